#!/usr/bin/env bash
# First-image benchmark (issue: one renderer; the first sharp image fast). In one run, on
# this machine:
#  - one 512x512 shaded image of ch2better with the same transfer function (brain.json) and
#    camera, process start to PNG: `volvault render` of the store as `volvault ingest`
#    makes it by default (gradients from central differences, as VTK's mappers compute
#    them), and of one ingested with --gradients, against VTK 9's fixed-point and GPU
#    mappers scripted in Python (start-up and reading the NIfTI included), each the median
#    and the best of RUNS runs;
#  - the quick start's label image (`render --labels-mode surface` of the 256^3 phantom):
#    wall time and peak RSS, and its converged frame against the shaded DVR frame of the
#    same store.
# Usage: bench/first_image.sh [--dir DIR] [--runs N]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
dir=${BENCH_DIR:-$here/data/bench}
runs=5
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    *) echo "bench/first_image.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
/usr/bin/python3 -c "import vtk" 2>/dev/null || { echo "bench/first_image.sh: needs python3-vtk9 (apt-get install python3-vtk9 xvfb)" >&2; exit 1; }
command -v xvfb-run >/dev/null || { echo "bench/first_image.sh: needs xvfb (apt-get install xvfb)" >&2; exit 1; }
mkdir -p "$dir"
cd "$dir"
echo "VolVault first-image benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs"
nii=/usr/share/mricron/templates/ch2better.nii.gz
[ -d ch2better.vv ] || "$vv" ingest "$nii" -o ch2better.vv --quiet >/dev/null
[ -d ch2betterg.vv ] || "$vv" ingest "$nii" --gradients -o ch2betterg.vv --quiet >/dev/null
[ -f phantom256.nhdr ] || "$vv" phantom --size 256 -o phantom256 --quiet >/dev/null
[ -d phantom256l.vv ] || "$vv" ingest phantom256.nhdr --labels phantom256-labels.nhdr \
    --label-names phantom256-labels.txt --gradients -o phantom256l.vv --quiet >/dev/null
cat >brain.json <<'TF'
{"points": [[40, 0.6, 0.3, 0.2, 0], [80, 0.95, 0.75, 0.6, 0.05], [130, 1, 1, 0.95, 0.3]]}
TF

# RUNS timings of a command: "median best peak_rss_mib" (wall seconds).
timed() {
    local t=()
    local rss=0
    local f
    f=$(mktemp)
    for _ in $(seq 1 "$runs"); do
        /usr/bin/time -o "$f" -f "%e %M" "$@" >/dev/null 2>&1 || { echo "failed: $*" >&2; exit 1; }
        local line
        line=$(tail -1 "$f")
        t+=("${line% *}")
        local m=${line#* }
        [ "$m" -gt "$rss" ] && rss=$m
    done
    rm -f "$f"
    printf '%s\n' "${t[@]}" | sort -g | awk -v rss="$rss" '{a[NR] = $1} END {
        printf "%.2f %.2f %.0f\n", a[int((NR + 1) / 2)], a[1], rss / 1024 }'
}

echo
echo "ch2better, 512x512, shaded, brain.json, orbit 30,20,1.8, step 0.5 voxel: process start to PNG"
printf '%-34s %10s %8s %10s\n' program "median s" "best s" "peak MiB"
ours=$(timed "$vv" render ch2better.vv --tf brain.json -o "$dir/first-vv.png")
printf '%-34s %10s %8s %10s\n' "volvault render" $ours
oursg=$(timed "$vv" render ch2betterg.vv --tf brain.json -o "$dir/first-vvg.png")
printf '%-34s %10s %8s %10s\n' "volvault render, stored gradients" $oursg
for m in fixed gpu; do
    out=$(xvfb-run -a -s "-screen 0 1024x768x24" bash -c "$(declare -f timed); runs=$runs; timed /usr/bin/python3 $here/bench/vtk_first_image.py $m $nii brain.json 0.5 $dir/first-vtk-$m.png")
    name=vtkFixedPointVolumeRayCastMapper
    [ $m = gpu ] && name=vtkGPUVolumeRayCastMapper
    printf '%-34s %10s %8s %10s\n' "$name" $out
    eval "vtk_$m=\"$out\""
done
best_vtk=$(printf '%s\n%s\n' "${vtk_fixed%% *}" "${vtk_gpu%% *}" | sort -g | head -1)
awk -v a="${ours%% *}" -v g="${oursg%% *}" -v b="$best_vtk" 'BEGIN {
    printf "volvault / faster VTK mapper (medians): %.2fx (target <= 0.5x); stored gradients %.2fx\n", a / b, g / b }'

echo
echo "Quick start's label image: render phantom256 --labels-mode surface --labels 1:off,2:opacity=0.3"
lab=$(timed "$vv" render phantom256l.vv --labels-mode surface --labels 1:off,2:opacity=0.3 -o "$dir/labels.png")
echo "wall: median ${lab%% *} s (best $(echo "$lab" | cut -d' ' -f2) s), peak RSS $(echo "$lab" | cut -d' ' -f3) MiB (targets < 3 s, <= 300 MiB)"
frame() { "$vv" render phantom256l.vv "$@" -o "$dir/frame.png" | sed -n 's/.*final frames \([0-9.]*\) ms.*/\1/p'; }
fl=$(frame --labels-mode surface --labels 1:off,2:opacity=0.3)
fd=$(frame --tf ct-bone)
awk -v l="$fl" -v d="$fd" 'BEGIN { printf "converged frame: label surfaces %.1f ms, shaded DVR (ct-bone) %.1f ms: %.2fx (target <= 1.5x)\n", l, d, l / d }'
