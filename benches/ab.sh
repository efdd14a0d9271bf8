#!/usr/bin/env bash
# benches/ab.sh — before/after on a noisy machine: several binaries timed in turn, run by run, on
# one file, with the default keys and with `--keys bounded` (0.1 %), so that a slow spell of the
# machine falls on every binary alike.
#
#   benches/ab.sh [--runs N] FILE.bvh BIN [BIN ...]
#
# Prints per binary and mode the best and the median whole-process wall time (output in /dev/shm)
# and the bounded/default ratio of the best times.
set -euo pipefail
runs=15
if [ "${1:-}" = --runs ]; then runs=$2; shift 2; fi
file=${1:?usage: benches/ab.sh [--runs N] FILE.bvh BIN [BIN ...]}
shift
[ $# -ge 1 ] || { echo "benches/ab.sh: name at least one binary" >&2; exit 2; }
out=$(mktemp -d /dev/shm/bvh2gltf-ab.XXXXXX)
trap 'rm -rf "$out"' EXIT
ms() { # wall ms of one run of "$@"
  local s=$EPOCHREALTIME
  "$@" >/dev/null 2>&1 || { echo "benches/ab.sh: failed: $*" >&2; exit 1; }
  local e=$EPOCHREALTIME
  awk -v s="$s" -v e="$e" 'BEGIN { printf "%.1f\n", (e - s) * 1000 }'
}
for k in $(seq "$runs"); do
  for i in $(seq $#); do
    b=${!i}
    ms "$b" convert "$file" -o "$out/d.glb" >>"$out/$i.default"
    ms "$b" convert "$file" --keys bounded --tolerance 0.1% -o "$out/b.glb" >>"$out/$i.bounded"
  done
done
echo "file: $file; $runs runs, binaries in turn; load average now $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%-40s %22s %22s %16s\n' binary "default best / median" "bounded best / median" bounded/default
for i in $(seq $#); do
  stat() { sort -n "$1" | awk '{a[NR]=$1} END {printf "%.1f %.1f", a[1], a[int((NR+1)/2)]}'; }
  read -r db dm <<<"$(stat "$out/$i.default")"
  read -r bb bm <<<"$(stat "$out/$i.bounded")"
  printf '%-40s %22s %22s %15.1fx\n' "${!i}" "$db / $dm" "$bb / $bm" "$(awk -v a="$bb" -v b="$db" 'BEGIN { print a / b }')"
done
