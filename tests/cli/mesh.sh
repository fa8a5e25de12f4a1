#!/usr/bin/env bash
# volvault mesh and volvault measure, end to end. Meshes of the phantom's labels in OBJ, PLY
# and STL are read back by a parser of this test: vertex and triangle counts as printed,
# indices in range, no NaN, every label's surface closed and wound outwards (each edge once
# each way, positive enclosed volume), areas as printed; the head (labels 1-5 merged) against
# the analytic ellipsoid of the phantom (volume from voxels within 0.1 %, mesh area within
# the bounds docs/ALGORITHMS.md states). On an oblique store (rotated, mirrored, offset):
# distances, paths, angles, box and ball volumes, value windows and histograms against numpy
# on the same voxels, --world points against voxel points. Bad input: one line, non-zero exit,
# no output file left.
# Usage: mesh.sh VOLVAULT
set -u
vv=$1
py=/usr/bin/python3
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvmesh-XXXXXX")
trap '[ -n "${KEEP:-}" ] || rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
"$py" -c "import numpy" 2>/dev/null || fail "python3-numpy is needed (run scripts/deps)"

"$vv" phantom --size 96,96,96 -o p --quiet >/dev/null || fail "phantom"
"$vv" ingest p.nhdr --labels p-labels.nhdr --label-names p-labels.txt -o p.vv --quiet >/dev/null || fail "ingest"

for ext in ply obj stl; do
    "$vv" mesh p.vv --label all -o "all.$ext" --json --quiet >"all-$ext.json" ||
        fail "mesh --label all -o all.$ext"
    [ -f "all.$ext.tmp" ] && fail "all.$ext.tmp left behind"
done
"$vv" mesh p.vv --label 1-5 --merge -o head.ply --json --quiet >head.json || fail "mesh --merge"
"$vv" mesh p.vv --label ventricle,brain,vessel --level 1 -o lv1.obj --json --quiet >lv1.json ||
    fail "mesh by names at level 1"
"$vv" measure p.vv volume --label 1-5 --json --quiet >headvol.json || fail "measure volume"
"$vv" measure p.vv area --label 1-5 --merge --json --quiet >headarea.json || fail "measure area"

"$py" - <<'PY' || fail "mesh files"
import json, struct, math, numpy as np

def read_ply(path):
    with open(path, 'rb') as f:
        data = f.read()
    end = data.index(b'end_header\n') + len(b'end_header\n')
    head = data[:end].decode().split('\n')
    nv = nf = 0
    labelled = False
    for line in head:
        w = line.split()
        if w[:2] == ['element', 'vertex']: nv = int(w[2])
        if w[:2] == ['element', 'face']: nf = int(w[2])
        if w[:3] == ['property', 'int', 'label']: labelled = True
    assert head[1] == 'format binary_little_endian 1.0', head[1]
    v = np.frombuffer(data, '<f4', nv * 3, end).reshape(-1, 3)
    rec = np.dtype([('n', 'u1'), ('i', '<i4', 3)] + ([('l', '<i4')] if labelled else []))
    fa = np.frombuffer(data, rec, nf, end + nv * 12)
    assert end + nv * 12 + nf * rec.itemsize == len(data), 'PLY size'
    assert (fa['n'] == 3).all()
    return v, fa['i'].astype(np.int64), (fa['l'] if labelled else np.ones(nf, np.int64))

def read_obj(path):
    vs, fs, ls, g = [], [], [], None
    for line in open(path):
        w = line.split()
        if not w or w[0] == '#': continue
        if w[0] == 'v': vs.append([float(t) for t in w[1:4]])
        elif w[0] == 'g': g = int(w[1].split('_')[1])
        elif w[0] == 'f':
            fs.append([int(t) - 1 for t in w[1:4]]); ls.append(g)
    return np.array(vs, np.float32), np.array(fs, np.int64), np.array(ls, np.int64)

def read_stl(path):
    data = open(path, 'rb').read()
    n = struct.unpack_from('<I', data, 80)[0]
    assert len(data) == 84 + 50 * n, 'STL size'
    rec = np.dtype([('n', '<f4', 3), ('v', '<f4', (3, 3)), ('a', '<u2')])
    return np.frombuffer(data, rec, n, 84)

def check_mesh(v, f, labels, summary, what):
    assert len(v) == summary['vertices'], (what, len(v), summary['vertices'])
    assert len(f) == summary['triangles'], (what, len(f), summary['triangles'])
    assert np.isfinite(v).all(), what
    assert f.min() >= 0 and f.max() < len(v), what
    for s in summary['surfaces']:
        sel = f[labels == s['id']]
        assert len(sel) == s['triangles'], (what, s['id'])
        p = v[sel].astype(np.float64)
        cr = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        area = 0.5 * np.linalg.norm(cr, axis=1).sum()
        assert abs(area - s['area']) <= 1e-4 * s['area'], (what, s['id'], area, s['area'])
        vol = np.einsum('ij,ij->i', p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6
        assert vol > 0 and abs(vol - s['volume']) <= 1e-3 * abs(s['volume']), (what, vol, s)
        # Closed and wound alike: every directed edge once, and its reverse once.
        e = np.concatenate([sel[:, [0, 1]], sel[:, [1, 2]], sel[:, [2, 0]]])
        key = e[:, 0] * (1 << 32) + e[:, 1]
        rev = e[:, 1] * (1 << 32) + e[:, 0]
        assert len(np.unique(key)) == len(key), (what, s['id'], 'an edge twice one way')
        assert np.isin(rev, key).all(), (what, s['id'], 'an open edge')

summ = {ext: json.load(open('all-%s.json' % ext)) for ext in ('ply', 'obj', 'stl')}
assert [s['id'] for s in summ['ply']['surfaces']] == [1, 2, 3, 4, 5]
assert summ['ply']['surfaces'] == summ['obj']['surfaces'] == summ['stl']['surfaces']
v, f, l = read_ply('all.ply'); check_mesh(v, f, l, summ['ply'], 'ply')
vo, fo, lo = read_obj('all.obj'); check_mesh(vo, fo, lo, summ['obj'], 'obj')
assert np.abs(vo - v).max() < 1e-4 * np.abs(v).max() and (fo == f).all(), 'OBJ and PLY differ'
t = read_stl('all.stl')
assert len(t) == summ['stl']['triangles']
assert np.abs(t['v'] - v[f]).max() == 0, 'STL triangles are not the PLY ones'
cr = np.cross(t['v'][:, 1] - t['v'][:, 0], t['v'][:, 2] - t['v'][:, 0])
nz = np.linalg.norm(cr, axis=1) > 0
assert (np.einsum('ij,ij->i', cr[nz], t['n'][nz]) > 0).all(), 'STL normals against the winding'

# The head: the union of labels 1-5 is the phantom's ellipsoid, semi-axes 0.80, 0.90, 0.85 of
# the half size, centred at voxel 47.5.
h = json.load(open('head.json'))
assert len(h['surfaces']) == 1 and h['surfaces'][0]['id'] == 1
vh, fh, lh = read_ply('head.ply'); check_mesh(vh, fh, lh, h, 'head')
a, b, c = 0.80 * 48, 0.90 * 48, 0.85 * 48
vol = 4 / 3 * math.pi * a * b * c
th, ph = np.meshgrid(np.linspace(0, math.pi, 2001), np.linspace(0, 2 * math.pi, 4001),
                     indexing='ij')
# |dr/dtheta x dr/dphi| of (a sin t cos p, b sin t sin p, c cos t)
n1 = b * c * np.sin(th) ** 2 * np.cos(ph)
n2 = a * c * np.sin(th) ** 2 * np.sin(ph)
n3 = a * b * np.sin(th) * np.cos(th)
g = np.sqrt(n1 ** 2 + n2 ** 2 + n3 ** 2)
area = np.trapz(np.trapz(g, ph[0], axis=1), th[:, 0])
hv = json.load(open('headvol.json'))
ev = hv['volume'] / vol - 1
ea = h['surfaces'][0]['area'] / area - 1
em = h['surfaces'][0]['volume'] / vol - 1
print('head: voxels %+.3f%%, mesh area %+.2f%%, enclosed volume %+.2f%%' %
      (100 * ev, 100 * ea, 100 * em))
assert abs(ev) < 0.001, ev
assert 0 < ea < 0.10, ea
assert abs(em) < 0.01, em
ha = json.load(open('headarea.json'))
assert ha['surfaces'] == h['surfaces'], 'measure area differs from mesh'
# Level 1 by names: brain (3), vessel (4), ventricle (5); voxels of 2 mm.
l1 = json.load(open('lv1.json'))
assert [s['id'] for s in l1['surfaces']] == [3, 4, 5] and l1['level'] == 1
vv1, fv1, lv1 = read_obj('lv1.obj'); check_mesh(vv1, fv1, lv1, l1, 'level 1')
full = {s['id']: s for s in summ['ply']['surfaces']}
# The brain keeps its volume at level 1; thin vessels and the small ventricles need not (the
# label rule takes the most common id of each 2x2x2 block).
s = l1['surfaces'][0]
assert abs(s['volume'] / full[3]['volume'] - 1) < 0.03, ('level 1 volume', s, full[3])
PY

# --- an oblique store: rotated, mirrored along one axis and offset ---
"$py" - <<'PY' || fail "writing the oblique volume"
import numpy as np, math
nx, ny, nz = 40, 34, 30
z, y, x = np.mgrid[0:nz, 0:ny, 0:nx]
rng = np.random.default_rng(3)
scan = (1000 + 40 * np.sin(x / 3.0) * np.cos(y / 4.0) + rng.integers(0, 300, x.shape)).astype(np.uint16)
lab = np.zeros(x.shape, np.uint16)
lab[(x - 15) ** 2 + (y - 16) ** 2 + (z - 14) ** 2 < 100] = 7
lab[(x > 25) & (y > 5) & (z > 8) & (z < 20)] = 300
scan.tofile('o.raw'); lab.tofile('ol.raw')
t = math.radians(30)
d = np.array([[0.9 * math.cos(t), 0.9 * math.sin(t), 0], [-0.7 * math.sin(t), 0.7 * math.cos(t), 0],
              [0, 0, -1.3]])  # rows: the directions of the index axes (the third mirrors)
o = np.array([12.5, -40.0, 80.0])
np.save('map.npy', np.vstack([d, o]))
for name, raw in (('o', 'o.raw'), ('ol', 'ol.raw')):
    with open(name + '.nhdr', 'w') as f:
        f.write('NRRD0004\ntype: uint16\ndimension: 3\nsizes: %d %d %d\n' % (nx, ny, nz))
        f.write('space: left-posterior-superior\nspace directions: %s\n' %
                ' '.join('(%.17g,%.17g,%.17g)' % tuple(r) for r in d))
        f.write('space origin: (%.17g,%.17g,%.17g)\nendian: little\nencoding: raw\n' % tuple(o))
        f.write('data file: %s\n' % raw)
PY
"$vv" ingest o.nhdr --labels ol.nhdr -o o.vv --brick 16 --quiet >/dev/null || fail "ingest oblique"
m() { "$vv" measure o.vv "$@" --json --quiet; }
m distance 3,4,5 30.5,20,11 >d.json || fail "distance"
m distance 3,4,5 30.5,20,11 --plane xy >d2.json || fail "distance --plane"
m path 0,0,0 10,0,0 10,10,0 10,10,10 >p.json || fail "path"
m angle 1,0,0 0,0,0 0,1,0 >a.json || fail "angle"
m volume --label 7 >v7.json || fail "volume --label"
m volume --box 5,6,7,33,30,25 --label 300 --histogram 16 >vb.json || fail "volume --box"
m volume --ball 15,16,14,9.5 --range 1100:1250 --histogram 8 >vs.json || fail "volume --ball"
m volume --range :1100 >vr.json || fail "volume --range"
"$vv" measure o.vv volume --ball 15,16,14,9.5 --range 1100:1250 --histogram 8 --csv --quiet \
    >vs.csv || fail "volume --csv"
"$vv" measure o.vv distance 3,4,5 30.5,20,11 --csv >d.csv || fail "distance --csv"
"$py" - <<'PY' || fail "oblique measurements"
import json, numpy as np, math
mp = np.load('map.npy'); d, o = mp[:3], mp[3]
W = lambda p: o + np.asarray(p, float) @ d   # voxel index to world
nx, ny, nz = 40, 34, 30
scan = np.fromfile('o.raw', np.uint16).reshape(nz, ny, nx)
lab = np.fromfile('ol.raw', np.uint16).reshape(nz, ny, nx)
J = lambda n: json.load(open(n))
close = lambda a, b, tol=1e-6: abs(a - b) <= tol * max(1.0, abs(b))
r = J('d.json')
assert close(r['length'], np.linalg.norm(W([30.5, 20, 11]) - W([3, 4, 5]))), r
assert np.allclose(r['points'][1]['world'], W([30.5, 20, 11]))
assert np.allclose(r['delta_world'], W([30.5, 20, 11]) - W([3, 4, 5]))
r = J('d2.json')
assert close(r['length'], np.linalg.norm(W([30.5, 20, 5]) - W([3, 4, 5]))), r
r = J('p.json')
pts = [W(p) for p in ([0, 0, 0], [10, 0, 0], [10, 10, 0], [10, 10, 10])]
assert close(r['length'], sum(np.linalg.norm(pts[i + 1] - pts[i]) for i in range(3))), r
assert close(r['length'], 10 * (0.9 + 0.7 + 1.3)), r
r = J('a.json')
u, v = W([1, 0, 0]) - W([0, 0, 0]), W([0, 1, 0]) - W([0, 0, 0])
assert close(r['degrees'], math.degrees(math.acos(u @ v / np.linalg.norm(u) / np.linalg.norm(v)))), r
vox = abs(np.linalg.det(d))
r = J('v7.json')
sel = lab == 7
assert r['voxels'] == sel.sum() and close(r['volume'], sel.sum() * vox), r
zz, yy, xx = np.nonzero(sel)
assert np.allclose(r['centroid_voxel'], [xx.mean(), yy.mean(), zz.mean()])
assert np.allclose(r['centroid'], W([xx.mean(), yy.mean(), zz.mean()]))
assert close(r['scan']['mean'], scan[sel].mean()) and close(r['scan']['std'], scan[sel].std())
def hist(vals, bins):
    lo, hi = int(scan.min()), int(scan.max())
    k = np.floor((vals.astype(float) - lo) / (hi - lo + 1) * bins).astype(int)
    return np.bincount(np.clip(k, 0, bins - 1), minlength=bins)
r = J('vb.json')
box = np.zeros(sel.shape, bool); box[7:25, 6:30, 5:33] = True
sel = box & (lab == 300)
assert r['shape_voxels'] == box.sum() and r['voxels'] == sel.sum(), r
assert r['histogram']['counts'] == hist(scan[sel], 16).tolist()
assert r['bbox_voxel'] == [[int(a.min()) for a in np.nonzero(sel)[::-1]],
                           [int(a.max()) for a in np.nonzero(sel)[::-1]]]
r = J('vs.json')
z, y, x = np.mgrid[0:nz, 0:ny, 0:nx]
w = o + np.stack([x, y, z], -1) @ d
ball = np.linalg.norm(w - W([15, 16, 14]), axis=-1) <= 9.5
sel = ball & (scan >= 1100) & (scan <= 1250)
assert r['shape_voxels'] == ball.sum() and r['voxels'] == sel.sum(), (r['voxels'], sel.sum())
assert close(r['volume'], sel.sum() * vox) and close(r['scan']['min'], scan[sel].min())
assert r['histogram']['counts'] == hist(scan[sel], 8).tolist()
assert r['histogram']['lo'] == scan.min() and r['histogram']['hi'] == scan.max() + 1
rows = open('vs.csv').read().split('\n')
assert rows[0] == 'bin_lo,bin_hi,count' and [int(t.split(',')[2]) for t in rows[1:9]] == r['histogram']['counts']
r = J('vr.json')
assert r['voxels'] == (scan <= 1100).sum()
rows = open('d.csv').read().split('\n')
assert rows[0].startswith('point,x,y,z,x_world') and float(rows[2].split(',')[-1]) > 0
np.save('wpts.npy', np.array([W([3, 4, 5]), W([30.5, 20, 11]), W([15, 16, 14])]))
print('oblique: distances, angle, volumes and histograms agree with numpy')
PY
# The same points given in world coordinates.
read -r w1 w2 wc < <("$py" -c "
import numpy as np; p = np.load('wpts.npy')
print(' '.join(','.join('%.17g' % c for c in q) for q in p))")
m distance "$w1" "$w2" --world >dw.json || fail "distance --world"
m volume --ball "$wc,9.5" --world --range 1100:1250 >vw.json || fail "volume --ball --world"
"$py" - <<'PY' || fail "--world points"
import json
a, b = json.load(open('d.json')), json.load(open('dw.json'))
assert abs(a['length'] - b['length']) < 1e-9 * a['length'], (a['length'], b['length'])
assert all(abs(x - y) < 1e-9 for x, y in zip(b['points'][0]['voxel'], [3, 4, 5])), b['points'][0]
assert json.load(open('vw.json'))['voxels'] == json.load(open('vs.json'))['voxels']
PY
# The mirrored store's meshes are wound outwards too (positive enclosed volume), and the
# ball's mesh volume is close to its voxels'.
"$vv" mesh o.vv --label 7 -o ball.ply --json --quiet >ball.json || fail "mesh oblique"
"$py" - <<'PY' || fail "oblique mesh"
import json
m, v = json.load(open('ball.json')), json.load(open('v7.json'))
s = m['surfaces'][0]
assert s['volume'] > 0 and abs(s['volume'] / v['volume'] - 1) < 0.03, (s, v['volume'])
PY

# --- bad input ---
expect() { # CODE DESCRIPTION COMMAND...
    local code=$1 what=$2; shift 2
    "$@" >out.txt 2>err.txt
    local rc=$?
    [ "$rc" = "$code" ] || fail "$what: exit $rc, not $code ($(cat err.txt))"
    [ "$(wc -l <err.txt)" = 1 ] || fail "$what: not one line on stderr: $(cat err.txt)"
}
expect 1 "unknown output type" "$vv" mesh p.vv --label all -o x.txt
[ -e x.txt ] || [ -e x.txt.tmp ] && fail "x.txt written"
expect 1 "absent label" "$vv" mesh p.vv --label 99 -o absent.ply --quiet
[ -e absent.ply ] || [ -e absent.ply.tmp ] || [ -e absent.ply.faces.tmp ] && fail "absent.ply left"
expect 2 "unknown label name" "$vv" mesh p.vv --label nosuch -o n.ply
expect 2 "label 0" "$vv" mesh p.vv --label 0 -o n.ply
expect 2 "no --label or --iso" "$vv" mesh p.vv -o n.ply
expect 2 "--iso not a number" "$vv" mesh p.vv --iso ten -o n.ply
expect 1 "level not stored" "$vv" mesh p.vv --label all --level 9 -o n.ply
expect 1 "iso never reached" "$vv" measure p.vv area --iso 1e9 --quiet
expect 2 "one point" "$vv" measure p.vv distance 1,2,3
expect 2 "bad point" "$vv" measure p.vv distance 1,2 3,4,5
expect 2 "what" "$vv" measure p.vv diameter 1,2,3
expect 2 "angle at B" "$vv" measure p.vv angle 1,1,1 1,1,1 2,2,2
expect 2 "bad box" "$vv" measure p.vv volume --box 1,2,3
expect 1 "box outside" "$vv" measure p.vv volume --box 0,0,0,97,10,10 --quiet
expect 2 "bad ball" "$vv" measure p.vv volume --ball 1,2,3,-4
expect 2 "bad range" "$vv" measure p.vv volume --range 5
expect 1 "missing store" "$vv" measure nothere.vv volume
echo "mesh and measure: ok"
