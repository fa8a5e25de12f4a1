#!/usr/bin/env bash
# Brick codecs (issue: the store, item 6). For the phantom (default 512^3) and ch2better,
# with each codec (lzo, the format's own and the baseline; lz4; zstd level 1), in one run:
#   ingest:   volvault ingest --codec C --threads T, wall seconds (best of --runs)
#   size:     bytes of bricks.db and of the scalar records
#   read:     every level-0 scalar record read through one cursor and decoded
#             (vv_read_bricks STORE scalar --decode, one thread; best of --runs)
#   converge: volvault render, process start to the converged PNG, 512x512, with a CPU
#             cache smaller than the store so that bricks are read and decoded as the view
#             needs them (--cpu-cache 64M --gpu-cache 64M; best of --runs)
# and prints each against LZO's from the same run.
# Usage: bench/codecs.sh [--size N] [--threads T] [--runs R] [--dir DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
rb=${VV_READ_BRICKS:-$here/build/bench/vv_read_bricks}
size=512
threads=2
runs=3
dir=${BENCH_DIR:-$here/data/bench}
while [ $# -gt 0 ]; do
    case $1 in
    --size) size=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    *) echo "bench/codecs.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
[ -f "ch2better.nii" ] || { echo "bench/codecs.sh: $dir/ch2better.nii is missing (bench/render_data.sh makes it)" >&2; exit 1; }
[ -f "codec-phantom$size.raw" ] || "$vv" phantom --size "$size" -o "codec-phantom$size" --quiet >/dev/null
cat >codec-bone.json <<'TF'
{"points": [[1174, 0.75, 0.6, 0.5, 0], [1324, 0.9, 0.8, 0.7, 0.08], [1824, 1, 0.95, 0.85, 0.4], [3024, 1, 1, 1, 0.8]]}
TF
# shellcheck source=bench/lib.sh
. "$here/bench/lib.sh"
echo "VolVault codec benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs, --threads $threads, best of $runs"
printf '%-14s %-5s %9s %7s %11s %7s %9s %7s %10s %7s\n' input codec "ingest s" "x lzo" \
    "bricks MiB" "x lzo" "read s" "x lzo" "render s" "x lzo"
for input in "codec-phantom$size.nhdr" ch2better.nii; do
    name=${input%%.*}
    name=${name#codec-}
    tf=codec-bone.json
    [ "$name" = ch2better ] && tf=mri
    declare -A base=()
    for codec in lzo lz4 zstd; do
        store="codec-$name-$codec.vv"
        rm -rf "$store"
        ing=$(best "$vv" ingest "$input" -o "$store" --codec "$codec" --threads "$threads" --quiet --force)
        bytes=$(stat -c %s "$store/bricks.db")
        read_s=999999
        for _ in $(seq "$runs"); do
            s=$("$rb" "$store" scalar --decode | sed -n 's/.* \([0-9.]*\) s.*/\1/p' | tail -1)
            [ -n "$s" ] && [ "$(echo "$s < $read_s" | bc -l)" = 1 ] && read_s=$s
        done
        ren=$(best "$vv" render "$store" --tf "$tf" --size 512x512 --cpu-cache 64M --gpu-cache 64M \
            -o "codec-$name-$codec.png")
        if [ "$codec" = lzo ]; then
            base[ing]=$ing; base[bytes]=$bytes; base[read]=$read_s; base[ren]=$ren
        fi
        printf '%-14s %-5s %9.2f %7.2f %11.1f %7.2f %9.3f %7.2f %10.2f %7.2f\n' "$name" "$codec" \
            "$ing" "$(echo "$ing / ${base[ing]}" | bc -l)" "$(echo "$bytes / 1048576" | bc -l)" \
            "$(echo "$bytes / ${base[bytes]}" | bc -l)" "$read_s" \
            "$(echo "$read_s / ${base[read]}" | bc -l)" "$ren" "$(echo "$ren / ${base[ren]}" | bc -l)"
    done
    unset base
done
