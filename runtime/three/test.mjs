// test.mjs: the three.js IK pass (bvh2gltf-ik.mjs) against the Rust `restore` runtime.
//
// For each corpus file: convert with --ik-targets (and, when the converter accepts it, also with
// --keys bounded --tolerance 0.1% --ik-targets), let the Rust example `restore --dump-json` play it
// at every source frame, play the same times in three.js, and compare the world position of every
// node (three's own scene graph: updateMatrixWorld) in units of the skeleton height.
//
// Two three.js playbacks are measured:
//   spec  - the glTF spec's LINEAR sampler (lerp, normalized shortest-path slerp, in float64, as
//           crates/runtime/src/sample.rs, node TRS read as float32 as the Rust loader does) writes
//           the pose into the loaded Object3Ds, then applyIK(). Both sides start the pass from the
//           same pose, so this compares the IK passes alone: they must agree to rounding
//           (TOL_SPEC), with and without the pass.
//   mixer - the game's path (example.mjs): three's AnimationMixer, then applyIK(). three's
//           QuaternionLinearInterpolant slerps without renormalizing (the "raw" slerp of
//           crates/convert/src/playback.rs), which applyIK() undoes by normalizing the clip's
//           rotations (createIK's `normalize`, on by default); what is left of the sampler
//           difference (nlerp for keys closer than dot 0.9995, node TRS read from the JSON as
//           float64) is small, but the pass amplifies it where a limb is nearly straight (the
//           elbow angle goes with the square root of the reach left). This path is held to the
//           requirement, TOL = 1e-4 of the height, plus the sampler's own difference (measured
//           without the pass against Rust without the pass, `mixer plain`).
// And the check that can fail: without the pass (enabled = false), three's pose must differ from
// Rust-with-IK by more than TOL x height on at least one file (the pass moves joints between keys).
//
// usage: node test.mjs --bin BVH2GLTF --restore RESTORE [--corpus DIR] [--file REL]... [--json]
// Run from a folder where `three` resolves (runtime/three/run-test does that). Prints one line per
// file and variant, then `PASS ...` or `FAIL ...`; exit code 0 only on PASS.

import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { execFileSync, spawnSync } from 'node:child_process';
import * as THREE from 'three';
import { loadCharacter } from './example.mjs';

// Node lacks ProgressEvent, which three's FileLoader may emit.
globalThis.ProgressEvent ??= class ProgressEvent extends Event {
  constructor(type, init = {}) { super(type); this.lengthComputable = !!init.lengthComputable; this.loaded = init.loaded || 0; this.total = init.total || 0; }
};

const TOL = 1e-4; // of the skeleton height: the requirement, for the game's (mixer) path
// For the IK passes alone (spec path) the port must agree to rounding: what is left are float64
// operation orders (three's matrices vs the Rust quaternion products), ~1e-15 of the height, and,
// where the file stores a constant rotation as the node's rest rotation in float32 (|q|^2 - 1 up
// to ~5e-8; --keys bounded does this), the different ways three's Matrix4.compose and glam's
// rotate apply a not exactly unit quaternion: up to ~3e-8 of the height.
const TOL_SPEC = 1e-7;

const DEFAULT_FILES = [
  'cmu-cgspeed-via-assimp/01_01.bvh', // CMU, 120 fps, 2752 frames
  'bvh-python/test_freebvh.bvh', // Mixamo rig
  'bandai-namco-motiondataset-1/dataset-1_walk_normal_001.bvh',
  'deep-motion-editing/xia_angry_13_000.bvh',
  'opencollar-secondlife/walks_run.bvh', // Second Life rig
];

function parseArgs(argv) {
  const o = { files: [], corpus: null, bin: null, restore: null, json: false };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    const next = () => { if (i + 1 >= argv.length) throw new Error(`missing value for ${a}`); return argv[++i]; };
    if (a === '--bin') o.bin = next();
    else if (a === '--restore') o.restore = next();
    else if (a === '--corpus') o.corpus = next();
    else if (a === '--file') o.files.push(next());
    else if (a === '--json') o.json = true;
    else throw new Error(`unknown argument ${a}`);
  }
  if (!o.bin || !o.restore) throw new Error('usage: node test.mjs --bin BVH2GLTF --restore RESTORE [--corpus DIR] [--file REL]...');
  o.corpus ??= path.join(process.cwd(), '..', 'shared', 'corpus');
  if (o.files.length === 0) o.files = DEFAULT_FILES;
  return o;
}

// ------------------------------------------------------------------ the spec's LINEAR sampler

// sample.rs `locate`: key index and factor, clamped to the first / last key.
function locate(times, t, step) {
  const n = times.length;
  if (n === 1 || t <= times[0]) return [0, 0];
  if (t >= times[n - 1]) return [n - 1, 0];
  let lo = 0, hi = n; // first index with times[i] > t
  while (lo < hi) { const mid = (lo + hi) >> 1; if (times[mid] <= t) lo = mid + 1; else hi = mid; }
  const k = lo - 1;
  if (step) return [k, 0];
  return [k, (t - times[k]) / (times[k + 1] - times[k])];
}
function normalize4(q) { const r = 1 / Math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]); return q.map((c) => c * r); }
// sample.rs `slerp_quat`: shortest path, normalized.
function slerpSpec(a, b0, u) {
  let d = a[0] * b0[0] + a[1] * b0[1] + a[2] * b0[2] + a[3] * b0[3];
  let b = b0;
  if (d < 0) { b = b0.map((c) => -c); d = -d; }
  if (d > 1 - 1e-12) return normalize4(a.map((c, i) => c + (b[i] - c) * u));
  const theta = Math.acos(Math.min(d, 1));
  const s = Math.sin(theta);
  const wa = Math.sin((1 - u) * theta) / s, wb = Math.sin(u * theta) / s;
  return normalize4(a.map((c, i) => c * wa + b[i] * wb));
}

// An accessor component as the Rust loader reads it (the gltf crate's `into_f32`): normalized
// integers become float32 `max(c * (1 / MAX), -1)` computed in float32.
function component(attr, i, k) {
  if (!attr.normalized) return attr.getComponent(i, k);
  const data = attr.isInterleavedBufferAttribute ? attr.data : null;
  const array = data ? data.array : attr.array;
  const raw = array[data ? i * data.stride + attr.offset + k : i * attr.itemSize + k];
  const max = { Int8Array: 127, Uint8Array: 255, Int16Array: 32767, Uint16Array: 65535 }[array.constructor.name];
  if (!max) throw new Error(`normalized ${array.constructor.name} accessor`);
  return Math.max(Math.fround(raw * Math.fround(1 / max)), -1);
}

async function specSampler(gltf, objects) {
  const json = gltf.parser.json;
  const anim = json.animations[0];
  const channels = [];
  for (const ch of anim.channels) {
    const s = anim.samplers[ch.sampler];
    const input = await gltf.parser.getDependency('accessor', s.input);
    const output = await gltf.parser.getDependency('accessor', s.output);
    const size = ch.target.path === 'rotation' ? 4 : 3;
    const times = Float64Array.from({ length: input.count }, (_, i) => input.getX(i));
    const values = Float64Array.from({ length: output.count * size }, (_, i) => component(output, Math.floor(i / size), i % size));
    channels.push({ obj: objects[ch.target.node], path: ch.target.path, times, values, size, step: s.interpolation === 'STEP' });
  }
  if (channels.some((c) => c.path === 'weights' || !c.obj)) throw new Error('unexpected channel');
  // Node TRS as the Rust loader reads them: float32 (the gltf crate), where three keeps the JSON's
  // float64 reading; without this, rest bone lengths differ by ~1e-9 and the pass would start
  // from a slightly different pose.
  const f32 = (a) => a.map(Math.fround);
  const rest = objects.map((o) => o && { p: f32(o.position.toArray()), q: f32(o.quaternion.toArray()), s: f32(o.scale.toArray()) });
  return (t) => {
    objects.forEach((o, i) => { if (o) { o.position.fromArray(rest[i].p); o.quaternion.fromArray(rest[i].q); o.scale.fromArray(rest[i].s); } });
    for (const c of channels) {
      const [k, u] = locate(c.times, t, c.step);
      const at = (j) => Array.from(c.values.subarray(j * c.size, (j + 1) * c.size));
      if (c.path === 'rotation') {
        const v = u === 0 ? normalize4(at(k)) : slerpSpec(at(k), at(k + 1), u);
        c.obj.quaternion.set(v[0], v[1], v[2], v[3]);
      } else {
        const a = at(k);
        const v = u === 0 ? a : a.map((x, i) => x + (at(k + 1)[i] - x) * u);
        c.obj[c.path === 'translation' ? 'position' : 'scale'].fromArray(v);
      }
    }
  };
}

// ------------------------------------------------------------------ comparison

// Largest distances (in units of `height`) between three's world positions, posed by `pose(f)`
// for every frame f, and each of the Rust frame lists `refs`.
function worst(gltf, objects, refs, height, pose) {
  const out = refs.map(() => ({ max: 0, at: null }));
  const v = new THREE.Vector3();
  refs[0].forEach((_, f) => {
    pose(f);
    gltf.scene.updateMatrixWorld(true);
    objects.forEach((o, i) => {
      v.setFromMatrixPosition(o.matrixWorld);
      refs.forEach((frames, r) => {
        const want = frames[f];
        const d = Math.hypot(v.x - want[3 * i], v.y - want[3 * i + 1], v.z - want[3 * i + 2]) / height;
        if (!(d <= out[r].max)) out[r] = { max: Number.isNaN(d) ? Infinity : d, at: { frame: f, node: i } };
      });
    });
  });
  return out;
}

async function checkFile(opt, rel, variant, extra, tmp) {
  const bvh = path.join(opt.corpus, rel);
  const glb = path.join(tmp, `${rel.replace(/[\\/]/g, '__')}.${variant}.glb`);
  const conv = spawnSync(opt.bin, ['convert', bvh, '-o', glb, '--ik-targets', ...extra], { encoding: 'utf8' });
  if (conv.status !== 0) return { rel, variant, skipped: (conv.stderr || conv.stdout).trim().split('\n').pop() };
  const rust = JSON.parse(execFileSync(opt.restore, [bvh, glb, '--dump-json'], { encoding: 'utf8', maxBuffer: 1 << 30 }));
  const bytes = fs.readFileSync(glb);
  const load = async () => {
    const character = await loadCharacter(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.length));
    const objects = new Array(character.gltf.parser.json.nodes.length).fill(null);
    for (const [obj, assoc] of character.gltf.parser.associations) if (obj?.isObject3D && assoc && Number.isInteger(assoc.nodes)) objects[assoc.nodes] ??= obj;
    if (objects.some((o) => !o) || objects.length !== rust.nodes.length) throw new Error(`${rel}: node mismatch`);
    const n = character.ik.chains.length;
    if (n === 0 || n !== rust.chains) throw new Error(`${rel}: ${n} IK chains in three, ${rust.chains} in Rust`);
    // Played once, not looped, so the clip's last time is its end, not its start.
    character.action.setLoop(THREE.LoopOnce, 1);
    character.action.clampWhenFinished = true;
    return { ...character, objects };
  };
  const { times, height } = rust;
  const t0 = performance.now();

  // The IK passes alone: both runtimes start from the spec's sampled pose.
  const a = await load();
  const spec = await specSampler(a.gltf, a.objects);
  const [specIk] = worst(a.gltf, a.objects, [rust.ik], height, (f) => { spec(times[f]); a.ik.applyIK(); });
  const [specPlain] = worst(a.gltf, a.objects, [rust.plain], height, (f) => spec(times[f]));

  // The game's path (example.mjs): mixer advanced by the time steps, the pass after it; every
  // frame is also shown a second time without advancing (a paused game: the mixer then writes
  // nothing and the pass must start from the sampled pose again, not from its own output).
  const mixerRun = async (enabled, refs) => {
    const c = await load();
    c.ik.enabled = enabled;
    let now = 0;
    return worst(c.gltf, c.objects, refs, height, (f) => { c.update(times[f] - now); now = times[f]; c.update(0); });
  };
  const [mixerIk] = await mixerRun(true, [rust.ik]);
  const [mixerNoIk, mixerPlain] = await mixerRun(false, [rust.ik, rust.plain]);
  const chains = a.ik.chains.length;
  const ms = performance.now() - t0;
  return { rel, variant, frames: times.length, chains, specIk, specPlain, mixerIk, mixerPlain, mixerNoIk, ms };
}

const pct = (x) => (100 * x).toExponential(3);

async function main() {
  const opt = parseArgs(process.argv.slice(2));
  const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'bvh2gltf-three-ik-'));
  const results = [];
  try {
    for (const rel of opt.files) {
      for (const [variant, extra] of [['features', []], ['bounded', ['--keys', 'bounded', '--tolerance', '0.1%']]]) {
        const r = await checkFile(opt, rel, variant, extra, tmp);
        results.push(r);
        if (r.skipped) { console.log(`${rel} [${variant}]: skipped (converter: ${r.skipped})`); continue; }
        console.log(`${rel} [${variant}]: ${r.frames} frames, ${r.chains} chains; max |three - rust| in % of height: ` +
          `spec+ik ${pct(r.specIk.max)}, spec plain ${pct(r.specPlain.max)}, mixer+ik ${pct(r.mixerIk.max)}, mixer plain ${pct(r.mixerPlain.max)}; ` +
          `without the pass vs rust+ik ${pct(r.mixerNoIk.max)}; ${r.ms.toFixed(0)} ms`);
        if (opt.json) console.log(JSON.stringify(r));
      }
    }
  } finally {
    fs.rmSync(tmp, { recursive: true, force: true });
  }
  const run = results.filter((r) => !r.skipped);
  const failures = [];
  if (!run.some((r) => r.variant === 'features')) failures.push('no file was checked');
  for (const r of run) {
    // The mixer's own sampler differs from the spec's by up to r.mixerPlain (see above): the pass
    // may not add more than TOL to that.
    for (const [k, tol] of [['specIk', TOL_SPEC], ['specPlain', TOL_SPEC], ['mixerIk', TOL + r.mixerPlain.max]]) {
      if (!(r[k].max <= tol)) failures.push(`${r.rel} [${r.variant}] ${k}: ${pct(r[k].max)}% > ${pct(tol)}% at ${JSON.stringify(r[k].at)}`);
    }
  }
  if (!run.some((r) => r.mixerNoIk.max > TOL)) failures.push('without the pass three.js agrees with Rust-with-IK on every file: the pass moved nothing');
  const worstOf = (k) => pct(Math.max(0, ...run.map((r) => r[k].max)));
  const summary = `files=${run.length} skipped=${results.length - run.length} max_spec_ik_pct=${worstOf('specIk')} max_mixer_ik_pct=${worstOf('mixerIk')} max_mixer_plain_pct=${worstOf('mixerPlain')} max_no_ik_pct=${worstOf('mixerNoIk')} tol_pct=${pct(TOL)} spec_tol_pct=${pct(TOL_SPEC)}`;
  if (failures.length) {
    for (const f of failures) console.log('  ' + f);
    console.log(`FAIL ${summary}`);
    process.exit(1);
  }
  console.log(`PASS ${summary}`);
}

main().catch((e) => { console.error(e?.stack ?? String(e)); process.exit(2); });
