#!/usr/bin/env bash
# Two binaries, each file converted by both in turn (the same host spell) with bounded keys and
# --compress meshopt: per file the bytes and the report's seconds of each, and whether the two
# outputs are byte-identical. Sum the columns for the corpus totals of docs/BENCHMARKS.md.
# COMPRESS=none compares core files instead; FLAGS adds options to both (e.g. FLAGS="--effort fast").
#   benches/meshopt-ab.sh OLD_BIN NEW_BIN TOLERANCE FILES...
#   e.g. benches/meshopt-ab.sh /tmp/old target/release/bvh2gltf 0.1% ../shared/corpus/*/*.bvh
set -euo pipefail
[ $# -ge 4 ] || { sed -n 2,6p "$0" >&2; exit 2; }
old=$1 new=$2 tol=$3
shift 3
tmp=$(mktemp -d /dev/shm/meshopt-ab.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
one() {
  # shellcheck disable=SC2086
  "$1" convert "$3" -o "$2" --keys bounded --tolerance "$tol" --compress "${COMPRESS:-meshopt}" ${FLAGS:-} --report json 2>/dev/null |
    python3 -c "import json,sys; r=json.load(sys.stdin); print(r['bytes'], '%.3f' % r['seconds'])"
}
echo "file old_bytes old_seconds new_bytes new_seconds"
for f in "$@"; do
  a=$(one "$old" "$tmp/a.glb" "$f")
  b=$(one "$new" "$tmp/b.glb" "$f")
  if cmp -s "$tmp/a.glb" "$tmp/b.glb"; then same=same; else same=differ; fi
  echo "$(basename "$f") $a $b $same"
done
