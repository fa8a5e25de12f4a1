#!/usr/bin/env bash
# Reading in columns of bricks (ingest --tile, or a --memory below what whole slices need):
# every record of every channel and level, the node index and the histograms equal a
# whole-slice ingest's, for odd grids, brick and apron sizes, gradients, two label channels,
# a mapped float scan in big-endian order and a gzip input (copied to a scratch file that is
# gone afterwards); a budget below the whole-slice need picks bands across the width and peak RSS stays
# within it; an ingest killed while reading squares or bands resumes to the same store; a resume
# with other columns is refused. Under a sanitizer (VV_SANITIZED set) a subset that takes
# every path once. Usage: columns.sh VOLVAULT CMP_STORES
set -u
vv=$1
cmp_stores=$2
dir=$(mktemp -d "${TMPDIR:-/tmp}/vvcol-XXXXXX")
trap 'rm -rf "$dir"' EXIT
cd "$dir" || exit 1
pass=0
fails=0
ok() { echo "ok   $*"; pass=$((pass + 1)); }
fail() { echo "FAIL $*"; fails=$((fails + 1)); }
same() { # NAME A B
    if "$cmp_stores" "$2" "$3" >cmp.log 2>&1; then ok "$1: $(tail -1 cmp.log)"; else fail "$1: $(head -3 cmp.log)"; fi
}

"$vv" phantom --size 300,257,130 -o p --quiet >/dev/null || { echo "FAIL phantom"; exit 1; }
in=(p.nhdr --labels p-labels.nhdr --labels2 p-labels.nhdr --quiet)
layouts=("--brick 32 --apron 1 --gradients" "--brick 16 --apron 2" "--brick 8 --apron 4"
    "--brick 16 --apron 3 --gradients" "--brick 32 --apron 0")
kills=("30 --tile 4" "70 --tile 4" "45 --memory 150M" "85 --memory 150M")
if [ -n "${VV_SANITIZED:-}" ]; then
    # Under the sanitizers (ten times slower) every path once: squares and bands, gradients,
    # a deep apron, a kill in each reading; the plain build runs the whole matrix.
    layouts=("--brick 32 --apron 1 --gradients" "--brick 8 --apron 4")
    kills=("30 --tile 4" "85 --memory 150M")
fi
for layout in "${layouts[@]}"; do
    # shellcheck disable=SC2086
    "$vv" ingest "${in[@]}" $layout -o ref.vv --force >/dev/null || { fail "$layout: whole slices"; continue; }
    tiles="2 8"
    [ "$layout" = "--brick 32 --apron 1 --gradients" ] && tiles="2 4 8"
    [ -n "${VV_SANITIZED:-}" ] && [ "$layout" = "--brick 32 --apron 1 --gradients" ] && tiles="2 4"
    for t in $tiles; do
        # shellcheck disable=SC2086
        out=$("$vv" ingest "${in[@]}" $layout --tile "$t" -o t.vv --force) || { fail "$layout --tile $t"; continue; }
        case "$out" in *"read in columns of ${t}x${t} bricks"*) ;;
            *) fail "$layout --tile $t: no columns line in: $out" ;; esac
        same "$layout --tile $t" ref.vv t.vv
    done
done

# A float scan in big-endian order (mapped to u16 from its range: the range pass reads the
# file in pieces) and gzip labels, which cannot be read at an offset.
/usr/bin/python3 - <<'EOF' || fail "making the float and gzip inputs"
import gzip, numpy as np
a = np.fromfile('p.raw', dtype='<u2').astype('>f4') * 0.5 - 100
a.tofile('pf.raw')
with gzip.open('pl.raw.gz', 'wb', compresslevel=1) as f:
    f.write(open('p-labels.raw', 'rb').read())
EOF
sed -e 's/encoding: raw/encoding: gzip/' -e 's/data file: .*/data file: pl.raw.gz/' p-labels.nhdr >plz.nhdr
f=(pf.raw --dims 300,257,130 --type f32be --labels plz.nhdr --quiet)
"$vv" ingest "${f[@]}" -o ref.vv --force >/dev/null || fail "float + gzip: whole slices"
out=$("$vv" ingest "${f[@]}" --tile 4 -o t.vv --force) || fail "float + gzip: --tile 4"
case "$out" in *"9.56 MiB of input copied to a scratch file first"*) ok "gzip labels copied to a scratch file (said)" ;;
    *) fail "no scratch copy said: $out" ;; esac
same "float big-endian scan + gzip labels, --tile 4" ref.vv t.vv
left=$(cd t.vv && ls | grep -v -E '^(bricks\.db|meta\.db|log\.[0-9]+)$')
[ -z "$left" ] && ok "no scratch file left in the store" || fail "left in the store: $left"

# The budget decides: wide slices, few of them.
"$vv" phantom --size 1024,1024,48 -o w --quiet >/dev/null || fail "wide phantom"
win=(w.nhdr --labels w-labels.nhdr --threads 2 --quiet)
"$vv" ingest "${win[@]}" -o wref.vv >/dev/null || fail "wide: whole slices"
msg=$("$vv" ingest "${win[@]}" --memory 50M -o x.vv 2>&1 >/dev/null)
case "$msg" in *"needs at least"*"of --memory (given 50.00 MiB)"*) ok "50M refused: $msg" ;;
    *) fail "50M: $msg" ;; esac
out=$("$vv" ingest "${win[@]}" --memory 150M -o w.vv) || fail "wide: --memory 150M"
echo "$out"
case "$out" in *"read in columns of 32x"*) ok "--memory 150M reads bands across the width" ;; *) fail "150M did not read bands: $out" ;; esac
rss=$(echo "$out" | sed -n 's/.*peak RSS \([0-9.]*\) MiB.*/\1/p')
if [ -n "${VV_SANITIZED:-}" ]; then echo "     (peak RSS $rss MiB not checked: a sanitizer's shadow memory counts in it)"
elif [ -n "$rss" ] && awk "BEGIN { exit !($rss <= 150) }"; then ok "peak RSS $rss MiB within --memory 150M"
else fail "peak RSS '$rss' MiB over --memory 150M"; fi
same "wide grid by budget" wref.vv w.vv

# Killed while reading columns (squares, then bands), then resumed.
t0=$(date +%s.%N)
"$vv" ingest "${win[@]}" --tile 4 -o k0.vv >/dev/null || fail "--tile 4"
full=$(echo "$(date +%s.%N) - $t0" | bc -l)
skipped_any=0
for run in "${kills[@]}"; do
    frac=${run%% *}
    read -r -a how <<<"${run#* }"
    rm -rf k.vv k.vv.partial
    "$vv" ingest "${win[@]}" "${how[@]}" -o k.vv >/dev/null 2>&1 &
    pid=$!
    sleep "$(echo "$full * $frac / 100" | bc -l)"
    kill -9 "$pid" 2>/dev/null
    wait "$pid" 2>/dev/null
    if [ -d k.vv.partial ]; then
        msg=$("$vv" ingest "${win[@]}" --tile 8 -o k.vv --resume 2>&1 >/dev/null)
        case "$msg" in *"'tile' differs"*) ;; *) fail "resume with --tile 8: $msg" ;; esac
        out=$("$vv" ingest "${win[@]}" "${how[@]}" -o k.vv --resume) || { fail "resume at $frac %"; continue; }
        n=$(echo "$out" | sed -n 's/^resumed: \([0-9]*\) bricks.*/\1/p')
        [ "${n:-0}" -gt 0 ] && skipped_any=1
        same "${how[*]}, killed at $frac % (${n:-0} bricks kept), resumed" wref.vv k.vv
    else
        echo "     (the ingest ended before the kill at $frac %)"
    fi
done
[ "$skipped_any" = 1 ] && ok "a resume kept committed column bricks" || fail "no resume kept any brick"

msg=$("$vv" ingest "${win[@]}" --tile 3 -o bad.vv 2>&1 >/dev/null)
rc=$?
case "$msg" in *"--tile wants a power of two"*) [ $rc -ne 0 ] && ok "--tile 3 refused: $msg" || fail "--tile 3: exit 0" ;;
    *) fail "--tile 3: $msg" ;; esac
[ ! -e bad.vv ] && [ ! -e bad.vv.partial ] && ok "nothing left by the refused --tile" || fail "--tile 3 left files"

echo "$pass passed, $fails failed"
[ "$fails" = 0 ]
