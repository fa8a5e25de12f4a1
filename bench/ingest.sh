#!/usr/bin/env bash
# Ingest benchmark (issue: foundation). In one run, for each input (the phantom, a smooth
# 512^3 u16 volume, ch2better):
#   read limit:      cat FILE > /dev/null
#   LZO limit:       lzop -1 -c FILE > /dev/null   (one thread)
#   zstd reference:  zstd -1 -c FILE               (size only, timed too)
#   VolVault:        volvault ingest FILE with the full pyramid, --threads T
# and prints times, sizes and peak RSS side by side.
# Usage: bench/ingest.sh [--size N] [--threads T] [--runs R] [--dir DIR] [--keep]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
size=1024
threads=2
runs=1
dir=${BENCH_DIR:-$here/data/bench}
keep=0
while [ $# -gt 0 ]; do
    case $1 in
    --size) size=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    --keep) keep=1; shift ;;
    *) echo "bench/ingest.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
for tool in lzop zstd; do
    command -v $tool >/dev/null || { echo "bench/ingest.sh: $tool is missing (apt-get install $tool)" >&2; exit 1; }
done
mkdir -p "$dir"
cd "$dir"

# shellcheck source=bench/lib.sh
. "$here/bench/lib.sh"

report() { # NAME FILE TARGET [ingest args...]: TARGET, the time target against lzop -1
    local name=$1 file=$2 target=$3
    shift 3
    local bytes t_cat t_lzo t_zstd s_lzo s_zstd t_vv s_vv rss line
    bytes=$(stat -c %s "$file")
    cat "$file" >/dev/null # warm the page cache: every contender reads from memory
    t_cat=$(best sh -c "cat '$file' >/dev/null")
    t_lzo=$(best sh -c "lzop -1 -c '$file' >/dev/null")
    s_lzo=$(lzop -1 -c "$file" | wc -c)
    t_zstd=$(best sh -c "zstd -q -1 -c '$file' >/dev/null")
    s_zstd=$(zstd -q -1 -c "$file" | wc -c)
    local best="" out=""
    for _ in $(seq "$runs"); do
        rm -rf "$name.vv"
        line=$("$vv" ingest "$file" "$@" --threads "$threads" --quiet -o "$name.vv")
        local t
        t=$(echo "$line" | sed -n 's/.*, \([0-9.]*\) s (.*/\1/p')
        if [ -z "$best" ] || [ "$(echo "$t < $best" | bc -l)" = 1 ]; then best=$t; out=$line; fi
    done
    t_vv=$best
    # The databases of the store and of its shards (the writers' own, STORE/shard-K).
    s_vv=$(find "$name.vv" -name bricks.db -o -name meta.db | xargs stat -c %s | paste -sd+ | bc)
    rss=$(echo "$out" | sed -n 's/.*peak RSS \(.*\)$/\1/p')
    local mb=$((bytes / 1048576))
    echo
    echo "== $name: $file, $mb MiB, $threads threads, best of $runs =="
    printf '%-34s %10s %10s %12s\n' "" "time (s)" "MB/s" "size (MiB)"
    printf '%-34s %10.3f %10.0f %12s\n' "cat FILE > /dev/null" "$t_cat" "$(echo "$bytes / $t_cat / 1000000" | bc -l)" "-"
    printf '%-34s %10.3f %10.0f %12.1f\n' "lzop -1 (one thread)" "$t_lzo" "$(echo "$bytes / $t_lzo / 1000000" | bc -l)" "$(echo "$s_lzo / 1048576" | bc -l)"
    printf '%-34s %10.3f %10.0f %12.1f\n' "zstd -1 (one thread)" "$t_zstd" "$(echo "$bytes / $t_zstd / 1000000" | bc -l)" "$(echo "$s_zstd / 1048576" | bc -l)"
    printf '%-34s %10.3f %10.0f %12.1f\n' "volvault ingest, full pyramid" "$t_vv" "$(echo "$bytes / $t_vv / 1000000" | bc -l)" "$(echo "$s_vv / 1048576" | bc -l)"
    printf 'ingest / lzop -1 time   %.2fx   (target <= %sx)\n' "$(echo "$t_vv / $t_lzo" | bc -l)" "$target"
    printf 'store / lzop -1 size    %.2fx   (target <= 1.10x); store / zstd -1 size %.2fx\n' \
        "$(echo "$s_vv / $s_lzo" | bc -l)" "$(echo "$s_vv / $s_zstd" | bc -l)"
    printf 'peak RSS                %s   (target <= 600 MiB)\n' "$rss"
    echo "volvault: $out"
}

echo "VolVault ingest benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs, $(uname -m)"
if [ ! -f "phantom$size.raw" ]; then
    "$vv" phantom --size "$size" -o "phantom$size" --quiet >/dev/null
fi
report "phantom$size" "phantom$size.raw" 1.25 --dims "$size,$size,$size" --type u16
# A smooth 512^3 u16 volume (low waves around 1000, no noise: runs of equal values), what
# compresses best and fastest.
if [ ! -f smooth512.raw ]; then
    /usr/bin/python3 - <<'PY'
import numpy as np
y, x = np.ogrid[0:512, 0:512]
with open('smooth512.raw', 'wb') as f:
    for k in range(512):
        v = np.rint(1000 + 40 * np.sin(x / 37.0) * np.cos(y / 53.0) +
                    30 * np.sin(k / 41.0 + x / 97.0) + 20 * np.cos(k / 29.0 - y / 71.0))
        f.write(np.asarray(v, dtype='<u2').reshape(512, 512).tobytes())
PY
fi
report smooth512 smooth512.raw 2 --dims 512,512,512 --type u16
tpl=/usr/share/mricron/templates
if [ -f "$tpl/ch2better.nii.gz" ]; then
    [ -f ch2better.nii ] || zcat "$tpl/ch2better.nii.gz" >ch2better.nii
    report ch2better ch2better.nii 2
else
    echo "(mricron-data is not installed: ch2better skipped)"
fi
if [ "$keep" = 0 ]; then
    # Only the stores this script wrote: the folder holds the other benchmarks' stores too.
    rm -rf "phantom$size.vv" smooth512.vv ch2better.vv
fi
