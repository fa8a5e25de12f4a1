#!/usr/bin/env bash
# Where a frame's CPU time goes on llvmpipe, by compiled function: runs `volvault render` with
# the given arguments for many frames, samples it with perf for a few seconds once it is
# drawing, reads the hottest stretch of the JIT's code with gdb and splits it at each `ret`.
# llvmpipe compiles the texture fetches of a shader as functions of their own (a trilinear
# R16 fetch has 64 two-byte loads, a texel fetch of the node buffer eight 16-byte loads), so
# the shares say how much of the frame the texture fetches take and how much the ray
# caster's own code. Prints each function of the stretch that has at least 0.5 % of the
# samples, its instructions and loads, then the share of all JIT code. The shares are of all
# the process's samples, which include writing each frame's PNG.
# Needs perf and gdb (and permission to attach: root, or ptrace_scope 0).
# Usage: bench/jitprof.sh [--seconds S] RENDER-ARGS...   (-o and --frames are set here)
# Example: bench/jitprof.sh data/bench/w125.world.json --size 512x512 --spin 9
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
secs=4
if [ "${1:-}" = "--seconds" ]; then
    secs=$2
    shift 2
fi
[ $# -gt 0 ] || { echo "usage: bench/jitprof.sh [--seconds S] RENDER-ARGS..." >&2; exit 2; }
for t in perf gdb; do
    command -v $t >/dev/null || { echo "bench/jitprof.sh: $t is missing" >&2; exit 1; }
done
work=$(mktemp -d "${TMPDIR:-/tmp}/vvjitprof-XXXXXX")
pid=
trap '[ -n "$pid" ] && kill "$pid" 2>/dev/null; rm -rf "$work"' EXIT
"$vv" render "$@" --frames 100000 -o "$work/frame.png" >/dev/null 2>"$work/render.err" &
pid=$!
# Past the start-up and the first frames (shader compilation, loading).
sleep 5
kill -0 "$pid" 2>/dev/null || { echo "bench/jitprof.sh: render stopped:" >&2; cat "$work/render.err" >&2; exit 1; }
perf record -q -p "$pid" -o "$work/perf.data" -- sleep "$secs" >/dev/null 2>&1
perf script -i "$work/perf.data" -F ip,dso 2>/dev/null >"$work/ips.txt"
# The hottest 256 bytes of code outside any mapped file (the JIT's), and 8 KiB around it.
hot=$(awk '$2 ~ /unknown|JIT|perf-[0-9]*\.map/ { print $1 }' "$work/ips.txt" |
    /usr/bin/python3 -c '
import collections, sys
c = collections.Counter(int(l, 16) >> 8 for l in sys.stdin if l.strip())
print(hex((c.most_common(1)[0][0] << 8) - 0x1000) if c else "")')
[ -n "$hot" ] || { echo "bench/jitprof.sh: no samples in JIT code" >&2; exit 1; }
gdb -q -batch -p "$pid" -ex "x/3000i $hot" 2>/dev/null | grep -E '^ *(=> )?0x' >"$work/dis.txt" || true
kill "$pid" 2>/dev/null || true
wait "$pid" 2>/dev/null || true
pid=
/usr/bin/python3 - "$work/ips.txt" "$work/dis.txt" <<'PY'
import re, sys
ips = []
jit = 0
for l in open(sys.argv[1]):
    f = l.split()
    if not f:
        continue
    try:
        a = int(f[0], 16)
    except ValueError:
        continue
    ips.append(a)
    jit += len(f) > 1 and ('unknown' in f[1] or 'JIT' in f[1] or 'perf-' in f[1])
ins = []
for l in open(sys.argv[2]):
    m = re.match(r'\s*(?:=>\s*)?(0x[0-9a-f]+)(?: <[^>]*>)?:\s*(.*)', l)
    if m:
        ins.append((int(m.group(1), 16), m.group(2)))
if not ins or not ips:
    sys.exit("bench/jitprof.sh: nothing to split (gdb could not read the code?)")
n = len(ips)
bounds = [ins[0][0]] + [a + 1 for a, t in ins if t.startswith('ret')] + [ins[-1][0] + 1]
print("%-8s %8s %8s %10s %10s  %s" % ("function", "share", "instr", "2-B loads", "16-B loads",
                                      "what its loads say"))
k = 0
for lo, hi in zip(bounds, bounds[1:]):
    s = sum(1 for a in ips if lo <= a < hi)
    body = [t for a, t in ins if lo <= a < hi]
    if s < 0.005 * n or not body:
        continue
    w2 = sum(1 for t in body if t.startswith(('movzwl', 'vpinsrw')))
    w16 = sum(1 for t in body if re.match(r'(vmovdq[au]|vmovaps|vmovups) \(', t) or
              re.match(r'vinsert[fi]128 \$0x1,\(', t))
    k += 1
    kind = ("8 texels of 2 bytes a lane: a trilinear R16 fetch" if w2 == 64 else
            "one 16-byte texel a lane: a texel fetch (the nodes)" if w16 == 8 and len(body) < 80 else
            "two 16-byte texels a lane: a linear RGBA32F fetch (the TF)" if w16 == 16 and len(body) < 160 else
            "the caster's code (or a part of it)")
    print("%-8s %7.1f%% %8d %10d %10d  %s" % ("#%d" % k, 100.0 * s / n, len(body), w2, w16, kind))
print("all JIT code: %.1f%% of %d samples" % (100.0 * jit / n, n))
PY
