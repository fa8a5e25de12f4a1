#!/usr/bin/env bash
# The ray tracer (issue: the VolVis tools, part 1). In one run, on the 256^3 phantom with the
# ct-bone TF, 512x512, 3 views 30 degrees apart, converged: the shaded DVR frame of the ray
# caster with one light (the baseline), then `render --trace` with 1, 2 and 3 lights and
# shadows, each frame's time beside the baseline's, and the part of it spent filling the
# shadow grids (a still view reuses them: the frame without that part is the one a still
# view redraws). Then the mirror scene (a reflective sphere beside the volume, its shadow
# on it) with 2 bounces.
# Usage: bench/trace.sh [--dir DIR] [--size WxH] [--shadow-res N]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
dir=${BENCH_DIR:-$here/data/bench}
size=512x512
res=64
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --size) size=$2; shift 2 ;;
    --shadow-res) res=$2; shift 2 ;;
    *) echo "bench/trace.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
[ -f phantom256.nhdr ] || "$vv" phantom --size 256 -o phantom256 --quiet >/dev/null
[ -d phantom256.vv ] || "$vv" ingest phantom256.nhdr -o phantom256.vv --quiet >/dev/null
L1='{"type": "directional", "direction": [0.6, -0.5, 0.6]}'
L2='{"type": "directional", "direction": [-0.7, -0.3, 0.4], "color": [0.6, 0.7, 1]}'
L3='{"type": "point", "position": [128, -200, 300], "color": [1, 0.9, 0.7], "attenuation": [1, 0, 0]}'
vol='{"store": "phantom256.vv", "tf": "ct-bone"}'
echo "{\"lights\": [$L1], \"volumes\": [$vol]}" >t1.world.json
echo "{\"lights\": [$L1, $L2], \"volumes\": [$vol]}" >t2.world.json
echo "{\"lights\": [$L1, $L2, $L3], \"volumes\": [$vol]}" >t3.world.json
cat >tm.world.json <<EOF
{"background": [0.1, 0.1, 0.15], "lights": [$L1],
 "volumes": [$vol],
 "surfaces": [{"shape": {"sphere": {"center": [128, -90, 128], "radius": 70}},
               "color": [0.85, 0.85, 0.85], "reflectance": 0.7,
               "bounds": {"min": [56, -162, 56], "max": [200, -18, 200]}}]}
EOF
# Per image: the last frame's total and shadow-grid times (ms), averaged over the images.
run() {
    local w=$1
    shift
    "$vv" render "$w" -o "${w%.world.json}.png" --size "$size" --orbit 30,20,1.6 --frames 3 \
        --spin 30 --shadow-res "$res" --verbose "$@" 2>&1 | awk '
        /: frame [0-9]+:/ {
            match($0, /total [0-9.]+ ms/); tt += substr($0, RSTART + 6, RLENGTH - 9); n++ }
        /ray tracer: shadow grids/ {
            match($0, /grids [0-9.]+ ms/); ss += substr($0, RSTART + 6, RLENGTH - 9) }
        END { if (n) printf "%.1f %.1f\n", tt / n, ss / n; else print "nan nan" }'
}
echo "== ray tracer: 256^3 phantom, ct-bone, $size, 3 views, converged, shadow grid $res =="
printf '%-40s %12s %10s %14s %12s\n' scene "frame (ms)" "x DVR" "shadows (ms)" "x DVR still"
read -r base _ < <(run t1.world.json)
printf '%-40s %12.1f %10.2f %14s %12s\n' "ray caster, shaded DVR, 1 light" "$base" 1 - -
for k in 1 2 3; do
    read -r ms sh < <(run t$k.world.json --trace)
    printf '%-40s %12.1f %10.2f %14.1f %12.2f\n' "--trace, $k light(s), shadows" "$ms" \
        "$(echo "$ms / $base" | bc -l)" "$sh" "$(echo "($ms - $sh) / $base" | bc -l)"
done
read -r ms sh < <(run tm.world.json --trace)
printf '%-40s %12.1f %10.2f %14.1f %12.2f\n' "--trace, mirror sphere, 2 bounces" "$ms" \
    "$(echo "$ms / $base" | bc -l)" "$sh" "$(echo "($ms - $sh) / $base" | bc -l)"
cp tm_0000.png tm-trace.png 2>/dev/null || true
read -r ms _ < <(run tm.world.json)
printf '%-40s %12.1f %10.2f %14s %12s\n' "ray caster, the same mirror scene" "$ms" \
    "$(echo "$ms / $base" | bc -l)" - -
# The VolVis figure: an MRI head (MRIcron's ch2better, bench/render_data.sh makes its store)
# beside a mirror sphere: its reflection in the sphere and its shadow on it.
if [ -d ch2better.vv ]; then
    cat >head.world.json <<'EOF'
{"background": [0.08, 0.08, 0.12],
 "lights": [{"type": "directional", "direction": [-1, -0.35, 0.35]},
            {"type": "directional", "direction": [0.3, -1, 0.6], "color": [0.5, 0.55, 0.6]}],
 "volumes": [{"store": "ch2better.vv", "tf": "mri"}],
 "surfaces": [{"shape": {"sphere": {"center": [215, 92, 79], "radius": 55}},
               "color": [0.8, 0.8, 0.85], "reflectance": 0.75,
               "bounds": {"min": [158, 35, 22], "max": [272, 149, 136]}}],
 "view": {"eye": [60, -330, 150], "center": [140, 92, 79], "up": [0, 0, 1], "fov": 30,
          "size": [512, 384]}}
EOF
    out=$("$vv" render head.world.json --trace -o trace-head.png 2>&1 | tail -1)
    ms=$(echo "$out" | sed -n 's/.*final frames \([0-9.]*\) ms.*/\1/p')
    printf '%-40s %12.1f   (the MRI head and a mirror sphere, 512x384: trace-head.png)\n' \
        "--trace, ch2better and a mirror sphere" "$ms"
fi
echo "(images: t1_*.png .. t3_*.png, tm-trace.png, tm_*.png in $dir)"
