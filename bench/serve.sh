#!/usr/bin/env bash
# Interaction latency of `volvault serve` (issue: interactive inspection). In one run, on this
# machine: 512x512 frames of the 1024^3 phantom with 256 MiB caches during a scripted orbit,
# request to frame received (median, 95th percentile), and how long the refined frame takes
# after the last move; baseline: the same orbit with a full-quality frame per move.
# Usage: bench/serve.sh [--dir DIR] [--size N] [--steps N]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
dir=${BENCH_DIR:-$here/data/bench}
args=()
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --size|--steps) args+=("$1" "$2"); shift 2 ;;
    *) echo "bench/serve.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
[ -f p1024.raw ] || "$vv" phantom --size 1024 -o p1024 --quiet >/dev/null
[ -d p1024.vv ] || "$vv" ingest p1024.nhdr -o p1024.vv --quiet >/dev/null
cat >bone.json <<'TF'
{"points": [[1174, 0.75, 0.6, 0.5, 0], [1324, 0.9, 0.8, 0.7, 0.08], [1824, 1, 0.95, 0.85, 0.4], [3024, 1, 1, 1, 0.8]]}
TF
echo "$(nproc) CPUs; GL: llvmpipe unless a GPU is present"
node "$here/bench/serve_latency.mjs" "$vv" p1024.vv bone.json --cache 256M "${args[@]}"
