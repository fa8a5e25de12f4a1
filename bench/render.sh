#!/usr/bin/env bash
# Rendering benchmark (issue: out-of-core GPU ray casting). In one run, on this machine:
#  in-core: 512x512 frames of the 256^3 phantom and of ch2better, 12 views 30 degrees apart,
#    one-voxel sample distance, the same transfer function, unshaded and shaded, for
#    volvault render and VTK 9's vtkGPUVolumeRayCastMapper and
#    vtkFixedPointVolumeRayCastMapper on the same OpenGL (llvmpipe here);
#  out-of-core: the 1024^3 phantom with 256 MiB caches: time to the first image, time to the
#    converged image, bricks loaded.
# Usage: bench/render.sh [--dir DIR] [--skip-ooc]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
dir=${BENCH_DIR:-$here/data/bench}
ooc=1
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --skip-ooc) ooc=0; shift ;;
    *) echo "bench/render.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
/usr/bin/python3 -c "import vtk" 2>/dev/null || { echo "bench/render.sh: needs python3-vtk9 (apt-get install python3-vtk9 xvfb)" >&2; exit 1; }
command -v xvfb-run >/dev/null || { echo "bench/render.sh: needs xvfb (apt-get install xvfb)" >&2; exit 1; }
mkdir -p "$dir"
cd "$dir"
echo "VolVault render benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs"
. "$here/bench/render_data.sh"

# Both programs render the same 12 views: VTK's camera is placed as `--orbit` places ours.
orbit=0,20,1.8

ours() { # STORE TF SHADE -> "ms Msamples/s" of the converged frames of 12 views
    local flag=""
    [ "$3" = shade ] || flag=--no-shading
    local out
    out=$("$vv" render "$1" --tf "$2" --size 512x512 --step 1 --orbit "$orbit" --frames 12 --spin 30 \
        $flag -o "$dir/frame.png")
    echo "$out" | sed -n 's/.*final frames \([0-9.]*\) ms (GPU [0-9.]* ms, \([0-9.]*\) Msamples\/s).*/\1 \2/p'
}

row() { # NAME STORE GSTORE TF HEADER RAW X Y Z TYPE SX SY SZ (GSTORE: with gradients)
    local name=$1 store=$2 gstore=$3 tf=$4 header=$5
    shift 5
    for shade in noshade shade; do
        local vg vf best
        vg=$(xvfb-run -a /usr/bin/python3 "$here/bench/vtk_render.py" gpu "$@" "$tf" "$shade" "$header" "$orbit" 2>/dev/null | awk '/Mapper/ {print $2}')
        vf=$(xvfb-run -a /usr/bin/python3 "$here/bench/vtk_render.py" fixed "$@" "$tf" "$shade" "$header" "$orbit" 2>/dev/null | awk '/Mapper/ {print $2}')
        best=$(awk -v a="$vg" -v b="$vf" 'BEGIN { print (a < b ? a : b) }')
        local kinds=plain
        [ "$shade" = shade ] && kinds="plain gradients"
        for kind in $kinds; do
            local o s=$store label=$shade
            [ "$kind" = gradients ] && { s=$gstore; label=shade+g; }
            o=$(ours "$s" "$tf" "$shade")
            printf '%-12s %-8s %14s %14s %14s %12s %10s\n' "$name" "$label" "${o%% *}" "$vg" "$vf" \
                "${o##* }" "$(awk -v b="$best" -v o="${o%% *}" 'BEGIN { printf "%.2fx", b / o }')"
        done
    done
}

echo
echo "== in-core: 512x512, 12 views, step 1 voxel, mean ms per converged frame =="
printf '%-12s %-8s %14s %14s %14s %12s %10s\n' volume shading "volvault" "VTK GPU" "VTK fixed" "Msamples/s" "speedup"
row phantom256 phantom256.vv phantom256g.vv bone.json 0 phantom256.raw 256 256 256 u16 1 1 1
row ch2better ch2better.vv ch2betterg.vv brain.json 352 ch2better.nii 301 370 316 u8 0.5 0.5 0.5
renderer=$("$vv" render phantom256.vv --size 8x8 -o "$dir/tiny.png" --verbose 2>&1 | sed -n 's/.*GL_RENDERER //p')
echo "(speedup: the faster VTK mapper's ms over volvault's; shade+g: the store with the gradient"
echo " channel, against the same VTK shaded figures; GL_RENDERER $renderer)"

if [ "$ooc" = 1 ]; then
    echo
    echo "== out-of-core: 1024^3 phantom (2 GiB), 512x512, --cpu-cache 256M --gpu-cache 256M =="
    [ -f phantom1024.raw ] || "$vv" phantom --size 1024 -o phantom1024 --quiet >/dev/null
    [ -d phantom1024.vv ] || "$vv" ingest phantom1024.raw --dims 1024,1024,1024 --type u16 -o phantom1024.vv --quiet >/dev/null
    sync
    for mode in first converged; do
        flag=""
        [ $mode = first ] && flag="--max-wait 0"
        t0=$(date +%s.%N)
        out=$("$vv" render phantom1024.vv --tf bone.json --size 512x512 --cpu-cache 256M --gpu-cache 256M $flag -o "$dir/ooc-$mode.png")
        t1=$(date +%s.%N)
        printf '%-10s %8.2f s  %s\n' "$mode" "$(echo "$t1 - $t0" | bc -l)" \
            "$(echo "$out" | sed -n 's/.*\(levels [0-9.]*\) (pixel error [0-9.]*), [0-9]* holes, \(.*wanted\), \([0-9]*\) loaded.*/\1, \2, \3 bricks loaded/p')"
    done
fi
