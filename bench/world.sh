#!/usr/bin/env bash
# World benchmark (issue: the VolVis world), after the multi-volume system's timing table:
# frame times of scenes of 2, 4 and 16 overlapping copies of the 256^3 phantom, of 125 small
# overlapping volumes (64^3 phantoms in a 5x5x5 grid), and of a CT + MRI + implant scene (the
# 256^3 phantom, ch2better from mricron-data scaled into it, and a cylinder implant defined by
# a formula), 512x512, each the mean of the converged frames of 3 views 30 degrees apart, with the
# bricks loaded and the peak RSS.
# Ratios: a world of one against the single-volume caster of a build before (VOLVAULT_BASE, its
# volvault binary, run on the store), N copies against N times the world of one, the CT + MRI +
# implant against the CT alone.
# Usage: bench/world.sh [--dir DIR] [--size WxH]   (WORLD_SCENES="w2 ctmri" runs a subset)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
dir=${BENCH_DIR:-$here/data/bench}
size=512x512
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --size) size=$2; shift 2 ;;
    *) echo "bench/world.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
echo "VolVault world benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs, $size, 3 views"
[ -f phantom256.raw ] || "$vv" phantom --size 256 -o phantom256 --quiet >/dev/null
[ -d phantom256.vv ] || "$vv" ingest phantom256.nhdr -o phantom256.vv --quiet >/dev/null
[ -f phantom64.raw ] || "$vv" phantom --size 64 -o phantom64 --quiet >/dev/null
[ -d phantom64.vv ] || "$vv" ingest phantom64.nhdr -o phantom64.vv --quiet >/dev/null
tpl=/usr/share/mricron/templates
[ -f ch2better.nii ] || zcat "$tpl/ch2better.nii.gz" >ch2better.nii
[ -d ch2better.vv ] || "$vv" ingest ch2better.nii -o ch2better.vv --quiet >/dev/null
copies() { # N -> a world of N overlapping, turned copies of the 256^3 phantom
    local n=$1 i
    printf '{"lights": [{"type": "directional", "direction": [1, -1, 1]}], "volumes": ['
    for ((i = 0; i < n; i++)); do
        [ $i -gt 0 ] && printf ','
        printf '{"store": "phantom256.vv", "tf": "ct-bone", "priority": %d, "transform": [' $((i % 2))
        printf '{"rotate": {"axis": [0, 0, 1], "degrees": %d}}, {"translate": [%d, %d, 0]}]}' \
            $((i * 360 / n)) $((40 * (i % 4))) $((40 * (i / 4)))
    done
    printf ']}\n'
}
grid() { # 125 small phantoms, 48 apart (each 64 wide: neighbours overlap)
    local i x y z first=1
    printf '{"volumes": ['
    for ((z = 0; z < 5; z++)); do for ((y = 0; y < 5; y++)); do for ((x = 0; x < 5; x++)); do
        [ $first = 1 ] || printf ','
        first=0
        printf '{"store": "phantom64.vv", "tf": "ct-bone", "transform": {"translate": [%d, %d, %d]}}' \
            $((48 * x)) $((48 * y)) $((48 * z))
    done; done; done
    printf ']}\n'
}
copies 2 >w2.world.json
copies 4 >w4.world.json
copies 16 >w16.world.json
grid >w125.world.json
# ch2better is 181x217x181 mm; placed inside the 256^3 phantom (1 mm voxels), an implant rod
# through both.
cat >ctmri.world.json <<'JSON'
{"lights": [{"type": "directional", "direction": [1, -1, 1]}],
 "volumes": [{"name": "ct", "store": "phantom256.vv", "tf": "ct-bone", "priority": 1},
             {"name": "mri", "store": "ch2better.vv", "tf": {"points": [[40, 0.6, 0.3, 0.2, 0], [80, 0.95, 0.75, 0.6, 0.05], [130, 1, 1, 0.95, 0.3]]},
              "transform": [{"translate": [38, 20, 38]}]}],
 "shapes": {"rod": {"intersection": [{"cylinder": {"center": [128, 128, 150], "axis": "x", "radius": 6}},
                                     {"halfspace": {"point": [200, 0, 0], "normal": [1, 0, 0]}},
                                     {"halfspace": {"point": [60, 0, 0], "normal": [-1, 0, 0]}}]}},
 "surfaces": [{"name": "implant", "shape": "rod", "color": [0.75, 0.8, 0.95],
               "bounds": {"min": [58, 120, 142], "max": [202, 136, 158]}}]}
JSON
# The MRI alone (placed and coloured as in ctmri) and CT + MRI without the implant.
cat >mri.world.json <<'JSON'
{"lights": [{"type": "directional", "direction": [1, -1, 1]}],
 "volumes": [{"name": "mri", "store": "ch2better.vv", "tf": {"points": [[40, 0.6, 0.3, 0.2, 0], [80, 0.95, 0.75, 0.6, 0.05], [130, 1, 1, 0.95, 0.3]]},
              "transform": [{"translate": [38, 20, 38]}]}]}
JSON
cat >ctmri0.world.json <<'JSON'
{"lights": [{"type": "directional", "direction": [1, -1, 1]}],
 "volumes": [{"name": "ct", "store": "phantom256.vv", "tf": "ct-bone", "priority": 1},
             {"name": "mri", "store": "ch2better.vv", "tf": {"points": [[40, 0.6, 0.3, 0.2, 0], [80, 0.95, 0.75, 0.6, 0.05], [130, 1, 1, 0.95, 0.3]]},
              "transform": [{"translate": [38, 20, 38]}]}]}
JSON
# A world of one: the CT alone (the first volume of ctmri), the reference of the ratios.
printf '{"lights": [{"type": "directional", "direction": [1, -1, 1]}], "volumes": [{"store": "phantom256.vv", "tf": "ct-bone"}]}\n' >w1.world.json
run() { # VOLVAULT SCENE-ARGS... -> "ms loads rss"
    local bin=$1 out ms loads rss
    shift
    out=$("$bin" render "$@" --size "$size" --frames 3 --spin 30 -o frame-%d.png)
    ms=$(echo "$out" | sed -n 's/.*final frames \([0-9.]*\) ms.*/\1/p')
    loads=$(echo "$out" | sed -n 's/.* \([0-9]*\) loaded (.*/\1/p')
    rss=$(echo "$out" | sed -n 's/.*peak RSS \(.*\)$/\1/p')
    echo "$ms $loads $rss"
}
row() { # LABEL VOLUMES "ms loads rss" RATIO
    set -- "$1" "$2" $3 "$4"
    printf "%-44s %12s %10s %8s %10s %16s\n" "$1" "$2" "$3" "$4" "$5 $6" "$7"
}
printf "\n%-44s %12s %10s %8s %10s %16s\n" scene volumes "frame ms" "loaded" "peak RSS" ratio
scenes=${WORLD_SCENES:-w2 w4 w16 w125 mri ctmri0 ctmri}
one=$(run "$vv" w1.world.json)
one_ms=${one%% *}
if [ -n "${VOLVAULT_BASE:-}" ]; then
    base=$(run "$VOLVAULT_BASE" phantom256.vv --tf ct-bone --light 1,-1,1)
    row "the CT, the single-volume caster before" 1 "$base" ""
    ratio=$(awk -v a="$one_ms" -v b="${base%% *}" 'BEGIN { printf "%.2fx before", a / b }')
else
    ratio="(VOLVAULT_BASE unset)"
fi
row "the CT as a world of one" 1 "$one" "$ratio"
row "the CT store (render STORE)" 1 "$(run "$vv" phantom256.vv --tf ct-bone --light 1,-1,1)" ""
for name in $scenes; do
    case $name in
    w2) nv=2 ;; w4) nv=4 ;; w16) nv=16 ;; w125) nv=125 ;; mri) nv=1 ;; ctmri0) nv=2 ;;
    ctmri) nv="2 + implant" ;;
    *) echo "bench/world.sh: unknown scene $name" >&2; exit 2 ;;
    esac
    r=$(run "$vv" $name.world.json)
    ms=${r%% *}
    case $name in
    w2 | w4 | w16)
        label="$nv copies of the 256^3 phantom"
        ratio=$(awk -v a="$ms" -v b="$one_ms" -v n="$nv" 'BEGIN { printf "%.2f N x one", a / (n * b) }') ;;
    w125) label="125 phantoms of 64^3"; ratio="" ;;
    mri | ctmri0 | ctmri)
        label="CT + MRI + implant"
        [ $name = mri ] && label="the MRI alone"
        [ $name = ctmri0 ] && label="CT + MRI"
        ratio=$(awk -v a="$ms" -v b="$one_ms" 'BEGIN { printf "%.2fx the CT", a / b }') ;;
    esac
    row "$label" "$nv" "$r" "$ratio"
done
