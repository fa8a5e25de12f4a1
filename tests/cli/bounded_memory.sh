#!/usr/bin/env bash
# Out-of-core rendering with small caches: the 1024^3 phantom (2 GiB) rendered with
# --cpu-cache 128M --gpu-cache 64M keeps its peak RSS under 400 MiB, and the image is still
# complete (no holes) at a coarser level. Usage: bounded_memory.sh VOLVAULT [SIZE]
set -u
vv=$1
size=${2:-1024}
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvbm-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL $*"; echo "0 passed, 1 failed"; exit 1; }
"$vv" phantom --size "$size" -o ph --quiet >/dev/null || fail "phantom"
"$vv" ingest ph.raw --dims "$size,$size,$size" --type u16 -o ph.vv --quiet >/dev/null || fail "ingest"
rm -f ph.raw ph-labels.raw
out=$("$vv" render ph.vv -o r.png --size 256x256 --tf ct-bone --orbit 30,20,1.2 \
    --pixel-error 0.5 --cpu-cache 128M --gpu-cache 64M --max-wait 60) || fail "render"
echo "$out"
rss=$(echo "$out" | sed -n 's/.*peak RSS \([0-9.]*\) MiB.*/\1/p')
holes=$(echo "$out" | sed -n 's/.*, \([0-9]*\) holes,.*/\1/p')
finest=$(echo "$out" | sed -n 's/.*levels \([0-9]*\)\.\..*/\1/p')
[ -n "$rss" ] || fail "no peak RSS in the summary"
awk "BEGIN { exit !($rss < 400) }" || fail "peak RSS $rss MiB >= 400 MiB"
[ "$holes" = 0 ] || fail "$holes holes in the image"
[ -s r.png ] || fail "no image"
echo "ok   peak RSS $rss MiB, 0 holes, finest level $finest"
echo "1 passed, 0 failed"
