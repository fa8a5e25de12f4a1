#!/usr/bin/env bash
# Filters at ingest (issue: the VolVis tools, part 5). In one run, on an N^3 phantom (default
# 512, u16): `volvault ingest` without a filter (the baseline) and with --filter gaussian:1,
# gaussian:2, median:3 and median:5, --threads T; prints the time, its ratio to the baseline,
# MB/s and peak RSS side by side. Inputs are in the page cache.
# Usage: bench/filters.sh [--size N] [--threads T] [--dir DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
size=512
threads=2
dir=${BENCH_DIR:-$here/data/bench}
while [ $# -gt 0 ]; do
    case $1 in
    --size) size=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    *) echo "bench/filters.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
p=flt-p$size
[ -f "$p.nhdr" ] || "$vv" phantom --size "$size" -o "$p" --quiet >/dev/null
cat "$p.raw" >/dev/null
bytes=$(stat -c %s "$p.raw")
echo "== filters at ingest: ${size}^3 u16 phantom ($((bytes / 1048576)) MiB), --threads $threads =="
printf '%-14s %10s %10s %8s %14s\n' filter "time (s)" "x none" "MB/s" "peak RSS (MiB)"
base=""
for f in none gaussian:1 gaussian:2 median:3 median:5; do
    args=()
    [ "$f" = none ] || args=(--filter "$f")
    rm -rf "$p.vv"
    out=$( { /usr/bin/time -f '%e %M' "$vv" ingest "$p.nhdr" "${args[@]}" --threads "$threads" \
        --quiet -o "$p.vv" >/dev/null; } 2>&1 | tail -1)
    t=${out% *}
    kb=${out#* }
    [ -n "$base" ] || base=$t
    printf '%-14s %10.2f %10.2f %8.0f %14.1f\n' "$f" "$t" "$(echo "$t / $base" | bc -l)" \
        "$(echo "$bytes / $t / 1000000" | bc -l)" "$(echo "$kb / 1024" | bc -l)"
done
rm -rf "$p.vv"
