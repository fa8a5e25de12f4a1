#!/usr/bin/env bash
# Several processes read one store at once (read-only opens of one Berkeley DB environment:
# three renders and a stats) while another process ingests a different store. Every one
# finishes, every image is byte-identical to the one rendered alone, the statistics match,
# and the new store verifies. Usage: concurrent.sh VOLVAULT
set -u
vv=$1
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvconc-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
"$vv" phantom --size 96 -o a --quiet >/dev/null || fail "phantom a"
"$vv" phantom --size 160 -o b --quiet >/dev/null || fail "phantom b"
"$vv" ingest a.nhdr --labels a-labels.nhdr -o a.vv --quiet >/dev/null || fail "ingest a"
"$vv" render a.vv --size 96x96 --tf ct-bone -o alone.png >/dev/null || fail "render alone"
"$vv" stats a.vv --csv --quiet >alone.csv || fail "stats alone"

pids=""
for i in 1 2 3; do
    "$vv" render a.vv --size 96x96 --tf ct-bone -o "r$i.png" >"r$i.log" 2>&1 &
    pids="$pids $!"
done
"$vv" stats a.vv --csv --quiet >together.csv 2>stats.log &
pids="$pids $!"
"$vv" ingest b.nhdr --labels b-labels.nhdr -o b.vv --quiet >ingest.log 2>&1 &
pids="$pids $!"
bad=0
for p in $pids; do
    wait "$p" || bad=$((bad + 1))
done
[ "$bad" -eq 0 ] || { cat ./*.log; fail "$bad of the concurrent processes failed"; }
for i in 1 2 3; do
    cmp -s alone.png "r$i.png" || fail "r$i.png differs from the image rendered alone"
done
cmp -s alone.csv together.csv || fail "statistics differ when read concurrently"
"$vv" verify b.vv --deep >/dev/null || fail "the store ingested meanwhile does not verify"
echo "ok: 3 renders and a stats of a.vv, with an ingest of b.vv at the same time"
