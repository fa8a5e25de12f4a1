#!/usr/bin/env bash
# End-to-end through the command: phantom -> ingest -> info -> extract, bit-exact at level 0,
# and the same for Debian's mricron-data ch2 with the AAL atlas and its label table.
# Usage: roundtrip.sh VOLVAULT
set -u
vv=$1
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvrt-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fails=0
passes=0
check() { # NAME COMMAND...
    local name=$1
    shift
    if "$@" >/dev/null 2>err.txt; then
        passes=$((passes + 1))
        echo "ok   $name"
    else
        fails=$((fails + 1))
        echo "FAIL $name: $(head -c 400 err.txt)"
    fi
}

check version "$vv" --version
check help "$vv" help
for c in ingest info extract phantom help; do
    check "help_$c" "$vv" help "$c"
done
check phantom "$vv" phantom --size 70,50,41 --seed 3 -o ph --quiet
check ingest "$vv" ingest ph.nhdr --labels ph-labels.nhdr --label-names ph-labels.txt \
    --gradients --brick 16 -o ph.vv --quiet
check info_text sh -c "'$vv' info ph.vv | grep -q 'ph.vv (complete)'"
check info_json sh -c "'$vv' info ph.vv --json | grep -q '\"name\": \"vessel\"'"
check extract_scalar "$vv" extract ph.vv -o s.raw
check scalar_bit_exact cmp s.raw ph.raw
check extract_labels "$vv" extract ph.vv --channel label -o l.raw
check labels_bit_exact cmp l.raw ph-labels.raw
check extract_nrrd "$vv" extract ph.vv -o s.nrrd
check nrrd_payload sh -c "tail -c $((70 * 50 * 41 * 2)) s.nrrd | cmp - ph.raw"
check nrrd_reingest "$vv" ingest s.nrrd -o s.vv --quiet
# --verbose: the stages' waits, printed by the command (the library only reports them).
check ingest_verbose sh -c "'$vv' ingest s.nrrd -o sv.vv --quiet --verbose 2>&1 | grep -q 'ingest stages: bricker waited'"
check extract_again "$vv" extract s.vv -o s2.raw
check reingest_bit_exact cmp s2.raw ph.raw
# A box: rows 10..19 of slices 5..6, the whole x range.
check extract_box "$vv" extract ph.vv --box 0,10,5,70,20,7 -o box.raw
check box_bit_exact sh -c "
  for z in 5 6; do dd if=ph.raw bs=140 skip=\$((z * 50 + 10)) count=10 2>/dev/null; done | cmp - box.raw"
check extract_level1 "$vv" extract ph.vv --level 1 -o l1.nrrd
check level1_size sh -c "test \$(stat -c %s l1.nrrd) -gt $((35 * 25 * 21 * 2))"
# The other codecs: the same voxels in every channel, the codec named by info and in the
# records, verify --deep clean, and a bad --codec refused.
check extract_gradients "$vv" extract ph.vv --channel gradient -o g.raw
for codec in lz4 zstd; do
    check "ingest_$codec" "$vv" ingest ph.nhdr --labels ph-labels.nhdr --label-names ph-labels.txt \
        --gradients --brick 16 --codec "$codec" -o "ph-$codec.vv" --quiet
    check "info_codec_$codec" sh -c "'$vv' info ph-$codec.vv --json | grep -q '\"codec\": \"$codec\"'"
    check "verify_$codec" "$vv" verify "ph-$codec.vv" --deep
    for ch in scalar label gradient; do
        check "extract_${ch}_$codec" "$vv" extract "ph-$codec.vv" --channel "$ch" -o "$ch-$codec.raw"
    done
    check "scalar_exact_$codec" cmp scalar-$codec.raw ph.raw
    check "labels_exact_$codec" cmp label-$codec.raw ph-labels.raw
    check "gradients_equal_$codec" cmp gradient-$codec.raw g.raw
    check "level2_equal_$codec" sh -c "'$vv' extract ph-$codec.vv --level 2 -o a-$codec.raw &&
        '$vv' extract ph.vv --level 2 -o b-$codec.raw && cmp a-$codec.raw b-$codec.raw"
done
check smaller_zstd sh -c "test \$(stat -c %s ph-zstd.vv/bricks.db) -lt \$(stat -c %s ph.vv/bricks.db)"
check codec_refused sh -c "'$vv' ingest ph.nhdr --codec lzma -o bad.vv 2>cerr.txt;
    test \$? -ne 0 && grep -q 'lzo, lz4 or zstd' cerr.txt && test ! -e bad.vv"
check extract_exists_refused sh -c "! '$vv' extract ph.vv -o s.raw"
check force_replace "$vv" ingest ph.nhdr -o ph.vv --force --quiet
check replaced_has_no_labels sh -c "! '$vv' info ph.vv | grep -q 'channel label'"

tpl=/usr/share/mricron/templates
if [ -f "$tpl/ch2.nii.gz" ]; then
    check mricron_ingest "$vv" ingest "$tpl/ch2.nii.gz" --labels "$tpl/aal.nii.gz" \
        --label-names "$tpl/aal.nii.txt" -o ch2.vv --quiet
    check mricron_scalar "$vv" extract ch2.vv -o ch2.raw
    check mricron_scalar_exact sh -c "zcat '$tpl/ch2.nii.gz' | tail -c +353 | cmp - ch2.raw"
    check mricron_labels "$vv" extract ch2.vv --channel label -o aal.raw
    check mricron_labels_exact sh -c "zcat '$tpl/aal.nii.gz' | tail -c +353 | cmp - aal.raw"
    check mricron_table sh -c "'$vv' info ch2.vv --json | grep -q 'Precentral_L'"
    check mricron_colours sh -c "'$vv' info ch2.vv --json | grep -q '\"rgb\"'"
else
    echo "FAIL mricron-data is not installed ($tpl/ch2.nii.gz)"
    fails=$((fails + 1))
fi
echo "$passes passed, $fails failed"
[ "$fails" -eq 0 ]
