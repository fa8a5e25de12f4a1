#!/usr/bin/env bash
# Out-of-core benchmark (issue: one renderer; the first sharp image fast). For the 1024^3 and
# 2048^3 phantoms (2 and 16 GiB of u16), 512x512, the bone transfer function, --gpu-cache
# 512M --cpu-cache 1G: process start to the first image (--max-wait 0) and to the converged
# one, the bricks loaded and the peak RSS against the caches.
# Usage: bench/ooc.sh [--dir DIR] [--sizes "1024 2048"]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
dir=${BENCH_DIR:-$here/data/bench}
sizes="1024 2048"
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --sizes) sizes=$2; shift 2 ;;
    *) echo "bench/ooc.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
echo "VolVault out-of-core benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs, $(free -g | awk '/Mem/ {print $2}') GiB"
cat >bone.json <<'TF'
{"points": [[1174, 0.75, 0.6, 0.5, 0], [1324, 0.9, 0.8, 0.7, 0.08], [1824, 1, 0.95, 0.85, 0.4], [3024, 1, 1, 1, 0.8]]}
TF
f=$(mktemp)
trap 'rm -f "$f"' EXIT
printf '%-6s %-10s %8s %10s  %s\n' size image "wall s" "peak MiB" "what was drawn"
for n in $sizes; do
    if [ ! -d "phantom$n.vv" ]; then
        [ -f "phantom$n.raw" ] || "$vv" phantom --size "$n" -o "phantom$n" --quiet >/dev/null
        "$vv" ingest "phantom$n.raw" --dims "$n,$n,$n" --type u16 -o "phantom$n.vv" --quiet >/dev/null
        rm -f "phantom$n.raw" "phantom$n.nhdr" "phantom$n-labels.raw" "phantom$n-labels.nhdr"
    fi
    sync
    for mode in first converged; do
        flag=""
        [ $mode = first ] && flag="--max-wait 0"
        # shellcheck disable=SC2086
        out=$(/usr/bin/time -o "$f" -f "%e %M" "$vv" render "phantom$n.vv" --tf bone.json \
            --size 512x512 --gpu-cache 512M --cpu-cache 1G $flag -o "$dir/ooc$n-$mode.png")
        read -r secs kib <"$f"
        drawn=$(echo "$out" | sed -n 's/.*\(levels [0-9.]*\) (pixel error [0-9.]*), [0-9]* holes, \(.*wanted\), \([0-9]*\) loaded.*/\1, \2, \3 loaded/p')
        state=$(echo "$out" | grep -o 'not converged\|converged' | head -1)
        printf '%-6s %-10s %8.2f %10.0f  %s, %s\n' "$n" "$mode" "$secs" "$((kib / 1024))" \
            "$drawn" "$state"
    done
done
echo "(targets: first image < 1 s, converged < 20 s, peak RSS <= 1536 + 150 MiB)"
