#!/usr/bin/env bash
# run from the project root after cargo build --release; needs ../shared/corpus
# docs/FEATURES.md table: bounded keys with and without IK targets on the gait clips
for t in 0.1% 0.5%; do
for f in pybvh/cmu_12_01_walk bvh-matlab/walk bandai-namco-motiondataset-1/dataset-1_walk_normal_001 bandai-namco-motiondataset-1/dataset-1_walk-back_tired_001 bandai-namco-motiondataset-1/dataset-1_run_happy_001 pymo/AV_8Walk_Meredith_HVHA_Rep1 bvh-toolbox/walk01 cmu-cgspeed-via-assimp/01_01; do
  a=$(./target/release/bvh2gltf convert ../shared/corpus/$f.bvh -o /tmp/t1.glb --keys bounded --tolerance $t --report json)
  b=$(./target/release/bvh2gltf convert ../shared/corpus/$f.bvh -o /tmp/t2.glb --keys bounded --tolerance $t --ik-targets --report json)
  python3 -c "
import json,sys
a=json.loads(sys.argv[1]); b=json.loads(sys.argv[2])
s=a['error']['sliding']; sb=b['error']['sliding']; ik=b['error']['ik']
print(f\"| {sys.argv[3]} | {sys.argv[4]} | {s['contacts']} | {s['source_cm']:.2f} | {a['bytes']:,} | {a['error']['sampler']['max_pct']:.3f} | {s['sampler_cm']:.2f} | {b['bytes']:,} | {b['error']['sampler']['max_pct']:.3f} | {ik['max_pct']:.2f} / {ik['mean_pct']:.3f} | {sb['ik_cm']:.2f} |\")
" "$a" "$b" "$f" "$t"
done; done
