#!/usr/bin/env bash
# Crash safety: `volvault ingest` of a phantom of several hundred MB (scan and labels) is
# killed with SIGKILL at 10 random points (seeded; the seed and each point are printed; set
# RESUME_SEED to replay a run). After each kill, render and stats refuse the store with
# "incomplete ingest", `ingest --resume` finishes it, and every decoded brick of every channel
# and level (and the node index and histograms) equals an uninterrupted ingest's. A second
# ingest into a store being written is refused. Then the same with the disk "full" (a file size limit) instead of a kill, the same for a filtered
# ingest (whose --resume with another filter is refused), and a changed input that --resume
# must refuse. Usage: resume.sh VOLVAULT CMP_STORES [SIZE]
set -u
vv=$1
cmp_stores=$2
size=${3:-448}
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvresume-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
now() { date +%s.%N; }

"$vv" phantom --size "$size,$size,$size" -o p --quiet >/dev/null || { echo "FAIL: phantom"; exit 1; }
args=(ingest p.nhdr --labels p-labels.nhdr --label-names p-labels.txt --threads 2 --quiet)
t0=$(now)

rm -rf ref.vv
"$vv" "${args[@]}" -o ref.vv >/dev/null || { echo "FAIL: reference ingest"; exit 1; }
t1=$(now)
full=$(echo "$t1 - $t0" | bc -l)
mb=$(( ($(stat -c %s p.raw) + $(stat -c %s p-labels.raw)) / 1048576 ))
echo "input $mb MiB; an uninterrupted ingest takes ${full} s"

# Killed before the store existed in the partial folder: --resume starts over.
rm -rf k.vv k.vv.partial
mkdir k.vv.partial
"$vv" "${args[@]}" -o k.vv --resume >/dev/null 2>&1 || fail "an empty partial folder: --resume failed"
"$cmp_stores" ref.vv k.vv >cmp.log 2>&1 || fail "an empty partial folder: the store differs"

seed=${RESUME_SEED:-$(( $(date +%s) % 100000 ))}
echo "seed $seed"
RANDOM=$seed
for i in $(seq 10); do
    rm -rf k.vv k.vv.partial
    # A point in 2 %..95 % of the uninterrupted time.
    frac=$(( 2 + RANDOM % 94 ))
    delay=$(echo "$full * $frac / 100" | bc -l)
    "$vv" "${args[@]}" -o k.vv >/dev/null 2>&1 &
    pid=$!
    sleep "$delay"
    kill -9 "$pid" 2>/dev/null
    wait "$pid" 2>/dev/null
    state="killed"
    [ -d k.vv ] && state="finished before the kill"
    [ -d k.vv.partial ] || [ -d k.vv ] || state="killed before the store existed"
    if [ -d k.vv.partial ]; then
        # The store is not in place: render names the interrupted ingest. The partial store
        # itself is refused by stats unless the kill came after its last commit: as an
        # incomplete ingest when its meta record can be read, else (its files not yet
        # recovered: the ingest kept its environment in its memory) as an interrupted one.
        # (A kill before the meta record existed leaves no name to give: "of its input".)
        msg=$("$vv" render k.vv --size 8x8 -o r.png 2>&1 >/dev/null)
        case "$msg" in *"incomplete ingest of "*"; run \`volvault ingest --resume\`"*) ;;
            *) fail "kill $i: render said: $msg" ;; esac
        if ! "$vv" stats k.vv.partial --quiet >/dev/null 2>stats.err; then
            case "$(cat stats.err)" in *"incomplete ingest of p.nhdr"* | *"is not a VolVault store"* | \
                *"the store of an interrupted ingest, not readable until it is resumed"*) ;;
                *) fail "kill $i: stats said: $(cat stats.err)" ;; esac
        fi
    fi
    out=$("$vv" "${args[@]}" -o k.vv --resume 2>&1) || fail "kill $i: --resume failed: $out"
    skipped=$(echo "$out" | sed -n 's/^resumed: \([0-9]*\) bricks.*/\1/p')
    echo "kill $i at ${frac}% (${delay%???????} s): $state; resumed with ${skipped:-0} bricks already committed"
    "$cmp_stores" ref.vv k.vv >cmp.log 2>&1 || { cat cmp.log | head -5; fail "kill $i: the resumed store differs"; }
done

# While an ingest runs, a second one into the same store is refused (with --resume, and
# with --force, which would otherwise start over in the first one's files), a reader of
# the partial store is refused, and the running ingest ends equal to the reference.
rm -rf k.vv k.vv.partial
"$vv" "${args[@]}" -o k.vv >/dev/null 2>&1 &
pid=$!
for _ in $(seq 1 1000); do
    [ -e k.vv.partial/meta.db ] && break
    sleep 0.005
done
rmsg=$("$vv" "${args[@]}" -o k.vv --resume 2>&1 >/dev/null)
rrc=$?
fmsg=$("$vv" "${args[@]}" -o k.vv --force 2>&1 >/dev/null)
frc=$?
smsg=$("$vv" stats k.vv.partial --quiet 2>&1 >/dev/null)
src=$?
if kill -0 "$pid" 2>/dev/null; then
    [ "$rrc" -ne 0 ] || fail "running: a second ingest with --resume was accepted"
    case "$rmsg" in *"k.vv.partial is being written by another ingest now"*) ;;
        *) fail "running: --resume said: $rmsg" ;; esac
    [ "$frc" -ne 0 ] || fail "running: a second ingest with --force was accepted"
    case "$fmsg" in *"k.vv.partial is being written by another ingest now"*) ;;
        *) fail "running: --force said: $fmsg" ;; esac
    [ "$src" -ne 0 ] || fail "running: stats read the partial store"
    case "$smsg" in *"incomplete ingest of p.nhdr, being written by an ingest now"* | \
                    *"being written by an ingest right now"*) ;;
        *) fail "running: stats said: $smsg" ;; esac
    echo "running: a second ingest refused ($rmsg); stats refused ($smsg)"
else
    echo "note: the ingest ended before the second one started; nothing checked while it ran"
fi
wait "$pid" || fail "running: the first ingest failed"
"$cmp_stores" ref.vv k.vv >cmp.log 2>&1 || fail "running: the first ingest's store differs"

# Disk full: a file size limit stops the ingest part way; the partial store is kept with a
# message, and --resume finishes it once the limit is gone.
rm -rf k.vv k.vv.partial
msg=$( (trap '' XFSZ; ulimit -f 40000; "$vv" "${args[@]}" -o k.vv) 2>&1 >/dev/null)
rc=$?
if [ "$rc" -eq 0 ]; then
    fail "disk full: the ingest succeeded under a 40 MB file size limit"
else
    echo "disk full: $msg"
    case "$msg" in *"--resume"*) ;; *) fail "disk full: the message does not say --resume" ;; esac
    case "$msg" in *"file size limit reached"*) ;; *) fail "disk full: the message does not name the cause" ;; esac
    [ "$(echo "$msg" | wc -l)" -eq 1 ] || fail "disk full: more than one line on stderr"
    [ -d k.vv.partial ] || fail "disk full: the partial store was not kept"
    "$vv" "${args[@]}" -o k.vv --resume >/dev/null 2>&1 || fail "disk full: --resume failed"
    "$cmp_stores" ref.vv k.vv >cmp.log 2>&1 || fail "disk full: the resumed store differs"
fi

# A filtered ingest stopped part way the same way: --resume with another filter is refused,
# with its own it ends equal to an uninterrupted filtered ingest.
rm -rf k.vv k.vv.partial fref.vv
"$vv" "${args[@]}" --filter gaussian:1 -o fref.vv >/dev/null 2>&1 || fail "filtered: the reference ingest failed"
if (trap '' XFSZ; ulimit -f 40000; "$vv" "${args[@]}" --filter gaussian:1 -o k.vv) >/dev/null 2>&1; then
    fail "filtered: the ingest succeeded under a 40 MB file size limit"
else
    [ -d k.vv.partial ] || fail "filtered: the partial store was not kept"
    msg=$("$vv" "${args[@]}" --filter median:3 -o k.vv --resume 2>&1 >/dev/null) &&
        fail "filtered: --resume with another filter was accepted"
    case "$msg" in *"'filter' differs"*) ;; *) fail "filtered: another filter: $msg" ;; esac
    "$vv" "${args[@]}" --filter gaussian:1 -o k.vv --resume >/dev/null 2>&1 ||
        fail "filtered: --resume failed"
    "$cmp_stores" fref.vv k.vv >cmp.log 2>&1 || fail "filtered: the resumed store differs"
    echo "filtered: another filter refused ($msg); resumed equal"
fi
rm -rf fref.vv

# A changed input is refused, and the partial store stays for the right input.
rm -rf k.vv k.vv.partial
"$vv" "${args[@]}" -o k.vv >/dev/null 2>&1 &
pid=$!
sleep "$(echo "$full / 2" | bc -l)"
kill -9 "$pid" 2>/dev/null
wait "$pid" 2>/dev/null
if [ -d k.vv.partial ]; then
    touch -d '2001-01-01' p.raw
    msg=$("$vv" "${args[@]}" -o k.vv --resume 2>&1 >/dev/null) && fail "changed input: --resume accepted it"
    case "$msg" in *"p.raw is not the input of the interrupted ingest"*) ;;
        *) fail "changed input: $msg" ;; esac
    [ -d k.vv.partial ] || fail "changed input: the partial store was removed"
    echo "changed input: $msg"
fi
[ "$fails" -eq 0 ] && echo "ok: 10 kills resumed, a second ingest refused while one ran, disk full resumed, a filtered ingest resumed, changed input refused"
[ "$fails" -eq 0 ]
