#!/usr/bin/env bash
# Ingest memory for any slice size: the N^3 phantom (default 2048: 16 GiB of u16 and 8 GiB of
# u8 labels) ingested under the default budget (512 MiB, which whole 2048x2048 slices do
# not fit: the ingest reads columns of bricks), side by side with the baseline, the same
# ingest from whole slices with --memory 1G. Prints time, MB/s and peak RSS of each and, with
# --check, compares the two stores record for record (vv_cmp_stores).
# Usage: bench/columns.sh [--size N] [--threads T] [--dir DIR] [--check] [--keep]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
cmp=${CMP_STORES:-$(dirname "$vv")/tests/vv_cmp_stores}
size=2048
threads=2
dir=${BENCH_DIR:-$here/data/bench}
check=0
keep=0
while [ $# -gt 0 ]; do
    case $1 in
    --size) size=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    --check) check=1; shift ;;
    --keep) keep=1; shift ;;
    *) echo "bench/columns.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
p=col$size
[ -f "$p.raw" ] && [ -f "$p-labels.raw" ] || "$vv" phantom --size "$size" -o "$p" --quiet >/dev/null
bytes=$(( $(stat -c %s "$p.raw") + $(stat -c %s "$p-labels.raw") ))
echo "VolVault ingest in columns, $(date -u +%Y-%m-%d), $(nproc) CPUs, ${size}^3 phantom with labels, $((bytes / 1048576)) MiB"

run() { # NAME ARGS...: prints "seconds rss_kib summary"
    local name=$1
    shift
    rm -rf "$name.vv" "$name.vv.partial"
    cat "$p.raw" "$p-labels.raw" >/dev/null 2>&1 || true # as warm as the page cache allows
    /usr/bin/time -o "$name.time" -f "%e %M" "$vv" ingest "$p.nhdr" --labels "$p-labels.nhdr" \
        --threads "$threads" --quiet -o "$name.vv" "$@" >"$name.out"
    echo "$(cat "$name.time") $(tail -1 "$name.out")"
}
col=$(run colrun)
sed -n '1p' colrun.out
whole=$(run wholerun --memory 1G)
row() { # LABEL "secs rss ..."
    local t rss
    t=$(echo "$2" | cut -d' ' -f1)
    rss=$(echo "$2" | cut -d' ' -f2)
    printf '%-44s %9.1f %8.0f %12.1f\n' "$1" "$t" "$(echo "$bytes / $t / 1000000" | bc -l)" "$(echo "$rss / 1024" | bc -l)"
}
echo
printf '%-44s %9s %8s %12s\n' "" "time (s)" "MB/s" "peak RSS MiB"
row "columns, default --memory (512M)" "$col"
row "whole slices, --memory 1G (baseline)" "$whole"
echo "target: the default budget, peak RSS <= 600 MiB"
echo "columns: $(echo "$col" | cut -d' ' -f3-)"
echo "whole:   $(echo "$whole" | cut -d' ' -f3-)"
if [ "$check" = 1 ]; then
    "$cmp" wholerun.vv colrun.vv | tail -1
fi
if [ "$keep" = 0 ]; then
    rm -rf colrun.vv wholerun.vv
fi
rm -f colrun.time wholerun.time colrun.out wholerun.out
