#!/usr/bin/env bash
# Disk full for real: `volvault ingest` of a phantom (scan and labels) onto a small tmpfs that
# fills during the ingest (up to the room an ingest keeps free). It must fail with one clear
# line on stderr that says --resume,
# keep the partial store with the bricks it committed, and, once the file system is made
# larger (remounted), `ingest --resume` must finish it with every decoded brick of every
# channel and level (and the node index and histograms) equal to an ingest onto a roomy disk.
# Needs root (it mounts); elsewhere it is skipped (exit 77).
# Usage: diskfull.sh VOLVAULT CMP_STORES [SIZE]
set -u
vv=$1
cmp_stores=$2
size=${3:-384}
if [ "$(id -u)" -ne 0 ]; then
    echo "skipped: mounting a tmpfs needs root"
    exit 77
fi
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvdiskfull-XXXXXX")
mnt=$dir/mnt
mkdir "$mnt"
trap 'umount "$mnt" 2>/dev/null; rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

"$vv" phantom --size "$size,$size,$size" -o p --quiet >/dev/null || { echo "FAIL: phantom"; exit 1; }
args=(ingest p.nhdr --labels p-labels.nhdr --label-names p-labels.txt --threads 2 --quiet)
"$vv" "${args[@]}" -o ref.vv >/dev/null || { echo "FAIL: reference ingest"; exit 1; }
# The store directory as it stands after an ingest: the databases and the log (an ingest
# keeps its environment's regions in its memory, so there are none; any would be counted).
# An ingest stops with 40 MiB still free (room for a batch and a cache of pages; README,
# "Disk full"): the tmpfs holds 64 MiB and about half of the rest, so that it fills up to
# the room while bricks are being committed.
need=$(du -sk ref.vv | cut -f1)
regions=$(du -ck ref.vv/__db.0* | tail -1 | cut -f1)
small=$((regions + 65536 + (need - regions) * 45 / 100))
echo "the store takes $need KiB ($regions KiB of regions); the tmpfs holds $small KiB"
mount -t tmpfs -o size=${small}k tmpfs "$mnt" || { echo "FAIL: cannot mount a tmpfs"; exit 1; }

msg=$("$vv" "${args[@]}" -o "$mnt/k.vv" 2>&1 >/dev/null)
rc=$?
if [ "$rc" -eq 0 ]; then
    fail "the ingest succeeded on a tmpfs of $small KiB"
else
    echo "exit $rc: $msg"
    [ "$(printf '%s\n' "$msg" | wc -l)" -eq 1 ] || fail "more than one line on stderr"
    case "$msg" in *"k.vv"*) ;; *) fail "the message does not name the store" ;; esac
    case "$msg" in *"--resume"*) ;; *) fail "the message does not say --resume" ;; esac
    [ -d "$mnt/k.vv.partial" ] || fail "the partial store was not kept"
    [ ! -e "$mnt/k.vv" ] || fail "a store that looks complete was left"
    # The partial store is refused by a reader, naming the interrupted ingest.
    rmsg=$("$vv" render "$mnt/k.vv" --size 8x8 -o r.png 2>&1 >/dev/null) && fail "render took the partial store"
    case "$rmsg" in *"incomplete ingest of "*) ;; *) fail "render said: $rmsg" ;; esac
    # Room again: the same file system, larger.
    mount -o remount,size=$((small + need * 2))k "$mnt" || fail "cannot remount the tmpfs larger"
    out=$("$vv" "${args[@]}" -o "$mnt/k.vv" --resume 2>&1) || fail "--resume failed: $out"
    skipped=$(echo "$out" | sed -n 's/^resumed: \([0-9]*\) bricks.*/\1/p')
    echo "resumed with ${skipped:-0} bricks already committed"
    [ "${skipped:-0}" -gt 0 ] || fail "nothing committed before the disk filled was kept"
    "$cmp_stores" ref.vv "$mnt/k.vv" >cmp.log 2>&1 || { head -5 cmp.log; fail "the resumed store differs"; }
fi
[ "$fails" -eq 0 ] && echo "ok: disk full on a tmpfs, resumed bit-exact"
[ "$fails" -eq 0 ]
