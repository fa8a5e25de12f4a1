#!/usr/bin/env bash
# Light-field benchmark (issue: PARC and light-field output). In one run, on this machine:
# the full 96-projector light field of the paper's display (datasets/displays/hpo96.json,
# 96 views of 320x240) for ch2better and for the 1024^3 phantom, rendered with one working
# set for all views (bricks loaded once) and with 96 independent renders (a renderer, and
# its caches, per view): time, time per view, bricks loaded, peak RSS.
# Usage: bench/lightfield.sh [--dir DIR] [--skip-1024]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vv=${VOLVAULT:-$here/build/volvault}
dir=${BENCH_DIR:-$here/data/bench}
big=1
while [ $# -gt 0 ]; do
    case $1 in
    --dir) dir=$2; shift 2 ;;
    --skip-1024) big=0; shift ;;
    *) echo "bench/lightfield.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$dir"
cd "$dir"
display=$here/datasets/displays/hpo96.json
echo "VolVault light-field benchmark, $(date -u +%Y-%m-%d), $(nproc) CPUs, 96 views of 320x240"
tpl=/usr/share/mricron/templates
[ -f ch2better.nii ] || zcat "$tpl/ch2better.nii.gz" >ch2better.nii
[ -d ch2better.vv ] || "$vv" ingest ch2better.nii -o ch2better.vv --quiet >/dev/null
cat >brain.json <<'TF'
{"points": [[40, 0.6, 0.3, 0.2, 0], [80, 0.95, 0.75, 0.6, 0.05], [130, 1, 1, 0.95, 0.3]]}
TF
cat >bone.json <<'TF'
{"points": [[1174, 0.75, 0.6, 0.5, 0], [1324, 0.9, 0.8, 0.7, 0.08], [1824, 1, 0.95, 0.85, 0.4], [3024, 1, 1, 1, 0.8]]}
TF
sets="ch2better:brain.json"
if [ $big = 1 ]; then
    [ -f p1024.raw ] || "$vv" phantom --size 1024 -o p1024 --quiet >/dev/null
    [ -d p1024.vv ] || "$vv" ingest p1024.nhdr -o p1024.vv --quiet >/dev/null
    sets="$sets p1024:bone.json"
fi
printf "\n%-10s %-22s %9s %11s %14s %10s\n" store way "total s" "ms/view" "bricks loaded" "peak RSS"
for s in $sets; do
    name=${s%%:*}
    tf=${s#*:}
    for way in shared independent; do
        flag=""
        [ $way = independent ] && flag=--independent
        out=$("$vv" lightfield $name.vv --display "$display" --tf $tf --cpu-cache 256M \
            --gpu-cache 256M -o lf-$name-$way --quiet $flag)
        echo "$out" >lf-$name-$way.txt
        t=$(echo "$out" | sed -n 's/.* views in \([0-9.]*\) s (\([0-9.]*\) ms per view), \([0-9]*\) bricks loaded.*peak RSS \(.*\)$/\1 \2 \3 \4/p')
        read -r secs ms loads rss <<<"$t"
        label="one working set"
        [ $way = independent ] && label="96 independent renders"
        printf "%-10s %-22s %9.2f %11.1f %14s %10s\n" $name "$label" "$secs" "$ms" "$loads" "$rss"
    done
done
