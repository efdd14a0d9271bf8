#!/usr/bin/env bash
# The IK-target tables of docs/FEATURES.md: bounded keys without and with --ik-targets.
#   bash docs/ik-table.sh            the gait clips at 0.1 % and 0.5 %
#   bash docs/ik-table.sh all 0.1%   every corpus file at one tolerance
# Run from the project root after `cargo build --release`; needs ../shared/corpus.
set -euo pipefail
gait="pybvh/cmu_12_01_walk bvh-matlab/walk bandai-namco-motiondataset-1/dataset-1_walk_normal_001
bandai-namco-motiondataset-1/dataset-1_walk-back_tired_001 bandai-namco-motiondataset-1/dataset-1_run_happy_001
pymo/AV_8Walk_Meredith_HVHA_Rep1 bvh-toolbox/walk01 cmu-cgspeed-via-assimp/01_01"
files=$gait
tolerances="0.1% 0.5%"
if [ "${1:-}" = all ]; then
  files=$(cd ../shared/corpus && ls */*.bvh | sed 's/\.bvh$//')
  tolerances=${2:-0.1%}
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for t in $tolerances; do
  for f in $files; do
    a=$(./target/release/bvh2gltf convert "../shared/corpus/$f.bvh" -o "$tmp/a.glb" --keys bounded --tolerance "$t" --report json)
    b=$(./target/release/bvh2gltf convert "../shared/corpus/$f.bvh" -o "$tmp/b.glb" --keys bounded --tolerance "$t" --ik-targets --report json)
    python3 -c "
import json, sys
a, b = json.loads(sys.argv[1]), json.loads(sys.argv[2])
s, sb, ik = a['error']['sliding'], b['error']['sliding'], b['error']['ik']
print(f\"| {sys.argv[3]} | {sys.argv[4]} | {s['contacts']} | {s['source_cm']:.2f} | {a['bytes']:,} | {a['error']['sampler']['max_pct']:.3f} | {s['sampler_cm']:.2f} | {b['bytes']:,} | {b['error']['sampler']['max_pct']:.3f} | {ik['max_pct']:.2f} / {ik['mean_pct']:.3f} | {sb['ik_cm']:.2f} |\")
" "$a" "$b" "$f" "$t"
  done
done
