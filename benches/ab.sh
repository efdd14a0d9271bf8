#!/usr/bin/env bash
# benches/ab.sh — before/after on a noisy machine: several binaries timed in turn, run by run, on
# one file, with the default keys and with `--keys bounded` (0.1 %), so that a slow spell of the
# machine falls on every binary alike.
#
#   benches/ab.sh [--runs N] FILE.bvh BIN [BIN ...]
#
# Prints per binary and mode the best and the median whole-process wall time (output in /dev/shm),
# the bounded/default ratio of the best times, and the bounded conversion's CPU time (user +
# system, all threads: it moves less with the machine's other load than the wall time). A binary
# may be a wrapper script adding flags (e.g. `--effort fast`).
set -euo pipefail
runs=15
if [ "${1:-}" = --runs ]; then runs=$2; shift 2; fi
file=${1:?usage: benches/ab.sh [--runs N] FILE.bvh BIN [BIN ...]}
shift
[ $# -ge 1 ] || { echo "benches/ab.sh: name at least one binary" >&2; exit 2; }
out=$(mktemp -d /dev/shm/bvh2gltf-ab.XXXXXX)
trap 'rm -rf "$out"' EXIT
ms() { # wall and CPU (user + system, bash's `time`) ms of one run of "$@"
  local t s=$EPOCHREALTIME
  if ! t=$( { TIMEFORMAT='%3U %3S'; time "$@" >/dev/null 2>&1; } 2>&1 ); then
    echo "benches/ab.sh: failed: $*" >&2
    exit 1
  fi
  local e=$EPOCHREALTIME
  awk -v s="$s" -v e="$e" -v t="$t" \
    'BEGIN { split(t, x, " "); printf "%.1f %.1f\n", (e - s) * 1000, (x[1] + x[2]) * 1000 }'
}
for k in $(seq "$runs"); do
  for i in $(seq $#); do
    b=${!i}
    ms "$b" convert "$file" -o "$out/d.glb" >>"$out/$i.default"
    ms "$b" convert "$file" --keys bounded --tolerance 0.1% -o "$out/b.glb" >>"$out/$i.bounded"
  done
done
echo "file: $file; $runs runs, binaries in turn; load average now $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%-40s %22s %22s %16s %22s\n' binary "default best / median" "bounded best / median" \
  bounded/default "bounded CPU min / med"
for i in $(seq $#); do
  # best and median of column $2 of file $1
  stat() { cut -d' ' -f"$2" "$1" | sort -n | awk '{a[NR]=$1} END {printf "%.1f %.1f", a[1], a[int((NR+1)/2)]}'; }
  read -r db dm <<<"$(stat "$out/$i.default" 1)"
  read -r bb bm <<<"$(stat "$out/$i.bounded" 1)"
  read -r cb cm <<<"$(stat "$out/$i.bounded" 2)"
  printf '%-40s %22s %22s %15.1fx %22s\n' "${!i}" "$db / $dm" "$bb / $bm" \
    "$(awk -v a="$bb" -v b="$db" 'BEGIN { print a / b }')" "$cb / $cm"
done
