#!/usr/bin/env bash
# OME-Zarr in and out. In: OME-Zarr 0.4 groups written by Debian's python3-zarr (v2) with
# uncompressed, blosc, zstd and gzip chunks, F order and big-endian, a 5D (t, c, z, y, x) image with
# --time/--channel, a missing chunk (its fill value), an image-label group as a label
# channel; Zarr v3 arrays with sharding_indexed (inner zstd + crc32c chunks, an empty inner
# chunk, a missing shard, the index with crc32c), transpose and big-endian bytes, written by
# this test. Each is ingested and extracted voxel for voxel against the source, and its
# scale and translation become the store's placement. Out: `volvault export` as OME-Zarr 0.4
# read back by python3-zarr (every level, labels, transforms) and as 0.5 read back by the
# reader above. Bad input: one line naming the file, nonzero exit, no store.
# Usage: zarr.sh VOLVAULT
set -u
vv=$1
py=/usr/bin/python3
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvzarr-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
"$py" -c "import zarr, numcodecs, numpy" 2>/dev/null ||
    fail "python3-zarr is needed (run scripts/deps)"
"$vv" phantom --size 40,36,28 -o p --quiet >/dev/null || fail "phantom"

"$py" - <<'PY' || fail "writing the Zarr inputs"
import json, os, struct, numpy as np, zarr
from numcodecs import Blosc, Zstd, GZip
v = np.fromfile('p.raw', dtype='<u2').reshape(28, 36, 40)
lab = np.fromfile('p-labels.raw', dtype='u1').reshape(28, 36, 40)
axes = [{"name": n, "type": "space", "unit": "micrometer"} for n in "zyx"]
def ome(g, name, extra=None, ax=axes, scale=(2.0, 0.5, 0.25), shift=(10, 20, 30)):
    g.attrs['multiscales'] = [{"version": "0.4", "name": name, "axes": ax, "datasets": [
        {"path": "0", "coordinateTransformations": [{"type": "scale", "scale": list(scale)},
                                                    {"type": "translation", "translation": list(shift)}]}]}]
    if extra:
        g.attrs.update(extra)
g = zarr.open_group('blosc.zarr', mode='w')
g.create_dataset('0', data=v, chunks=(16, 16, 16), compressor=Blosc(cname='lz4', shuffle=Blosc.SHUFFLE))
ome(g, 'blosc')
lg = zarr.open_group('blosc.zarr/labels/seg', mode='w')
lg.create_dataset('0', data=lab, chunks=(16, 16, 16), compressor=Blosc(cname='zstd'))
ome(lg, 'seg', {"image-label": {"version": "0.4", "colors": [{"label-value": 2, "rgba": [255, 255, 255, 255]}]}})
zarr.open_group('blosc.zarr/labels', mode='a').attrs['labels'] = ['seg']
a = zarr.open_array('fzstd.zarr', mode='w', shape=v.shape, chunks=(10, 7, 9), dtype='>u2',
                    order='F', compressor=Zstd(level=1), dimension_separator='/')
a[:] = v
a = zarr.open_array('raw.zarr', mode='w', shape=v.shape, chunks=(7, 36, 40), dtype='<u2',
                    compressor=None)
a[:] = v
a = zarr.open_array('gzip.zarr', mode='w', shape=v.shape, chunks=(5, 36, 13), dtype='<f4',
                    compressor=GZip(1), fill_value=7)
a[:] = v.astype('<f4')  # whole numbers: stored exactly
os.remove('gzip.zarr/1.0.1')       # a missing chunk reads as the fill value
want = v.astype('<f4')
want[5:10, :, 13:26] = 7
want.tofile('gzip.want')
five = np.stack([np.stack([v + 1000 * (2 * t + c) for c in range(2)]) for t in range(3)])
g = zarr.open_group('five.zarr', mode='w')
g.create_dataset('0', data=five, chunks=(1, 1, 16, 16, 16), compressor=Blosc())
ome(g, 'five', ax=[{"name": "t", "type": "time"}, {"name": "c", "type": "channel"}] + axes,
    scale=(1, 1, 2.0, 0.5, 0.25), shift=(0, 0, 10, 20, 30))
five[2, 1].astype('<u2').tofile('five-2-1.raw')

# Zarr v3 with sharding, written here.
def crc32c(b):
    crc = 0xffffffff
    for x in b:
        crc ^= x
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82f63b78 if crc & 1 else 0)
    return crc ^ 0xffffffff
def v3(path, shape, shard, inner, arr, fill=0, drop_inner=(), drop_shard=()):
    os.makedirs(path, exist_ok=True)
    meta = {"zarr_format": 3, "node_type": "array", "shape": list(shape), "data_type": "uint16",
            "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": list(shard)}},
            "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
            "fill_value": fill, "dimension_names": ["z", "y", "x"],
            "codecs": [{"name": "sharding_indexed", "configuration": {
                "chunk_shape": list(inner),
                "codecs": [{"name": "bytes", "configuration": {"endian": "little"}},
                           {"name": "zstd", "configuration": {"level": 1, "checksum": False}},
                           {"name": "crc32c"}],
                "index_codecs": [{"name": "bytes", "configuration": {"endian": "little"}},
                                 {"name": "crc32c"}],
                "index_location": "end"}}]}
    json.dump(meta, open(path + '/zarr.json', 'w'))
    grid = [-(-shape[k] // shard[k]) for k in range(3)]
    per = [shard[k] // inner[k] for k in range(3)]
    for sz in range(grid[0]):
        for sy in range(grid[1]):
            for sx in range(grid[2]):
                if (sz, sy, sx) in drop_shard:
                    continue
                blob, index = b'', b''
                for iz in range(per[0]):
                    for iy in range(per[1]):
                        for ix in range(per[2]):
                            o = [sz * shard[0] + iz * inner[0], sy * shard[1] + iy * inner[1],
                                 sx * shard[2] + ix * inner[2]]
                            if (sz, sy, sx, iz, iy, ix) in drop_inner or any(o[k] >= shape[k] for k in range(3)):
                                index += struct.pack('<QQ', 2**64 - 1, 2**64 - 1)
                                continue
                            c = np.full(inner, fill, dtype='<u2')
                            part = arr[o[0]:o[0] + inner[0], o[1]:o[1] + inner[1], o[2]:o[2] + inner[2]]
                            c[:part.shape[0], :part.shape[1], :part.shape[2]] = part
                            e = Zstd(1).encode(c.tobytes())
                            e += struct.pack('<I', crc32c(e))
                            index += struct.pack('<QQ', len(blob), len(e))
                            blob += e
                index += struct.pack('<I', crc32c(index))
                os.makedirs(f'{path}/c/{sz}/{sy}', exist_ok=True)
                open(f'{path}/c/{sz}/{sy}/{sx}', 'wb').write(blob + index)
exp = v.copy()
# shards of 16x16x32, inner chunks 8x8x16; inner (0,0,0) of shard (0,0,0) and shard (1,2,1) empty
exp[0:8, 0:8, 0:16] = 5
exp[16:28, 32:36, 32:40] = 5
v3('sharded.zarr', v.shape, (16, 16, 32), (8, 8, 16), v, fill=5,
   drop_inner=[(0, 0, 0, 0, 0, 0)], drop_shard=[(1, 2, 1)])
exp.tofile('sharded.want')
g3 = {"zarr_format": 3, "node_type": "group", "attributes": {"ome": {"version": "0.5", "multiscales": [
    {"name": "s", "axes": axes, "datasets": [{"path": "s0", "coordinateTransformations": [
        {"type": "scale", "scale": [2.0, 0.5, 0.25]}, {"type": "translation", "translation": [10, 20, 30]}]}]}]}}}
os.makedirs('ome5.zarr', exist_ok=True)
json.dump(g3, open('ome5.zarr/zarr.json', 'w'))
v3('ome5.zarr/s0', v.shape, (28, 36, 40), (14, 18, 20), v)
# transpose and big-endian bytes, blosc, no sharding
os.makedirs('tr.zarr/c/0/0', exist_ok=True)
json.dump({"zarr_format": 3, "node_type": "array", "shape": [28, 36, 40], "data_type": "uint16",
           "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [28, 36, 40]}},
           "chunk_key_encoding": {"name": "default"}, "fill_value": 0,
           "codecs": [{"name": "transpose", "configuration": {"order": [2, 1, 0]}},
                      {"name": "bytes", "configuration": {"endian": "big"}},
                      {"name": "blosc", "configuration": {"cname": "lz4", "clevel": 1, "shuffle": "shuffle", "typesize": 2, "blocksize": 0}}]},
          open('tr.zarr/zarr.json', 'w'))
open('tr.zarr/c/0/0/0', 'wb').write(Blosc(cname='lz4', clevel=1).encode(
    np.ascontiguousarray(v.astype('>u2').transpose(2, 1, 0)).tobytes()))
PY

ing() { "$vv" ingest "$@" --brick 16 --quiet >/dev/null 2>ing.err || fail "ingest $*: $(cat ing.err)"; }
ing blosc.zarr --labels blosc.zarr/labels/seg -o blosc.vv
"$vv" extract blosc.vv -o a.raw >/dev/null && cmp -s a.raw p.raw || fail "blosc: voxels differ"
"$vv" extract blosc.vv --channel label -o l.raw >/dev/null && cmp -s l.raw p-labels.raw ||
    fail "blosc: the image-label group's voxels differ"
ing fzstd.zarr -o fzstd.vv
"$vv" extract fzstd.vv -o f.raw >/dev/null && cmp -s f.raw p.raw || fail "F order, big-endian, zstd: voxels differ"
ing raw.zarr -o raw.vv
"$vv" extract raw.vv -o r.raw >/dev/null && cmp -s r.raw p.raw || fail "uncompressed chunks: voxels differ"
ing gzip.zarr -o gzip.vv
"$vv" extract gzip.vv -o g.raw >/dev/null && cmp -s g.raw gzip.want ||
    fail "gzip float32 with a missing chunk: voxels differ from the source and fill value"
ing five.zarr --time 2 --channel 1 -o five.vv
"$vv" extract five.vv -o five.raw >/dev/null && cmp -s five.raw five-2-1.raw || fail "5D pick: voxels differ"
ing sharded.zarr -o sharded.vv
"$vv" extract sharded.vv -o s.raw >/dev/null && cmp -s s.raw sharded.want ||
    fail "sharded v3: voxels differ (an empty inner chunk and a missing shard are the fill value)"
ing ome5.zarr -o ome5.vv
"$vv" extract ome5.vv -o o5.raw >/dev/null && cmp -s o5.raw p.raw || fail "OME-Zarr 0.5: voxels differ"
ing tr.zarr -o tr.vv
"$vv" extract tr.vv -o t.raw >/dev/null && cmp -s t.raw p.raw || fail "transpose + big endian: voxels differ"
for s in blosc ome5; do
    "$vv" info "$s.vv" --json >"$s.json" || fail "info $s"
done
"$py" - <<'PY' || fail "OME scale and translation into the store"
import json, numpy as np
for n in ('blosc', 'ome5'):
    j = json.load(open(n + '.json'))
    m = np.array(j['world']['matrix']).reshape(3, 4)
    want = np.array([[0.25, 0, 0, 30], [0, 0.5, 0, 20], [0, 0, 2.0, 10]])
    assert np.allclose(m, want), (n, m)
    assert j['unit'] == 'micron', j['unit']
print('placement ok')
PY

# Export: OME-Zarr 0.4 read by python3-zarr; 0.5 read by our reader.
"$vv" ingest p.nhdr --labels p-labels.nhdr --label-names p-labels.txt --brick 16 -o pl.vv \
    --quiet >/dev/null || fail "ingest the phantom"
"$vv" ingest blosc.zarr --labels blosc.zarr/labels/seg --brick 16 -o bl2.vv --quiet >/dev/null
"$vv" export pl.vv -o e2.zarr --quiet >exp.out || fail "export --zarr 2"
grep -q "OME-Zarr 0.4" exp.out || fail "export says: $(cat exp.out)"
"$vv" export pl.vv -o e2.zarr --quiet >/dev/null 2>exists.err && fail "export over an existing OUT"
grep -q "already exists" exists.err || fail "refusal: $(cat exists.err)"
"$vv" export blosc.vv -o b3.zarr --zarr 3 --chunk 16 --quiet >/dev/null || fail "export --zarr 3"
for l in 0 1 2; do "$vv" extract pl.vv --level $l -o "pl$l.raw" >/dev/null; done
"$vv" extract pl.vv --channel label --level 1 -o pll1.raw >/dev/null
"$py" - <<'PY' || fail "the 0.4 export read by python3-zarr"
import numpy as np, zarr
g = zarr.open_group('e2.zarr', mode='r')
ms = g.attrs['multiscales'][0]
assert [a['name'] for a in ms['axes']] == ['z', 'y', 'x'] and ms['version'] == '0.4'
dims = [(28, 36, 40), (14, 18, 20), (7, 9, 10)]
for l in range(3):
    a = g[str(l)][:]
    want = np.fromfile(f'pl{l}.raw', dtype='<u2').reshape(dims[l])
    assert a.dtype == np.uint16 and np.array_equal(a, want), l
    t = ms['datasets'][l]['coordinateTransformations']
    assert t[0]['scale'] == [2.0 ** l] * 3, t
    assert np.allclose(t[1]['translation'], [(2 ** l - 1) / 2] * 3), t
lab = zarr.open_group('e2.zarr/labels', mode='r')
assert lab.attrs['labels'] == ['label']
lg = zarr.open_group('e2.zarr/labels/label', mode='r')
assert 'image-label' in lg.attrs and len(lg.attrs['image-label']['colors']) > 0
want = np.fromfile('pll1.raw', dtype='u1').reshape(14, 18, 20)
assert np.array_equal(lg['1'][:], want)
print('0.4 export ok')
PY
"$vv" ingest b3.zarr --labels b3.zarr/labels/label --brick 16 -o b3.vv --quiet >/dev/null 2>b3.err ||
    fail "ingest the 0.5 export: $(cat b3.err)"
"$vv" extract b3.vv -o b3.raw >/dev/null && cmp -s b3.raw p.raw || fail "0.5 export: voxels differ"
"$vv" extract b3.vv --channel label -o b3l.raw >/dev/null && cmp -s b3l.raw p-labels.raw ||
    fail "0.5 export: label voxels differ"
"$vv" info b3.vv --json >b3.json
"$py" -c "
import json; a = json.load(open('b3.json'))['world']; b = json.load(open('blosc.json'))['world']
assert a == b, (a, b)" || fail "0.5 export: the placement did not come back"
"$vv" export pl.vv -o pl.nii.gz --level 1 >/dev/null || fail "export NIfTI"
"$py" -c "
import nibabel as nb, numpy as np
a = np.asarray(nb.load('pl.nii.gz').dataobj); w = np.fromfile('pl1.raw', dtype='<u2').reshape(14, 18, 20).transpose(2, 1, 0)
assert np.array_equal(a, w)" || fail "export NIfTI: voxels differ"

# Bad input: one line naming the file, nonzero, no store.
bad() { # NAME EXPECTED-TEXT: ingest bad/NAME must fail with that text
    rm -rf out.vv out.vv.partial
    if "$vv" ingest "bad/$1" -o out.vv --quiet >out.txt 2>err.txt; then fail "$1 was accepted"; fi
    [ "$(wc -l <err.txt)" -eq 1 ] || fail "$1: not one line: $(cat err.txt)"
    grep -q "$2" err.txt || fail "$1: '$(cat err.txt)' does not say '$2'"
    [ ! -e out.vv ] && [ ! -e out.vv.partial ] || fail "$1 left a store behind"
}
mkdir -p bad
cp -r blosc.zarr bad/trunc.zarr && head -c 40 blosc.zarr/0/0.0.0 >bad/trunc.zarr/0/0.0.0
bad trunc.zarr "bad/trunc.zarr/0/0.0.0: blosc"
cp -r fzstd.zarr bad/dtype.zarr && sed -i 's/">u2"/">c8"/' bad/dtype.zarr/.zarray
bad dtype.zarr "dtype '>c8' is not supported"
cp -r fzstd.zarr bad/noshape.zarr && "$py" -c "
import json; m = json.load(open('bad/noshape.zarr/.zarray')); del m['shape']; json.dump(m, open('bad/noshape.zarr/.zarray', 'w'))"
bad noshape.zarr "shape and chunks"
cp -r fzstd.zarr bad/huge.zarr && "$py" -c "
import json; m = json.load(open('bad/huge.zarr/.zarray')); m['chunks'] = [2**31, 2**31, 2**31]; json.dump(m, open('bad/huge.zarr/.zarray', 'w'))"
bad huge.zarr "too large\|over 256 MiB"
cp -r sharded.zarr bad/crc.zarr && printf 'XXXX' | dd of=bad/crc.zarr/c/0/0/0 bs=1 seek=$(($(stat -c %s sharded.zarr/c/0/0/0) - 4)) conv=notrunc 2>/dev/null
bad crc.zarr "crc32c"
cp -r blosc.zarr bad/nods.zarr && rm bad/nods.zarr/0/.zarray
bad nods.zarr "not a Zarr array"
cp -r five.zarr bad/pick.zarr
bad pick.zarr "pick one with --time"
mkdir -p bad/codec.zarr && cp tr.zarr/zarr.json bad/codec.zarr/ && sed -i 's/"blosc"/"lzma"/' bad/codec.zarr/zarr.json
bad codec.zarr "codec 'lzma' is not supported"
echo "ok: OME-Zarr 0.4 and 0.5 in (blosc, zstd, gzip, F order, big endian, 5D, shards, labels) and out"
