#!/usr/bin/env bash
# Sort-last rendering on MPI (issue: beyond one machine, part 3). In one run, strong scaling:
# the 256^3 phantom (ct-bone, 512x512, one view, converged) rendered alone and by
# `mpirun -np 1, 2, 4` (oversubscribed beyond this machine's cores): each rank's converged
# frame (the slowest rank's is the frame), the binary-swap compositing's time and bytes sent
# per frame, and the whole run's wall time; the images against the single-process one
# (PSNR). Weak scaling: a row of N phantoms on N ranks, alone and on N ranks.
# Usage: bench/mpi.sh [--dir DIR] [--size WxH]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
dir=${BENCH_DIR:-$here/data/bench}
size=512x512
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --size) size=$2; shift 2 ;;
    *) echo "bench/mpi.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
command -v mpirun >/dev/null || { echo "bench/mpi.sh: mpirun not found (scripts/deps)" >&2; exit 1; }
mkdir -p "$dir"
cd "$dir"
[ -f phantom256.nhdr ] || "$vv" phantom --size 256 -o phantom256 --quiet >/dev/null
[ -d phantom256.vv ] || "$vv" ingest phantom256.nhdr -o phantom256.vv --quiet >/dev/null
opts=(phantom256.vv --tf ct-bone --size "$size" --orbit 30,20,1.6 --no-jitter)
t0=$(date +%s.%N)
alone=$("$vv" render "${opts[@]}" -o mpi-1.png | sed -n 's/.*final frames \([0-9.]*\) ms.*/\1/p')
t1=$(date +%s.%N)
echo "== sort-last rendering: 256^3 phantom, ct-bone, $size, converged; $(nproc) CPUs =="
printf '%-22s %14s %12s %14s %16s %10s %8s\n' run "frame (ms)" "x alone" "compositing" "bytes sent" "wall (s)" "PSNR"
printf '%-22s %14.1f %12.2f %14s %16s %10.2f %8s\n' "alone" "$alone" 1 - - "$(echo "$t1 - $t0" | bc)" -
for n in 1 2 4; do
    t0=$(date +%s.%N)
    out=$(mpirun --allow-run-as-root --oversubscribe --bind-to none --mca btl self,vader,tcp \
        --mca btl_tcp_if_include lo -np "$n" "$vv" render "${opts[@]}" -o mpi-np$n.png 2>&1)
    t1=$(date +%s.%N)
    if [ "$n" = 1 ]; then
        fr=$(echo "$out" | sed -n 's/.*final frames \([0-9.]*\) ms.*/\1/p')
        cm=0
        by=0
    else
        fr=$(echo "$out" | sed -n 's/^rank .*final frames \([0-9.]*\) ms.*/\1/p' | sort -g | tail -1)
        cm=$(echo "$out" | sed -n 's/^rank .*compositing \([0-9.]*\) ms.*/\1/p' | sort -g | head -1)
        by=$(echo "$out" | sed -n 's/^rank .* \([0-9]*\) bytes sent.*/\1/p' | paste -sd+ | bc)
    fi
    db=$(ffmpeg -hide_banner -i mpi-1.png -i mpi-np$n.png -lavfi psnr -f null - 2>&1 |
        sed -n 's/.*average:\([0-9.inf]*\).*/\1/p')
    printf '%-22s %14.1f %12.2f %11.1f ms %16s %10.2f %8s\n' "mpirun -np $n" "$fr" \
        "$(echo "$fr / $alone" | bc -l)" "$cm" "$by" "$(echo "$t1 - $t0" | bc)" "$db"
done
echo "(frame: the slowest rank's converged frame; compositing: the fastest rank's, the others"
echo " include waiting for their partners; bytes: all ranks' sends of one frame)"

# Weak scaling: a world of N phantoms side by side (N = 1, 2, 4: one per rank) in an image N
# times as wide (the same camera distance: each phantom covers as many pixels as one alone),
# alone and on N ranks.
echo
h=${size#*x}
echo "== weak scaling: a row of N 256^3 phantoms (ct-bone), (N x ${size%x*})x$h, converged; $(nproc) CPUs =="
printf '%-22s %6s %12s %14s %14s %16s %10s\n' run volumes image "frame (ms)" "compositing" "bytes sent" "PSNR"
for n in 1 2 4; do
    {
        printf '{"volumes": ['
        for k in $(seq 0 $((n - 1))); do
            [ "$k" -gt 0 ] && printf ', '
            printf '{"store": "phantom256.vv", "tf": "ct-bone", "transform": {"translate": [%d, 0, 0]}}' $((k * 272))
        done
        printf ']}\n'
    } >weak$n.world.json
    xc=$((128 + 136 * (n - 1)))
    wopts=(--size "$(( ${size%x*} * n ))x$h" --no-jitter --camera "$xc,-530,367,$xc,128,128,0,0,1")
    alone=$("$vv" render weak$n.world.json "${wopts[@]}" -o weak$n-1.png |
        sed -n 's/.*final frames \([0-9.]*\) ms.*/\1/p')
    printf '%-22s %6d %12s %14.1f %14s %16s %10s\n' "alone" "$n" "${wopts[1]}" "$alone" - - -
    [ "$n" = 1 ] && continue
    out=$(mpirun --allow-run-as-root --oversubscribe --bind-to none --mca btl self,vader,tcp \
        --mca btl_tcp_if_include lo -np "$n" "$vv" render weak$n.world.json "${wopts[@]}" \
        -o weak$n-np.png 2>&1)
    fr=$(echo "$out" | sed -n 's/^rank .*final frames \([0-9.]*\) ms.*/\1/p' | sort -g | tail -1)
    cm=$(echo "$out" | sed -n 's/^rank .*compositing \([0-9.]*\) ms.*/\1/p' | sort -g | head -1)
    by=$(echo "$out" | sed -n 's/^rank .* \([0-9]*\) bytes sent.*/\1/p' | paste -sd+ | bc)
    db=$(ffmpeg -hide_banner -i weak$n-1.png -i weak$n-np.png -lavfi psnr -f null - 2>&1 |
        sed -n 's/.*average:\([0-9.inf]*\).*/\1/p')
    printf '%-22s %6d %12s %14.1f %11.1f ms %16s %10s\n' "mpirun -np $n" "$n" "${wopts[1]}" "$fr" "$cm" "$by" "$db"
done
