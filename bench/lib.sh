# Shared by the benchmark scripts (sourced): wall-clock helpers.
# now: seconds since the epoch, with nanoseconds.
now() { date +%s.%N; }
# best CMD...: the fastest wall time of $runs runs of CMD (its output discarded), seconds.
best() {
    local b="" t0 t1 dt
    for _ in $(seq "$runs"); do
        t0=$(now)
        "$@" >/dev/null 2>&1
        t1=$(now)
        dt=$(echo "$t1 - $t0" | bc -l)
        if [ -z "$b" ] || [ "$(echo "$dt < $b" | bc -l)" = 1 ]; then b=$dt; fi
    done
    echo "$b"
}
