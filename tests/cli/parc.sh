#!/usr/bin/env bash
# parc-calibrate measures every level, records the best one for this GL renderer in the
# store, and `render --parc auto` then uses it: the same image as `--parc LEVEL`, and the
# same as without PARC. A store without a calibration renders without PARC and says so;
# bad --parc and --levels values are refused. Usage: parc.sh VOLVAULT
set -u
vv=$1
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvparc-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
"$vv" phantom --size 64 -o p --quiet >/dev/null || fail "phantom"
"$vv" ingest p.nhdr --brick 16 -o p.vv --quiet >/dev/null || fail "ingest"
opts="--size 64x64 --tf ct-soft --no-jitter --pixel-error 0"
"$vv" render p.vv $opts --parc auto -o none.png >none.out 2>none.err || fail "render before calibration"
grep -q "no PARC calibration" none.err || fail "no note about the missing calibration: $(cat none.err)"
# shellcheck disable=SC2086
"$vv" parc-calibrate p.vv $opts --views 2 --levels 0-5 --csv t.csv >cal.out 2>&1 ||
    { cat cal.out; fail "parc-calibrate"; }
[ "$(wc -l <t.csv)" -eq 8 ] || fail "t.csv should hold a header, the frame without PARC and 6 levels"
level=$(sed -n 's/^recorded level \([0-9]*\) for .*/\1/p' cal.out)
[ -n "$level" ] || fail "no level recorded: $(cat cal.out)"
# shellcheck disable=SC2086
"$vv" render p.vv $opts --parc auto --verbose -o auto.png >auto.out 2>auto.err || fail "render --parc auto"
grep -q "PARC level $level (recorded for" auto.err || fail "--parc auto did not take level $level: $(cat auto.err)"
# shellcheck disable=SC2086
"$vv" render p.vv $opts --parc "$level" -o fixed.png >/dev/null 2>&1 || fail "render --parc $level"
cmp -s auto.png fixed.png || fail "--parc auto differs from --parc $level"
cmp -s none.png fixed.png || fail "PARC changed the image"
"$vv" render p.vv --parc 99 -o x.png >/dev/null 2>err.txt && fail "--parc 99 accepted"
grep -q -- "--parc" err.txt || fail "no message for --parc 99"
"$vv" parc-calibrate p.vv --levels 5-2 >/dev/null 2>err.txt && fail "--levels 5-2 accepted"
grep -q -- "--levels" err.txt || fail "no message for --levels 5-2"
"$vv" render p.vv --parc 2 --labels-mode tint -o x.png >/dev/null 2>&1 && fail "PARC with a label mode accepted"
"$vv" verify p.vv >/dev/null || fail "the store does not verify after the calibration was recorded"
echo "ok: calibrated level $level, --parc auto used it, images equal"
