#!/usr/bin/env bash
# Input formats benchmark (issue: formats). In one run:
#   ingest of the phantom (default 512^3) from raw, against ingest of the same voxels from
#   OME-Zarr 0.4 (Zarr v2, blosc-lz4 chunks of 64^3) and 0.5 (Zarr v3, shards of 64 x 512 x
#   512 holding chunks of 64^3) made by `volvault export`, and from a DICOM series of one
#   file a slice (uncompressed, written with python3-pydicom) (target: <= 1.3x the raw ingest);
#   export of the 1024^3 phantom's store as OME-Zarr 0.4 and 0.5 against `lzop -1` of its raw
#   file (one thread, the LZO ingest's own baseline).
# Wall seconds, best of --runs. Usage: bench/formats.sh [--size N] [--big N] [--runs R] [--dir DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
size=512
big=1024
runs=3
dir=${BENCH_DIR:-$here/data/bench}
while [ $# -gt 0 ]; do
    case $1 in
    --size) size=$2; shift 2 ;;
    --big) big=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    *) echo "bench/formats.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
command -v lzop >/dev/null || { echo "bench/formats.sh: lzop is missing (apt-get install lzop)" >&2; exit 1; }
mkdir -p "$dir"
cd "$dir"
# shellcheck source=bench/lib.sh
. "$here/bench/lib.sh"
echo "VolVault input formats benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs, best of $runs"
p=zarr-phantom$size
[ -f "$p.raw" ] || "$vv" phantom --size "$size" -o "$p" --quiet >/dev/null
"$vv" ingest "$p.raw" --dims "$size,$size,$size" --type u16 -o "$p.vv" --quiet --force >/dev/null
for v in 2 3; do
    "$vv" export "$p.vv" -o "$p-v$v.zarr" --zarr $v --chunk 64 --force --quiet >/dev/null
done
raw=$(best "$vv" ingest "$p.raw" --dims "$size,$size,$size" --type u16 -o zarr-in.vv --quiet --force)
printf '%-44s %9s %9s\n' "ingest of the ${size}^3 phantom" "seconds" "x raw"
printf '%-44s %9.2f %9.2f\n' "from raw" "$raw" 1
for v in 2 3; do
    t=$(best "$vv" ingest "$p-v$v.zarr" -o zarr-in.vv --quiet --force)
    printf '%-44s %9.2f %9.2f\n' "from OME-Zarr $([ $v = 2 ] && echo 0.4 || echo 0.5) (Zarr v$v)" "$t" \
        "$(echo "$t / $raw" | bc -l)"
done
if [ ! -f "$p-dicom.done" ]; then
    rm -rf "$p-dicom"
    mkdir -p "$p-dicom"
    /usr/bin/python3 - "$p.raw" "$size" "$p-dicom" <<'PY'
import sys, numpy as np
from pydicom.dataset import FileDataset, FileMetaDataset
from pydicom.uid import ExplicitVRLittleEndian, generate_uid, CTImageStorage
raw, n, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
v = np.memmap(raw, dtype='<u2', mode='r', shape=(n, n, n))
suid = generate_uid()
for k in range(n):
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID = CTImageStorage, generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = FileDataset(None, {}, file_meta=meta, preamble=b"\0" * 128)
    ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
    ds.Modality, ds.SeriesInstanceUID, ds.StudyInstanceUID = 'CT', suid, '1.2.3'
    ds.Rows = ds.Columns = n
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, 'MONOCHROME2'
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.PixelSpacing, ds.ImageOrientationPatient = [1, 1], [1, 0, 0, 0, 1, 0]
    ds.ImagePositionPatient = [0, 0, float(k)]
    ds.PixelData = np.ascontiguousarray(v[k]).tobytes()
    ds.is_little_endian, ds.is_implicit_VR = True, False
    ds.save_as(f'{out}/s{k:05d}.dcm', write_like_original=False)
PY
    touch "$p-dicom.done"
fi
t=$(best "$vv" ingest "$p-dicom" -o zarr-in.vv --quiet --force)
printf '%-44s %9.2f %9.2f\n' "from a DICOM series ($size files)" "$t" "$(echo "$t / $raw" | bc -l)"
rm -rf zarr-in.vv
q=phantom$big
if [ ! -d "$q.vv" ]; then
    "$vv" phantom --size "$big" -o "zarr-$q" --quiet >/dev/null
    "$vv" ingest "zarr-$q.raw" --dims "$big,$big,$big" --type u16 -o "$q.vv" --quiet >/dev/null
fi
[ -f "zarr-$q.raw" ] || "$vv" extract "$q.vv" -o "zarr-$q.raw" >/dev/null
lz=$(best sh -c "lzop -1 -c zarr-$q.raw >/dev/null")
printf '%-44s %9s %9s\n' "export of the ${big}^3 phantom" "seconds" "x lzop -1"
printf '%-44s %9.2f %9.2f\n' "lzop -1 of the raw file" "$lz" 1
for v in 2 3; do
    t=$(best "$vv" export "$q.vv" -o "zarr-$q-v$v.zarr" --zarr $v --chunk 64 --force --quiet)
    printf '%-44s %9.2f %9.2f\n' "export to OME-Zarr (Zarr v$v), all levels" "$t" "$(echo "$t / $lz" | bc -l)"
    rm -rf "zarr-$q-v$v.zarr"
done
