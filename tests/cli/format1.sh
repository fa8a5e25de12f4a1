#!/usr/bin/env bash
# A store written in format 1 (before the world transform; tests/store/fixtures/format1.tar.xz,
# made by the build before format 2: `volvault phantom --size 32,32,24 --noise 0 -o ph` and
# `volvault ingest ph.nhdr --labels ph-labels.nhdr --label-names ph-labels.txt --brick 16
# -o v1`, its bricks.db, meta.db and log) still opens, verifies, extracts bit-exact and renders
# as a store of the same voxels ingested by this build.
# Usage: format1.sh VOLVAULT VV_PSNR FIXTURE
set -u
vv=$1
psnr=$2
fixture=$3
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvformat1-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
mkdir v1 && tar xJf "$fixture" -C v1 || fail "unpacking $fixture"
"$vv" info v1 --json >info.json || fail "info"
grep -q '"format": 1' info.json || fail "not a format-1 store: $(head -c 400 info.json)"
grep -q '"known": false' info.json || fail "a format-1 store has no transform"
"$vv" info v1 | grep -q "^world      not placed" || fail "info text"
"$vv" verify v1 --deep >verify.out 2>&1 || { cat verify.out; fail "verify --deep"; }
"$vv" phantom --size 32,32,24 --noise 0 -o ph --quiet >/dev/null || fail "phantom"
"$vv" extract v1 -o s.raw >/dev/null || fail "extract scalar"
"$vv" extract v1 -o l.raw --channel label >/dev/null || fail "extract labels"
cmp -s s.raw ph.raw || fail "the scalar channel differs from the phantom"
cmp -s l.raw ph-labels.raw || fail "the label channel differs from the phantom's labels"
"$vv" ingest ph.nhdr --labels ph-labels.nhdr --label-names ph-labels.txt --brick 16 -o v2 \
    --quiet >/dev/null || fail "ingest"
"$vv" info v2 --json | grep -q '"format": 2' || fail "this build does not write format 2"
for mode in "" "--labels-mode surface"; do
    # shellcheck disable=SC2086
    "$vv" render v1 -o a.png --size 64x64 $mode >/dev/null 2>&1 || fail "render v1 $mode"
    # shellcheck disable=SC2086
    "$vv" render v2 -o b.png --size 64x64 $mode >/dev/null 2>&1 || fail "render v2 $mode"
    cmp -s a.png b.png || fail "the format-1 store renders differently ($mode)"
    shown=$("$psnr" a.png a.png | awk '{print $2}')
    awk -v s="$shown" 'BEGIN { exit !(s > 0.05) }' || fail "a.png is blank ($shown shown)"
done
"$vv" stats v1 --csv --quiet >a.csv && "$vv" stats v2 --csv --quiet >b.csv || fail "stats"
cmp -s a.csv b.csv || fail "stats differ"
echo "format 1: ok"
