#!/usr/bin/env bash
# Seeds the fuzz corpora from the project's own outputs (samples/ is made by
# examples/make-samples.rs; the glTF seeds by the converter; the config seeds are the
# project's pipeline.toml files). Run from fuzz/ after `cargo build --release` at the root.
set -euo pipefail
bin=../target/release/bvh2gltf
mkdir -p corpus/parse_bvh corpus/convert corpus/load_gltf corpus/pipeline_config
for f in ../samples/*.bvh; do
  n=$(basename "$f" .bvh)
  cp "$f" "corpus/parse_bvh/$n.bvh"
  # a short clip keeps the convert seeds fast: the header and first 20 frames
  # (first byte: key mode by % 3, IK targets by 0x10, effort by (>> 5) % 3: 32 bounded balanced, 65 bounded fast)
  for m in 0 1 2 17 32 65; do
    { printf "\\x$(printf %02x $m)"; awk '/^Frames:/ {print "Frames: 20"; next} {print} /^Frame Time/ {n=1} n && ++k > 20 {exit}' "$f"; } > "corpus/convert/$n.$m"
  done
  "$bin" convert "$f" -o "corpus/load_gltf/$n.glb" 2>/dev/null
  "$bin" convert "$f" -o "corpus/load_gltf/$n.ik.glb" --ik-targets 2>/dev/null
  "$bin" convert "$f" -o "corpus/load_gltf/$n.bounded.glb" --keys bounded 2>/dev/null
  "$bin" convert "$f" -o "corpus/load_gltf/$n.meshopt.glb" --keys bounded --compress meshopt 2>/dev/null
done
cp ../pipeline.toml corpus/pipeline_config/pipeline.toml
cp ../examples/build-script/pipeline.toml corpus/pipeline_config/build-script.toml 2>/dev/null || true
# pipeline.toml's [[bundle]] example, uncommented (the fuzzer starts from a live bundle table)
sed -n '/^# \[\[bundle\]\]/,/^$/p' ../pipeline.toml | sed 's/^# \{0,1\}//' \
  | cat ../pipeline.toml - > corpus/pipeline_config/bundle.toml
echo "seeded: $(ls corpus/*/ | wc -l) files"
