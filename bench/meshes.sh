#!/usr/bin/env bash
# Meshes in the ray caster (issue: the VolVis tools, part 2). In one run, on the 256^3
# phantom with its labels, a semi-transparent TF, 512x512, 3 views 30 degrees apart: the
# converged frame time of the volume alone (the baseline), with the vessel mesh (`volvault
# mesh --label vessel`) inside it, and with every label's mesh at level 1 (soft tissue and
# bone at opacity 0.2); the meshes' triangles beside them.
# Usage: bench/meshes.sh [--dir DIR] [--size WxH]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
dir=${BENCH_DIR:-$here/data/bench}
size=512x512
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --size) size=$2; shift 2 ;;
    *) echo "bench/meshes.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
[ -f phantom256.nhdr ] || "$vv" phantom --size 256 -o phantom256 --quiet >/dev/null
[ -d meshp256.vv ] || "$vv" ingest phantom256.nhdr --labels phantom256-labels.nhdr \
    --label-names phantom256-labels.txt -o meshp256.vv --quiet >/dev/null
"$vv" mesh meshp256.vv --label vessel -o vessels.ply --quiet >/dev/null
"$vv" mesh meshp256.vv --label all --level 1 -o labels1.ply --quiet >/dev/null
tf='{"points": [[0,0,0,0,0],[900,0,0,0,0],[1100,0.9,0.6,0.5,0.01],[1900,0.9,0.6,0.5,0.01],[2100,1,1,0.9,0.05],[65535,1,1,0.9,0.05]]}'
vol="{\"store\": \"meshp256.vv\", \"tf\": $tf}"
echo "{\"volumes\": [$vol]}" >m0.world.json
echo "{\"volumes\": [$vol], \"meshes\": [{\"file\": \"vessels.ply\", \"color\": [0.9, 0.2, 0.2]}]}" >m1.world.json
echo "{\"volumes\": [$vol], \"meshes\": [{\"file\": \"labels1.ply\", \"color\": [0.8, 0.8, 0.7], \"opacity\": 0.2}]}" >m2.world.json
tris() { "$vv" world check "$1" | sed -n 's/.*, \([0-9]*\) triangles,.*/\1/p' | head -1; }
echo "== meshes in the ray caster: 256^3 phantom, $size, 3 views, converged =="
printf '%-44s %10s %12s %10s\n' scene triangles "frame (ms)" "x volume"
base=""
for s in m0 m1 m2; do
    out=$("$vv" render $s.world.json -o $s.png --size "$size" --orbit 30,20,1.4 --frames 3 \
        --spin 30 2>&1 | tail -1)
    ms=$(echo "$out" | sed -n 's/.*final frames \([0-9.]*\) ms.*/\1/p')
    [ -n "$base" ] || base=$ms
    name=$([ $s = m0 ] && echo "volume alone (baseline)" || { [ $s = m1 ] && echo "+ vessel mesh (level 0)" || echo "+ every label's mesh (level 1, opacity 0.2)"; })
    printf '%-44s %10s %12.1f %10.2f\n' "$name" "$([ $s = m0 ] && echo 0 || tris $s.world.json)" \
        "$ms" "$(echo "$ms / $base" | bc -l)"
done
