#!/usr/bin/env bash
# Parallel ingest on MPI (README, "Parallel ingest"; docs/SCALE.md), oversubscribed on this
# machine's cores: `mpirun -np 1, 2, 3, 4 volvault ingest` of the 256^3 phantom with labels,
# a label table and gradients, each store compared brick for brick (voxels, keys, node index,
# histograms) with a single process's, both ways. The 4-rank sharded store is opened as one
# store by info (and --json), verify --deep, extract (bit-exact against the input), stats
# (the same figures), render (the same image, alone and on 2 ranks); a copy made with cp -r
# verifies and renders the same; a corrupted shard is found by verify; a shard opened on its
# own is refused. A rank killed during an ingest ends the run with mpirun naming the rank,
# --resume on another rank count is refused naming the count, and --resume on the same
# completes it bit-exact. A failing input gives one error line; more ranks than columns are
# refused. Usage: mpi_ingest.sh VOLVAULT CMP_STORES
set -u
vv=$1
cmp_stores=$2
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvmpiing-XXXXXX")
trap '[ -n "${KEEP:-}" ] || rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
ok() { echo "  $*"; }
command -v mpirun >/dev/null || fail "mpirun is needed (openmpi-bin; run scripts/deps)"
mpi() { timeout 300 mpirun --allow-run-as-root --oversubscribe --mca btl self,vader,tcp \
    --mca btl_tcp_if_include lo -np "$@"; }
same() { # A B: brick for brick, both ways
    "$cmp_stores" "$1" "$2" >cmp.log 2>&1 || { head -3 cmp.log; return 1; }
    "$cmp_stores" "$2" "$1" >>cmp.log 2>&1 || { tail -3 cmp.log; return 1; }
}

"$vv" phantom --size 256 -o p --quiet >/dev/null || fail "phantom"
args=(ingest p.nhdr --labels p-labels.nhdr --label-names p-labels.txt --gradients --quiet)
"$vv" "${args[@]}" -o ref.vv >/dev/null || fail "single-process ingest"

for n in 1 2 3 4; do
    mpi "$n" "$vv" "${args[@]}" -o "m$n.vv" >"m$n.log" 2>&1 || { cat "m$n.log"; fail "np $n: ingest"; }
    same ref.vv "m$n.vv" || fail "np $n: the store differs from the single process's"
    shards=$(ls -d "m$n.vv"/shard-* 2>/dev/null | wc -l)
    want=$((n > 1 ? n - 1 : 0))
    [ "$shards" -eq "$want" ] || fail "np $n: $shards shard folders, expected $want"
    ok "np $n: $(tail -1 cmp.log), $shards shard folders"
done
grep -q "4 ranks, 4 shards" m4.log || fail "np 4: the report does not name the ranks: $(cat m4.log)"

# The sharded store as one store.
"$vv" info m4.vv >info.txt || fail "info of the sharded store"
grep -q "^shards     4 " info.txt || fail "info does not show the shards: $(cat info.txt)"
"$vv" info --json m4.vv | grep -q '"shards": 4' || fail "info --json does not count the shards"
"$vv" info ref.vv | grep -q "^shards" && fail "info shows shards for a plain store"
files=$(awk '/^directory/ {print $2}' info.txt)
[ "$files" -ge 9 ] || fail "info counts $files files: not the shards' ($(grep directory info.txt))"
"$vv" verify --deep m4.vv >verify.txt 2>&1 || fail "verify --deep: $(cat verify.txt)"
grep -q ", 0 faults" verify.txt || fail "verify: $(cat verify.txt)"
recs=$("$vv" verify ref.vv | sed -n 's/.*: \([0-9]*\) records.*/\1/p')
grep -q ": $recs records" verify.txt || fail "verify walked other than $recs records: $(cat verify.txt)"
ok "info and verify --deep: $(cat verify.txt)"
"$vv" extract m4.vv -o e.raw >/dev/null || fail "extract"
cmp -s e.raw p.raw || fail "extract of the scan differs from the input"
"$vv" extract m4.vv --channel label -o l.raw >/dev/null || fail "extract labels"
cmp -s l.raw p-labels.raw || fail "extract of the labels differs from the input"
ok "extract: scan and labels bit-exact"
"$vv" stats ref.vv >s1.txt 2>/dev/null || fail "stats of the plain store"
"$vv" stats m4.vv >s4.txt 2>/dev/null || fail "stats of the sharded store"
[ "$(wc -l <s4.txt)" -ge 5 ] || fail "stats printed too little: $(cat s4.txt)"
cmp -s s1.txt s4.txt || fail "stats differ: $(diff s1.txt s4.txt | head -4)"
ok "stats: the same $(($(wc -l <s4.txt) - 1)) rows"
ropts=(--size 96x80 --no-jitter --orbit 30,20,1.8)
"$vv" render ref.vv "${ropts[@]}" -o r1.png >/dev/null 2>&1 || fail "render of the plain store"
"$vv" render m4.vv "${ropts[@]}" -o r4.png >/dev/null 2>&1 || fail "render of the sharded store"
cmp -s r1.png r4.png || fail "the sharded store renders another image"
mpi 2 "$vv" render m4.vv "${ropts[@]}" -o rm.png >/dev/null 2>&1 || fail "render on 2 ranks"
mpi 2 "$vv" render ref.vv "${ropts[@]}" -o rr.png >/dev/null 2>&1 || fail "render on 2 ranks"
cmp -s rr.png rm.png || fail "on 2 ranks the sharded store renders another image"
[ "$(stat -c %s r4.png)" -gt 2000 ] || fail "the render is blank"
ok "render: the same image alone and on 2 ranks"

# A copy is the store; a corrupted shard is found; a shard alone is refused.
cp -r m4.vv copy.vv
"$vv" verify --deep copy.vv >/dev/null 2>&1 || fail "verify of a cp -r copy"
"$vv" render copy.vv "${ropts[@]}" -o rc.png >/dev/null 2>&1 || fail "render of a copy"
cmp -s r1.png rc.png || fail "the copy renders another image"
/usr/bin/python3 - copy.vv/shard-2/bricks.db <<'PY'
import os, sys
f = open(sys.argv[1], 'r+b')
size = os.path.getsize(sys.argv[1])
for i in range(40):
    f.seek(size // 3 + i * 16411)
    f.write(b'\xa5' * 8)
PY
"$vv" verify --deep copy.vv >bad.txt 2>&1 && fail "verify passed a corrupted shard: $(cat bad.txt)"
grep -q "shard-2" bad.txt || grep -qE "[1-9][0-9]* faults" bad.txt ||
    fail "verify did not report the shard's faults: $(tail -2 bad.txt)"
ok "a corrupted shard: $(tail -1 bad.txt | cut -c1-100)"
msg=$("$vv" render m4.vv/shard-1 -o x.png 2>&1)
case "$msg" in *"a shard of the sharded store"*) ;; *) fail "a shard opened alone: $msg" ;; esac

# A rank killed in the middle: mpirun names it; --resume finishes the same store.
"$vv" phantom --size 320 -o q --quiet >/dev/null || fail "phantom"
qargs=(ingest q.nhdr --labels q-labels.nhdr --threads 1 --quiet)
"$vv" "${qargs[@]}" -o qref.vv >/dev/null || fail "single-process ingest"
(mpi 2 "$vv" "${qargs[@]}" -o k.vv >k.log 2>&1; echo "rc=$?" >>k.log) &
job=$!
pid=
for _ in $(seq 600); do
    for p in $(pgrep -f "volvault ingest q.nhdr"); do
        tr '\0' '\n' <"/proc/$p/environ" 2>/dev/null | grep -qx OMPI_COMM_WORLD_RANK=1 && pid=$p
    done
    f=k.vv.partial/shard-1/bricks.db
    [ -n "$pid" ] && [ -f "$f" ] && [ "$(stat -c %s "$f")" -gt 2000000 ] && break
    sleep 0.02
done
[ -n "$pid" ] || fail "rank 1 was not found running"
kill -9 "$pid"
wait "$job"
grep -q "rc=0" k.log && fail "the run with a killed rank exited 0"
grep -q "rank 1" k.log || fail "the killed rank is not named: $(cat k.log)"
ok "killed rank 1: $(grep -m1 'rank 1' k.log | sed 's/^ *//')"
[ -d k.vv.partial ] || fail "no partial store was left to resume"
msg=$("$vv" render k.vv --size 8x8 -o x.png 2>&1)
case "$msg" in *"incomplete ingest of "*) ;; *) fail "render of the interrupted store: $msg" ;; esac
msg=$(mpi 4 "$vv" "${qargs[@]}" -o k.vv --resume 2>&1)
case "$msg" in *"ran on 2 ranks; resume it on as many"*) ;; *) fail "--resume on 4 ranks: $msg" ;; esac
mpi 2 "$vv" "${qargs[@]}" -o k.vv --resume >r.log 2>&1 || fail "--resume: $(cat r.log)"
same qref.vv k.vv || fail "the resumed store differs"
"$vv" verify --deep k.vv >/dev/null 2>&1 || fail "verify of the resumed store"
ok "--resume on 2 ranks: $(tail -1 cmp.log)"

# Failures: one line from the rank that failed; too many ranks for the columns.
mpi 2 "$vv" ingest nothing.nhdr -o n.vv >n.log 2>&1 && fail "a missing input was ingested"
[ "$(grep -c '^volvault:' n.log)" -eq 1 ] || fail "a missing input: $(grep '^volvault:' n.log)"
grep -q "nothing.nhdr" n.log || fail "a missing input is not named: $(cat n.log)"
[ -e n.vv ] || [ -e n.vv.partial ] && fail "a failed ingest left a store behind"
mpi 5 "$vv" ingest p.nhdr --brick 64 -o t.vv >t.log 2>&1 && fail "5 ranks for 4 columns ran"
grep -q "cannot be split into 5 columns" t.log || fail "5 ranks for 4 columns: $(grep volvault: t.log)"
ok "failures: $(grep -m1 '^volvault:' n.log | cut -c1-90)"
echo "PASS"
