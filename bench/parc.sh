#!/usr/bin/env bash
# PARC benchmark (issue: PARC and light-field output), after the paper's analysis (VolVis,
# section 4). In one run, on this machine, for a solid well connected object (ch2better from
# mricron-data) and a sparse branching one (the generated neuron, 256^3):
#  - T_poly, T_ray, T_over and T_total against the PARC level, PARC over brute-force
#    sampling (CSV per object and one PNG plot);
#  - brute-force ray casting, PARC at its best level, the rope-octree caster, and the
#    rope-octree caster bounded by PARC at its best level, with the speedups.
# Every figure is an average over 12 views turning 30 degrees about y, working set loaded.
# Usage: bench/parc.sh [--dir DIR] [--size WxH]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
plot=${VV_PLOT_PARC:-$here/build/bench/vv_plot_parc}
dir=${BENCH_DIR:-$here/data/bench}
size=256x256
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --size) size=$2; shift 2 ;;
    *) echo "bench/parc.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
echo "VolVault PARC benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs, ${size}, 12 views"
tpl=/usr/share/mricron/templates
[ -f ch2better.nii ] || zcat "$tpl/ch2better.nii.gz" >ch2better.nii
[ -d ch2better.vv ] || "$vv" ingest ch2better.nii -o ch2better.vv --quiet >/dev/null
[ -f neuron256.raw ] || "$vv" phantom --kind neuron --size 256 -o neuron256 --quiet >/dev/null
[ -d neuron256.vv ] || "$vv" ingest neuron256.nhdr -o neuron256.vv --quiet >/dev/null
# The brain and the neurites, in each store's original units.
cat >brain.json <<'TF'
{"points": [[40, 0.6, 0.3, 0.2, 0], [80, 0.95, 0.75, 0.6, 0.05], [130, 1, 1, 0.95, 0.3]]}
TF
cat >neurites.json <<'TF'
{"points": [[400, 0.9, 0.8, 0.6, 0], [1000, 1, 0.95, 0.85, 0.6], [1600, 1, 1, 1, 0.9]]}
TF
common="--size $size --pixel-error 0 --no-record"
best() { # CSV -> "level total" of the least total among levels >= 0
    awk -F, 'NR > 1 && $1 >= 0 && (b == "" || $6 < b) { b = $6; l = $1 } END { print l, b }' "$1"
}
off() { awk -F, 'NR > 1 && $1 < 0 { print $6 }' "$1"; }
printf "\n%-10s %12s %18s %12s %18s %10s %10s\n" object "brute ms" "PARC best (l) ms" "rope ms" \
    "rope+PARC (l) ms" "PARC/brute" "PARC/rope"
for obj in ch2better neuron256; do
    tf=brain.json
    [ $obj = neuron256 ] && tf=neurites.json
    # shellcheck disable=SC2086
    "$vv" parc-calibrate $obj.vv --tf $tf $common --brute --csv parc-$obj-brute.csv >parc-$obj-brute.txt
    # shellcheck disable=SC2086
    "$vv" parc-calibrate $obj.vv --tf $tf $common --csv parc-$obj-rope.csv >parc-$obj-rope.txt
    read -r bl bt < <(best parc-$obj-brute.csv)
    read -r rl rt < <(best parc-$obj-rope.csv)
    b0=$(off parc-$obj-brute.csv)
    r0=$(off parc-$obj-rope.csv)
    printf "%-10s %12.1f %13.1f (%d) %12.1f %13.1f (%d) %9.2fx %9.2fx\n" $obj "$b0" "$bt" "$bl" \
        "$r0" "$rt" "$rl" "$(awk -v a="$b0" -v b="$bt" 'BEGIN { print a / b }')" \
        "$(awk -v a="$r0" -v b="$bt" 'BEGIN { print a / b }')"
done
for obj in ch2better neuron256; do
    echo
    echo "$obj, PARC over brute-force sampling (parc-$obj-brute.csv):"
    sed -n '2,$p' parc-$obj-brute.txt
done
"$plot" parc-levels.png "ch2better (solid)" parc-ch2better-brute.csv "neuron (sparse)" parc-neuron256-brute.csv
echo
echo "plot: $dir/parc-levels.png"
