#!/bin/sh
# Ingests the real MRI volumes and atlases that Debian's mricron-data package ships:
#   data/ch2better.vv   ch2better.nii.gz (301x370x316, 0.5 mm, u8)
#   data/ch2-aal.vv     ch2.nii.gz (181x217x181, 1 mm) with the AAL atlas and its label table
#   data/ch2-aal-brodmann.vv  ch2.nii.gz with AAL as labels and the Brodmann areas as labels2,
#                             two segmentations of one grid for comparisons
set -eu
cd "$(dirname "$0")/.."
tpl=/usr/share/mricron/templates
if [ ! -f "$tpl/ch2better.nii.gz" ]; then
    echo "datasets/mricron.sh: $tpl/ch2better.nii.gz is missing: apt-get install mricron-data" >&2
    exit 1
fi
vv=${VOLVAULT:-build/volvault}
mkdir -p data
"$vv" ingest "$tpl/ch2better.nii.gz" --gradients -o data/ch2better.vv --force
"$vv" ingest "$tpl/ch2.nii.gz" --labels "$tpl/aal.nii.gz" --label-names "$tpl/aal.nii.txt" \
    -o data/ch2-aal.vv --force
"$vv" ingest "$tpl/ch2.nii.gz" --labels "$tpl/aal.nii.gz" \
    --labels2 "$tpl/brodmann.nii.gz" --label-names "$tpl/aal.nii.txt" \
    -o data/ch2-aal-brodmann.vv --force
