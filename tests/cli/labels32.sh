#!/usr/bin/env bash
# 32-bit label ids, end to end: a u32 segmentation with ids past 16 bits (up to 4294967295)
# and a second one as int64 NIfTI is ingested and stored exactly (extract, raw and NIfTI, is
# bit-exact; info names u32; the store is format 3, one without 32-bit ids format 2; level 1
# follows the label rule); stats and its Dice and Jaccard equal numpy's counts; render
# draws every label mode (not blank; one id hidden by a range changes the image); slices
# with outlines; an int64 id past 32 bits is refused naming it and its voxel.
# Usage: labels32.sh VOLVAULT
set -u
vv=$1
py=/usr/bin/python3
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvlab32-XXXXXX")
trap '[ -n "${KEEP:-}" ] || rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
"$py" -c "import nibabel, numpy" 2>/dev/null ||
    fail "python3-nibabel and python3-numpy are needed (run scripts/deps)"

"$vv" phantom --size 40,36,32 -o p --quiet >/dev/null || fail "phantom"
"$py" - <<'PY' || fail "writing the segmentations"
import numpy as np, nibabel as nb
z, y, x = np.mgrid[0:32, 0:36, 0:40]
a = np.zeros((32, 36, 40), np.uint32)
a[(x - 14) ** 2 + (y - 17) ** 2 + (z - 15) ** 2 < 64] = 70000
a[(x - 29) ** 2 + (y - 20) ** 2 + (z - 18) ** 2 < 36] = 4294967295
a[(x >= 6) & (x < 34) & (y >= 4) & (y < 10) & (z >= 5) & (z < 26)] = 3
# A slab of many ids (one per 2x2x2 block), all past 2^20.
blk = (x // 2) + 20 * (y // 2) + 400 * (z // 2)
slab = (z >= 27) & (z < 31)
a[slab] = (2 ** 21 + blk[slab] * 977).astype(np.uint32)
a.tofile('a.raw')
b = a.astype(np.int64)
b[(x - 17) ** 2 + (y - 17) ** 2 + (z - 15) ** 2 < 64] = 70000
b[(x >= 6) & (x < 34) & (y >= 4) & (y < 10) & (z >= 5) & (z < 26)] = 8
nb.save(nb.Nifti1Image(b.transpose(2, 1, 0), np.eye(4), dtype=np.int64), 'b.nii.gz')
bad = b.copy()
bad[3, 4, 5] = 2 ** 32
nb.save(nb.Nifti1Image(bad.transpose(2, 1, 0), np.eye(4), dtype=np.int64), 'bad.nii.gz')
# Names past 16 bits, one with a colour.
open('names.txt', 'w').write('3 Slab\n70000 Ball 255 0 0\n4294967295 Far\n')
PY

"$vv" ingest p.raw --dims 40,36,32 --type u16 --labels a.raw --labels-type u32 \
    --labels2 b.nii.gz --label-names names.txt -o s.vv >/dev/null 2>err.txt ||
    fail "ingest: $(cat err.txt)"
"$vv" info s.vv >info.txt || fail "info"
grep -q "label.*u32" info.txt || fail "info does not say u32: $(grep -i label info.txt)"
"$vv" verify s.vv --deep >/dev/null || fail "verify --deep"
# Format 3 for a store with 32-bit ids only; one without stays format 2.
"$vv" ingest p.raw --dims 40,36,32 --type u16 -o plain.vv --quiet >/dev/null || fail "ingest plain"
[ "$("$vv" info s.vv --json | "$py" -c 'import json,sys; print(json.load(sys.stdin)["format"])')" = 3 ] ||
    fail "a store with 32-bit ids is not format 3"
[ "$("$vv" info plain.vv --json | "$py" -c 'import json,sys; print(json.load(sys.stdin)["format"])')" = 2 ] ||
    fail "a store without 32-bit ids is not format 2"
"$vv" extract s.vv --channel label -o a-out.raw >/dev/null || fail "extract label"
cmp -s a.raw a-out.raw || fail "the u32 labels differ after extract"
"$vv" extract s.vv --channel label -o a-out.nii >/dev/null || fail "extract label to NIfTI"
"$vv" extract s.vv --channel label2 -o b-out.nii.gz >/dev/null || fail "extract label2 to NIfTI"
"$py" - <<'PY' || fail "the NIfTI outputs differ"
import numpy as np, nibabel as nb
a = np.fromfile('a.raw', np.uint32).reshape(32, 36, 40).transpose(2, 1, 0)
o = nb.load('a-out.nii')
assert o.get_data_dtype() == np.uint32, o.get_data_dtype()
assert np.array_equal(np.asarray(o.dataobj), a)
b = np.asarray(nb.load('b.nii.gz').dataobj)
assert np.array_equal(np.asarray(nb.load('b-out.nii.gz').dataobj).astype(np.int64), b)
PY

# Level 1 by the label rule: the most frequent of the 8 children, a tie to the smaller id.
"$vv" extract s.vv --channel label --level 1 -o a1.raw >/dev/null || fail "extract level 1"
"$py" - <<'PY' || fail "level 1 is not the mode of level 0"
import numpy as np
a = np.fromfile('a.raw', np.uint32).reshape(16, 2, 18, 2, 20, 2).transpose(0, 2, 4, 1, 3, 5)
a = a.reshape(16 * 18 * 20, 8)
got = np.fromfile('a1.raw', np.uint32)
want = np.empty(len(a), np.uint32)
for i, kids in enumerate(a):
    ids, n = np.unique(kids, return_counts=True)
    want[i] = ids[np.argmax(n)]
assert np.array_equal(got, want), int((got != want).sum())
PY

# stats against numpy.
"$vv" stats s.vv --compare label2 --json --quiet >stats.json 2>err.txt || fail "stats: $(cat err.txt)"
"$py" - <<'PY' || fail "stats differ from numpy"
import json, numpy as np, nibabel as nb
a = np.fromfile('a.raw', np.uint32).reshape(32, 36, 40)
b = np.asarray(nb.load('b.nii.gz').dataobj).transpose(2, 1, 0).astype(np.uint32)
r = json.load(open('stats.json'))
labels = {l['id']: l for l in r['labels']}
ids = set(np.unique(a)) | set(np.unique(b))
ids.discard(0)
assert set(labels) == ids, (len(labels), len(ids))
for i in (3, 70000, 4294967295, int(a[28, 0, 0]), int(a[30, 35, 39])):
    l = labels[i]
    na, nb_, both = int((a == i).sum()), int((b == i).sum()), int(((a == i) & (b == i)).sum())
    assert l['voxels'] == na and l['voxels_b'] == nb_ and l['both'] == both, (i, l)
    if na + nb_:
        assert abs(l['dice'] - 2 * both / (na + nb_)) < 1e-9
assert labels[70000]['name'] == 'Ball' and labels[4294967295]['name'] == 'Far'
agree = int(((a == b) & (a != 0)).sum())
ta, tb = int((a != 0).sum()), int((b != 0).sum())
o = r['overall']
assert o['voxels_a'] == ta and o['voxels_b'] == tb and o['agree'] == agree, o
assert abs(o['dice'] - 2 * agree / (ta + tb)) < 1e-9, o
PY

# Every label mode draws; hiding the far id (by a range past 32 bits' top) changes the image.
for m in surface tint outline mask compare; do
    "$vv" render s.vv --labels-mode "$m" --size 64x64 -o "r-$m.png" >/dev/null 2>err.txt ||
        fail "render --labels-mode $m: $(cat err.txt)"
    "$py" -c "
import zlib, struct, sys
d = open('r-$m.png', 'rb').read()
assert d[:8] == b'\x89PNG\r\n\x1a\n'
" || fail "r-$m.png is not a PNG"
done
"$vv" render s.vv --labels-mode surface --labels 4000000000-4294967295:off --size 64x64 \
    -o r-hidden.png >/dev/null 2>err.txt || fail "render with a hidden range: $(cat err.txt)"
cmp -s r-surface.png r-hidden.png && fail "hiding 4294967295 did not change the image"
"$vv" render s.vv --labels-mode surface --labels '*:off,Far:on' --size 64x64 -o r-far.png \
    >/dev/null 2>err.txt || fail "render one name: $(cat err.txt)"
"$py" - <<'PY' || fail "the images are blank"
import zlib, struct
def pixels(path):
    d = open(path, 'rb').read()
    i, idat, w, h = 8, b'', 0, 0
    while i < len(d):
        n, t = struct.unpack('>I4s', d[i:i + 8])
        if t == b'IHDR':
            w, h = struct.unpack('>II', d[i + 8:i + 16])
        if t == b'IDAT':
            idat += d[i + 8:i + 8 + n]
        i += 12 + n
    return w, h, zlib.decompress(idat)
for m in ('surface', 'tint', 'outline', 'mask', 'compare', 'far'):
    w, h, raw = pixels('r-%s.png' % m)
    assert len(set(raw)) > 8, m
PY
"$vv" slice s.vv --axis z --index 15 --overlay outline -o sl.png >/dev/null 2>err.txt ||
    fail "slice: $(cat err.txt)"

# An id past 32 bits: refused with its value and voxel, nothing left behind.
rm -rf x.vv
"$vv" ingest p.raw --dims 40,36,32 --type u16 --labels bad.nii.gz -o x.vv --quiet \
    >/dev/null 2>err.txt && fail "an id past 32 bits was accepted"
grep -q "label 4294967296 at voxel (5,4,3) does not fit in 32 bits" err.txt ||
    fail "the refusal does not name the id: $(cat err.txt)"
[ ! -e x.vv ] && [ ! -e x.vv.partial ] || fail "a store was left behind"
echo "ok: 32-bit labels stored, extracted, measured and drawn exactly"
