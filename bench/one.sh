#!/usr/bin/env bash
# A world of one against the single-volume caster of a build before (issue: one renderer):
# the cases of bench/render.sh (512x512, 12 views 30 degrees apart, step 1 voxel, converged
# frames, the phantom and ch2better, unshaded, shaded, shaded with stored gradients), each run
# by both builds in turn for several rounds; the mean ms per converged frame of each run, the
# median over the rounds, and the ratio now / before.
# Usage: VOLVAULT_BASE=OLD/volvault bench/one.sh [--dir DIR] [--rounds N]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
base=${VOLVAULT_BASE:?"set VOLVAULT_BASE to the volvault binary of the build to compare with"}
dir=${BENCH_DIR:-$here/data/bench}
rounds=3
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --rounds) rounds=$2; shift 2 ;;
    *) echo "bench/one.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
echo "VolVault world of one against the single-volume caster, $(date -u +%Y-%m-%d), $(nproc) CPUs, $rounds rounds"
. "$here/bench/render_data.sh"
frames() { # VOLVAULT STORE TF FLAG -> mean ms per converged frame of the 12 views
    "$1" render "$2" --tf "$3" --size 512x512 --step 1 --orbit 0,20,1.8 --frames 12 --spin 30 \
        $4 -o "$dir/one-frame.png" | sed -n 's/.*final frames \([0-9.]*\) ms.*/\1/p'
}
median() { tr ' ' '\n' | grep . | sort -g | awk '{ a[NR] = $1 } END { print (NR % 2 ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2) }'; }
printf '\n%-12s %-8s %12s %12s %8s   %s\n' volume shading "before ms" "now ms" ratio "(each round: before / now)"
for c in "phantom256 plain phantom256.vv bone.json --no-shading" \
    "phantom256 shade phantom256.vv bone.json -" \
    "phantom256 shade+g phantom256g.vv bone.json -" \
    "ch2better plain ch2better.vv brain.json --no-shading" \
    "ch2better shade ch2better.vv brain.json -" \
    "ch2better shade+g ch2betterg.vv brain.json -"; do
    set -- $c
    flag=$5
    [ "$flag" = - ] && flag=""
    b="" n="" each=""
    for ((i = 0; i < rounds; i++)); do
        x=$(frames "$base" "$3" "$4" "$flag")
        y=$(frames "$vv" "$3" "$4" "$flag")
        b="$b $x"
        n="$n $y"
        each="$each $x/$y"
    done
    mb=$(echo "$b" | median)
    mn=$(echo "$n" | median)
    printf '%-12s %-8s %12s %12s %8s  %s\n' "$1" "$2" "$mb" "$mn" \
        "$(awk -v a="$mn" -v b="$mb" 'BEGIN { printf "%.3f", a / b }')" "$each"
done
