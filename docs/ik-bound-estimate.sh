#!/usr/bin/env bash
# run from the project root after cargo build --release; needs ../shared/corpus
# Lower bound of what an "error after IK" key mode could save (docs/FEATURES.md)
for t in 0.03% 0.1% 0.5%; do
  for f in ../shared/corpus/*/*.bvh; do
    line=$(BVH2GLTF_IK_ESTIMATE=1 ./target/release/bvh2gltf convert "$f" -o /tmp/e.glb --keys bounded --tolerance $t 2>&1 >/dev/null | grep 'ik-bound estimate')
    echo "$(stat -c %s /tmp/e.glb) $line"
  done | awk -v t=$t '{r=($1-$5+$7)/$1; s+=log(r); n++; if (r<1) k++; if (r<=0.8) q++} END {printf "%s: %d files, geomean best-case size %.3f, smaller in %d, >= 20%% smaller in %d\n", t, n, exp(s/n), k, q}'
done
