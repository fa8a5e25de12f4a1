#!/usr/bin/env bash
# DICOM series (made here with Debian's python3-pydicom, compressed with GDCM's gdcmconv):
# a folder of two series (an oblique signed 12-bit CT with Rescale Intercept -1024, its files
# named in shuffled order, and an unsigned 16-bit MR) is refused with both listed; --series
# picks each; values come out voxel for voxel in original units (Hounsfield units for the
# CT); the placement (LPS) is the orientation, spacing and first position; JPEG lossless
# (process 14), JPEG-LS, JPEG 2000 and RLE copies read the same; 8- and 32-bit series; an enhanced
# multi-frame CT whose frames are stored top to bottom (ordered by their own positions);
# a glob and an @LIST; a missing slice, two slices at one position, a truncated file, a file
# without its file meta information and a folder without DICOM files are refused with one line, nonzero, and no store.
# Usage: dicom.sh VOLVAULT
set -u
vv=$1
py=/usr/bin/python3
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvdicom-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
"$py" -c "import pydicom, numpy" 2>/dev/null || fail "python3-pydicom is needed (run scripts/deps)"
command -v gdcmconv >/dev/null || fail "gdcmconv is needed (libgdcm-tools; run scripts/deps)"
"$vv" phantom --size 40,36,24 -o p --quiet >/dev/null || fail "phantom"

"$py" - <<'PY' || fail "writing the DICOM series"
import numpy as np, os, random
from pydicom.dataset import Dataset, FileDataset, FileMetaDataset
from pydicom.sequence import Sequence
from pydicom.uid import ExplicitVRLittleEndian, generate_uid, CTImageStorage, MRImageStorage
v = np.fromfile('p.raw', dtype='<u2').reshape(24, 36, 40)
def dataset(sop, suid):
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = sop
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = FileDataset(None, {}, file_meta=meta, preamble=b"\0" * 128)
    ds.SOPClassUID, ds.SOPInstanceUID = sop, meta.MediaStorageSOPInstanceUID
    ds.SeriesInstanceUID, ds.StudyInstanceUID = suid, '1.2.3.4'
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, 'MONOCHROME2'
    ds.is_little_endian, ds.is_implicit_VR = True, False
    return ds
def series(folder, arr, signed, intercept, iop, origin, step, ps, desc, sop, names, bits=16):
    os.makedirs(folder, exist_ok=True)
    suid = generate_uid()
    n = np.cross(iop[:3], iop[3:])
    for k in range(arr.shape[0]):
        ds = dataset(sop, suid)
        ds.Modality = 'CT' if sop == CTImageStorage else 'MR'
        ds.SeriesDescription, ds.InstanceNumber = desc, k + 1
        ds.Rows, ds.Columns = arr.shape[1], arr.shape[2]
        ds.BitsAllocated, ds.BitsStored = bits, 12 if signed else bits
        ds.HighBit, ds.PixelRepresentation = ds.BitsStored - 1, 1 if signed else 0
        ds.PixelSpacing, ds.SliceThickness = list(ps), step
        ds.ImageOrientationPatient = list(iop)
        ds.ImagePositionPatient = [float(x) for x in np.array(origin) + k * step * n]
        ds.RescaleSlope, ds.RescaleIntercept = 1, intercept
        ds.PixelData = arr[k].astype('<i2' if signed else {8: 'u1', 16: '<u2', 32: '<u4'}[bits]).tobytes()
        ds.save_as(os.path.join(folder, names[k]), write_like_original=False)
    return suid
a = np.deg2rad(25)
iop = [float(np.cos(a)), float(np.sin(a)), 0.0, 0.0, 0.0, -1.0]
ct = (v.astype(np.int32) // 2 - 500).clip(-2048, 2047)
shuffled = ['s%03d' % i for i in random.Random(3).sample(range(100), 24)]
u_ct = series('two', ct, True, -1024, iop, [-30, 40, 60], 2.5, (0.8, 0.7), 'ct', CTImageStorage, shuffled)
u_mr = series('two', v, False, 0, [1, 0, 0, 0, 1, 0], [0, 0, 0], 1.5, (1, 1), 'mr', MRImageStorage,
              ['m%03d' % k for k in range(24)])
open('two/notes.txt', 'w').write('not a DICOM file\n')
# A 32-bit series (the phantom's values plus 100000, u32), alone in its folder.
series('wide', v.astype('<u4') + 100000, False, 0, [1, 0, 0, 0, 1, 0], [0, 0, 0], 1.0, (1, 1),
       'u32', MRImageStorage, ['w%03d' % k for k in range(24)], bits=32)
(v.astype('<u4') + 100000).tofile('wide.raw')
# An 8-bit series (u8 of the phantom's labels) with no rescale, alone in its folder.
series('eight', np.fromfile('p-labels.raw', dtype='u1').reshape(24, 36, 40), False, 0,
       [1, 0, 0, 0, 1, 0], [0, 0, 0], 1.0, (1, 1), 'u8', MRImageStorage,
       ['e%03d' % k for k in range(24)], bits=8)
open('uids', 'w').write(u_ct + '\n' + u_mr + '\n')
(ct - 1024).astype('<i2').tofile('ct-hu.raw')
# The placement the CT must get: x along the row direction times the column spacing (0.7),
# y along the column direction times the row spacing (0.8), z along the normal times 2.5.
n = np.cross(iop[:3], iop[3:])
M = np.zeros((3, 4))
M[:, 0] = np.array(iop[:3]) * 0.7
M[:, 1] = np.array(iop[3:]) * 0.8
M[:, 2] = n * 2.5
M[:, 3] = [-30, 40, 60]
np.save('M.npy', M)
# An enhanced multi-frame CT: 24 frames, intercept -1000.
ds = dataset('1.2.840.10008.5.1.4.1.1.2.1', generate_uid())
ds.Modality, ds.Rows, ds.Columns, ds.NumberOfFrames = 'CT', 36, 40, 24
ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
sh, pm, po, pt = Dataset(), Dataset(), Dataset(), Dataset()
pm.PixelSpacing, pm.SliceThickness, pm.SpacingBetweenSlices = [0.9, 0.6], 3.0, 3.0
po.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
pt.RescaleIntercept, pt.RescaleSlope, pt.RescaleType = -1000, 1, 'HU'
sh.PixelMeasuresSequence, sh.PlaneOrientationSequence = Sequence([pm]), Sequence([po])
sh.PixelValueTransformationSequence = Sequence([pt])
ds.SharedFunctionalGroupsSequence = Sequence([sh])
frames = []
for k in range(24):
    f, pp = Dataset(), Dataset()
    pp.ImagePositionPatient = [5, 6, 7 + 3.0 * (23 - k)]  # frames stored top to bottom
    f.PlanePositionSequence = Sequence([pp])
    frames.append(f)
ds.PerFrameFunctionalGroupsSequence = Sequence(frames)
ds.PixelData = v.astype('<u2').tobytes()
ds.save_as('mf.dcm', write_like_original=False)
(v[::-1].astype(np.int32) - 1000).astype('<i2').tofile('mf-hu.raw')  # i16 holds them
PY
ct_uid=$(sed -n 1p uids)
mr_uid=$(sed -n 2p uids)

"$vv" ingest two -o x.vv --quiet >/dev/null 2>two.err && fail "a folder of two series was accepted"
[ "$(wc -l <two.err)" -eq 1 ] && grep -q "2 series; pick one with --series" two.err &&
    grep -q "$ct_uid 'ct' CT 40x36x24" two.err && grep -q "$mr_uid 'mr' MR 40x36x24" two.err ||
    fail "the series are not listed: $(cat two.err)"
[ ! -e x.vv ] || fail "a store was left behind"
"$vv" ingest two --series "$ct_uid" -o ct.vv --quiet >/dev/null || fail "ingest the CT"
"$vv" extract ct.vv -o ct.raw >/dev/null || fail "extract the CT"
cmp -s ct.raw ct-hu.raw || fail "the CT's voxels differ from the source in Hounsfield units"
"$vv" ingest two --series "$mr_uid" -o mr.vv --quiet >/dev/null || fail "ingest the MR"
"$vv" extract mr.vv -o mr.raw >/dev/null && cmp -s mr.raw p.raw || fail "the MR's voxels differ"
"$vv" info ct.vv --json >ct.json
"$py" - <<'PY' || fail "the CT's placement"
import json, numpy as np
w = json.load(open('ct.json'))['world']
m = np.array(w['matrix']).reshape(3, 4)
assert w['space'] == 'LPS' and np.allclose(m, np.load('M.npy'), atol=1e-9), m
PY
"$vv" ingest wide -o wide.vv --quiet >/dev/null || fail "ingest the 32-bit series"
"$vv" extract wide.vv -o wide-out.raw >/dev/null && cmp -s wide-out.raw wide.raw || fail "the 32-bit series differs"
"$vv" ingest eight -o eight.vv --quiet >/dev/null || fail "ingest the 8-bit series"
"$vv" extract eight.vv -o eight.raw >/dev/null && cmp -s eight.raw p-labels.raw || fail "the 8-bit series differs"
for c in jpeg jpegls j2k rle; do
    mkdir "$c"
    for f in two/s*; do gdcmconv "--$c" "$f" "$c/$(basename "$f")" >/dev/null 2>&1 || fail "gdcmconv --$c"; done
    "$vv" ingest "$c" -o "$c.vv" --quiet >/dev/null 2>"$c.err" || fail "ingest the $c copy: $(cat "$c.err")"
    [ -s "$c.err" ] && fail "the $c ingest printed: $(cat "$c.err")"
    "$vv" extract "$c.vv" -o "$c.raw" >/dev/null && cmp -s "$c.raw" ct-hu.raw || fail "the $c copy reads differently"
done
"$vv" ingest mf.dcm -o mf.vv --quiet >/dev/null || fail "ingest the multi-frame CT"
"$vv" extract mf.vv -o mf.raw >/dev/null && cmp -s mf.raw mf-hu.raw || fail "the multi-frame CT's voxels differ"
"$vv" info mf.vv | grep -q "spacing 0.6 x 0.9 x 3 mm" || fail "multi-frame spacing: $("$vv" info mf.vv | sed -n 2p)"
"$vv" info mf.vv | grep -q "voxel 0 at (5, 6, 7)" || fail "multi-frame placement: $("$vv" info mf.vv | sed -n 3p)"
"$vv" ingest 'two/m*' -o glob.vv --quiet >/dev/null || fail "ingest a glob"
"$vv" extract glob.vv -o glob.raw >/dev/null && cmp -s glob.raw p.raw || fail "the glob reads differently"
ls two/s* | sort -r >list.txt
"$vv" ingest @list.txt -o list.vv --quiet >/dev/null || fail "ingest an @LIST"
"$vv" extract list.vv -o list.raw >/dev/null && cmp -s list.raw ct-hu.raw || fail "the @LIST reads differently"

bad() { # WHAT EXPECTED-TEXT ARGS...
    local what=$1 want=$2
    shift 2
    rm -rf out.vv out.vv.partial
    if "$vv" ingest "$@" -o out.vv --quiet >out.txt 2>err.txt; then fail "$what was accepted"; fi
    [ "$(wc -l <err.txt)" -eq 1 ] || fail "$what: not one line: $(cat err.txt)"
    grep -q "$want" err.txt || fail "$what: '$(cat err.txt)' does not say '$want'"
    [ ! -e out.vv ] && [ ! -e out.vv.partial ] || fail "$what left a store behind"
}
mkdir gap && cp two/m* gap/ && rm gap/m011
bad "a missing slice" "uneven slice spacing: 3 mm between the slices at 15 and 18 mm" gap
mkdir dup && cp two/m* dup/ && cp two/m005 dup/m005b
bad "two slices at one position" "two slices at the same position" dup
mkdir trunc && head -c 200 two/m000 >trunc/a.dcm
bad "a truncated file" "trunc/a.dcm" trunc/a.dcm
mkdir none && echo hello >none/a.dcm && echo world >none/b.dcm
bad "a folder without DICOM files" "no DICOM files\|not a DICOM file" none/a.dcm
# A preamble and DICM but no file meta group: GDCM would guess the encoding from pixel bytes.
{ head -c 128 /dev/zero; printf 'DICM'; printf '\001\001\003\000US\000\000'; head -c 600 two/m000 | tail -c 400; } >nometa.dcm
bad "a file without its file meta" "nometa.dcm: no transfer syntax (0002,0010)" nometa.dcm
bad "an unknown series" "no series 1.2.3.999" two --series 1.2.3.999
echo "ok: DICOM series in (two series, shuffled, oblique, HU, 4 compressed syntaxes, multi-frame)"
