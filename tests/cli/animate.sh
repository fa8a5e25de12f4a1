#!/usr/bin/env bash
# volvault animate, end to end on a 48^3 phantom: the MP4 decodes (ffprobe: H.264, the frame
# count and size asked for); PNG frames at the key frames are the images `volvault render`
# draws for the same views and TFs (pixel for pixel); --frames and --resume finish an
# interrupted run (one killed part way too) with the frames of an uninterrupted one; bad
# input gets one line naming the field and a non-zero exit.
# Usage: animate.sh VOLVAULT
set -u
vv=$1
py=/usr/bin/python3
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvanim-XXXXXX")
trap '[ -n "${KEEP:-}" ] || rm -rf "$dir"' EXIT
cd "$dir" || exit 1
fail() { echo "FAIL: $*"; exit 1; }
command -v ffprobe >/dev/null || fail "ffprobe is needed (the ffmpeg package; run scripts/deps)"

"$vv" phantom --size 48 -o p --quiet >/dev/null || fail "phantom"
"$vv" ingest p.nhdr --labels p-labels.nhdr -o p.vv --brick 16 --quiet >/dev/null || fail "ingest"
tf1='{"points": [[0, 0, 0, 0, 0], [900, 0, 0, 0, 0], [1100, 0.9, 0.6, 0.5, 0.05], [2100, 1, 1, 0.9, 0.4], [65535, 1, 1, 0.9, 0.4]]}'
tf2='{"points": [[0, 0, 0, 0, 0], [900, 0, 0, 0, 0], [1100, 0.3, 0.6, 0.9, 0.1], [2100, 1, 0.8, 0.5, 0.8], [65535, 1, 0.8, 0.5, 0.8]]}'
# PNG rows as stored (filtered): equal bytes, equal images.
cat >pngrows.py <<'PY'
import struct, zlib
def png(path):
    data = open(path, 'rb').read()
    assert data[:8] == b'\x89PNG\r\n\x1a\n'
    i, idat, w = 8, b'', 0
    while i < len(data):
        n = struct.unpack('>I', data[i:i + 4])[0]
        t = data[i + 4:i + 8]
        if t == b'IHDR':
            w, h = struct.unpack('>II', data[i + 8:i + 16])
        if t == b'IDAT':
            idat += data[i + 8:i + 8 + n]
        i += 12 + n
    return w, h, zlib.decompress(idat)
PY
echo "$tf1" >tf1.json
echo "$tf2" >tf2.json
cat >a.json <<EOF
{"scene": "p.vv", "fps": 8, "size": [64, 48],
 "keyframes": [
  {"view": {"orbit": [0, 20, 1.6]}, "tf": $tf1, "steps": 5},
  {"view": {"orbit": [120, 35, 1.8]}, "steps": 4, "easing": "smooth"},
  {"view": {"orbit": [200, -10, 1.5]}, "tf": $tf2}]}
EOF
# 10 frames: keys at 0, 5 and 9.
"$vv" animate a.json -o movie.mp4 --quiet || fail "animate -o movie.mp4"
read -r codec w h n < <(ffprobe -v error -count_frames -select_streams v:0 \
    -show_entries stream=codec_name,width,height,nb_read_frames -of csv=p=0 movie.mp4 | tr ',' ' ')
[ "$codec $w $h $n" = "h264 64 48 10" ] || fail "ffprobe: $codec $w $h $n, not h264 64 48 10"
"$vv" animate a.json -o movie2.mp4 --size 32x32 --fps 5 --quiet || fail "animate --size --fps"
r=$(ffprobe -v error -select_streams v:0 -show_entries stream=width,height,r_frame_rate -of csv=p=0 movie2.mp4)
[ "$r" = "32,32,5/1" ] || fail "--size 32x32 --fps 5 gave $r"

"$vv" animate a.json -o full/%03d.png --quiet || fail "animate -o full/%03d.png"
[ "$(ls full | wc -l)" = 10 ] || fail "$(ls full | wc -l) PNG frames, not 10"
# The key frames against `volvault render` of the same view and TF (frame 5's TF is key 0's).
"$vv" render p.vv --orbit 0,20,1.6 --tf tf1.json --size 64x48 -o k0.png >/dev/null 2>&1 || fail "render key 0"
"$vv" render p.vv --orbit 120,35,1.8 --tf tf1.json --size 64x48 -o k1.png >/dev/null 2>&1 || fail "render key 1"
"$vv" render p.vv --orbit 200,-10,1.5 --tf tf2.json --size 64x48 -o k2.png >/dev/null 2>&1 || fail "render key 2"
"$py" - <<'PY' || fail "key frames"
from pngrows import png
for f, k in ((0, 0), (5, 1), (9, 2)):
    a, b = png('full/%03d.png' % f), png('k%d.png' % k)
    assert a[:2] == (64, 48), a[:2]
    assert a == b, 'frame %d differs from the render of key %d' % (f, k)
# Not blank, and the frames between the keys differ from them.
raw = png('full/002.png')[2]
assert len(set(raw)) > 20, 'frame 2 looks blank'
assert png('full/002.png') != png('full/000.png') and png('full/007.png') != png('full/005.png')
print('key frames 0, 5 and 9 equal the renders of their views')
PY
# An interaction log (as the viewer exports it): entries at 0, 1000 and 2400 ms (and one at
# 1020 ms, the same frame at 10 fps, which replaces the one at 1000) replay as frames 0, 10
# and 24, each the image `volvault render` draws for the logged camera and TF.
cam() { echo "{\"eye\": [$1], \"center\": [24, 24, 24], \"up\": [0, 0, 1], \"fov\": 30, \"ortho\": false, \"height\": 83}"; }
cat >log.json <<EOF
{"scene": "p.vv", "fps": 10, "size": [64, 48],
 "log": [
  {"t": 0, "state": {"store": 0, "camera": $(cam 120,-60,60), "mode": "dvr", "tf": $tf1, "labels": {"mode": "none", "spec": ""}, "cuts": []}},
  {"t": 1000, "state": {"camera": $(cam 0,-90,40), "tf": $tf1, "cuts": []}},
  {"t": 1020, "state": {"camera": $(cam -60,-80,50), "tf": $tf2, "cuts": []}},
  {"t": 2400, "state": {"camera": $(cam -100,30,70), "tf": $tf2,
                        "cuts": [{"type": "plane", "point": [24, 24, 24], "normal": [1, 0, 0]}]}}]}
EOF
"$vv" animate log.json -o replay/%03d.png --quiet || fail "animate log.json"
[ "$(ls replay | wc -l)" = 25 ] || fail "$(ls replay | wc -l) frames replayed, not 25"
"$vv" render p.vv --camera 120,-60,60,24,24,24,0,0,1 --tf tf1.json --size 64x48 -o l0.png >/dev/null 2>&1 || fail "render log 0"
"$vv" render p.vv --camera -60,-80,50,24,24,24,0,0,1 --tf tf2.json --size 64x48 -o l1.png >/dev/null 2>&1 || fail "render log 2"
echo '{"cuts": [{"type": "plane", "point": [24, 24, 24], "normal": [1, 0, 0]}], "volumes": [{"store": "p.vv", "tf": "tf2.json"}]}' >lc.world.json
"$vv" render lc.world.json --camera -100,30,70,24,24,24,0,0,1 --size 64x48 -o l2.png >/dev/null 2>&1 || fail "render log 3"
"$py" - <<'PY' || fail "replayed log"
from pngrows import png
for f, k in ((0, 0), (10, 1), (24, 2)):
    assert png('replay/%03d.png' % f) == png('l%d.png' % k), 'replayed frame %d differs from the logged view %d' % (f, k)
assert len(set(png('replay/005.png')[2])) > 20, 'frame 5 looks blank'
print('the log replays its views at frames 0, 10 and 24')
PY
echo '{"scene": "p.vv", "log": [{"t": 10, "state": {"camera": {"eye": [1, 2, 3], "center": [0, 0, 0]}}}, {"t": 5, "state": {}}]}' >back.json
"$vv" animate back.json -o z.mp4 --quiet 2>err.txt && fail "a log going back in time was accepted"
grep -q "back.json: log\[1\]: t: 5 ms goes back in time" err.txt || fail "log back in time: $(cat err.txt)"
# Interrupted: frames 0-3, then the rest by --resume.
"$vv" animate a.json -o part/%03d.png --frames 0-3 --quiet || fail "--frames 0-3"
[ "$(ls part | wc -l)" = 4 ] || fail "--frames 0-3 wrote $(ls part | wc -l) files"
out=$("$vv" animate a.json -o part/%03d.png --resume 2>&1) || fail "--resume: $out"
echo "$out" | grep -q "6 frame(s) of 64x48 at 8 fps, 4 skipped" || fail "--resume said: $out"
cmp -s <(cat full/*.png) <(cat part/*.png) || fail "resumed frames differ from the whole run's"
# Killed part way: every file there is whole, and --resume completes the same frames.
"$vv" animate a.json -o kill/%03d.png --quiet &
pid=$!
for _ in $(seq 200); do
    [ "$(ls kill 2>/dev/null | grep -c 'png$')" -ge 3 ] && break
    sleep 0.05
done
kill -9 "$pid" 2>/dev/null
wait "$pid" 2>/dev/null
n=$(ls kill | grep -c 'png$')
"$vv" animate a.json -o kill/%03d.png --resume --quiet || fail "--resume after kill"
rm -f kill/*.tmp
cmp -s <(cat full/*.png) <(cat kill/*.png) || fail "frames after a kill (at $n) and --resume differ"

# --- bad input ---
expect() { # CODE DESCRIPTION COMMAND...
    local code=$1 what=$2; shift 2
    "$@" >out.txt 2>err.txt
    local rc=$?
    [ "$rc" = "$code" ] || fail "$what: exit $rc, not $code ($(cat err.txt))"
    [ "$(wc -l <err.txt)" = 1 ] || fail "$what: not one line on stderr: $(cat err.txt)"
    [ -z "${3:-}" ] || true
}
sed 's/"steps": 5/"steps": 0/' a.json >zero.json
expect 1 "zero steps" "$vv" animate zero.json -o z.mp4 --quiet
grep -q "zero.json: keyframes\[0\].steps: wants a whole number" err.txt || fail "zero steps: $(cat err.txt)"
sed 's/"easing"/"easeing"/' a.json >unk.json
expect 1 "unknown field" "$vv" animate unk.json -o z.mp4 --quiet
grep -q "keyframes\[1\].easeing: unknown field" err.txt || fail "unknown field: $(cat err.txt)"
[ -e z.mp4 ] && fail "z.mp4 written for a bad file"
expect 2 "odd size" "$vv" animate a.json -o z.mp4 --size 33x32 --quiet
expect 2 "pattern" "$vv" animate a.json -o frames/%d%d.png --quiet
expect 2 "output type" "$vv" animate a.json -o z.gif --quiet
expect 2 "resume a movie" "$vv" animate a.json -o z.mp4 --resume --quiet
sed 's/"p.vv"/"nothere.vv"/' a.json >nost.json
expect 1 "missing scene" "$vv" animate nost.json -o z.mp4 --quiet
[ -e z.mp4 ] && fail "z.mp4 left behind"
echo "animate: ok"
