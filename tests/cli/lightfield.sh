#!/usr/bin/env bash
# volvault lightfield writes one image per projector, the packed frames and a quilt, with a
# shared working set (fewer bricks loaded than a renderer per view); a bad display file gets
# one line naming the file and the field, and nothing is written. Usage: lightfield.sh VOLVAULT
set -u
vv=$1
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvlf-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
"$vv" phantom --size 64 -o p --quiet >/dev/null || fail "phantom"
"$vv" ingest p.nhdr --brick 16 -o p.vv --quiet >/dev/null || fail "ingest"
cat >small.json <<'JSON'
{"name": "small test display", "projectors": 20, "projector_size": [64, 48],
 "screen_pixel_mm": 4, "angular_accuracy_deg": 1.5, "emitter_distance_mm": 500,
 "viewer_distance_mm": 900, "frame_size": [256, 208], "header_rows": 16}
JSON
"$vv" lightfield p.vv --display small.json --quilt 3x2 --size 40x30 --tf ct-soft -o out --quiet \
    >shared.out 2>shared.err || { cat shared.err; fail "lightfield"; }
n=$(find out -name 'projector_*.png' | wc -l)
[ "$n" -eq 20 ] || fail "$n projector images, want 20"
[ -f out/frame_0.png ] && [ -f out/frame_1.png ] && [ ! -f out/frame_2.png ] ||
    fail "want frames 0 and 1 (16 tiles a frame)"
[ -f out/quilt.png ] || fail "no quilt"
file out/frame_0.png | grep -q "256 x 208" || fail "frame size: $(file out/frame_0.png)"
file out/quilt.png | grep -q "120 x 60" || fail "quilt size: $(file out/quilt.png)"
file out/projector_000.png | grep -q "64 x 48" || fail "projector size"
# A renderer per view against one for all, on 5 projectors of the display.
sed 's/"projectors": 20/"projectors": 5/' small.json >five.json
"$vv" lightfield p.vv --display five.json --tf ct-soft -o one --quiet >shared.out 2>&1 ||
    fail "lightfield on five projectors"
"$vv" lightfield p.vv --display five.json --tf ct-soft -o ind --independent --quiet \
    >ind.out 2>&1 || fail "lightfield --independent"
shared=$(sed -n 's/.* \([0-9]*\) bricks loaded.*/\1/p' shared.out)
ind=$(sed -n 's/.* \([0-9]*\) bricks loaded.*/\1/p' ind.out)
[ -n "$shared" ] && [ -n "$ind" ] && [ "$shared" -lt "$ind" ] ||
    fail "shared working set loaded $shared bricks, a renderer per view $ind"
for i in 000 002 004; do
    cmp -s "one/projector_$i.png" "ind/projector_$i.png" || fail "projector $i differs between the two ways"
done
echo '{"projectors": 20, "projector_size": [64, -1]}' >bad.json
"$vv" lightfield p.vv --display bad.json -o bad >/dev/null 2>err.txt && fail "bad display accepted"
[ "$(wc -l <err.txt)" -eq 1 ] && grep -q "bad.json: projector_size\[1\]" err.txt ||
    fail "message for the bad display: $(cat err.txt)"
[ ! -e bad ] || fail "output written for a bad display"
"$vv" lightfield p.vv --quilt 0x2 -o q >/dev/null 2>&1 && fail "--quilt 0x2 accepted"
echo "ok: 20 projector images, 2 frames, a quilt; $shared bricks shared against $ind"
