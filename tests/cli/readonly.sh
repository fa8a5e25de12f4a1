#!/usr/bin/env bash
# Read-only media: a store on a read-only mount (a bind mount of its directory, remounted
# read-only) opens for every reading command (info, extract, verify --deep, render, stats,
# slice, histogram, lightfield, world check, serve) without writing anything there, and
# gives the same results as the writable original. Needs root (it mounts); elsewhere it is
# skipped (exit 77). Usage: readonly.sh VOLVAULT
set -u
vv=$1
if [ "$(id -u)" -ne 0 ]; then
    echo "skipped: a read-only bind mount needs root"
    exit 77
fi
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvreadonly-XXXXXX")
ro=$dir/ro.vv
mkdir "$ro"
trap 'umount "$ro" 2>/dev/null; rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

"$vv" phantom --size 64 -o p --quiet >/dev/null || { echo "FAIL: phantom"; exit 1; }
"$vv" ingest p.nhdr --labels p-labels.nhdr --label-names p-labels.txt -o rw.vv --quiet \
    >/dev/null || { echo "FAIL: ingest"; exit 1; }
# The comparisons run on a copy, so that nothing writes the mounted directory underneath.
cp -a rw.vv orig.vv
mount --bind rw.vv "$ro" && mount -o remount,bind,ro "$ro" || { echo "FAIL: cannot mount"; exit 1; }
touch "$ro/probe" 2>/dev/null && fail "the mount is writable"
listing() { ls -la --time-style=full-iso "$ro" | grep -v ' \.\.$'; }
before=$(listing)

# Each command on the read-only store must succeed; its output (files, stdout) must equal the
# same command's on the writable original where it is deterministic.
run() { # NAME ARGS... (the store as STORE)
    local name=$1
    shift
    local a=("${@//STORE/$ro}") b=("${@//STORE/orig.vv}")
    if ! "$vv" "${a[@]//OUT/ro-$name}" >"ro-$name.txt" 2>"ro-$name.err"; then
        fail "$name on the read-only store: $(cat "ro-$name.err")"
        return
    fi
    "$vv" "${b[@]//OUT/rw-$name}" >"rw-$name.txt" 2>&1 || fail "$name on the original"
    echo "ok   $name"
}
run info info STORE
run extract extract STORE --level 1 -o OUT.raw
cmp -s ro-extract.raw rw-extract.raw || fail "extract: the boxes differ"
run verify verify STORE --deep
grep -q " 0 faults" ro-verify.txt || fail "verify: $(cat ro-verify.txt)"
run render render STORE --size 48x48 --tf ct-bone -o OUT.png
cmp -s ro-render.png rw-render.png || fail "render: the images differ"
run labels render STORE --size 48x48 --labels-mode surface -o OUT.png
cmp -s ro-labels.png rw-labels.png || fail "render --labels-mode surface: the images differ"
run stats stats STORE --quiet
cmp -s ro-stats.txt rw-stats.txt || fail "stats: the tables differ"
run slice slice STORE -o OUT.png
cmp -s ro-slice.png rw-slice.png || fail "slice: the images differ"
run histogram histogram STORE -o OUT.csv
run lightfield lightfield STORE --quilt 2x1 --size 32x32 -o OUT
printf '{"volumes": [{"store": "%s", "tf": "ct-bone"}]}\n' "$ro" >ro.world.json
"$vv" world check ro.world.json >world.txt 2>&1 || fail "world check: $(cat world.txt)"
"$vv" render ro.world.json --size 48x48 -o world.png >/dev/null 2>&1 || fail "render of a world of the read-only store"
port=$((20000 + RANDOM % 20000))
"$vv" serve "$ro" --port "$port" >serve.log 2>&1 &
pid=$!
code=000
for _ in $(seq 50); do
    code=$(curl -s -o /dev/null -w '%{http_code}' "http://127.0.0.1:$port/" || true)
    [ "$code" = 200 ] && break
    sleep 0.2
done
kill "$pid" 2>/dev/null
wait "$pid" 2>/dev/null
[ "$code" = 200 ] || fail "serve: the page answered $code ($(tail -2 serve.log))"
after=$(listing)
[ "$before" = "$after" ] || { diff <(echo "$before") <(echo "$after"); fail "the read-only store's directory changed"; }
[ "$fails" -eq 0 ] && echo "ok: every reading command on a read-only mount"
[ "$fails" -eq 0 ]
