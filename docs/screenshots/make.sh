#!/usr/bin/env bash
# Makes the screenshots of docs/screenshots: the report of a real clip, its preview mesh played
# in three.js, and the `check --html` index of the samples. Needs the release binary,
# ../shared/corpus, Debian's `chromium` and the npm
# `three` package that ../shared/tools installs into its cache (run ../shared/tools/selftest once).
#
#   docs/screenshots/make.sh            (from the repository root)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
clip=../shared/corpus/bandai-namco-motiondataset-1/dataset-1_punch_normal_001.bvh
out=docs/screenshots
tmp=$(mktemp -d)
trap 'kill "${server:-}" 2>/dev/null || true; rm -rf "$tmp"' EXIT
cache="${BVH_TOOLS_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/bvh-gltf-tools}"
chrome=(chromium --headless --no-sandbox --hide-scrollbars --enable-unsafe-swiftshader --use-angle=swiftshader)

target/release/bvh2gltf report "$clip" -o "$tmp/report.html" --glb "$tmp/clip.glb"
"${chrome[@]}" --window-size=1000,2000 --screenshot="$out/report.png" "file://$tmp/report.html" 2>/dev/null

# three.js needs the page served over HTTP (module imports); the glb and three beside it
cp "$out/preview_mesh.html" "$tmp/index.html"
ln -s "$cache/node_modules/three" "$tmp/three"
(cd "$tmp" && exec python3 -m http.server 8765 --bind 127.0.0.1 >/dev/null 2>&1) &
server=$!
sleep 1
"${chrome[@]}" --window-size=1200,420 --virtual-time-budget=20000 \
  --screenshot="$out/preview_mesh.png" "http://127.0.0.1:8765/index.html?file=clip.glb" 2>/dev/null
# the index page of check --html over the samples
mkdir "$tmp/project"
cp -r samples pipeline.toml "$tmp/project/"
bin="$(pwd)/target/release/bvh2gltf"
(cd "$tmp/project" && "$bin" build --quiet && "$bin" check --quiet --html out/assets.html) >/dev/null 2>&1
"${chrome[@]}" --window-size=1000,640 --screenshot="$out/index.png" "file://$tmp/project/out/assets.html" 2>/dev/null
echo "wrote $out/report.png, $out/preview_mesh.png and $out/index.png"
