#!/usr/bin/env bash
# benches/memory.sh — issue 9's memory probe: peak RSS of a default conversion of a generated
# clip of about SIZE_MB megabytes, against the clip's numeric data.
#
# usage (from the repository root):
#   benches/memory.sh [--sample FILE.bvh] SIZE_MB
#   benches/memory.sh 50          # quick
#   benches/memory.sh 200
#   benches/memory.sh 1000        # the issue's 1 GB clip: needs about 1 GB free in /dev/shm for the
#                                 # input (plus the output) and the RAM of the conversion itself;
#                                 # run it only on a machine nobody else is using
#   BVH2GLTF_BIN=path benches/memory.sh 50   # measure that binary instead of building this tree
#   JOBS=1 benches/memory.sh 200  # one thread (convert --jobs 1 when the binary has it, and
#                                 # RAYON_NUM_THREADS=1)
#
# The clip is the sample's (default samples/walk.bvh) hierarchy with its motion lines repeated
# until the text reaches SIZE_MB x 10^6 bytes; it is written to /dev/shm, never into the
# repository, converted with the default settings (`bvh2gltf convert CLIP -o /dev/shm/...glb`),
# and both files are removed at the end.
#
# Prints the clip (bytes, frames x channels), the numeric data (frames x channels x 4 bytes: one
# f32 per channel value per frame, issue 9's definition), the wall time (start to exit), the peak
# RSS (`/usr/bin/time -v`, "Maximum resident set size") and the ratio peak RSS / numeric data
# (issue 9's target on the 1 GB clip: <= 3). MB = 10^6 bytes. Exits non-zero when a tool is
# missing or the conversion fails, never on the ratio.
set -euo pipefail
export LC_ALL=C

die() { echo "memory.sh: $*" >&2; exit 1; }

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
sample=$root/samples/walk.bvh
size=""
while [ $# -gt 0 ]; do
  case "$1" in
    --sample) [ $# -ge 2 ] || die "--sample needs a file"; sample=$(realpath "$2"); shift 2 ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) [ -z "$size" ] || die "one SIZE_MB only"; size=$1; shift ;;
  esac
done
[ -n "$size" ] || die "usage: benches/memory.sh [--sample FILE.bvh] SIZE_MB"
[[ $size =~ ^[1-9][0-9]*$ ]] || die "SIZE_MB must be a positive whole number of megabytes, not '$size'"
[ -f "$sample" ] || die "no such sample: $sample"
[ -z "${JOBS:-}" ] || [[ $JOBS =~ ^[1-9][0-9]*$ ]] || die "JOBS must be a positive integer, not '$JOBS'"
for tool in cargo awk /usr/bin/time; do
  command -v "$tool" >/dev/null || die "missing tool: $tool"
done
{ [ -d /dev/shm ] && [ -w /dev/shm ]; } || die "/dev/shm (a tmpfs) is needed"
avail=$(df -Pk /dev/shm | awk 'NR == 2 { print $4 }')
[ "$avail" -gt $((size * 1000 * 2)) ] || die "/dev/shm has only $((avail / 1000)) MB free; ${size} MB of input and its output need about twice that"

cd "$root"
if [ -n "${BVH2GLTF_BIN:-}" ]; then
  bin=$BVH2GLTF_BIN
  [ -x "$bin" ] || die "BVH2GLTF_BIN=$bin is not an executable"
else
  echo "building the release binary (cargo build --release) ..." >&2
  cargo build --release --quiet || die "cargo build --release failed"
  bin=$root/target/release/bvh2gltf
fi
jobs_arg=()
if [ -n "${JOBS:-}" ]; then
  export RAYON_NUM_THREADS=$JOBS
  if "$bin" convert --help | grep -q -- '--jobs'; then jobs_arg=(--jobs "$JOBS"); fi
fi

work=$(mktemp -d /dev/shm/bvh2gltf-memory.XXXXXX)
trap 'rm -rf "$work"' EXIT
clip=$work/clip-${size}MB.bvh

# Generate: header as in the sample, then its motion lines cycled to about SIZE_MB x 10^6 bytes.
# Prints "frames channels" on stdout (the clip goes to $clip).
echo "generating about $size MB from ${sample#"$root/"} ..." >&2
dims=$(awk -v target="$((size * 1000000))" -v out="$clip" '
  motion == 0 {
    head = head $0 "\n"
    if ($1 == "CHANNELS") channels += $2
    if ($1 == "MOTION") motion = 1
    next
  }
  motion == 1 && /^[[:space:]]*Frames:/ { next }
  motion == 1 && /^[[:space:]]*Frame Time:/ { ft = $0; motion = 2; next }
  motion == 2 && NF > 0 { sub(/\r$/, ""); line[k++] = $0; bytes += length($0) + 1 }
  END {
    if (k == 0 || channels == 0) { print "0 0"; exit 1 }
    hdr = length(head) + length(ft) + 1 + 20
    n = int((target - hdr) / (bytes / k)); if (n < 1) n = 1
    printf "%s", head > out
    print "Frames: " n > out
    print ft > out
    for (i = 0; i < n; i++) print line[i % k] > out
    close(out)
    print n, channels
  }' "$sample") || die "could not generate the clip from $sample"
read -r frames channels <<<"$dims"
[ "${frames:-0}" -gt 0 ] || die "could not generate the clip from $sample"
text_bytes=$(stat -c %s "$clip")

echo "converting ..." >&2
t0=$EPOCHREALTIME
if ! /usr/bin/time -v -o "$work/time.txt" "$bin" convert "$clip" -o "$work/out.glb" "${jobs_arg[@]}" 2>"$work/convert.log"; then
  cat "$work/convert.log" >&2
  die "the conversion failed"
fi
t1=$EPOCHREALTIME
rss_kb=$(awk -F': ' '/Maximum resident set size/ { print $2 }' "$work/time.txt")
out_bytes=$(stat -c %s "$work/out.glb")
commit=$(git rev-parse --short HEAD 2>/dev/null || echo '?')
if [ -n "$(git status --porcelain --untracked-files=no 2>/dev/null)" ]; then commit="$commit (dirty)"; fi

awk -v tb="$text_bytes" -v f="$frames" -v c="$channels" -v rss="$rss_kb" -v t0="$t0" -v t1="$t1" \
    -v ob="$out_bytes" -v sample="${sample#"$root/"}" -v jobs="${JOBS:-default (one per core)}" \
    -v load="$(cut -d' ' -f1-3 /proc/loadavg)" -v commit="$commit" -v nproc="$(nproc)" '
  BEGIN {
    num = f * c * 4; r = rss * 1024
    printf "clip:         %.1f MB of text (%s motion repeated), %d frames x %d channels\n", tb / 1e6, sample, f, c
    printf "numeric data: %.1f MB (frames x channels x 4 bytes)\n", num / 1e6
    printf "convert:      %.2f s wall (whole process, default keys, output %.1f MB in /dev/shm)\n", t1 - t0, ob / 1e6
    printf "peak RSS:     %.1f MB\n", r / 1e6
    printf "ratio:        peak RSS / numeric data = %.2f (target <= 3); peak RSS / text = %.2f\n", r / num, r / tb
    printf "machine:      nproc %s, load average %s; threads %s; tree %s\n", nproc, load, jobs, commit
  }'
echo "report: $(tail -n 1 "$work/convert.log")"
