#!/bin/sh
# Runs every libFuzzer target of a -DVV_FUZZ=ON build for a bounded time, starting from its
# seed corpus (tests/fuzz/corpus/TARGET, not modified: new inputs go to a scratch folder).
# Fails on any finding and prints the input that caused it; copy it into the target's
# corpus folder once fixed, so that the replay tests keep it.
# Usage: tests/fuzz/run.sh BUILD_DIR [SECONDS_PER_TARGET]
set -eu
build=$1
secs=${2:-30}
here=$(cd "$(dirname "$0")" && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/vvfuzzrun-XXXXXX")
trap 'rm -rf "$work"' EXIT
export LSAN_OPTIONS="suppressions=$here/lsan.supp${LSAN_OPTIONS:+:$LSAN_OPTIONS}"
status=0
for seeds in "$here"/corpus/*/; do
    t=$(basename "$seeds")
    exe="$build/tests/fuzz/fuzz_$t"
    [ -x "$exe" ] || { echo "fuzz: $exe is missing (build with -DVV_FUZZ=ON)" >&2; exit 1; }
    mkdir -p "$work/$t" "$work/$t-findings"
    if "$exe" -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
        -artifact_prefix="$work/$t-findings/" "$work/$t" "$seeds" >"$work/$t.log" 2>&1; then
        runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$work/$t.log")
        echo "fuzz $t: ${runs:-?} inputs in ${secs} s, no findings"
    else
        echo "fuzz $t: FINDING"
        tail -40 "$work/$t.log"
        for f in "$work/$t-findings"/*; do
            [ -f "$f" ] && { echo "input ($f):"; od -c "$f" | head -20; }
        done
        status=1
    fi
done
exit $status
