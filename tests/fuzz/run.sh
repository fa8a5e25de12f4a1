#!/bin/sh
# Runs every libFuzzer target of a -DVV_FUZZ=ON build for a bounded time, starting from its
# seed corpus (tests/fuzz/corpus/TARGET, not modified: new inputs go to a scratch folder).
# The targets run side by side, one per CPU. Fails on any finding and prints the input that
# caused it; copy it into the target's corpus folder once fixed, so that the replay tests
# keep it.
# Usage: tests/fuzz/run.sh BUILD_DIR [SECONDS_PER_TARGET]
set -eu
build=$1
secs=${2:-30}
here=$(cd "$(dirname "$0")" && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/vvfuzzrun-XXXXXX")
trap 'rm -rf "$work"' EXIT
export LSAN_OPTIONS="suppressions=$here/lsan.supp${LSAN_OPTIONS:+:$LSAN_OPTIONS}"
# One target: its line (and, on a finding, the log's end and the input) in $work/$t.out.
run_one() {
    t=$1
    seeds=$2
    exe="$build/tests/fuzz/fuzz_$t"
    mkdir -p "$work/$t" "$work/$t-findings"
    if "$exe" -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
        -artifact_prefix="$work/$t-findings/" "$work/$t" "$seeds" >"$work/$t.log" 2>&1; then
        runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$work/$t.log")
        echo "fuzz $t: ${runs:-?} inputs in ${secs} s, no findings" >"$work/$t.out"
    else
        {
            echo "fuzz $t: FINDING"
            # The error's own lines first (an out-of-memory report is followed by a long
            # allocation stack that the log's end alone would show instead).
            grep -E '^==[0-9]+== ?ERROR|ERROR: libFuzzer|^SUMMARY' "$work/$t.log" | head -5 || true
            tail -40 "$work/$t.log"
            for f in "$work/$t-findings"/*; do
                [ -f "$f" ] && { echo "input ($f):"; od -c "$f" | head -20; }
            done
        } >"$work/$t.out"
        touch "$work/$t.failed"
    fi
}
# As many targets at once as there are CPUs (each target is one process, one core).
jobs=$(nproc 2>/dev/null || echo 1)
running=0
for seeds in "$here"/corpus/*/; do
    t=$(basename "$seeds")
    [ -x "$build/tests/fuzz/fuzz_$t" ] ||
        { echo "fuzz: $build/tests/fuzz/fuzz_$t is missing (build with -DVV_FUZZ=ON)" >&2; exit 1; }
    run_one "$t" "$seeds" &
    running=$((running + 1))
    if [ "$running" -ge "$jobs" ]; then
        wait
        running=0
    fi
done
wait
status=0
for seeds in "$here"/corpus/*/; do
    t=$(basename "$seeds")
    cat "$work/$t.out"
    [ ! -e "$work/$t.failed" ] || status=1
done
exit $status
