#!/usr/bin/env bash
# Marching cubes (issue: the VolVis tools, part 2). In one run, on an N^3 phantom with its
# five labels (default 1024, u8 labels): `volvault mesh --label all -o all.ply` (out-of-core,
# a brick row in memory, the file written while walking) and `volvault measure area --label
# all` (no file), at level 0 and level 1, against VTK's vtkDiscreteFlyingEdges3D on the same
# labels, whole volume in memory (bench/vtk_mesh.py): wall time, peak RSS, triangles, area.
# Inputs are in the page cache.
# Usage: bench/mesh.sh [--size N] [--dir DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
size=1024
dir=${BENCH_DIR:-$here/data/bench}
while [ $# -gt 0 ]; do
    case $1 in
    --size) size=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    *) echo "bench/mesh.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
p=mesh-p$size
[ -f "$p.nhdr" ] || "$vv" phantom --size "$size" -o "$p" --quiet >/dev/null
[ -d "$p.vv" ] || "$vv" ingest "$p.nhdr" --labels "$p-labels.nhdr" --label-names "$p-labels.txt" \
    -o "$p.vv" --quiet >/dev/null
cat "$p-labels.raw" "$p.vv"/* >/dev/null
echo "== marching cubes of every label: ${size}^3 phantom, 5 labels =="
printf '%-40s %9s %9s %12s %14s %12s\n' run "time (s)" "RSS MiB" triangles "area (mm^2)" "file MiB"
row() { # NAME CMD... (prints the time, RSS and, from --json, triangles and area)
    local name=$1; shift
    local out
    out=$( { /usr/bin/time -f 'TIME %e %M' "$@" >"$p.json"; } 2>&1 | grep '^TIME')
    local t kb tri area fsz=""
    t=$(echo "$out" | cut -d' ' -f2)
    kb=$(echo "$out" | cut -d' ' -f3)
    read -r tri area < <(/usr/bin/python3 -c "
import json; j = json.load(open('$p.json'))
print(sum(s['triangles'] for s in j['surfaces']), sum(s['area'] for s in j['surfaces']))")
    [ -f all.ply ] && fsz=$(echo "$(stat -c %s all.ply) / 1048576" | bc)
    printf '%-40s %9.2f %9.1f %12s %14.6g %12s\n' "$name" "$t" "$(echo "$kb / 1024" | bc -l)" \
        "$tri" "$area" "${fsz:--}"
    rm -f all.ply
}
row "volvault mesh --label all -o all.ply" "$vv" mesh "$p.vv" --label all -o all.ply --json --quiet
row "volvault measure area --label all" "$vv" measure "$p.vv" area --label all --json --quiet
row "volvault mesh --level 1 -o all.ply" "$vv" mesh "$p.vv" --label all --level 1 -o all.ply \
    --json --quiet
out=$( { /usr/bin/time -f 'TIME %e %M' /usr/bin/python3 "$here/bench/vtk_mesh.py" \
    "$p-labels.raw" "$size" "$size" "$size" 5; } 2>&1)
read -r rd fe tri area < <(echo "$out" | grep -v '^TIME')
tm=$(echo "$out" | grep '^TIME')
printf '%-40s %9.2f %9.1f %12s %14.6g %12s\n' "VTK DiscreteFlyingEdges3D (surface only)" "$fe" \
    "$(echo "$(echo "$tm" | cut -d' ' -f3) / 1024" | bc -l)" "$tri" "$area" -
printf '%-40s %9.2f\n' "  VTK, reading the raw labels" "$rd"
printf '%-40s %9.2f\n' "  VTK, process total" "$(echo "$tm" | cut -d' ' -f2)"
rm -f "$p.json"
