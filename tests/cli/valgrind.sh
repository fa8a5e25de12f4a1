#!/usr/bin/env bash
# The suite's CPU-side cases once under valgrind memcheck, zero reports wanted (definite
# leaks included; Berkeley DB's documented uninitialised-padding reports are suppressed, see
# tests/valgrind.supp). GPU cases are left to ASan: llvmpipe under memcheck takes hours.
# Usage: valgrind.sh BUILD_DIR
set -u
build=$1
here=$(cd "$(dirname "$0")/.." && pwd)
command -v valgrind >/dev/null || { echo "valgrind.sh: valgrind is missing (apt-get install valgrind)"; exit 1; }
vg() {
    valgrind -q --suppressions="$here/valgrind.supp" --error-exitcode=9 --leak-check=full \
        --errors-for-leak-kinds=definite "$@"
}
fails=0
run() { # NAME CMD...
    local name=$1
    shift
    if vg "$@" >"$tmp/out.log" 2>&1; then
        echo "ok   $name"
    else
        echo "FAIL $name"
        tail -40 "$tmp/out.log"
        fails=$((fails + 1))
    fi
}
tmp=$(mktemp -d "${TMPDIR:-/tmp}/vvvg-XXXXXX")
trap 'rm -rf "$tmp"' EXIT
t=$build/tests
run common "$t/test_common"
run store "$t/test_store"
for c in readers_raw readers_nrrd readers_nifti readers_mhd readers_tiff pyramid_levels \
    label_rule odd_sizes uniform_absent gradients refusals label_tables; do
    run "ingest.$c" "$t/test_ingest" "$c"
done
for c in brute_compare refusals real_aal; do run "stats.$c" "$t/test_stats" "$c"; done
for c in table closed; do run "mesh.$c" "$t/test_mesh" "$c"; done
for c in lut_spec slice_aniso slice_hippocampus compose_views; do run "labels.$c" "$t/test_labels" "$c"; done
for f in "$t"/fuzz/fuzz_*; do
    n=$(basename "$f")
    run "$n" "$f" "$here/fuzz/corpus/${n#fuzz_}"
done
# The command line on a store: ingest, info, verify, stats, slice, histogram.
vv=$build/volvault
"$vv" phantom --size 48 -o "$tmp/p" --quiet >/dev/null
run cli.ingest "$vv" ingest "$tmp/p.nhdr" --labels "$tmp/p-labels.nhdr" --label-names "$tmp/p-labels.txt" -o "$tmp/p.vv" --quiet
run cli.info "$vv" info "$tmp/p.vv"
run cli.verify "$vv" verify "$tmp/p.vv" --deep
run cli.stats "$vv" stats "$tmp/p.vv" --json --quiet
run cli.slice "$vv" slice "$tmp/p.vv" --plane 24,24,24,1,1,1 --overlay both -o "$tmp/s.png"
run cli.histogram "$vv" histogram "$tmp/p.vv" --label bone -o "$tmp/h" --quiet
run cli.mesh_ply "$vv" mesh "$tmp/p.vv" --label all -o "$tmp/m.ply" --quiet
run cli.mesh_stl "$vv" mesh "$tmp/p.vv" --iso 1200 -o "$tmp/m.stl" --quiet
run cli.measure_volume "$vv" measure "$tmp/p.vv" volume --ball 20,20,20,9 --label bone --histogram 8 --json --quiet
# Formats: OME-Zarr out and in (v2 and v3 with shards), NIfTI out, a JPEG-lossless DICOM in.
run cli.export_zarr2 "$vv" export "$tmp/p.vv" -o "$tmp/e2.zarr" --quiet
run cli.export_zarr3 "$vv" export "$tmp/p.vv" -o "$tmp/e3.zarr" --zarr 3 --chunk 16 --quiet
run cli.ingest_zarr2 "$vv" ingest "$tmp/e2.zarr" --labels "$tmp/e2.zarr/labels/label" -o "$tmp/z2.vv" --quiet
run cli.ingest_zarr3 "$vv" ingest "$tmp/e3.zarr" -o "$tmp/z3.vv" --quiet --codec zstd
run cli.extract_nifti "$vv" extract "$tmp/z3.vv" -o "$tmp/z3.nii.gz"
run cli.ingest_dicom "$vv" ingest "$here/fuzz/corpus/dicom/ct-jpeg" -o "$tmp/d.vv" --quiet
echo "$fails failed"
[ "$fails" -eq 0 ]
