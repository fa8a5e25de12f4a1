#!/usr/bin/env bash
# Parallel ingest on MPI (issue: beyond one machine, part 2; docs/SCALE.md). In one run:
# strong scaling, the 512^3 phantom with its labels (384 MiB of input) ingested alone and by
# `mpirun -np 1, 2, 4`; weak scaling, 512x512x(128 N) phantoms on N = 1, 2, 4 ranks (the
# same input per rank). Each line: wall time from the command's start to its end, input MB/s,
# the time rank 0 spent in the collective steps and the bytes it gave to them, and whether
# the store equals the single process's brick for brick (strong scaling). Beyond this
# machine's cores the ranks are oversubscribed: the table says how many CPUs there were.
# Usage: bench/mpi_ingest.sh [--dir DIR] [--size N]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
cmp=${CMP_STORES:-$(dirname "$vv")/tests/vv_cmp_stores}
dir=${BENCH_DIR:-$here/data/bench}
size=512
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --size) size=$2; shift 2 ;;
    *) echo "bench/mpi_ingest.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
command -v mpirun >/dev/null || { echo "bench/mpi_ingest.sh: mpirun not found (scripts/deps)" >&2; exit 1; }
[ -x "$cmp" ] || { echo "bench/mpi_ingest.sh: $cmp not built" >&2; exit 1; }
mkdir -p "$dir/mpi-ingest"
cd "$dir/mpi-ingest"
cpus=$(nproc)
mpi() { mpirun --allow-run-as-root --oversubscribe --bind-to none --mca btl self,vader,tcp \
    --mca btl_tcp_if_include lo -np "$@"; }
now() { date +%s.%N; }
row() { # LABEL N INPUT_BYTES LOG SECONDS SAME
    local coll ex
    coll=$(sed -n 's/.*spent \([0-9.]*\) s in the collective.*/\1/p' "$4")
    ex=$(sed -n 's/.*exchanging \([0-9.]* [KMG]*i*B\)).*/\1/p' "$4")
    printf '%-26s %6s %10.2f %10.0f %14s %14s %8s\n' "$1" "$2" "$5" \
        "$(echo "$3 / $5 / 1000000" | bc -l)" "${coll:--}" "${ex:--}" "$6"
}
header() {
    printf '%-26s %6s %10s %10s %14s %14s %8s\n' run ranks "wall (s)" "MB/s" "collective (s)" \
        "exchanged" "same"
}

[ -f "p$size.nhdr" ] || "$vv" phantom --size "$size" -o "p$size" --quiet >/dev/null
in=$(( $(stat -c %s "p$size.raw") + $(stat -c %s "p$size-labels.raw") ))
args=(ingest "p$size.nhdr" --labels "p$size-labels.nhdr" --quiet)
echo "== strong scaling: ${size}^3 phantom and labels ($((in >> 20)) MiB), $cpus CPUs =="
header
rm -rf alone.vv
t0=$(now)
"$vv" "${args[@]}" -o alone.vv >alone.log
t1=$(now)
row "alone ($cpus threads)" - "$in" alone.log "$(echo "$t1 - $t0" | bc)" -
rm -rf alone1.vv
t0=$(now)
"$vv" "${args[@]}" --threads 1 -o alone1.vv >alone1.log
t1=$(now)
row "alone (1 thread)" - "$in" alone1.log "$(echo "$t1 - $t0" | bc)" -
for n in 1 2 4; do
    rm -rf "s$n.vv"
    th=$(( cpus / n > 0 ? cpus / n : 1 ))
    t0=$(now)
    mpi "$n" "$vv" "${args[@]}" --threads "$th" -o "s$n.vv" >"s$n.log"
    t1=$(now)
    same=no
    "$cmp" alone.vv "s$n.vv" >/dev/null 2>&1 && same=yes
    row "mpirun ($th threads each)" "$n" "$in" "s$n.log" "$(echo "$t1 - $t0" | bc)" "$same"
done

echo
echo "== weak scaling: ${size}x${size}x(128 N) phantoms and labels, N ranks, $cpus CPUs =="
header
for n in 1 2 4; do
    z=$((128 * n))
    [ -f "w$z.nhdr" ] || "$vv" phantom --size "$size,$size,$z" -o "w$z" --quiet >/dev/null
    win=$(( $(stat -c %s "w$z.raw") + $(stat -c %s "w$z-labels.raw") ))
    rm -rf "w$n.vv"
    th=$(( cpus / n > 0 ? cpus / n : 1 ))
    t0=$(now)
    mpi "$n" "$vv" ingest "w$z.nhdr" --labels "w$z-labels.nhdr" --quiet --threads "$th" \
        -o "w$n.vv" >"w$n.log"
    t1=$(now)
    row "mpirun, $((win >> 20)) MiB" "$n" "$win" "w$n.log" "$(echo "$t1 - $t0" | bc)" -
done
echo "(wall: the whole command, mpirun's start included; collective: rank 0's time in the"
echo " reductions, waiting for the slowest rank included; exchanged: what rank 0 gave to them)"
