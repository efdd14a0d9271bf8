// solvers-test.mjs: twoBone / ccd of bvh2gltf-ik.mjs against crates/runtime/src/ik.rs on the cases
// the Rust integration test writes (external_tools::three_js_solvers_match_ik_rs_on_edge_cases:
// random limbs and spines and every degenerate case ik.rs has a rule for). Needs no three.js.
//
// usage: node solvers-test.mjs CASES.json   (prints per-kind figures, then PASS or FAIL)
import fs from 'node:fs';
import { twoBone, ccd } from './bvh2gltf-ik.mjs';

// Rotations may differ by rounding, amplified where a limb is nearly straight; the rules
// (which branch, which hemisphere, keep-the-input) must come out the same.
const TOL = 1e-9;
const cases = JSON.parse(fs.readFileSync(process.argv[2], 'utf8'));
const tr = (t) => ({ r: t.r, p: t.p });
const stats = {};
const failures = [];
cases.forEach((c, i) => {
  const tol = c.tolerance === 'NaN' ? NaN : c.tolerance;
  const sol = c.kind === 'two_bone'
    ? twoBone(tr(c.parent), c.locals.map(tr), c.target, c.target_rot)
    : ccd(tr(c.parent), c.locals.map(tr), c.target, c.target_rot, tol, c.iterations);
  let rot = 0;
  let exact = sol.rotations.length === c.rotations.length;
  c.rotations.forEach((q, j) => q.forEach((x, k) => {
    const d = Math.abs(x - (sol.rotations[j]?.[k] ?? NaN));
    rot = Number.isNaN(d) || d > rot ? (Number.isNaN(d) ? Infinity : d) : rot;
    exact &&= d === 0;
  }));
  const want = c.position_error ?? Infinity;
  const err = want === sol.positionError ? 0 : Math.abs(want - sol.positionError);
  const s = (stats[c.kind] ??= { cases: 0, exact: 0, maxRot: 0, maxErr: 0 });
  s.cases++;
  if (exact) s.exact++;
  s.maxRot = Math.max(s.maxRot, rot);
  s.maxErr = Math.max(s.maxErr, Number.isNaN(err) ? Infinity : err);
  if (!(rot <= TOL && err <= TOL)) failures.push(`case ${i} (${c.kind}): rotation diff ${rot}, error diff ${err}`);
});
for (const [k, s] of Object.entries(stats)) {
  console.log(`${k}: ${s.cases} cases, ${s.exact} bit-identical, max rotation component diff ${s.maxRot.toExponential(2)}, max position-error diff ${s.maxErr.toExponential(2)}`);
}
failures.slice(0, 20).forEach((f) => console.log('  ' + f));
const total = Object.values(stats).reduce((n, s) => n + s.cases, 0);
console.log(`${failures.length || total === 0 ? 'FAIL' : 'PASS'} cases=${total} failures=${failures.length} tol=${TOL}`);
process.exit(failures.length || total === 0 ? 1 : 0);
