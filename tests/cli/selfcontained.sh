#!/usr/bin/env bash
# A closed store is its files: after an ingest, a resumed ingest, parc-calibrate (writers)
# and every reading command, the directory holds bricks.db, meta.db and one log file, no
# region files; reading changes no file in it. Copies made with cp -r, tar and rsync open,
# verify --deep, and render and measure byte-identically to the original.
# Usage: selfcontained.sh VOLVAULT
set -u
vv=$1
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvself-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
only_files() { # STORE WHAT: the directory holds the databases and one log file
    local got
    got=$(cd "$1" && ls -A | sort | tr '\n' ' ')
    case "$got" in
    "bricks.db log.0000000001 meta.db " | "bricks.db log.00000000"[0-9][0-9]" meta.db ") ;;
    *) fail "$2: $1 holds: $got" ;;
    esac
}
sums() { (cd "$1" && ls -A | sort && md5sum ./*); }

"$vv" phantom --size 96 -o p --quiet >/dev/null || fail "phantom"
"$vv" ingest p.nhdr --labels p-labels.nhdr --label-names p-labels.txt --gradients -o p.vv \
    --quiet >/dev/null || fail "ingest"
only_files p.vv "after ingest"
sums p.vv >before.sums
"$vv" info p.vv >/dev/null || fail "info"
"$vv" verify p.vv --deep >/dev/null || fail "verify"
"$vv" extract p.vv -o x.raw >/dev/null || fail "extract"
"$vv" render p.vv --size 64x64 -o a.png >/dev/null 2>&1 || fail "render"
"$vv" render p.vv --size 64x64 --labels-mode surface -o as.png >/dev/null 2>&1 || fail "render labels"
"$vv" stats p.vv --csv --quiet >a.csv || fail "stats"
"$vv" histogram p.vv -o h --quiet >/dev/null || fail "histogram"
"$vv" slice p.vv --axis z -o s.png >/dev/null 2>&1 || fail "slice"
"$vv" lightfield p.vv --quilt 2x1 --size 32x32 -o lf >/dev/null 2>&1 || fail "lightfield"
echo '{"volumes": [{"store": "p.vv"}]}' >w.world.json
"$vv" world check w.world.json >/dev/null || fail "world check"
only_files p.vv "after the reading commands"
sums p.vv >after.sums
cmp -s before.sums after.sums || fail "reading changed the store's files: $(diff before.sums after.sums)"

# A writer that opens a complete store, and a resumed ingest.
"$vv" parc-calibrate p.vv --size 64x64 --views 1 --levels 0-1 >/dev/null 2>&1 || fail "parc-calibrate"
only_files p.vv "after parc-calibrate"
"$vv" phantom --size 288 -o big --quiet >/dev/null || fail "phantom big"
"$vv" ingest big.nhdr -o big.vv --threads 1 --quiet >/dev/null 2>&1 &
pid=$!
for _ in $(seq 1 500); do # killed once some bricks are on disk
    [ "$(stat -c %s big.vv.partial/bricks.db 2>/dev/null || echo 0)" -gt 2000000 ] && break
    sleep 0.02
done
kill -9 "$pid" 2>/dev/null
wait "$pid" 2>/dev/null
if [ -d big.vv.partial ]; then
    "$vv" ingest big.nhdr -o big.vv --threads 1 --resume >resume.out 2>&1 || fail "resume"
    grep -q "already committed" resume.out || fail "nothing was resumed: $(cat resume.out)"
else
    echo "note: the ingest ended before it was killed; no resume checked"
fi
only_files big.vv "after a resumed ingest"
"$vv" verify big.vv --deep >/dev/null || fail "verify the resumed store"

# Copies: cp -r, tar, rsync.
cp -r p.vv cp.vv || fail "cp -r"
mkdir tarred && tar cf - p.vv | tar xf - -C tarred || fail "tar"
command -v rsync >/dev/null || fail "rsync is missing (run scripts/deps)"
rsync -a p.vv/ rs.vv/ || fail "rsync"
"$vv" render p.vv --size 64x64 -o a.png >/dev/null 2>&1 || fail "render after parc-calibrate"
for c in cp.vv tarred/p.vv rs.vv; do
    "$vv" info "$c" >/dev/null || fail "info $c"
    "$vv" verify "$c" --deep >/dev/null || fail "verify $c"
    "$vv" render "$c" --size 64x64 -o c.png >/dev/null 2>&1 || fail "render $c"
    cmp -s a.png c.png || fail "$c renders differently"
    "$vv" render "$c" --size 64x64 --labels-mode surface -o cs.png >/dev/null 2>&1 || fail "render labels $c"
    cmp -s as.png cs.png || fail "$c renders its labels differently"
    "$vv" stats "$c" --csv --quiet >c.csv || fail "stats $c"
    cmp -s a.csv c.csv || fail "$c measures differently"
    only_files "$c" "the copy $c after reading"
done
echo "ok: closed stores are their files; cp -r, tar and rsync copies read identically"
