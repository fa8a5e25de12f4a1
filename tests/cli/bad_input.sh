#!/usr/bin/env bash
# Bad input gets one clear line on stderr naming the file, a non-zero exit, and leaves no
# store behind (neither OUT nor OUT.partial). Usage: bad_input.sh VOLVAULT MKBAD
set -u
vv=$1
mkbad=$2
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvcli-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
"$mkbad" . || exit 1
fails=0
passes=0

# expect NAME WANT_IN_MESSAGE -- volvault ARGS...
expect() {
    local name=$1 want=$2
    shift 3
    rm -rf out.vv out.vv.partial
    "$vv" "$@" >stdout.txt 2>stderr.txt
    local rc=$? lines
    lines=$(wc -l <stderr.txt)
    local msg
    msg=$(cat stderr.txt)
    local ok=1
    [ "$rc" -ne 0 ] || { echo "FAIL $name: exit status 0"; ok=0; }
    [ "$lines" -eq 1 ] || { echo "FAIL $name: $lines lines on stderr:"; cat stderr.txt; ok=0; }
    case "$msg" in *"$want"*) ;; *) echo "FAIL $name: message lacks '$want': $msg"; ok=0 ;; esac
    [ ! -e out.vv ] || { echo "FAIL $name: out.vv was left"; ok=0; }
    [ ! -e out.vv.partial ] || { echo "FAIL $name: out.vv.partial was left"; ok=0; }
    if [ $ok -eq 1 ]; then
        passes=$((passes + 1))
        echo "ok   $name: $msg"
    else
        fails=$((fails + 1))
    fi
}

expect truncated_raw "short.raw" -- ingest short.raw --dims 64,64,64 --type u16 -o out.vv
expect size_mismatch "long.raw" -- ingest long.raw --dims 64,64,64 --type u8 -o out.vv
expect unknown_type "u12" -- ingest long.raw --dims 64,64,64 --type u12 -o out.vv
expect raw_without_dims "needs both --dims and --type" -- ingest long.raw --type u16 -o out.vv
expect zero_dim "long.raw" -- ingest long.raw --dims 64,0,64 --type u16 -o out.vv
expect bad_spacing "--spacing" -- ingest long.raw --dims 64,64,64 --type u16 --spacing 1,-1,1 -o out.vv
expect nrrd_bad_type "badtype.nrrd" -- ingest badtype.nrrd -o out.vv
expect nrrd_huge "huge.nrrd" -- ingest huge.nrrd -o out.vv
expect nrrd_negative "negative.nrrd" -- ingest negative.nrrd -o out.vv
expect mhd_huge "huge.mhd" -- ingest huge.mhd -o out.vv
expect mhd_short_data "short.raw" -- ingest short.mhd -o out.vv
expect nifti_negative "negdim.nii" -- ingest negdim.nii -o out.vv
expect nifti_huge "hugedim.nii" -- ingest hugedim.nii -o out.vv
expect nifti_zero_spacing "zerospacing.nii: pixdim[2] is 0" -- ingest zerospacing.nii -o out.vv
expect nifti_negative_spacing "negspacing.nii: pixdim[3] is -2" -- ingest negspacing.nii -o out.vv
expect nrrd_negative_spacing "negspacing.nrrd: axis 1 has spacing -1" -- ingest negspacing.nrrd -o out.vv
expect nifti_type "float128.nii" -- ingest float128.nii -o out.vv
expect nifti_bad_datatype "baddt.nii: NIfTI datatype 7777 is none NIfTI defines" -- ingest baddt.nii -o out.vv
expect nifti2_huge "hugedim2.nii: NIfTI dimension 1 is 2199023255552" -- ingest hugedim2.nii -o out.vv
expect nifti2_cut "cut2.nii: too short for a NIfTI-2 header" -- ingest cut2.nii -o out.vv
expect nifti2_series_no_time "series2.nii: the image has 3 time points: pick one with --time" -- ingest series2.nii -o out.vv
expect nifti2_series_past "series2.nii: --time 3 is past the image's 3 time points (0..2)" -- ingest series2.nii --time 3 -o out.vv
expect nifti2_series_short "short2.nii" -- ingest short2.nii --time 2 -o out.vv
expect time_on_3d "long.raw: --time and --channel pick a volume of a 4D or 5D NIfTI or Zarr image" -- ingest long.raw --dims 64,64,128 --type u8 --time 0 -o out.vv
expect time_not_number "--time" -- ingest series2.nii --time two -o out.vv
expect tiff_rgb "rgb.tif: 3 samples of 8 bits per pixel" -- ingest rgb.tif -o out.vv
# A tiled stack cut before its last page's directory, and one whose first tile is damaged.
head -c $(($(stat -c %s tiled.tif) - 40)) tiled.tif >tiled-cut.tif
expect tiff_cut "tiled-cut.tif: cannot read page 2" -- ingest tiled-cut.tif -o out.vv
cp tiled.tif tiled-bad.tif
printf '\377\377\377\377\377\377\377\377\377\377\377\377\377\377\377\377' |
    dd of=tiled-bad.tif bs=1 seek=10 conv=notrunc 2>/dev/null
expect tiff_bad_tile "ingest: tiled-bad.tif: cannot read the tile at 0,0" -- ingest tiled-bad.tif -o out.vv
expect nifti_truncated_gz "cut.nii.gz" -- ingest cut.nii.gz -o out.vv
expect nifti_not_gzip "notgzip.nii.gz" -- ingest notgzip.nii.gz -o out.vv
expect missing_input "nothere.nii: cannot open" -- ingest nothere.nii -o out.vv
expect directory_as_raw "not a regular file" -- ingest . --dims 4,4,4 --type u8 -o out.vv
expect unknown_format "data.xyz" -- ingest data.xyz -o out.vv
expect unwritable_output "no-such-dir/out.vv" -- ingest good.nii.gz -o no-such-dir/out.vv
expect tiny_budget "needs at least" -- ingest good.nii.gz --memory 1M -o out.vv
expect labels_mismatch "labels grid" -- ingest long.raw --dims 64,64,32 --type u32 --labels good.nii.gz -o out.vv
expect bad_option "--frobnicate" -- ingest good.nii.gz --frobnicate -o out.vv
expect bad_threads "--threads" -- ingest good.nii.gz --threads 0 -o out.vv
expect no_output "-o STORE" -- ingest good.nii.gz

# An existing store is kept as it was without --force.
rm -rf keep.vv
"$vv" ingest good.nii.gz -o keep.vv --quiet >/dev/null 2>&1 || { echo "FAIL: good input refused"; fails=$((fails + 1)); }
# One time point of the NIfTI-2 series: extract gives back exactly its 64 bytes.
if "$vv" ingest series2.nii --time 1 -o s2.vv --quiet >/dev/null 2>&1 &&
    "$vv" extract s2.vv -o s2.raw >/dev/null 2>&1 &&
    tail -c +$((544 + 64 + 1)) series2.nii | head -c 64 | cmp -s - s2.raw; then
    passes=$((passes + 1))
    echo "ok   nifti2_series_time: time point 1 extracts bit-exact"
else
    echo "FAIL nifti2_series_time: time point 1 of series2.nii does not round-trip"
    fails=$((fails + 1))
fi
before=$(cd keep.vv && ls -l bricks.db meta.db)
expect existing_store "keep.vv already exists" -- ingest good.nii.gz -o keep.vv
after=$(cd keep.vv && ls -l bricks.db meta.db)
[ "$before" = "$after" ] || { echo "FAIL existing_store: store changed"; fails=$((fails + 1)); }
# A failed --force ingest leaves the old store in place.
"$vv" ingest cut.nii.gz -o keep.vv --force --quiet >/dev/null 2>&1 && { echo "FAIL: cut input accepted"; fails=$((fails + 1)); }
"$vv" info keep.vv >/dev/null 2>&1 || { echo "FAIL force_failure: old store lost"; fails=$((fails + 1)); }
expect info_not_store "nothere.vv" -- info nothere.vv
expect extract_no_channel "no label channel" -- extract keep.vv --channel label -o x.raw
expect extract_bad_box "--box" -- extract keep.vv --box 0,0,0,65,64,64 -o x.raw
[ ! -e x.raw ] || { echo "FAIL: x.raw written"; fails=$((fails + 1)); }
expect render_no_store "nothere.vv" -- render nothere.vv -o r.png
expect render_no_output "-o OUT.png" -- render keep.vv
expect render_bad_mode "--mode" -- render keep.vv --mode xray -o r.png
expect render_bad_size "--size" -- render keep.vv --size 0x10 -o r.png
expect render_bad_orbit "--orbit" -- render keep.vv --orbit 1,2 -o r.png
expect render_bad_view "sideways" -- render keep.vv --view sideways -o r.png
expect render_bad_preset "xray" -- render keep.vv --tf xray -o r.png
expect render_missing_tf "none.json" -- render keep.vv --tf none.json -o r.png
printf '{"points": [[0, 1, 1, 1, 7]]}' > badtf.json
expect render_bad_tf "badtf.json" -- render keep.vv --tf badtf.json -o r.png
printf '{"points": ' > cuttf.json
expect render_cut_tf "cuttf.json" -- render keep.vv --tf cuttf.json -o r.png
expect render_bad_step "--step wants 0.05..4 voxels, got '4.5'" -- render keep.vv --step 4.5 -o r.png
if "$vv" render keep.vv --step 4 --size 16x16 -o step4.png >/dev/null 2>&1 && [ -s step4.png ]; then
    passes=$((passes + 1))
    echo "ok   render_step_4: --step 4 renders"
else
    echo "FAIL render_step_4: --step 4 refused or no image"
    fails=$((fails + 1))
fi
expect render_bad_cache "--gpu-cache" -- render keep.vv --gpu-cache lots -o r.png
expect render_tiny_gpu_cache "gpu-cache" -- render keep.vv --gpu-cache 100K -o r.png
expect render_bad_gpu "--gpu 7" -- render keep.vv --gpu 7 -o r.png
expect render_unwritable "no-such-dir/r.png" -- render keep.vv --size 16x16 -o no-such-dir/r.png
[ ! -e r.png ] || { echo "FAIL: r.png written by a failed render"; fails=$((fails + 1)); }
# Segmentations: label channels the store lacks, unknown label names, ids past 32 bits.
printf '\x07' > one.raw
printf '\x00\x00\x00\x00\x01\x00\x00\x00' > bigid.raw
expect label_id_32bit "label 4294967296 at voxel (0,0,0) does not fit in 32 bits" -- ingest one.raw --dims 1,1,1 --type u8 --labels bigid.raw --labels-type u64 -o out.vv
rm -rf lab.vv
"$vv" ingest good.nii.gz --labels good.nii.gz -o lab.vv --quiet >/dev/null 2>&1 || { echo "FAIL: labelled input refused"; fails=$((fails + 1)); }
expect render_no_labels "no label channel" -- render keep.vv --labels-mode surface --size 16x16 -o r.png
expect render_no_label2 "no label2 channel" -- render lab.vv --labels-mode compare --size 16x16 -o r.png
expect render_unknown_label "lab.vv: --labels: no label named 'thalamus'" -- render lab.vv --labels-mode surface --labels thalamus:on --size 16x16 -o r.png
expect render_label_range "outside 0..4294967295" -- render lab.vv --labels-mode surface --labels 4294967296:off --size 16x16 -o r.png
expect render_bad_label_action "unknown action" -- render lab.vv --labels-mode surface --labels 5:blue --size 16x16 -o r.png
expect render_bad_labels_mode "--labels-mode" -- render lab.vv --labels-mode xray -o r.png
expect render_bad_compare_view "--compare-view" -- render lab.vv --compare-view quad -o r.png
[ ! -e r.png ] || { echo "FAIL: r.png written by a failed render"; fails=$((fails + 1)); }
expect slice_unknown_label "no label named 'x*'" -- slice lab.vv --labels 'x*:on' -o s.png
expect slice_bad_index "lab.vv: slice index 64 outside 0..63" -- slice lab.vv --axis z --index 64 -o s.png
expect slice_bad_axis "--axis" -- slice lab.vv --axis w -o s.png
expect slice_zero_normal "normal is zero" -- slice lab.vv --plane 1,1,1,0,0,0 -o s.png
expect slice_no_label2 "lab.vv: the store has no label2 channel" -- slice lab.vv --channel label2 -o s.png
[ ! -e s.png ] || { echo "FAIL: s.png written by a failed slice"; fails=$((fails + 1)); }
expect stats_no_labels "no label channel" -- stats keep.vv
expect stats_no_label2 "no label2 channel" -- stats lab.vv --compare label2
expect stats_bad_channel "--channel" -- stats lab.vv --channel scalar
expect histogram_unknown_label "no label 'nosuch'" -- histogram lab.vv --label nosuch
expect histogram_label_range "no label '4294967296'" -- histogram lab.vv --label 4294967296
expect histogram_background "lab.vv: label 0 is the background" -- histogram lab.vv --label 0
"$vv" verify keep.vv --deep >/dev/null 2>&1 || { echo "FAIL verify: a good store has faults"; fails=$((fails + 1)); }
expect verify_not_store "nothere.vv" -- verify nothere.vv
expect unknown_command "frob" -- frob

echo "$passes passed, $fails failed"
[ "$fails" -eq 0 ]
