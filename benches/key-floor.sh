#!/usr/bin/env bash
# benches/key-floor.sh — how far the geomean ratio to the best like-for-like peer (docs/SIZE.md)
# could go if the key data shrank: every corpus file converted with bounded keys (core and
# meshopt, 0.03 / 0.1 / 0.5 %), the report's bytes by kind, and the best peer within the bound
# from docs/size.csv; the geomean with the key bytes (times, rotations, translations, scales)
# scaled by 1, 0.8, 0.6, 0.5, 0.3 and 0 (the floor: the JSON, the inverse bind matrices and the
# headers only).
#
#   benches/key-floor.sh BIN CORPUS_DIR [docs/size.csv]
set -euo pipefail
bin=${1:?usage: benches/key-floor.sh BIN CORPUS_DIR [size.csv]}
corpus=${2:?usage: benches/key-floor.sh BIN CORPUS_DIR [size.csv]}
csv=${3:-docs/size.csv}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for t in 0.03 0.1 0.5; do
  for m in core mo; do
    extra=()
    [ "$m" = mo ] && extra=(--compress meshopt)
    for f in "$corpus"/*/*.bvh; do
      r=$("$bin" convert "$f" -o "$out/o.glb" --keys bounded --tolerance "$t%" "${extra[@]}" --report json 2>/dev/null)
      echo "$t $m ${f#"$corpus"/} $r" >>"$out/rows"
    done
  done
done
python3 - "$out/rows" "$csv" <<'PY'
import csv, json, math, sys
rows, table = sys.argv[1], sys.argv[2]
peer = {}
for r in csv.DictReader(open(table)):
    if r['by'] == 'ours' or r['status'] != 'ok':
        continue
    # gltfpack drops a clip in which nothing moves (SIZE.md does not count those outputs)
    if r['variant'].startswith('gp') and (r['file'].endswith('/rest.bvh') or r['file'].endswith('/standard_skeleton.bvh')):
        continue
    kind = 'mo' if r['variant'] == 'gp-af0-cc' else 'core'
    peer.setdefault(r['file'], []).append((kind, float(r['max_err_pct']), int(r['bytes'])))
res = {}
for line in open(rows):
    t, m, f, rep = line.split(' ', 3)
    d = json.loads(rep)
    k = d['bytes_by_kind']
    keys = k['times'] + k['rotations'] + k['translations'] + k['scales']
    within = [b for kind, e, b in peer.get(f, []) if kind == m and e <= float(t)]
    if within:
        res.setdefault((float(t), m), []).append((d['bytes'], keys, min(within)))
factors = [1, 0.8, 0.6, 0.5, 0.3, 0]
print('bound kind files key-share ' + ' '.join(f'x{x}' for x in factors))
for (t, m), v in sorted(res.items(), key=lambda x: (x[0][1], x[0][0])):
    share = sum(k for _, k, _ in v) / sum(b for b, _, _ in v)
    g = [math.exp(sum(math.log((b - k + x * k) / p) for b, k, p in v) / len(v)) for x in factors]
    print(f'{t}% {m} {len(v)} {share:.0%} ' + ' '.join(f'{x:.3f}' for x in g))
PY
