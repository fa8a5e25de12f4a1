#!/usr/bin/env bash
# World files: `world check` describes a valid one; `render WORLD.json` draws its volumes in
# one pass with the world's view; bad worlds (a missing store, a singular matrix, an unknown
# unit, a misspelt field, bad cuts) get one line naming the file and the JSON path, exit 1.
# Usage: world.sh VOLVAULT
set -u
vv=$1
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvworld-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
"$vv" phantom --size 48 -o p --quiet >/dev/null || fail "phantom"
"$vv" ingest p.nhdr --brick 16 -o p.vv --quiet >/dev/null || fail "ingest"
cat >scene.world.json <<'JSON'
{
  "units": "mm",
  "background": [0.05, 0.05, 0.1],
  "lights": [{"type": "directional", "direction": [1, -1, 1]}],
  "volumes": [
    {"name": "ct", "store": "p.vv", "tf": "ct-bone"},
    {"name": "copy", "store": "p.vv", "tf": "ct-soft", "priority": 1,
     "transform": [{"rotate": {"axis": [0, 0, 1], "degrees": 30}}, {"translate": [40, 0, 0]}],
     "cuts": [{"type": "plane", "point": [24, 24, 24], "normal": [0, -1, 0]}]}
  ],
  "view": {"orbit": [20, 20, 1.6], "size": [96, 64]}
}
JSON
"$vv" world check scene.world.json >check.out 2>&1 || { cat check.out; fail "world check"; }
grep -q "2 volume(s)" check.out || fail "check: $(cat check.out)"
grep -q "volumes\[1\] copy: .*priority 1, 1 cut(s)" check.out || fail "check volumes: $(cat check.out)"
"$vv" render scene.world.json -o scene.png >render.out 2>&1 || { cat render.out; fail "render world"; }
grep -q "96x64" render.out || fail "the world's view size was not used: $(cat render.out)"
file scene.png | grep -q "96 x 64" || fail "scene.png: $(file scene.png)"
# Label modes in a world: every volume whose store has labels draws them (the unlabelled
# copy its scan); a world file's per-volume overrides; refusals with one line.
"$vv" ingest p.nhdr --labels p-labels.nhdr --label-names p-labels.txt --brick 16 -o pl.vv \
    --quiet >/dev/null || fail "ingest labels"
cat >labels.world.json <<'JSON'
{"volumes": [{"store": "pl.vv", "tf": "ct-bone", "labels": "*:off,1-3:on"},
             {"store": "p.vv", "tf": "ct-bone", "transform": {"translate": [40, 0, 0]}}],
 "view": {"orbit": [20, 20, 1.6], "size": [64, 48]}}
JSON
"$vv" world check labels.world.json >check.out 2>&1 || { cat check.out; fail "world check labels"; }
grep -qF "labels: 6 named id(s), overrides '*:off,1-3:on', one label channel" check.out ||
    fail "check labels: $(cat check.out)"
for m in surface tint outline mask; do
    "$vv" render labels.world.json --labels-mode $m -o lab-$m.png >lab.out 2>&1 ||
        { cat lab.out; fail "render world --labels-mode $m"; }
    file lab-$m.png | grep -q "64 x 48" || fail "lab-$m.png: $(file lab-$m.png)"
done
cmp -s lab-surface.png lab-tint.png && fail "surface and tint drew the same image"
"$vv" render labels.world.json --compare-view side --left scan --right surface -o side.png \
    >lab.out 2>&1 || { cat lab.out; fail "render world --compare-view side"; }
file side.png | grep -q "128 x 48" || fail "side.png: $(file side.png)"
"$vv" lightfield labels.world.json --quilt 2x1 --size 32x24 -o quilt >lab.out 2>&1 ||
    { cat lab.out; fail "lightfield --quilt of a world"; }
file quilt/quilt.png | grep -q "64 x 24" || fail "quilt.png: $(file quilt/quilt.png)"
"$vv" render scene.world.json --labels-mode surface -o x.png >/dev/null 2>err.txt &&
    fail "label mode on a world without labels accepted"
[ "$(wc -l <err.txt)" -eq 1 ] && grep -qF "scene.world.json: no volume's store has a label channel" err.txt ||
    fail "world without labels: $(cat err.txt)"
"$vv" render labels.world.json --labels-mode surface --labels 'nosuchname:on' -o x.png \
    >/dev/null 2>err.txt && fail "a bad --labels accepted"
[ "$(wc -l <err.txt)" -eq 1 ] && grep -qF "volumes[0]: " err.txt || fail "bad --labels: $(cat err.txt)"
bad() { # NAME EXPECTED-TEXT JSON
    echo "$3" >"$1.json"
    "$vv" world check "$1.json" >/dev/null 2>err.txt && fail "$1 accepted"
    [ "$(wc -l <err.txt)" -eq 1 ] || fail "$1: more than one line: $(cat err.txt)"
    grep -qF "$1.json: $2" err.txt || fail "$1: got '$(cat err.txt)', want '$2'"
    "$vv" render "$1.json" -o x.png >/dev/null 2>&1 && fail "$1 rendered"
    return 0
}
bad missing 'volumes[0].store: ' '{"volumes": [{"store": "nowhere.vv"}]}'
bad singular 'volumes[0].transform[0].matrix: is singular' \
    '{"volumes": [{"store": "p.vv", "transform": [{"matrix": [1,0,0,0, 0,0,0,0, 0,0,1,0, 0,0,0,1]}]}]}'
bad affine 'volumes[0].transform[0].matrix: the last row must be 0 0 0 1' \
    '{"volumes": [{"store": "p.vv", "transform": [{"matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]}]}]}'
bad unit "units: unknown unit 'parsec'" '{"units": "parsec", "volumes": [{"store": "p.vv"}]}'
bad vunit "volumes[0].unit: unknown unit 'cubit'" '{"volumes": [{"store": "p.vv", "unit": "cubit"}]}'
bad field 'volumes[0].transfrom: unknown field' '{"volumes": [{"store": "p.vv", "transfrom": []}]}'
bad novol 'volumes: wants a list of at least one volume' '{"volumes": []}'
bad cut 'cuts[0].normal: is the zero vector' \
    '{"cuts": [{"type": "plane", "point": [0,0,0], "normal": [0,0,0]}], "volumes": [{"store": "p.vv"}]}'
bad box 'volumes[0].cuts[0].max: must exceed min on every axis' \
    '{"volumes": [{"store": "p.vv", "cuts": [{"type": "box", "min": [0,0,0], "max": [1,0,1]}]}]}'
bad light 'lights[0].type: wants directional or point' '{"lights": [{"type": "spot"}], "volumes": [{"store": "p.vv"}]}'
bad tf 'volumes[0].tf: ' '{"volumes": [{"store": "p.vv", "tf": "no-such-preset"}]}'
bad nolabels "volumes[0].labels: " '{"volumes": [{"store": "p.vv", "labels": "*:off"}]}'
bad badlabels "volumes[0].labels: " '{"volumes": [{"store": "pl.vv", "labels": "3:blue"}]}'
bad numlabels "volumes[0].labels: wants label overrides as a string" '{"volumes": [{"store": "pl.vv", "labels": 3}]}'
bad syntax 'line ' '{"volumes": [ '
bad cyclic "shapes.b.union[0]: shape 'a' refers to itself" \
    '{"shapes": {"a": {"union": ["b"]}, "b": {"union": ["a"]}}, "surfaces": [{"shape": "a"}], "volumes": [{"store": "p.vv"}]}'
bad emptycsg 'surfaces[0].shape.union: is empty' \
    '{"surfaces": [{"shape": {"union": []}}], "volumes": [{"store": "p.vv"}]}'
bad noshape "surfaces[0].shape: no shape named 'implant'" \
    '{"surfaces": [{"shape": "implant"}], "volumes": [{"store": "p.vv"}]}'
bad bound "volumes[0].bound: no surface named 'shell'" '{"volumes": [{"store": "p.vv", "bound": "shell"}]}'
# A CT, a rotated copy and an implant defined by a formula, with a shell.
cat >implant.world.json <<'JSON'
{"volumes": [{"store": "p.vv", "tf": "ct-soft", "bound": "shell"},
             {"store": "p.vv", "tf": "ct-bone", "transform": {"translate": [30, 0, 0]}}],
 "shapes": {"rod": {"intersection": [{"cylinder": {"center": [40, 24, 24], "axis": "x", "radius": 4}},
                                     {"halfspace": {"point": [60, 0, 0], "normal": [1, 0, 0]}},
                                     {"halfspace": {"point": [20, 0, 0], "normal": [-1, 0, 0]}}]}},
 "surfaces": [{"name": "implant", "shape": "rod", "color": [0.7, 0.8, 1.0]},
              {"name": "shell", "visible": false, "shape": {"sphere": {"center": [24, 24, 24], "radius": 20}}}],
 "view": {"orbit": [30, 25, 1.7], "size": [80, 60]}}
JSON
"$vv" world check implant.world.json >implant.out 2>&1 || { cat implant.out; fail "check of the implant world"; }
# The ray tracer: "render": "trace" in the file (world check says so; render fills shadow
# grids), --no-trace overrides it; refusals.
cat >traced.world.json <<'JSON'
{"render": "trace", "trace": {"bounces": 1, "shadow_res": 32},
 "lights": [{"type": "directional", "direction": [1, -1, 1]}, {"type": "point", "position": [24, -60, 80]}],
 "volumes": [{"store": "p.vv", "tf": "ct-bone"}],
 "surfaces": [{"shape": {"sphere": {"center": [70, 24, 24], "radius": 14}}, "reflectance": 0.6,
               "bounds": {"min": [55, 9, 9], "max": [85, 39, 39]}}],
 "view": {"orbit": [-30, 20, 1.5], "size": [64, 48]}}
JSON
"$vv" world check traced.world.json >traced.out 2>&1 || { cat traced.out; fail "check of the traced world"; }
grep -q "ray traced: 1 bounce(s), shadows, shadow grid 32" traced.out || fail "traced check: $(cat traced.out)"
"$vv" render traced.world.json -o traced.png --verbose >traced.out 2>&1 || { cat traced.out; fail "render of the traced world"; }
grep -q "ray tracer: shadow grids" traced.out || fail "the world's render: trace was not used: $(cat traced.out)"
file traced.png | grep -q "64 x 48" || fail "traced.png: $(file traced.png)"
"$vv" render traced.world.json --no-trace -o cast.png --verbose >cast.out 2>&1 || { cat cast.out; fail "--no-trace"; }
grep -q "ray tracer" cast.out && fail "--no-trace still traced"
cmp -s traced.png cast.png && fail "the traced and cast images are the same"
"$vv" render traced.world.json --mode mip -o x.png >err.txt 2>&1; rc=$?
[ $rc -eq 1 ] && [ "$(wc -l <err.txt)" -eq 1 ] && grep -q "dvr or iso" err.txt || fail "trace in mip mode: rc $rc, $(cat err.txt)"
"$vv" render p.vv --trace --bounces 9 -o x.png >err.txt 2>&1; rc=$?
[ $rc -eq 2 ] && grep -q "bounces" err.txt || fail "--bounces 9: rc $rc, $(cat err.txt)"
bad render 'render: wants "cast" or "trace"' '{"volumes": [{"store": "p.vv"}], "render": "raytrace"}'
bad bounces 'trace.bounces: 9 is outside 0..8' '{"volumes": [{"store": "p.vv"}], "trace": {"bounces": 9}}'
bad reflectance 'meshes[0].reflectance: 2 is outside 0..1' '{"volumes": [{"store": "p.vv"}], "meshes": [{"file": "m.obj", "reflectance": 2}]}'

"$vv" render implant.world.json -o implant.png >implant.out 2>&1 || { cat implant.out; fail "render of the implant world"; }
echo "ok: check and render of worlds with two volumes, an implant and a shell; label modes, a comparison view and a quilt of a world; 22 bad worlds refused with their JSON paths; a traced world"
