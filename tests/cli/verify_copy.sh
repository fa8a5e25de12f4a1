#!/usr/bin/env bash
# verify reads the disk: a store with a dead writer's region files (their cache holds clean
# pages of every record) is copied with `cp -r`, and 40 runs of 8 bytes of the copy's
# bricks.db are overwritten; `verify --deep` of the copy must find faults and exit 1, however
# clean the copied region files' pages are, while the original still verifies with none.
# Usage: verify_copy.sh VOLVAULT VV_DEAD_WRITER
set -u
vv=$1
dead=$2
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvverifycopy-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

"$vv" phantom --size 96 -o p --quiet >/dev/null || { echo "FAIL: phantom"; exit 1; }
"$vv" ingest p.nhdr -o a.vv --quiet >/dev/null || { echo "FAIL: ingest"; exit 1; }
"$vv" verify a.vv --deep >/dev/null || fail "the fresh store does not verify"
# Readers of a closed store leave no region files; a writer that died in it does, its cache
# holding the pages it read (vv_dead_writer reads every record and ends without closing).
"$dead" a.vv >/dev/null || fail "vv_dead_writer"
cp -r a.vv b.vv
ls b.vv/__db.0* >/dev/null 2>&1 || fail "the copy has no region files (the test needs them)"
size=$(stat -c %s b.vv/bricks.db)
for i in $(seq 40); do
    # Spread over the file past its first 16 KiB (the B-tree's meta and root pages).
    off=$((16384 + (size - 16384) * i / 41))
    printf '\125\252\125\252\125\252\125\252' | dd of=b.vv/bricks.db bs=1 seek="$off" conv=notrunc 2>/dev/null
done
out=$("$vv" verify b.vv --deep 2>faults.txt)
rc=$?
echo "copy: exit $rc, $out"
[ "$rc" -eq 1 ] || fail "verify --deep of the damaged copy exited $rc"
n=$(echo "$out" | sed -n 's/.*, \([0-9]*\) faults.*/\1/p')
[ "${n:-0}" -gt 0 ] || fail "verify --deep of the damaged copy found no fault"
"$vv" verify a.vv --deep >/dev/null || fail "the original does not verify"
[ "$fails" -eq 0 ] && echo "ok: $n faults found in the damaged copy, none in the original"
[ "$fails" -eq 0 ]
