#!/usr/bin/env bash
# Sort-last rendering on MPI (docs/SCALE.md), oversubscribed on this machine's cores:
# `mpirun -np 1, 2, 4 volvault render` of the 64^3 phantom (DVR and label surfaces) and of a
# world of two overlapping semi-transparent volumes (the compositing order across ranks),
# MIP of both, a comparison view,
# a light-field quilt, a display's projector views of that world and functionally defined
# surfaces across the splits against the single-process images (PSNR >= 45 dB, not blank);
# a rank count that is not a power of two and a rank that fails end the run with one clear
# line and a non-zero exit, not a hang.
# Usage: mpi.sh VOLVAULT
set -u
vv=$1
py=/usr/bin/python3
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvmpi-XXXXXX")
trap '[ -n "${KEEP:-}" ] || rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
command -v mpirun >/dev/null || fail "mpirun is needed (openmpi-bin; run scripts/deps)"
# As root (CI), more ranks than cores; nothing but shared memory and loopback TCP.
mpi() { timeout 300 mpirun --allow-run-as-root --oversubscribe --mca btl self,vader,tcp \
    --mca btl_tcp_if_include lo -np "$@"; }
"$vv" phantom --size 64 -o p --quiet >/dev/null || fail "phantom"
"$vv" ingest p.nhdr --labels p-labels.nhdr --brick 16 -o p.vv --quiet >/dev/null || fail "ingest"
cat >ov.world.json <<'JSON'
{"volumes": [{"store": "p.vv", "tf": {"points": [[0,0,0,0,0],[900,0,0,0,0],[1100,0.9,0.5,0.3,0.03],[2200,1,1,0.9,0.06],[65535,1,1,0.9,0.06]]}},
             {"store": "p.vv", "transform": {"translate": [30, 10, 5]},
              "tf": {"points": [[0,0,0,0,0],[900,0,0,0,0],[1100,0.3,0.5,0.9,0.03],[2200,0.6,0.9,1,0.06],[65535,0.6,0.9,1,0.06]]}}],
 "view": {"orbit": [35, 20, 1.5], "size": [128, 96]}}
JSON
psnr() { # A.png B.png: the PSNR of the two, failing when either is blank
    "$py" - "$1" "$2" <<'PY'
import math, struct, sys, zlib
def png(path):
    data = open(path, 'rb').read()
    i, idat = 8, b''
    while i < len(data):
        n = struct.unpack('>I', data[i:i + 4])[0]
        t = data[i + 4:i + 8]
        if t == b'IHDR':
            w, h, bd, ct = struct.unpack('>IIBB', data[i + 8:i + 18])
        if t == b'IDAT':
            idat += data[i + 8:i + 8 + n]
        i += 12 + n
    bpp = 4 if ct == 6 else 3
    raw, stride = zlib.decompress(idat), w * bpp
    out, prev = bytearray(), bytearray(stride)
    for y in range(h):
        f, row = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for x in range(stride):
            a = row[x - bpp] if x >= bpp else 0
            b = prev[x]
            c = prev[x - bpp] if x >= bpp else 0
            if f == 1: row[x] = (row[x] + a) & 255
            elif f == 2: row[x] = (row[x] + b) & 255
            elif f == 3: row[x] = (row[x] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                row[x] = (row[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        out += row
        prev = row
    return w, h, bpp, out
wa, ha, ba, A = png(sys.argv[1])
wb, hb, bb, B = png(sys.argv[2])
assert (wa, ha) == (wb, hb), 'sizes differ'
def shown(img, bpp):
    bg = img[:3]
    return sum(1 for i in range(0, len(img), bpp) if max(abs(img[i + k] - bg[k]) for k in range(3)) > 2) / (len(img) // bpp)
if shown(A, ba) < 0.01 or shown(B, bb) < 0.01:
    print('blank'); sys.exit(1)
se = sum((A[i * ba + k] - B[i * bb + k]) ** 2 for i in range(wa * ha) for k in range(3))
print('inf' if se == 0 else '%.1f' % (10 * math.log10(255 * 255 * 3 * wa * ha / se)))
PY
}
check() { # NAME REFERENCE IMAGE [MIN_DB, default 45]
    local db
    db=$(psnr "$2" "$3") || fail "$1: $db"
    [ "$db" = inf ] || "$py" -c "import sys; sys.exit(0 if float('$db') >= ${4:-45} else 1)" ||
        fail "$1: $db dB against the single-process image (at least ${4:-45})"
    echo "  $1: $db dB"
}
opts=(--size 128x128 --no-jitter --orbit 30,20,1.8)
"$vv" render p.vv --tf ct-bone "${opts[@]}" -o d1.png >/dev/null || fail "render alone"
"$vv" render p.vv --tf ct-bone --labels-mode surface "${opts[@]}" -o l1.png >/dev/null || fail "labels alone"
"$vv" render ov.world.json --no-jitter -o w1.png >/dev/null || fail "world alone"
for n in 1 2 4; do
    mpi "$n" "$vv" render p.vv --tf ct-bone "${opts[@]}" -o d$n-mpi.png >out.txt 2>&1 ||
        { cat out.txt; fail "mpirun -np $n render"; }
    [ "$n" = 1 ] || [ "$(grep -c '^rank [0-9]* of' out.txt)" = "$n" ] || fail "np $n: $(cat out.txt)"
    check "dvr, $n rank(s)" d1.png d$n-mpi.png
    mpi "$n" "$vv" render p.vv --tf ct-bone --labels-mode surface "${opts[@]}" -o l$n-mpi.png \
        >out.txt 2>&1 || { cat out.txt; fail "mpirun -np $n label surfaces"; }
    check "label surfaces, $n rank(s)" l1.png l$n-mpi.png
    mpi "$n" "$vv" render ov.world.json --no-jitter -o w$n-mpi.png >out.txt 2>&1 ||
        { cat out.txt; fail "mpirun -np $n world"; }
    check "two overlapping semi-transparent volumes, $n rank(s)" w1.png w$n-mpi.png
done
# Functionally defined surfaces crossing the regions' splits: a semi-transparent sphere
# around the phantom's middle and an opaque rod through it, beside the volume.
cat >surf.world.json <<'JSON'
{"volumes": [{"store": "p.vv", "tf": "ct-bone"}],
 "surfaces": [{"name": "ball", "shape": {"sphere": {"center": [32, 32, 32], "radius": 22}},
               "color": [0.9, 0.5, 0.3], "opacity": 0.45},
              {"name": "rod", "shape": {"intersection": [{"cylinder": {"center": [32, 32, 32], "axis": "x", "radius": 5}},
                                                         {"halfspace": {"point": [74, 0, 0], "normal": [1, 0, 0]}},
                                                         {"halfspace": {"point": [-10, 0, 0], "normal": [-1, 0, 0]}}]},
               "color": [0.6, 0.7, 1.0]}],
 "view": {"orbit": [35, 20, 1.6], "size": [80, 60]}}
JSON
"$vv" render surf.world.json --no-jitter -o s1.png >/dev/null || fail "surfaces alone"
for n in 2 4; do
    mpi "$n" "$vv" render surf.world.json --no-jitter -o s$n-mpi.png >out.txt 2>&1 ||
        { cat out.txt; fail "mpirun -np $n surfaces"; }
    check "surfaces across the splits, $n ranks" s1.png s$n-mpi.png
done
# A comparison view: each side composited on its own (the scan beside its label surfaces).
"$vv" render p.vv --tf ct-bone "${opts[@]}" --compare-view side --left scan --right surface \
    -o c1.png >/dev/null || fail "comparison alone"
for n in 2 4; do
    mpi "$n" "$vv" render p.vv --tf ct-bone "${opts[@]}" --compare-view side --left scan \
        --right surface -o c$n-mpi.png >out.txt 2>&1 || { cat out.txt; fail "mpirun -np $n comparison"; }
    check "scan beside label surfaces, $n ranks" c1.png c$n-mpi.png
done
# MIP: the ranks' maxima composited by the larger (the phantom, and the two-volume world).
"$vv" render p.vv --mode mip --tf ct-bone "${opts[@]}" -o m1.png >/dev/null || fail "MIP alone"
"$vv" render ov.world.json --mode mip --no-jitter -o mw1.png >/dev/null || fail "world MIP alone"
for n in 2 4; do
    mpi "$n" "$vv" render p.vv --mode mip --tf ct-bone "${opts[@]}" -o m$n-mpi.png >out.txt 2>&1 ||
        { cat out.txt; fail "mpirun -np $n MIP"; }
    check "MIP, $n ranks" m1.png m$n-mpi.png
    mpi "$n" "$vv" render ov.world.json --mode mip --no-jitter -o mw$n-mpi.png >out.txt 2>&1 ||
        { cat out.txt; fail "mpirun -np $n world MIP"; }
    check "MIP of the two-volume world, $n ranks" mw1.png mw$n-mpi.png
done
# A light-field quilt (6 views) on 2 and 4 ranks against the single process's.
"$vv" lightfield p.vv --tf ct-bone --quilt 3x2 --size 48x48 -o lf1 --quiet >/dev/null || fail "lightfield alone"
for n in 2 4; do
    mpi "$n" "$vv" lightfield p.vv --tf ct-bone --quilt 3x2 --size 48x48 -o lf$n --quiet \
        >out.txt 2>&1 || { cat out.txt; fail "mpirun -np $n lightfield"; }
    check "a 3x2 quilt, $n ranks" lf1/quilt.png lf$n/quilt.png
done
# A light-field display's projector views (rays from a line of origins: the order of the
# regions goes column by column; seen from the front, the line crosses the first split) on 2
# and 4 ranks, of the overlapping semi-transparent world.
cat >five.json <<'JSON'
{"name": "five projectors", "projectors": 5, "projector_size": [64, 48],
 "screen_pixel_mm": 4, "angular_accuracy_deg": 6, "emitter_distance_mm": 500,
 "viewer_distance_mm": 900, "frame_size": [256, 208], "header_rows": 16}
JSON
"$vv" lightfield ov.world.json --display five.json --orbit 0,10,1.5 -o d1 --quiet >/dev/null || fail "display alone"
for n in 2 4; do
    mpi "$n" "$vv" lightfield ov.world.json --display five.json --orbit 0,10,1.5 -o d$n --quiet \
        >out.txt 2>&1 || { cat out.txt; fail "mpirun -np $n lightfield --display"; }
    # 55 dB: ordered by the eye alone, projector 0 came out at 49 dB.
    for i in 000 002 004; do
        check "projector $i of a display, world, $n ranks" d1/projector_$i.png d$n/projector_$i.png 55
    done
    cmp -s d1/frame_0.png d$n/frame_0.png || check "packed frame 0, $n ranks" d1/frame_0.png d$n/frame_0.png
done
# The regions of 4 ranks differ (each draws its own bricks).
mpi 4 "$vv" render p.vv --tf ct-bone "${opts[@]}" -o x.png >out.txt 2>&1 || fail "np 4 again"
[ "$(grep -o 'region ([^)]*) .. ([^)]*)' out.txt | sort -u | wc -l)" = 4 ] || fail "4 ranks, not 4 regions: $(cat out.txt)"
# Refusals end every rank with one line, no hang.
mpi 3 "$vv" render p.vv -o x.png >out.txt 2>&1 && fail "3 ranks accepted"
grep -q "power of two of ranks, not 3" out.txt || fail "3 ranks: $(cat out.txt)"
mpi 2 "$vv" render p.vv --trace -o x.png >out.txt 2>&1 && fail "the ray tracer on 2 ranks accepted"
grep -q "ray tracer" out.txt || fail "the ray tracer on 2 ranks: $(cat out.txt)"
mpi 2 "$vv" render nothere.vv -o x.png >out.txt 2>&1 && fail "a missing store accepted"
grep -q "nothere.vv" out.txt || fail "missing store: $(cat out.txt)"
echo "mpi: ok"
