#!/usr/bin/env bash
# Matched-quality benchmark: VolVault against VTK 9 at the same image error rather than at the
# same step. For each case of bench/render.sh (the 256^3 phantom and ch2better; unshaded,
# shaded, shaded from the stored gradients), on this machine, in one run:
#  - a converged reference of each store: `volvault render --reference` (the CPU reference
#    caster, which shades from the stored gradients where the store has them) at a step of
#    1/8 voxel, no jitter, views 0 and 3 of bench/render.sh's 12 (orbit 0,20,1.8 and
#    90,20,1.8);
#  - VTK's vtkFixedPointVolumeRayCastMapper and vtkGPUVolumeRayCastMapper at step 1 (the mean ms
#    of the 12 views, each a complete frame) and at 1/8 voxel (its own converged image);
#  - VolVault at steps 0.25, 0.5, 0.75, 1, 1.5, 2, 3 and 4 voxels (the mean ms of the converged
#    frames of the same 12 views).
# Error: the PSNR of the pooled squared error over the 8-bit RGB of views 0 and 3 (vv_psnr).
# VolVault's error is against the reference. VTK's is measured two ways: against the same
# reference (as the issue defines the comparison: what a user sees against the converged
# image), and against VTK's own image at 1/8 voxel (the error its step alone adds, leaving
# out where VTK's lighting or TF conventions differ from VolVault's). Matched: the largest
# step of VolVault whose PSNR is at least the faster VTK mapper's at step 1, once for each
# bar; speedup: that mapper's ms over VolVault's ms at the matched step.
# Usage: bench/matched.sh [--dir DIR]   (MATCHED_CASES="phantom256:noshade" runs a subset)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
psnr=${VV_PSNR:-$(dirname "$vv")/bench/vv_psnr}
dir=${BENCH_DIR:-$here/data/bench}
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    *) echo "bench/matched.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
/usr/bin/python3 -c "import vtk" 2>/dev/null || { echo "bench/matched.sh: needs python3-vtk9 (apt-get install python3-vtk9 xvfb)" >&2; exit 1; }
command -v xvfb-run >/dev/null || { echo "bench/matched.sh: needs xvfb (apt-get install xvfb)" >&2; exit 1; }
[ -x "$psnr" ] || { echo "bench/matched.sh: no $psnr (build the vv_psnr target)" >&2; exit 1; }
mkdir -p "$dir/matched"
cd "$dir"
echo "VolVault matched-quality benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs, 512x512"
. "$here/bench/render_data.sh"
out=$dir/matched
steps="0.25 0.5 0.75 1 1.5 2 3 4"

vtk() { # MAPPER STEP PREFIX RAW X Y Z TYPE SX SY SZ TF SHADE HEADER -> mean ms
    local m=$1 st=$2 pre=$3
    shift 3
    local raw=$1 x=$2 y=$3 z=$4 ty=$5 sx=$6 sy=$7 sz=$8 tf=$9 sh=${10} hd=${11}
    xvfb-run -a /usr/bin/python3 "$here/bench/vtk_render.py" "$m" "$raw" "$x" "$y" "$z" "$ty" \
        "$sx" "$sy" "$sz" "$tf" "$sh" "$hd" 0,20,1.8 "$pre" "$st" 2>/dev/null |
        awk '/Mapper/ {print $2}'
}

ours() { # STORE TF SHADE STEP PREFIX -> mean ms of the converged frames of 12 views
    local flag=""
    [ "$3" = shade ] || flag=--no-shading
    "$vv" render "$1" --tf "$2" --size 512x512 --step "$4" --orbit 0,20,1.8 --frames 12 --spin 30 \
        $flag -o "$5-%d.png" | sed -n 's/.*final frames \([0-9.]*\) ms.*/\1/p'
}

err() { # REFPREFIX IMGPREFIX -> PSNR of views 0 and 3
    "$psnr" "$1-0.png" "$2-0.png" "$1-3.png" "$2-3.png" | awk '{print $1}'
}

# NAME STORE GSTORE TF RAW X Y Z TYPE SX SY SZ HEADER
cases() {
    echo "phantom256 phantom256.vv phantom256g.vv bone.json phantom256.raw 256 256 256 u16 1 1 1 0"
    echo "ch2better ch2better.vv ch2betterg.vv brain.json ch2better.nii 301 370 316 u8 0.5 0.5 0.5 352"
}

printf '\n%-11s %-8s %8s %8s | %13s %13s | %8s %8s | %-22s | %-22s\n' volume shading \
    "VTKf ms" "VTKg ms" "VTKf dB ref/own" "VTKg dB ref/own" "vv@1 ms" "vv@1 dB" \
    "bar ref: step ms x" "bar own: step ms x"
cases | while read -r name store gstore tf raw x y z ty sx sy sz hd; do
    for shade in noshade shade; do
        case " ${MATCHED_CASES:-$name:$shade} " in *" $name:$shade "*) ;; *) continue ;; esac
        flag=""
        [ $shade = shade ] || flag=--no-shading
        declare -A vms vdb
        for m in fixed gpu; do
            vms[$m]=$(vtk $m 1 "$out/$name-$shade-vtk$m" "$raw" $x $y $z $ty $sx $sy $sz "$tf" $shade $hd)
            vtk $m 0.125 "$out/$name-$shade-vtk$m-conv" "$raw" $x $y $z $ty $sx $sy $sz "$tf" $shade $hd >/dev/null
            vdb[$m]=$(err "$out/$name-$shade-vtk$m-conv" "$out/$name-$shade-vtk$m")
        done
        fast=fixed
        awk -v a="${vms[gpu]}" -v b="${vms[fixed]}" 'BEGIN { exit !(a < b) }' && fast=gpu
        kinds=plain
        [ $shade = shade ] && kinds="plain gradients"
        for kind in $kinds; do
            s=$store label=$shade
            [ $kind = gradients ] && { s=$gstore; label=shade+g; }
            # The reference of this store (the CPU reference reads stored gradients too).
            ref=$out/$name-$label-ref
            for k in 0 3; do
                "$vv" render "$s" --tf "$tf" --size 512x512 --orbit $((30 * k)),20,1.8 --no-jitter \
                    --reference --step 0.125 $flag -o "$ref-$k.png" >/dev/null
            done
            declare -A vref
            for m in fixed gpu; do
                vref[$m]=$(err "$ref" "$out/$name-$shade-vtk$m")
            done
            table=""
            for st in $steps; do
                ms=$(ours "$s" "$tf" $shade $st "$out/$name-$label-vv$st")
                db=$(err "$ref" "$out/$name-$label-vv$st")
                table="$table$st $ms $db"$'\n'
            done
            one=$(echo "$table" | awk '$1 == 1')
            # The largest step whose error is no worse than the faster mapper's at step 1.
            matched() { # BAR -> "step ms speedup" or "- - -"
                echo "$table" | awk -v bar="$1" -v vt="${vms[$fast]}" 'NF == 3 && $3 >= bar { s = $1; m = $2 }
                    END { if (s) printf "%s %s %.2fx\n", s, m, vt / m; else print "none -" }'
            }
            printf '%-11s %-8s %8s %8s | %13s %13s | %8s %8s | %-22s | %-22s\n' "$name" "$label" \
                "${vms[fixed]}" "${vms[gpu]}" "${vref[fixed]}/${vdb[fixed]}" "${vref[gpu]}/${vdb[gpu]}" \
                "$(echo "$one" | awk '{print $2}')" "$(echo "$one" | awk '{print $3}')" \
                "$(matched "${vref[$fast]}")" "$(matched "${vdb[$fast]}")"
            echo "$table" | awk -v n="$name" -v l="$label" 'NF == 3 { printf "    %s %s step %s: %s ms, %s dB\n", n, l, $1, $2, $3 }'
        done
    done
done
renderer=$("$vv" render phantom256.vv --size 8x8 -o "$out/tiny.png" --verbose 2>&1 | sed -n 's/.*GL_RENDERER //p')
echo "(VTKf/VTKg: fixed-point and GPU mappers at step 1; dB: PSNR of views 0 and 3 against the CPU"
echo " reference / against the mapper's own image at 1/8 voxel; bar ref, bar own: VolVault's largest"
echo " step whose PSNR against the reference is at least the faster mapper's by that measure, its ms"
echo " and the faster mapper's ms over it; GL_RENDERER $renderer)"
