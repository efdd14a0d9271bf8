// bvh2gltf-ik.mjs: the bvh2gltf runtime IK pass for three.js.
//
// A file written by `bvh2gltf convert --ik-targets` carries, per effector (head, hands, feet), a
// node `<effector>_ik_target` with its own animated position and rotation, and in the animation's
// `extras.bvh2gltf.ik` the chains that move each effector onto its target. After the clip has been
// sampled (three's AnimationMixer), `applyIK()` runs the pass of the Rust runtime
// (crates/runtime/src/ik_pass.rs): chains in file order (the head chain first, then the limbs),
// "two_bone" chains by analytic two-bone IK that keeps the sampled bend plane, the others by
// cyclic coordinate descent (16 sweeps, tolerance 1e-6 x chain length); each effector's world
// orientation is set to its target's.
//
// The solvers are a line-by-line port of crates/runtime/src/ik.rs (same degenerate-case rules:
// straight limbs hinge from the mid joint's frame, Kahan's triangle angle, the half-turn fallback
// axis, "keep the input pose if the solve does not improve it", output quaternions in the input's
// hemisphere), in float64 like the Rust code, with glam's formulas for the quaternion products, so
// both runtimes agree to rounding. The math is done on plain arrays and written back into the
// Object3Ds' `quaternion`s; the module itself needs nothing from `three` (any three.js whose
// GLTFLoader fills `parser.associations` and `parser.json` works).
//
// Usage (see README.md, "The IK pass in three.js"):
//   const ik = createIK(gltf);          // gltf from GLTFLoader; clip = gltf.animations[0]
//   mixer.update(dt); ik.applyIK();     // every frame, after the mixer
//
// Before solving, applyIK() makes the clip's rotations unit (three's mixer slerps without
// renormalizing; the spec's sampler and the Rust runtime normalize) and puts back the sampled
// rotation of every chain joint the mixer did not write this frame (it writes only values that
// changed), so each pass starts from the sampled pose as in Rust.
//
// Assumptions, as in the Rust runtime: unit node scales (what bvh2gltf writes); the pass works in
// the space of the glTF scene's root nodes, so the model may be placed anywhere in a game's scene.

/** The version of `extras.bvh2gltf` this module reads (crates/runtime/src/extras.rs). */
export const IK_EXTRAS_VERSION = 1;

/** CCD sweeps per chain and frame (crates/runtime/src/ik_pass.rs). */
export const CCD_ITERATIONS = 16;

const EPS = 2.220446049250313e-16; // f64::EPSILON
const MIN_POSITIVE = 2.2250738585072014e-308; // f64::MIN_POSITIVE
const REL_EPS = 1e-12;
const STRAIGHT_SIN = 1e-9;
const KICK_ANGLE = 0.5;
const PI = Math.PI;

// ------------------------------------------------------------------ f64 helpers (Rust semantics)

// f64::max / f64::min: a NaN argument yields the other one.
const rmax = (a, b) => (Number.isNaN(a) ? b : Number.isNaN(b) ? a : a > b ? a : b);
const rmin = (a, b) => (Number.isNaN(a) ? b : Number.isNaN(b) ? a : a < b ? a : b);
// glam's max_element: `if a > b { a } else { b }` folded from the right.
const gmax = (a, b) => (a > b ? a : b);
// f64::signum: +-1 by the sign bit (also for zeros), NaN for NaN.
const signum = (x) => (Number.isNaN(x) ? NaN : x > 0 || Object.is(x, 0) ? 1 : -1);
const clamp = (x, lo, hi) => rmax(rmin(x, hi), lo);
const notNaN = (x) => (Number.isNaN(x) ? Infinity : x);

// ------------------------------------------------------------------ vectors [x, y, z]

const X = [1, 0, 0];
const ZERO = [0, 0, 0];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const div = (a, s) => [a[0] / s, a[1] / s, a[2] / s];
const neg = (a) => [-a[0], -a[1], -a[2]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - b[1] * a[2], a[2] * b[0] - b[2] * a[0], a[0] * b[1] - b[0] * a[1]];
const length = (a) => Math.sqrt(dot(a, a));
const absMax = (a) => gmax(Math.abs(a[0]), gmax(Math.abs(a[1]), Math.abs(a[2])));
const isFinite3 = (a) => Number.isFinite(a[0]) && Number.isFinite(a[1]) && Number.isFinite(a[2]);
const isNaN3 = (a) => Number.isNaN(a[0]) || Number.isNaN(a[1]) || Number.isNaN(a[2]);

/** Length without overflow or underflow (ik.rs `norm`). */
function norm(v) {
  const m = absMax(v);
  if (m > 0 && Number.isFinite(m)) return m * length(div(v, m));
  if (isNaN3(v)) return NaN;
  return m;
}

/** Direction of `v`, or null when it is zero or not finite (ik.rs `unit`). */
function unit(v) {
  const m = absMax(v);
  if (!(m > 0 && Number.isFinite(m)) || isNaN3(v)) return null;
  const w = div(v, m);
  return div(w, length(w));
}

/** glam's `DVec3::any_orthonormal_vector` (Pixar's branchless basis). */
function anyOrthonormal(v) {
  const sign = signum(v[2]);
  const a = -1 / (sign + v[2]);
  const b = v[0] * v[1] * a;
  return [b, sign + v[1] * v[1] * a, -v[1]];
}

// ------------------------------------------------------------------ quaternions [x, y, z, w]

const QID = [0, 0, 0, 1];
const qdot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
const qneg = (q) => [-q[0], -q[1], -q[2], -q[3]];
const qconj = (q) => [-q[0], -q[1], -q[2], q[3]]; // glam's inverse of a unit quaternion
const qfinite = (q) => q.every(Number.isFinite);
function qmul(a, b) {
  const [x0, y0, z0, w0] = a;
  const [x1, y1, z1, w1] = b;
  return [
    w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
    w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
    w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
    w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
  ];
}
/** q * v (glam's `mul_vec3`). */
function qrot(q, v) {
  const w = q[3];
  const b = [q[0], q[1], q[2]];
  const b2 = dot(b, b);
  return add(add(mul(v, w * w - b2), mul(b, dot(v, b) * 2)), mul(cross(b, v), w * 2));
}
function qnormalize(q) {
  const r = 1 / Math.sqrt(qdot(q, q));
  return [q[0] * r, q[1] * r, q[2] * r, q[3] * r];
}
function qaxisAngle(axis, angle) {
  const s = Math.sin(angle * 0.5);
  const c = Math.cos(angle * 0.5);
  return [axis[0] * s, axis[1] * s, axis[2] * s, c];
}

/** Unit quaternion for `q`; the identity for a zero or non-finite one (ik.rs `sanitize`). */
function sanitize(q) {
  if (!qfinite(q)) return QID;
  // Already unit (to rounding): kept bit for bit, so no-op solves return their input.
  if (Math.abs(qdot(q, q) - 1) <= 4 * EPS) return q;
  const m = gmax(gmax(Math.abs(q[0]), Math.abs(q[1])), gmax(Math.abs(q[2]), Math.abs(q[3])));
  if (m === 0) return QID;
  const v = q.map((c) => c / m);
  const l = Math.sqrt(qdot(v, v));
  return v.map((c) => c / l);
}

function validRotation(q) {
  return q && qfinite(q) && qdot(q, q) > 0 ? sanitize(q) : null;
}

const sameHemisphere = (q, reference) => (qdot(q, reference) < 0 ? qneg(q) : q);

// ------------------------------------------------------------------ geometry (ik.rs helpers)

function perpendicular(dir, hint) {
  const h = unit(hint);
  const p = h && unit(sub(h, mul(dir, dot(dir, h))));
  if (p && length(sub(p, mul(dir, dot(dir, p)))) > 0.5) return p;
  return anyOrthonormal(dir);
}

function midFrameHinge(midWorld, lowerBoneLocal) {
  const a = lowerBoneLocal.map(Math.abs);
  const axis = a[0] <= a[1] && a[0] <= a[2] ? [1, 0, 0] : a[1] <= a[2] ? [0, 1, 0] : [0, 0, 1];
  const b = unit(lowerBoneLocal) ?? ZERO;
  return qrot(midWorld, sub(axis, mul(b, dot(b, axis))));
}

function arc(from, to, fallbackAxis) {
  const f = unit(from);
  const t = unit(to);
  if (!f || !t) return QID;
  const c = cross(f, t);
  const sin = length(c);
  const cos = dot(f, t);
  if (sin <= 1e-15) return cos > 0 ? QID : qaxisAngle(perpendicular(f, fallbackAxis), PI);
  return qaxisAngle(div(c, sin), Math.atan2(sin, cos));
}

function triangleAngle(a0, b0, c0) {
  let [a, b] = a0 >= b0 ? [a0, b0] : [b0, a0];
  let c = c0;
  const m = rmax(a, c);
  if (!(m > 0 && Number.isFinite(m)) || Number.isNaN(b)) return 0;
  if (!(m >= 1e-100 && m <= 1e100)) {
    a /= m;
    b /= m;
    c /= m;
  }
  c = clamp(c, a - b, a + b);
  const mu = b >= c ? c - (a - b) : b - (a - c);
  const num = (a - b + c) * rmax(mu, 0);
  const den = (a + (b + c)) * (a - c + b);
  if (den <= 0) return num > 0 ? PI : 0;
  return 2 * Math.atan(Math.sqrt(rmax(num / den, 0)));
}

/** World transforms {r, p} of a chain from sanitized parts (ik.rs `compose`). */
function compose(parent, translations, rotations) {
  let rot = parent.r;
  let pos = parent.p;
  return translations.map((t, i) => {
    pos = add(pos, qrot(rot, t));
    rot = qmul(rot, rotations[i]);
    return { r: rot, p: pos };
  });
}

function effectorError(parent, translations, rotations, target) {
  return norm(sub(compose(parent, translations, rotations)[2].p, target));
}

// ------------------------------------------------------------------ solvers

/**
 * Analytic two-bone IK (ik.rs `two_bone`). `parent` = {r, p}: world rotation and position of the
 * chain root's parent; `locals` = three {r, p} local transforms (upper, mid, effector);
 * `targetRot` may be null. Returns {rotations, positionError}.
 */
export function twoBone(parent, locals, targetPos, targetRot) {
  const inputs = locals.map((l) => sanitize(l.r));
  const parentRot = sanitize(parent.r);
  const parentPos = parent.p;
  const finite = isFinite3(parentPos) && isFinite3(targetPos) && locals.every((l) => isFinite3(l.p));
  if (!finite) return { rotations: inputs, positionError: Infinity };

  const [t0, t1, t2] = locals.map((l) => l.p);
  const l1 = norm(t1);
  const l2 = norm(t2);
  const tiny = REL_EPS * (l1 + l2);

  const r0 = qmul(parentRot, inputs[0]);
  const a = add(parentPos, qrot(parentRot, t0));
  const upperBone = qrot(r0, t1);
  const r1 = qmul(r0, inputs[1]);
  const lowerBone = qrot(r1, t2);
  const current = add(add(a, upperBone), lowerBone);
  const startError = norm(sub(current, targetPos));
  const alreadyThere = REL_EPS * (l1 + l2) + 16 * EPS * (norm(a) + norm(targetPos));

  const P = { r: parentRot, p: parentPos };
  const translations = [t0, t1, t2];
  let q = inputs;
  let midWorld = r1;
  const toTarget = sub(targetPos, a);
  const targetDist = norm(toTarget);
  const solvable = Number.isFinite(l1) && Number.isFinite(l2) && Number.isFinite(targetDist);
  if (solvable && startError > alreadyThere && targetDist > tiny) {
    const solved = inputs.slice();
    let solvedMid = r1;
    let lower = lowerBone;
    let bendAxis = X;
    const u = unit(neg(upperBone));
    const v = unit(lower);
    if (l1 > tiny && l2 > tiny && u && v) {
      // Bend the mid joint about the bend-plane normal until |end - upper| is right.
      const c = cross(u, v);
      const sin = length(c);
      bendAxis = sin > STRAIGHT_SIN ? div(c, sin) : perpendicular(u, midFrameHinge(r1, t2));
      const currentAngle = Math.atan2(sin, dot(u, v));
      const wanted = clamp(targetDist, Math.abs(l1 - l2), l1 + l2);
      const delta = triangleAngle(l1, l2, wanted) - currentAngle;
      if (delta !== 0) {
        const bend = qaxisAngle(bendAxis, delta);
        solved[1] = qnormalize(qmul(qmul(qconj(r0), bend), r1));
        solvedMid = qmul(bend, r1);
        lower = qrot(bend, lower);
      }
    }
    // Swing the upper joint so the effector direction meets the target direction.
    const reach = add(upperBone, lower);
    if (norm(reach) > tiny) {
      const swing = arc(reach, toTarget, bendAxis);
      solved[0] = qnormalize(qmul(qmul(qconj(parentRot), swing), r0));
      solvedMid = qmul(swing, solvedMid);
    }
    // Keep the input pose if the solve did not improve it (only in degenerate geometry).
    if (effectorError(P, translations, solved, targetPos) <= startError) {
      q = solved;
      midWorld = solvedMid;
    }
  }
  q = q.slice();
  const rot = validRotation(targetRot);
  if (rot) q[2] = qnormalize(qmul(qconj(midWorld), rot));
  q = q.map((x, i) => sameHemisphere(x, inputs[i]));
  return { rotations: q, positionError: notNaN(effectorError(P, translations, q, targetPos)) };
}

function kick(q, world, translations) {
  const n = q.length;
  if (n < 3) return;
  const k = Math.max(Math.floor((n - 1) / 2), 1);
  const rot = world[k].r;
  const bone = unit(qrot(rot, translations[k + 1]));
  if (!bone) return;
  const axis = perpendicular(bone, midFrameHinge(rot, translations[k + 1]));
  const turn = qaxisAngle(axis, KICK_ANGLE);
  q[k] = qnormalize(qmul(qmul(qconj(world[k - 1].r), turn), rot));
}

/**
 * Cyclic coordinate descent (ik.rs `ccd`) for chains of any length; arguments as in `twoBone`
 * plus the position tolerance and the most sweeps. Returns {rotations, positionError}.
 */
export function ccd(parent0, locals, targetPos, targetRot, tolerance0, maxIterations) {
  const inputs = locals.map((l) => sanitize(l.r));
  const parent = { r: sanitize(parent0.r), p: parent0.p };
  const finite = isFinite3(parent.p) && isFinite3(targetPos) && locals.every((l) => isFinite3(l.p));
  if (!finite) return { rotations: inputs, positionError: Infinity };
  const n = locals.length;
  if (n === 0) return { rotations: inputs, positionError: notNaN(norm(sub(parent.p, targetPos))) };

  const translations = locals.map((l) => l.p);
  let scale = 0;
  for (let i = 1; i < n; i++) scale += norm(translations[i]);
  const tiny = REL_EPS * scale;
  const tolerance = Number.isNaN(tolerance0) ? 0 : rmax(tolerance0, 0);
  let q = inputs.slice();
  let world = compose(parent, translations, q);
  let error = norm(sub(world[n - 1].p, targetPos));
  const rounding = 16 * EPS * (norm(world[0].p) + norm(targetPos));
  const stop = rmax(tolerance, tiny + rounding);
  if (n >= 2 && error > stop) {
    const root = world[0].p;
    let best = [q.slice(), error];
    let kicked = false;
    for (let iter = 0; iter < maxIterations; iter++) {
      let effector = world[n - 1].p;
      for (let i = n - 2; i >= 0; i--) {
        const pivot = world[i].p;
        const toEffector = sub(effector, pivot);
        const toTarget = sub(targetPos, pivot);
        if (norm(toEffector) <= tiny || norm(toTarget) <= tiny) continue;
        const turn = arc(toEffector, toTarget, X);
        const parentWorld = i === 0 ? parent.r : world[i - 1].r;
        q[i] = qnormalize(qmul(qmul(qconj(parentWorld), turn), world[i].r));
        effector = add(pivot, qrot(turn, toEffector));
      }
      world = compose(parent, translations, q);
      const newError = norm(sub(world[n - 1].p, targetPos));
      const progressed = newError < error - tiny;
      error = newError;
      if (error < best[1]) best = [q.slice(), error];
      if (error <= stop) break;
      if (!progressed) {
        // Stuck: bend a straight chain aimed along the line of a nearer target once, go on.
        const reachable = norm(sub(targetPos, root)) < scale - tiny;
        if (kicked || n < 3 || !reachable) break;
        kicked = true;
        kick(q, world, translations);
        world = compose(parent, translations, q);
        error = norm(sub(world[n - 1].p, targetPos));
      }
    }
    if (best[1] < error) {
      q = best[0];
      world = compose(parent, translations, q);
      error = best[1];
    }
  }
  const rot = validRotation(targetRot);
  if (rot) {
    const parentWorld = n >= 2 ? world[n - 2].r : parent.r;
    q[n - 1] = qnormalize(qmul(qconj(parentWorld), rot));
  }
  q = q.map((x, i) => sameHemisphere(x, inputs[i]));
  return { rotations: q, positionError: notNaN(error) };
}

// ------------------------------------------------------------------ the pass on a loaded glTF

/**
 * The IK chains of an animation's extras, checked against `nodeCount` nodes (extras.rs
 * `ik_chains`): extras of another tool or version, or entries that do not fit, give no chain.
 */
export function ikChains(extras, nodeCount) {
  const b = extras && typeof extras === 'object' ? extras.bvh2gltf : undefined;
  if (!b || b.version !== IK_EXTRAS_VERSION || !Array.isArray(b.ik)) return [];
  const index = (k) => Number.isInteger(k) && k >= 0 && k < nodeCount;
  const out = [];
  for (const c of b.ik) {
    if (!c || typeof c !== 'object') continue;
    const nodes = c.chain_nodes;
    if (!Array.isArray(nodes) || nodes.length === 0 || !nodes.every(index) || !index(c.target_node)) continue;
    if (c.solver !== 'two_bone' && c.solver !== 'ccd') continue;
    out.push({
      part: String(c.part ?? ''),
      chain: nodes.slice(),
      target: c.target_node,
      solver: c.solver === 'two_bone' && nodes.length === 3 ? 'two_bone' : 'ccd',
    });
  }
  return out;
}

/**
 * Prepares the IK pass for one clip of a glTF loaded by three's GLTFLoader.
 *
 * `gltf` is GLTFLoader's result (`gltf.parser.json` and `gltf.parser.associations` are read);
 * `clip` one of `gltf.animations` (default: the first). Returns
 * `{ chains, enabled, applyIK() }`: `applyIK()` is called after `mixer.update(dt)` each frame and
 * moves the chain joints' `quaternion`s; with `enabled = false` it only puts back the sampled pose
 * (normalized, see `normalize` below; `{ normalize: false }` leaves three's rotations as they are). A clip without
 * bvh2gltf IK extras gives no chains (then `applyIK()` does nothing).
 */
export function createIK(gltf, clip = gltf.animations[0], { normalize = true } = {}) {
  if (!clip) return { chains: [], enabled: true, applyIK() {} }; // a file without animation
  const json = gltf.parser.json;
  const animIndex = gltf.animations.indexOf(clip);
  if (animIndex < 0) throw new Error('createIK: the clip is not one of gltf.animations');
  const jsonNodes = json.nodes ?? [];
  const objects = new Array(jsonNodes.length).fill(null);
  for (const [obj, assoc] of gltf.parser.associations) {
    if (obj && obj.isObject3D && assoc && Number.isInteger(assoc.nodes) && objects[assoc.nodes] === null) objects[assoc.nodes] = obj;
  }
  const parents = new Array(jsonNodes.length).fill(-1);
  jsonNodes.forEach((n, i) => (n.children ?? []).forEach((c) => { if (Number.isInteger(c) && c >= 0 && c < parents.length) parents[c] = i; }));
  const anim = (json.animations ?? [])[animIndex] ?? {};
  // Joints the clip rotates; a chain joint it does not animate is put back to its rest rotation
  // before each pass (the mixer leaves such a joint as the last pass left it; the Rust runtime
  // starts every sample from the rest pose).
  const rotated = new Set((anim.channels ?? []).filter((c) => c?.target?.path === 'rotation').map((c) => c.target.node));
  const chains = ikChains(anim.extras, jsonNodes.length).filter((c) =>
    [...c.chain, c.target].every((k) => objects[k] !== null));
  // Per chain joint: the sampled rotation the last pass started from (`pre`) and the rotation it
  // wrote (`post`). three's PropertyMixer writes a property only when its sampled value changed
  // since its own last write, so a joint whose sample did not change (a constant stretch of its
  // track, a paused clip, a joint the clip does not rotate) still holds the pass's last output;
  // the pass then starts from `pre` instead, as the Rust runtime starts every time from the
  // sampled pose. A joint the clip does not rotate starts from its rest rotation.
  const joints = new Map();
  for (const c of chains) {
    for (const j of c.chain) {
      if (!joints.has(j)) joints.set(j, { pre: objects[j].quaternion.toArray(), post: null, animated: rotated.has(j) });
    }
  }
  // three's QuaternionLinearInterpolant slerps without renormalizing, so between keys (int16
  // keys above all) a rotation is off unit length by up to ~1e-5 and three's matrices then scale
  // the bones; the glTF spec's sampler (and the Rust runtime) normalizes. With `normalize` every
  // rotation the clip animates is made unit before the pass, so bone lengths are exact and the
  // pass starts from the spec's pose to rounding.
  const animated = normalize ? [...rotated].filter((k) => Number.isInteger(k) && objects[k]).map((k) => objects[k]) : [];
  const sampled = () => {
    for (const [j, s] of joints) {
      const q = objects[j].quaternion;
      const held = s.post !== null && q.x === s.post[0] && q.y === s.post[1] && q.z === s.post[2] && q.w === s.post[3];
      if (s.animated && !held) s.pre = q.toArray();
      else q.fromArray(s.pre);
      s.post = null;
    }
  };

  const local = (k) => {
    const o = objects[k];
    return { r: [o.quaternion.x, o.quaternion.y, o.quaternion.z, o.quaternion.w], p: [o.position.x, o.position.y, o.position.z] };
  };
  // World transform of node k in the space of the glTF scene's root nodes, composed from the top
  // down as the Rust runtime does (world = parent world * local).
  const world = (k) => {
    const path = [];
    for (let i = k, guard = 0; i >= 0 && guard <= jsonNodes.length; i = parents[i], guard++) path.push(i);
    let w = local(path[path.length - 1]);
    for (let i = path.length - 2; i >= 0; i--) {
      const l = local(path[i]);
      w = { r: qmul(w.r, l.r), p: add(w.p, qrot(w.r, l.p)) };
    }
    return w;
  };

  const self = {
    chains,
    enabled: true,
    /** Runs the pass on the current pose (call after `mixer.update`). */
    applyIK() {
      sampled();
      for (const o of animated) {
        const q = o.quaternion;
        const u = sanitize([q.x, q.y, q.z, q.w]);
        if (u[0] !== q.x || u[1] !== q.y || u[2] !== q.z || u[3] !== q.w) q.set(u[0], u[1], u[2], u[3]);
      }
      if (!self.enabled) return;
      for (const c of chains) {
        const p = parents[c.chain[0]];
        const parentWorld = p >= 0 ? world(p) : { r: QID, p: ZERO };
        const target = world(c.target);
        const locals = c.chain.map(local);
        let solution;
        if (c.solver === 'two_bone') {
          solution = twoBone(parentWorld, locals, target.p, target.r);
        } else {
          let len = 0;
          for (let i = 1; i < locals.length; i++) len += length(locals[i].p);
          solution = ccd(parentWorld, locals, target.p, target.r, 1e-6 * rmax(len, MIN_POSITIVE), CCD_ITERATIONS);
        }
        c.chain.forEach((j, i) => {
          const q = solution.rotations[i];
          objects[j].quaternion.set(q[0], q[1], q[2], q[3]);
          joints.get(j).post = q;
        });
      }
    },
  };
  return self;
}
