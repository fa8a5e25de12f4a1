#!/usr/bin/env bash
# Statistics benchmark (issue: segmentation). In one run, on the phantom's labels:
#   I/O limit:   every level-0 label record read through one cursor (vv_read_bricks), then
#                read and decoded, then with the scalar brick at each key read and decoded
#   VolVault:    volvault stats --no-intensity (labels only) and volvault stats (labels and
#                the scan's intensity), with --threads T and with one thread
# and prints times, ratios and peak RSS side by side.
# Usage: bench/stats.sh [--size N] [--threads T] [--runs R] [--dir DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
rb=${VV_READ_BRICKS:-$here/build/bench/vv_read_bricks}
size=1024
threads=2
runs=3
dir=${BENCH_DIR:-$here/data/bench}
while [ $# -gt 0 ]; do
    case $1 in
    --size) size=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    *) echo "bench/stats.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
[ -x "$rb" ] || { echo "bench/stats.sh: $rb is missing (build the project first)" >&2; exit 1; }
mkdir -p "$dir"
cd "$dir"
store=p$size.vv
if [ ! -d "$store" ]; then
    [ -f "p$size.nhdr" ] || "$vv" phantom --size "$size" -o "p$size" --quiet
    "$vv" ingest "p$size.nhdr" --labels "p$size-labels.nhdr" --label-names "p$size-labels.txt" \
        -o "$store" --quiet
fi

# best CMD...: the fastest of $runs runs of a command printing "... X s ..." (seconds after
# the last ', '), and that run's output line.
best() {
    local b="" line="" l t
    for _ in $(seq "$runs"); do
        l=$("$@" 2>&1 >/dev/null | tail -1)
        [ -n "$l" ] || l=$("$@" 2>/dev/null | tail -1)
        t=$(echo "$l" | sed -n 's/.* \([0-9.]*\) s[ ,(].*/\1/p' | tail -1)
        if [ -z "$b" ] || [ "$(echo "$t < $b" | bc -l)" = 1 ]; then b=$t; line=$l; fi
    done
    echo "$b|$line"
}

cat "$store/bricks.db" >/dev/null # warm the page cache: every contender reads from memory
r1=$(best "$rb" "$store" label); t_read=${r1%%|*}
r2=$(best "$rb" "$store" label --decode); t_dec=${r2%%|*}
r3=$(best "$rb" "$store" label --decode --scalar); t_sc=${r3%%|*}
s1=$(best "$vv" stats "$store" --no-intensity --threads "$threads"); t_s1=${s1%%|*}
s2=$(best "$vv" stats "$store" --threads "$threads"); t_s2=${s2%%|*}
s3=$(best "$vv" stats "$store" --no-intensity --threads 1); t_s3=${s3%%|*}
s4=$(best "$vv" stats "$store" --threads 1); t_s4=${s4%%|*}
rss() { echo "$1" | sed -n 's/.*peak RSS \([0-9]* MiB\).*/\1/p'; }
echo
echo "== stats on $store ($size^3 phantom labels), best of $runs =="
echo "${r1#*|}"
printf '%-52s %8s %8s %9s\n' "" "time (s)" "ratio" "peak RSS"
printf '%-52s %8s %8s %9s\n' "read label records (one cursor)" "$t_read" "1.00" "-"
printf '%-52s %8s %8.2f %9s\n' "read + decode label records" "$t_dec" "$(echo "$t_dec / $t_read" | bc -l)" "-"
printf '%-52s %8s %8.2f %9s\n' "read + decode label and scalar records" "$t_sc" "$(echo "$t_sc / $t_read" | bc -l)" "-"
printf '%-52s %8s %8.2f %9s\n' "volvault stats --no-intensity, $threads threads" "$t_s1" "$(echo "$t_s1 / $t_read" | bc -l)" "$(rss "${s1#*|}")"
printf '%-52s %8s %8.2f %9s\n' "volvault stats --no-intensity, 1 thread" "$t_s3" "$(echo "$t_s3 / $t_read" | bc -l)" "$(rss "${s3#*|}")"
printf '%-52s %8s %8.2f %9s\n' "volvault stats (with intensity), $threads threads" "$t_s2" "$(echo "$t_s2 / $t_read" | bc -l)" "$(rss "${s2#*|}")"
printf '%-52s %8s %8.2f %9s\n' "volvault stats (with intensity), 1 thread" "$t_s4" "$(echo "$t_s4 / $t_read" | bc -l)" "$(rss "${s4#*|}")"
printf 'labels only: stats / label record reads           %.2fx (target <= 1.3x)\n' "$(echo "$t_s1 / $t_read" | bc -l)"
printf 'labels only: stats / label reads with decoding     %.2fx\n' "$(echo "$t_s1 / $t_dec" | bc -l)"
printf 'with intensity: stats / label+scalar reads, decoded %.2fx (%s threads), %.2fx (1 thread)\n' \
    "$(echo "$t_s2 / $t_sc" | bc -l)" "$threads" "$(echo "$t_s4 / $t_sc" | bc -l)"
