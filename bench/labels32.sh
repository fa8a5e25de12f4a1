#!/usr/bin/env bash
# 32-bit label ids against the 8-bit ids of the same phantom (issue: the store, part 5). In
# one run, on an N^3 phantom (default 512) with three segmentations of the same voxels:
#   u8:        the phantom's 5 tissue labels, as `volvault phantom` writes them (baseline)
#   u32:       the same 5 labels as ids 3000000000 + k (u32 storage, the 32-bit atlas)
#   instances: every labelled voxel split into cells of 8^3 voxels, one id per tissue and
#              cell (2^24 * tissue + cell): hundreds of thousands of distinct 32-bit ids
# prints ingest time and store size, `stats` time and peak RSS (dense accumulators against
# hashed ones), and the time to a converged label-surface render at 512^2, side by side;
# then `serve`'s /api/labels on a table of a million names: the first page, the last page
# and a name search, each answered in (ms, best of the runs).
# Usage: bench/labels32.sh [--size N] [--runs R] [--dir DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
size=512
runs=3
dir=${BENCH_DIR:-$here/data/bench}
while [ $# -gt 0 ]; do
    case $1 in
    --size) size=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    *) echo "bench/labels32.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
. "$here/bench/lib.sh"
py=/usr/bin/python3
mkdir -p "$dir"
cd "$dir"
p=l32-p$size
[ -f "$p.nhdr" ] || "$vv" phantom --size "$size" -o "$p" --quiet
if [ ! -f "$p-inst.raw" ]; then
    "$py" - "$p" "$size" <<'PY'
import sys, numpy as np
p, n = sys.argv[1], int(sys.argv[2])
l = np.fromfile(p + '-labels.raw', np.uint8).reshape(n, n, n)
w = np.where(l > 0, np.uint32(3000000000) + l.astype(np.uint32), np.uint32(0)).astype('<u4')
w.tofile(p + '-u32.raw')
z, y, x = np.ogrid[0:n, 0:n, 0:n]
cell = ((z // 8) * (n // 8) + y // 8) * (n // 8) + x // 8
inst = np.where(l > 0, l.astype(np.uint32) * np.uint32(1 << 24) + cell.astype(np.uint32),
                np.uint32(0)).astype('<u4')
inst.tofile(p + '-inst.raw')
print('distinct instance ids:', len(np.unique(inst)) - 1)
PY
fi
for k in u32 inst; do
    printf 'NRRD0004\ntype: uint32\ndimension: 3\nsizes: %s %s %s\nencoding: raw\nendian: little\ndata file: %s\n\n' \
        "$size" "$size" "$size" "$p-$k.raw" >"$p-$k.nhdr"
done
declare -A lab=([u8]="$p-labels.nhdr" [u32]="$p-u32.nhdr" [instances]="$p-inst.nhdr")
order="u8 u32 instances"
for k in $order; do
    cat "$p.raw" "${lab[$k]%.nhdr}.raw" >/dev/null 2>&1 || true
done
declare -A t_ing mib t_st rss_st t_r
for k in $order; do
    st=$p-$k.vv
    t0=$(now)
    "$vv" ingest "$p.nhdr" --labels "${lab[$k]}" -o "$st" --force --quiet >/dev/null
    t_ing[$k]=$(echo "$(now) - $t0" | bc -l)
    mib[$k]=$(du -sm "$st" | cut -f1)
    t_st[$k]=$(best "$vv" stats "$st" --no-intensity --quiet)
    rss_st[$k]=$(/usr/bin/time -f %M "$vv" stats "$st" --no-intensity --quiet 2>&1 >/dev/null | tail -1)
    t_r[$k]=$(best "$vv" render "$st" --labels-mode surface --size 512x512 -o "$p-$k.png")
done
echo
echo "== 32-bit labels on the ${size}^3 phantom, best of $runs (one ingest each) =="
printf '%-10s %10s %10s %10s %14s %12s\n' ids "ingest s" "store MiB" "stats s" "stats RSS MiB" "render s"
for k in $order; do
    printf '%-10s %10.2f %10s %10.2f %14.1f %12.2f\n' "$k" "${t_ing[$k]}" "${mib[$k]}" \
        "${t_st[$k]}" "$(echo "${rss_st[$k]} / 1024" | bc -l)" "${t_r[$k]}"
done
for k in u32 instances; do
    printf '%s / u8: ingest %.2fx, stats %.2fx, render %.2fx\n' "$k" \
        "$(echo "${t_ing[$k]} / ${t_ing[u8]}" | bc -l)" "$(echo "${t_st[$k]} / ${t_st[u8]}" | bc -l)" \
        "$(echo "${t_r[$k]} / ${t_r[u8]}" | bc -l)"
done

# A million names on a small store: the label list through the server.
m=l32-names
if [ ! -d "$m.vv" ]; then
    [ -f "$m.nhdr" ] || "$vv" phantom --size 64 -o "$m" --quiet
    "$py" -c "
with open('$m.txt', 'w') as f:
    for k in range(1000000):
        f.write('%d cell_%07d\n' % (3000000000 + k, k))
"
    t0=$(now)
    "$vv" ingest "$m.nhdr" --labels "$m-labels.nhdr" --label-names "$m.txt" -o "$m.vv" --quiet >/dev/null
    echo "ingest with a table of 1000000 names: $(printf '%.2f' "$(echo "$(now) - $t0" | bc -l)") s"
fi
log=$(mktemp)
"$vv" serve "$m.vv" --port 0 >"$log" 2>&1 &
spid=$!
trap 'kill $spid 2>/dev/null; rm -f "$log"' EXIT
url=""
for _ in $(seq 200); do
    url=$(sed -n 's|.*\(http://[0-9.]*:[0-9]*/\).*|\1|p' "$log" | head -1)
    [ -n "$url" ] && break
    sleep 0.1
done
[ -n "$url" ] || { echo "bench/labels32.sh: serve did not start: $(cat "$log")" >&2; exit 1; }
ms() { # best of $runs: milliseconds to fetch URL
    local b=""
    for _ in $(seq "$runs"); do
        t=$(curl -s -o /dev/null -w '%{time_total}' "$1")
        if [ -z "$b" ] || [ "$(echo "$t < $b" | bc -l)" = 1 ]; then b=$t; fi
    done
    printf '%.1f' "$(echo "$b * 1000" | bc -l)"
}
echo "serve /api/labels over 1000000 names: first page $(ms "${url}api/labels?store=0&limit=200") ms," \
    "last page $(ms "${url}api/labels?store=0&offset=999800&limit=200") ms," \
    "search 'cell_09999' $(ms "${url}api/labels?store=0&q=cell_09999") ms," \
    "/api/stores $(ms "${url}api/stores") ms"
