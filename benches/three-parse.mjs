#!/usr/bin/env node
// three-parse.mjs — time three.js's BVHLoader.parse of BVH text already in memory (issue 9's
// reference: "BVHLoader.parse of the text already in memory, best of 5 after a warm-up, in Node").
//
// usage: node benches/three-parse.mjs FILE.bvh [--runs N]        (N default 5)
// Prints one line:  file=.. bytes=.. frames=.. tracks=.. runs=N best_ms=.. median_ms=.. mb_per_s=..
// (mb_per_s = bytes / best time, 1 MB = 1e6 bytes). Exit 2 when three.js cannot be found or the
// file cannot be read or parsed.
//
// Nothing is installed into this repository. three.js is the one ../shared/tools installs (run
// ../shared/tools/selftest once). Because ../shared is read-only, ../shared/tools/_run installs
// its packages into a cache folder; the first of these that holds three/ is used:
//   $THREE_NODE_MODULES                                 (explicit override)
//   <repo>/../shared/tools/node_modules                 (computed from this script's location)
//   $BVH_TOOLS_CACHE/node_modules, else $XDG_CACHE_HOME/bvh-gltf-tools/node_modules,
//   else $HOME/.cache/bvh-gltf-tools/node_modules       (where ../shared/tools/_run installs)

import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';
import { performance } from 'node:perf_hooks';

function die(msg) {
  process.stderr.write(`three-parse: ${msg}\n`);
  process.exit(2);
}

const here = path.dirname(fileURLToPath(import.meta.url));
const repo = path.resolve(here, '..');
const home = process.env.HOME || '/tmp';
const cache =
  process.env.BVH_TOOLS_CACHE ||
  path.join(process.env.XDG_CACHE_HOME || path.join(home, '.cache'), 'bvh-gltf-tools');
const candidates = [
  process.env.THREE_NODE_MODULES,
  path.join(repo, '..', 'shared', 'tools', 'node_modules'),
  path.join(cache, 'node_modules'),
].filter(Boolean);
const modules = candidates.find((d) =>
  fs.existsSync(path.join(d, 'three', 'examples', 'jsm', 'loaders', 'BVHLoader.js')),
);
if (!modules) {
  die(`three.js not found in ${candidates.join(', ')}; run ../shared/tools/selftest once to install it`);
}

const args = process.argv.slice(2);
let file = null;
let runs = 5;
for (let i = 0; i < args.length; i++) {
  if (args[i] === '--runs') runs = Number(args[++i]);
  else if (args[i] === '-h' || args[i] === '--help') {
    process.stdout.write('usage: node benches/three-parse.mjs FILE.bvh [--runs N]\n');
    process.exit(0);
  } else if (file === null) file = args[i];
  else die(`unexpected argument ${args[i]}`);
}
if (!file) die('usage: node benches/three-parse.mjs FILE.bvh [--runs N]');
if (!(Number.isInteger(runs) && runs >= 1)) die('--runs must be a positive integer');

const { BVHLoader } = await import(
  pathToFileURL(path.join(modules, 'three', 'examples', 'jsm', 'loaders', 'BVHLoader.js')).href
);
const { version } = JSON.parse(fs.readFileSync(path.join(modules, 'three', 'package.json'), 'utf8'));

let text;
try {
  text = fs.readFileSync(file, 'utf8');
} catch (e) {
  die(`cannot read ${file}: ${e.message}`);
}
const bytes = Buffer.byteLength(text, 'utf8');
const loader = new BVHLoader();

let result;
try {
  result = loader.parse(text); // warm-up (JIT), not counted
} catch (e) {
  die(`BVHLoader.parse failed on ${file}: ${e.message}`);
}
const times = [];
for (let r = 0; r < runs; r++) {
  const t0 = performance.now();
  result = loader.parse(text);
  times.push(performance.now() - t0);
}
times.sort((a, b) => a - b);
const best = times[0];
const median =
  times.length % 2 ? times[(times.length - 1) / 2] : (times[times.length / 2 - 1] + times[times.length / 2]) / 2;
const tracks = result.clip.tracks.length;
const frames = tracks ? result.clip.tracks[0].times.length : 0;
process.stdout.write(
  `file=${file} bytes=${bytes} frames=${frames} tracks=${tracks} runs=${runs} ` +
    `best_ms=${best.toFixed(2)} median_ms=${median.toFixed(2)} ` +
    `mb_per_s=${(bytes / 1e6 / (best / 1e3)).toFixed(1)} three=${version}\n`,
);
