#!/usr/bin/env bash
# Key-frame movies (issue: the VolVis tools, part 3). In one run: `volvault animate` of a
# FRAMES-frame orbit (default 300, one turn, a key frame every 60 frames, smooth easing) of
# the N^3 phantom (default 1024, the TF bench/render.sh uses) at SIZE (default 512x512), every
# frame converged, into an H.264 MP4; prints the total and per-frame time and the peak RSS,
# beside one converged `volvault render` of the first view from a fresh process (the same
# frame as a one-off).
# Usage: bench/animate.sh [--size N] [--frames F] [--image WxH] [--dir DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
size=1024
frames=300
image=512x512
dir=${BENCH_DIR:-$here/data/bench}
while [ $# -gt 0 ]; do
    case $1 in
    --size) size=$2; shift 2 ;;
    --frames) frames=$2; shift 2 ;;
    --image) image=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    *) echo "bench/animate.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
p=p$size
# The store and TF of bench/lightfield.sh and bench/render.sh.
if [ ! -d "$p.vv" ]; then
    [ -f $p.nhdr ] || "$vv" phantom --size "$size" -o $p --quiet >/dev/null
    "$vv" ingest $p.nhdr -o "$p.vv" --quiet >/dev/null
fi
cat >bone.json <<'TF'
{"points": [[1174, 0.75, 0.6, 0.5, 0], [1324, 0.9, 0.8, 0.7, 0.08], [1824, 1, 0.95, 0.85, 0.4], [3024, 1, 1, 1, 0.8]]}
TF
w=${image%x*}
h=${image#*x}
steps=$((frames / 5))
{
    echo "{\"scene\": \"$p.vv\", \"fps\": 30, \"size\": [$w, $h], \"keyframes\": ["
    for k in 0 1 2 3 4; do
        printf '  {"view": {"orbit": [%d, 20, 1.6]}, "steps": %d, "easing": "smooth"%s},\n' \
            $((k * 72)) "$steps" "$([ $k = 0 ] && echo ", \"tf\": $(tr -d '\n' <bone.json)")"
    done
    echo '  {"view": {"orbit": [360, 20, 1.6]}}]}'
} >orbit.anim.json
total=$((5 * steps + 1))
echo "== volvault animate: ${total} frames of ${image}, the ${size}^3 phantom, converged, H.264 MP4 =="
out=$( { /usr/bin/time -f 'TIME %e %M' "$vv" animate orbit.anim.json -o orbit.mp4 --quiet; } 2>&1)
t=$(echo "$out" | grep '^TIME' | cut -d' ' -f2)
kb=$(echo "$out" | grep '^TIME' | cut -d' ' -f3)
one=$( { /usr/bin/time -f 'TIME %e %M' "$vv" render "$p.vv" --tf bone.json --orbit 0,20,1.6 \
    --size "$image" -o one.png >/dev/null; } 2>&1 | grep '^TIME')
printf '%-44s %10s %12s %14s\n' run "total (s)" "per frame (s)" "peak RSS (MiB)"
printf '%-44s %10.1f %12.3f %14.1f\n' "animate, $total frames into orbit.mp4" "$t" \
    "$(echo "$t / $total" | bc -l)" "$(echo "$kb / 1024" | bc -l)"
printf '%-44s %10.2f %12.3f %14.1f\n' "render of frame 0 alone (fresh process)" \
    "$(echo "$one" | cut -d' ' -f2)" "$(echo "$one" | cut -d' ' -f2)" \
    "$(echo "$(echo "$one" | cut -d' ' -f3) / 1024" | bc -l)"
ffprobe -v error -count_frames -select_streams v:0 \
    -show_entries stream=codec_name,width,height,nb_read_frames -of csv=p=0 orbit.mp4 |
    sed 's/^/ffprobe: /'
rm -f one.png
