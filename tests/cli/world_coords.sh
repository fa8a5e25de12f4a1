#!/usr/bin/env bash
# World coordinates: the index-to-world transform is read from NIfTI (sform, else qform),
# NRRD (space directions and origin; LAS turned into RAS) and MetaImage (TransformMatrix and
# Offset, LPS), kept in the store, printed by info, written by extract into NRRD and NIfTI
# (read back by nibabel), and used by stats (centroids and world boxes), histogram and world
# files (a volume without a transform is placed by its store's; LPS and RAS scans of the same
# voxels line up in one world).
# Usage: world_coords.sh VOLVAULT
set -u
vv=$1
py=/usr/bin/python3
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvcoords-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
"$py" -c "import nibabel, numpy" 2>/dev/null ||
    fail "python3-nibabel and python3-numpy are needed (run scripts/deps)"

"$vv" phantom --size 40,36,28 -o p --quiet >/dev/null || fail "phantom"
# The same voxels under four headers: NIfTI with an oblique sform, NIfTI with only a qform,
# MetaImage with a TransformMatrix, NRRD in left-anterior-superior.
"$py" - <<'PY' || fail "writing the inputs"
import numpy as np, nibabel as nb
v = np.fromfile('p.raw', dtype='<u2').reshape(28, 36, 40).transpose(2, 1, 0)
a = np.deg2rad(20)
R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
A = np.eye(4); A[:3, :3] = R @ np.diag([0.8, 0.9, 1.5]); A[:3, 3] = [-12.5, 30, 7.25]
img = nb.Nifti1Image(v, A); img.set_sform(A, 1); img.set_qform(None, 0)
nb.save(img, 'sform.nii.gz')
q = nb.Nifti1Image(v, None); q.set_qform(A, 1); q.set_sform(None, 0)
nb.save(q, 'qform.nii')
np.save('A.npy', A)
with open('p.mhd', 'w') as f:
    f.write('ObjectType = Image\nNDims = 3\nDimSize = 40 36 28\nElementType = MET_USHORT\n')
    # The same placement in LPS: x and y negated.
    f.write('ElementSpacing = 0.8 0.9 1.5\nOffset = 12.5 -30 7.25\n')
    Rl = np.diag([-1, -1, 1]) @ R
    f.write('TransformMatrix = ' + ' '.join('%.17g' % x for x in Rl.T.flatten()) + '\n')
    f.write('ElementDataFile = p.raw\n')
with open('las.nhdr', 'w') as f:
    f.write('NRRD0004\ntype: ushort\ndimension: 3\nspace: left-anterior-superior\n')
    f.write('sizes: 40 36 28\nspace directions: (2,0,0) (0,2,0) (0,0,2)\n')
    f.write('space origin: (10,20,30)\nencoding: raw\nendian: little\ndata file: p.raw\n')
PY
for n in sform.nii.gz qform.nii p.mhd las.nhdr; do
    "$vv" ingest "$n" -o "${n%%.*}.vv" --labels p-labels.nhdr --label-names p-labels.txt \
        --brick 16 --quiet >/dev/null || fail "ingest $n"
    "$vv" info "${n%%.*}.vv" --json >"${n%%.*}.json" || fail "info $n"
done
"$vv" info sform.vv >info.txt || fail "info"
grep -q "^world      RAS, oblique, voxel 0 at (-12.5, 30, 7.25)" info.txt || fail "info: $(cat info.txt)"
"$vv" phantom --size 8 -o raw --quiet >/dev/null
"$vv" ingest raw.raw --dims 8,8,8 --type u16 --spacing 2,2,2 -o raw.vv --quiet >/dev/null
"$vv" info raw.vv | grep -q "^world      not placed" || fail "a raw scan is not 'not placed'"

# info --json against nibabel's affines (the NIfTI sform and qform; MetaImage in LPS is the
# same matrix; LAS is RAS with x negated).
"$py" - <<'PY' || fail "transforms in the stores"
import json, numpy as np
A = np.load('A.npy')
def world(n):
    w = json.load(open(n + '.json'))['world']
    assert w['known'], n
    return np.array(w['matrix']).reshape(3, 4), w['space']
F = np.diag([-1, -1, 1, 1.])
for n, want, space in [('sform', A[:3], 'RAS'), ('qform', A[:3], 'RAS'), ('p', (F @ A)[:3], 'LPS'),
                       ('las', np.array([[-2, 0, 0, -10], [0, 2, 0, 20], [0, 0, 2, 30.]]), 'RAS')]:
    m, s = world(n)
    assert s == space, (n, s)
    assert np.allclose(m, want, atol=2e-6), (n, m, want)
print('transforms ok')
PY

# extract: NIfTI (.nii.gz, a level-1 box) and NRRD carry the box's transform.
"$vv" extract sform.vv -o box.nii.gz --level 1 --box 2,3,4,15,16,12 >/dev/null || fail "extract nii.gz"
"$vv" extract p.vv -o box.nii --box 2,3,4,30,31,20 >/dev/null || fail "extract nii (LPS)"
"$vv" extract p.vv -o box.nrrd --box 2,3,4,30,31,20 >/dev/null || fail "extract nrrd"
"$vv" extract p.vv -o lab.nii --channel label >/dev/null || fail "extract labels"
"$py" - <<'PY' || fail "extracted files"
import numpy as np, nibabel as nb
A = np.load('A.npy')
src = np.fromfile('p.raw', dtype='<u2').reshape(28, 36, 40).transpose(2, 1, 0)
b = nb.load('box.nii.gz')
# level 1: index j is level-0 index 2 (lo + j) + 1/2
L = np.eye(4); L[:3, :3] = np.diag([2, 2, 2]); L[:3, 3] = 2 * np.array([2, 3, 4]) + 0.5
assert np.allclose(b.affine, A @ L, atol=1e-4), (b.affine, A @ L)
assert b.shape == (13, 13, 8)
c = nb.load('box.nii')      # from the LPS store, turned back into RAS
F = np.diag([-1, -1, 1, 1.])
T = np.eye(4); T[:3, 3] = [2, 3, 4]
assert np.allclose(c.affine, A @ T, atol=1e-4), (c.affine, A @ T)
assert np.array_equal(np.asarray(c.dataobj), src[2:30, 3:31, 4:20])
lab = np.fromfile('p-labels.raw', dtype='u1').reshape(28, 36, 40).transpose(2, 1, 0)
assert np.array_equal(np.asarray(nb.load('lab.nii').dataobj), lab)
hdr = open('box.nrrd', 'rb').read().split(b'\n\n')[0].decode()
f = dict(l.split(': ', 1) for l in hdr.splitlines()[1:] if ': ' in l)
assert f['space'] == 'left-posterior-superior', f
dirs = [list(map(float, d.strip('()').split(','))) for d in f['space directions'].split()]
org = list(map(float, f['space origin'].strip('()').split(',')))
M = (F @ A @ T)[:3]
assert np.allclose(np.array(dirs).T, M[:, :3], atol=1e-9) and np.allclose(org, M[:, 3]), f
print('extracts ok')
PY

# stats: centroids in world coordinates beside voxel indices; world boxes.
"$vv" stats sform.vv --json --quiet >stats.json || fail "stats"
"$py" - <<'PY' || fail "stats world positions"
import json, numpy as np
A = np.load('A.npy')
lab = np.fromfile('p-labels.raw', dtype='u1').reshape(28, 36, 40).transpose(2, 1, 0)
for l in json.load(open('stats.json'))['labels']:
    idx = np.argwhere(lab == l['id'])
    cv = idx.mean(axis=0)
    assert np.allclose(l['centroid_voxel'], cv, atol=1e-9), l
    assert np.allclose(l['centroid'], A[:3, :3] @ cv + A[:3, 3], atol=1e-6), l
    lo, hi = idx.min(axis=0) - 0.5, idx.max(axis=0) + 0.5
    corners = np.array([[(hi if c >> k & 1 else lo)[k] for k in range(3)] for c in range(8)])
    w = corners @ A[:3, :3].T + A[:3, 3]
    assert np.allclose(l['world_lo'], w.min(axis=0)) and np.allclose(l['world_hi'], w.max(axis=0)), l
    assert abs(l['volume'] / (len(idx) * 0.8 * 0.9 * 1.5) - 1) < 1e-6, l  # a float sform
print('stats ok')
PY
"$vv" histogram sform.vv --label 3 -o h --quiet >hist.out || fail "histogram"
grep -q "^label 3 .*voxels .*, world (.*)\.\.(.*) mm RAS$" hist.out || fail "histogram region: $(cat hist.out)"

# Worlds: placed by the stores' transforms; the LPS MetaImage and the RAS NIfTI of the same
# voxels have the same world box; a volume with its own transform keeps it.
cat >w.world.json <<'JSON'
{"volumes": [{"store": "sform.vv"}, {"store": "p.vv"},
             {"store": "sform.vv", "transform": {"translate": [0, 0, 100]}}]}
JSON
"$vv" world check w.world.json >check.out 2>&1 || { cat check.out; fail "world check"; }
grep -q "RAS$" check.out || fail "the world's space: $(head -1 check.out)"
[ "$(grep -c "placed by its store's transform$" check.out)" = 1 ] || fail "placement: $(cat check.out)"
grep -q "placed by its store's transform, turned into the world's space" check.out ||
    fail "LPS into RAS: $(cat check.out)"
grep -q "placed by its transform" check.out || fail "own transform: $(cat check.out)"
b0=$(grep -o "box ([^)]*) .. ([^)]*)" check.out | sed -n 2p)
b1=$(grep -o "box ([^)]*) .. ([^)]*)" check.out | sed -n 3p)
[ -n "$b0" ] && [ "$b0" = "$b1" ] || fail "the two scans do not line up: '$b0' and '$b1'"
"$vv" render w.world.json -o w.png --size 64x48 >/dev/null 2>&1 || fail "render the world"
echo "world coordinates: ok"
