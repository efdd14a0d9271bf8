#!/usr/bin/env bash
# benches/compare.sh — issue 9's side-by-side speed check: our whole-process conversion against
# three.js's BVHLoader.parse of the same text, in one run on one machine.
#
# usage (from the repository root):
#   benches/compare.sh [--runs N] [--long FRAMES] [--build] [FILE.bvh ...]
#   JOBS=1 benches/compare.sh ...          # cap the threads of our convert/info (see below)
#   BVH2GLTF_BIN=path benches/compare.sh   # time that binary instead of building this tree
#
#   FILE.bvh ...    files to compare (default ../shared/corpus/cmu-cgspeed-via-assimp/01_03.bvh)
#   --runs N        timed runs per measurement after one warm-up run (default 5)
#   --long FRAMES   also a long clip: samples/walk.bvh's motion repeated to FRAMES frames, written
#                   to /dev/shm (never into the repository) and removed at the end
#   --build         also `bvh2gltf build --force --quiet` over a copy of ../shared/corpus in /dev/shm,
#                   --jobs 1 against the default (one worker per core), and `bvh2gltf check` over
#                   the built tree likewise (the setup of docs/BENCHMARKS.md "build over the corpus")
#   --many N        the same over N copies of samples/jump.bvh (an asset build of many small clips;
#                   see docs/BENCHMARKS.md "A build of many inputs")
#
# What is timed, per file (issue 9's timing rules):
#   three.js   BVHLoader.parse of the text already in memory, in Node (benches/three-parse.mjs):
#              best and median of N after one warm-up parse
#   info       whole process `target/release/bvh2gltf info FILE`, start to exit
#   convert    whole process `bvh2gltf convert FILE -o <tmpfs>/out.glb` with the default keys
#              (the error report is part of every conversion)
#   bounded    the same with `--keys bounded --tolerance 0.1%`
#   Each of ours is the wall time from start to exit (bash's $EPOCHREALTIME around the command),
#   best and median of N after one warm-up run. Output goes to a fresh folder in /dev/shm, so no
#   disk flush is counted. Peak RSS comes from one more run of each conversion under
#   `/usr/bin/time -f %M` (KiB; printed as MB = 10^6 bytes, like the file sizes).
#
# JOBS=N caps the threads of our process (issue 9: "--jobs N caps every thread the process
# uses"): `convert` gets --jobs N when the binary has that option (since 00bf4a6; the script
# checks `bvh2gltf convert --help`), and RAYON_NUM_THREADS=N is set for convert and info either
# way (`info` has no --jobs; every worker thread comes from rayon's global pool, which that
# variable sizes). JOBS does not apply to --build, which always compares --jobs 1 with the default
# (one worker per core).
#
# Targets (issue 9): three.js parse / ours convert >= 10x (floor), 20x (aim) on 01_03;
# bounded / default <= 4x; build and check on 2 cores >= 1.8x faster than --jobs 1.
# The ratios use the best times. The script reports them; it does not fail on them: it exits
# non-zero only when a tool is missing or a run fails.
set -euo pipefail
export LC_ALL=C   # a '.' in $EPOCHREALTIME and in awk's numbers

die() { echo "compare.sh: $*" >&2; exit 1; }

runs=5
long=""
build=0
many=""
files=()
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) [ $# -ge 2 ] || die "--runs needs a value"; runs=$2; shift 2 ;;
    --long) [ $# -ge 2 ] || die "--long needs a frame count"; long=$2; shift 2 ;;
    --build) build=1; shift ;;
    --many) [ $# -ge 2 ] || die "--many needs a count"; many=$2; shift 2 ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) files+=("$1"); shift ;;
  esac
done
[[ $runs =~ ^[1-9][0-9]*$ ]] || die "--runs must be a positive integer, not '$runs'"
[ -z "$long" ] || [[ $long =~ ^[1-9][0-9]*$ ]] || die "--long must be a positive frame count, not '$long'"
[ -z "$many" ] || [[ $many =~ ^[1-9][0-9]*$ ]] || die "--many must be a positive count, not '$many'"
[ -z "${JOBS:-}" ] || [[ $JOBS =~ ^[1-9][0-9]*$ ]] || die "JOBS must be a positive integer, not '$JOBS'"

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
corpus=$root/../shared/corpus
[ ${#files[@]} -gt 0 ] || files=("$corpus/cmu-cgspeed-via-assimp/01_03.bvh")
for i in "${!files[@]}"; do
  [ -f "${files[$i]}" ] || die "no such file: ${files[$i]}"
  files[i]=$(realpath "${files[$i]}")
done
if [ "$build" = 1 ]; then [ -d "$corpus" ] || die "--build needs $corpus"; fi

for tool in cargo node git awk realpath /usr/bin/time; do
  command -v "$tool" >/dev/null || die "missing tool: $tool"
done
{ [ -d /dev/shm ] && [ -w /dev/shm ]; } || die "/dev/shm (a tmpfs) is needed for the outputs"

cd "$root"
shm=$(mktemp -d /dev/shm/bvh2gltf-bench.XXXXXX)
build_dirs=()
cleanup() { rm -rf "$shm"; [ ${#build_dirs[@]} -eq 0 ] || rm -rf "${build_dirs[@]}"; }
trap cleanup EXIT

if [ -n "${BVH2GLTF_BIN:-}" ]; then
  bin=$BVH2GLTF_BIN # an earlier build, for a before/after table
  [ -x "$bin" ] || die "BVH2GLTF_BIN=$bin is not an executable"
else
  echo "building the release binary (cargo build --release) ..." >&2
  cargo build --release --quiet || die "cargo build --release failed"
  bin=$root/target/release/bvh2gltf
fi
[ -x "$bin" ] || die "no binary at $bin"
# the three.js side must work before anything is timed
node "$root/benches/three-parse.mjs" --help >/dev/null || die "node cannot run benches/three-parse.mjs"

jobs_arg=()
jobs_how="default (one per core)"
if [ -n "${JOBS:-}" ]; then
  export RAYON_NUM_THREADS=$JOBS
  if "$bin" convert --help | grep -q -- '--jobs'; then
    jobs_arg=(--jobs "$JOBS")
    jobs_how="JOBS=$JOBS (convert --jobs $JOBS; RAYON_NUM_THREADS=$JOBS for convert and info; not for --build)"
  else
    jobs_how="JOBS=$JOBS (RAYON_NUM_THREADS=$JOBS for convert and info: this convert has no --jobs; not for --build)"
  fi
fi

# ---------------------------------------------------------------- helpers
# stats MS... -> "best median" (ms, 1 decimal)
stats() {
  printf '%s\n' "$@" | sort -g | awk '{ v[NR] = $1 }
    END { m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2;
          printf "%.1f %.1f\n", v[1], m }'
}

# run_once CMD... : runs CMD with its output in $shm/last.log; on failure says so on stderr (with
# the end of its output) and returns 1.
run_once() {
  if ! "$@" >"$shm/last.log" 2>&1; then
    echo "compare.sh: failed: $*" >&2
    tail -n 20 "$shm/last.log" >&2
    return 1
  fi
}

# timed CMD... -> "best median" of $runs wall times in ms, after one warm-up run; returns 1 at the
# first failed run.
timed() {
  local t0 t1 r times=()
  run_once "$@" || return 1
  for ((r = 0; r < runs; r++)); do
    t0=$EPOCHREALTIME
    run_once "$@" || return 1
    t1=$EPOCHREALTIME
    times+=("$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", (b - a) * 1000 }')")
  done
  stats "${times[@]}"
}

# peak_rss CMD... -> peak resident set of one run, in MB (10^6 bytes).
peak_rss() {
  run_once /usr/bin/time -f %M -o "$shm/rss" "$@" || return 1
  awk '{ printf "%.1f", $1 * 1024 / 1e6 }' "$shm/rss"
}

# div A B -> A / B with one decimal, or "-" when either is not a number (a failed run)
div() {
  awk -v a="$1" -v b="$2" 'BEGIN {
    num = "^[0-9]+([.][0-9]*)?$"
    if (a ~ num && b ~ num && b > 0) printf "%.1fx", a / b; else print "-" }'
}

loadavg() { cut -d' ' -f1-3 /proc/loadavg; }

# ---------------------------------------------------------------- machine
load_start=$(loadavg)
cpu=$(awk -F': ' '/^model name/ { print $2; exit }' /proc/cpuinfo)
commit=$(git rev-parse --short HEAD)
dirty=$(git status --porcelain --untracked-files=no | wc -l)
if [ "$dirty" -eq 0 ]; then tree="clean"; else tree="dirty ($dirty tracked files changed)"; fi
three_version="?"

if [ -n "$long" ]; then
  clip=$shm/walk-x$long.bvh
  awk -v n="$long" '
    motion == 0 { print; if ($1 == "MOTION") motion = 1; next }
    motion == 1 && /^[[:space:]]*Frames:/ { next }
    motion == 1 && /^[[:space:]]*Frame Time:/ { ft = $0; motion = 2; next }
    motion == 2 && NF > 0 { line[k++] = $0 }
    END {
      if (k == 0) exit 1
      print "Frames: " n; print ft
      for (i = 0; i < n; i++) print line[i % k]
    }' "$root/samples/walk.bvh" >"$clip" || die "could not generate the long clip"
  files+=("$clip")
fi

# ---------------------------------------------------------------- files
rows=()
failed=0
for f in "${files[@]}"; do
  name=$(realpath --relative-to="$root" "$f")
  if [[ $f == "$shm"/* ]]; then name="walk.bvh x $long frames (/dev/shm)"; fi
  echo "timing $name ..." >&2
  size=$(awk -v b="$(stat -c %s "$f")" 'BEGIN { printf "%.2f", b / 1e6 }')
  if three_line=$(node "$root/benches/three-parse.mjs" "$f" --runs "$runs"); then
    three_best=$(sed -n 's/.*best_ms=\([0-9.]*\).*/\1/p' <<<"$three_line")
    three_med=$(sed -n 's/.*median_ms=\([0-9.]*\).*/\1/p' <<<"$three_line")
    three_version=$(sed -n 's/.*three=\([0-9.]*\).*/\1/p' <<<"$three_line")
  else
    echo "compare.sh: failed: three.js BVHLoader.parse of $f" >&2
    three_best=FAILED three_med=-; failed=1
  fi
  out=$shm/out.glb
  bounded=(--keys bounded --tolerance 0.1% "${jobs_arg[@]}")
  if res=$(timed "$bin" info "$f"); then read -r info_best info_med <<<"$res"
  else info_best=FAILED info_med=-; failed=1; fi
  if res=$(timed "$bin" convert "$f" -o "$out" "${jobs_arg[@]}"); then read -r conv_best conv_med <<<"$res"
  else conv_best=FAILED conv_med=-; failed=1; fi
  if res=$(timed "$bin" convert "$f" -o "$out" "${bounded[@]}"); then read -r bnd_best bnd_med <<<"$res"
  else bnd_best=FAILED bnd_med=-; failed=1; fi
  rss_def=- rss_bnd=-
  if [ "$conv_best" != FAILED ]; then rss_def=$(peak_rss "$bin" convert "$f" -o "$out" "${jobs_arg[@]}") || { rss_def=FAILED; failed=1; }; fi
  if [ "$bnd_best" != FAILED ]; then rss_bnd=$(peak_rss "$bin" convert "$f" -o "$out" "${bounded[@]}") || { rss_bnd=FAILED; failed=1; }; fi
  rows+=("$(printf '%s|%s|%s / %s|%s / %s|%s / %s|%s|%s / %s|%s|%s|%s' \
    "$name" "$size" "$three_best" "$three_med" "$info_best" "$info_med" \
    "$conv_best" "$conv_med" "$(div "$three_best" "$conv_best")" \
    "$bnd_best" "$bnd_med" "$(div "$bnd_best" "$conv_best")" "$rss_def" "$rss_bnd")")
done

# ---------------------------------------------------------------- build / check
# build_timing DIR WHAT: `build --force` and `check` over DIR/in (with its pipeline.toml), --jobs 1
# and the default alternated; prints two '|' rows (build, check) labelled WHAT.
build_timing() {
  (
    cd "$1"
    unset RAYON_NUM_THREADS   # JOBS does not apply here: --jobs 1 against the default, always
    run_once "$bin" build --quiet || exit 1   # warm the page cache, write the manifest
    # alternate the two settings so a change of load hits both alike
    one=() two=() c1=() c2=()
    for ((r = 0; r < runs; r++)); do
      for jobs in "--jobs 1" ""; do
        # shellcheck disable=SC2086 # $jobs is empty or two words, on purpose
        {
          t0=$EPOCHREALTIME; run_once "$bin" build --force --quiet $jobs || exit 1; t1=$EPOCHREALTIME
          ms=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", (b - a) * 1000 }')
          t0=$EPOCHREALTIME; run_once "$bin" check --quiet $jobs || exit 1; t1=$EPOCHREALTIME
          cms=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", (b - a) * 1000 }')
        }
        if [ -n "$jobs" ]; then one+=("$ms"); c1+=("$cms"); else two+=("$ms"); c2+=("$cms"); fi
      done
    done
    read -r b1 m1 < <(stats "${one[@]}")
    read -r b2 m2 < <(stats "${two[@]}")
    read -r cb1 cm1 < <(stats "${c1[@]}")
    read -r cb2 cm2 < <(stats "${c2[@]}")
    printf 'build --force --quiet, %s|%s / %s|%s / %s|%s|%s\n' "$2" "$b1" "$m1" "$b2" "$m2" \
      "$(div "$m1" "$m2")" "$(div "$b1" "$b2")"
    printf 'check --quiet, %s|%s / %s|%s / %s|%s|%s\n' "$2" "$cb1" "$cm1" "$cb2" "$cm2" \
      "$(div "$cm1" "$cm2")" "$(div "$cb1" "$cb2")"
  )
}

# new_build_dir -> a fresh folder in /dev/shm with in/ and the pipeline.toml of "build over the
# corpus" (on a tmpfs, as the conversions above: each output's flush to disk is not counted)
new_build_dir() {
  local d
  d=$(mktemp -d /dev/shm/bvh2gltf-build.XXXXXX)
  mkdir -p "$d/in"
  printf '[input]\nroots = ["in"]\n\n[output]\nroot = "out"\n' >"$d/pipeline.toml"
  echo "$d"
}

build_rows=()
default_jobs=$(nproc)
if [ "$build" = 1 ]; then
  echo "timing build and check over a copy of ../shared/corpus ..." >&2
  d=$(new_build_dir); build_dirs+=("$d")
  (cd "$corpus" && find . -name '*.bvh' -exec cp --parents {} "$d/in/" \;)
  ninputs=$(find "$d/in" -name '*.bvh' | wc -l)
  build_timing "$d" "$ninputs corpus files" >>"$shm/build.rows" || die "build/check timing failed"
fi
if [ -n "$many" ]; then
  echo "timing build and check over $many copies of samples/jump.bvh ..." >&2
  d=$(new_build_dir); build_dirs+=("$d")
  for ((k = 1; k <= many; k++)); do cp "$root/samples/jump.bvh" "$d/in/c$k.bvh"; done
  build_timing "$d" "$many copies of samples/jump.bvh" >>"$shm/build.rows" || die "build/check timing failed"
fi
[ ! -f "$shm/build.rows" ] || mapfile -t build_rows <"$shm/build.rows"
load_end=$(loadavg)

# ---------------------------------------------------------------- report
# table RULE: '|'-separated lines on stdin as aligned columns (first left, the others right);
# RULE=1 draws a line of dashes under the header.
table() {
  awk -F'|' -v rule="$1" '
    { for (i = 1; i <= NF; i++) { cell[NR, i] = $i; if (length($i) > w[i]) w[i] = length($i) } n = NF }
    END {
      for (r = 1; r <= NR; r++) {
        line = ""
        for (i = 1; i <= n; i++) line = line sprintf(i == 1 ? "%-*s" : "  %*s", w[i], cell[r, i])
        print line
        if (r == 1 && rule) { s = ""; for (i = 1; i <= n; i++) { d = sprintf("%*s", w[i], ""); gsub(/ /, "-", d); s = s (i == 1 ? "" : "  ") d } print s }
      }
    }'
}
echo
echo "bvh2gltf compare (issue 9) — $(date -u '+%Y-%m-%d %H:%M UTC')"
echo "machine: nproc $(nproc), $cpu; load average at start $load_start, at end $load_end"
echo "tree:    $commit, $tree; $(rustc --version 2>/dev/null || echo 'rustc ?'); node $(node --version | tr -d v), three $three_version"
echo "threads: $jobs_how"
echo "runs:    best / median of $runs after one warm-up; ours = whole process, start to exit, output in /dev/shm"
echo
{
  echo "file|size MB|three.js parse ms|ours info ms|ours convert ms|three/convert|bounded 0.1% ms|bounded/default|peak RSS MB default|peak RSS MB bounded"
  printf '%s\n' "${rows[@]}"
} | table 1
echo
echo "targets: three/convert >= 10x floor, 20x aim (01_03); bounded/default <= 4x; ratios of best times"
if [ ${#build_rows[@]} -gt 0 ]; then
  echo
  {
    echo "command, inputs|--jobs 1 ms best / median|default ($default_jobs) ms best / median|speed-up (medians)|speed-up (best)"
    printf '%s\n' "${build_rows[@]}"
  } | table 0
  echo
  echo "target: build (and check) >= 1.8x faster with one worker per core (2) than with --jobs 1"
fi
if [ "$failed" = 1 ]; then
  echo
  echo "compare.sh: some runs failed (FAILED in the table; their output is above, on stderr)" >&2
  exit 1
fi
