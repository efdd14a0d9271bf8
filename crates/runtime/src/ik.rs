//! Inverse kinematics over local joint transforms (f64): analytic two-bone IK and cyclic
//! coordinate descent (CCD).
//!
//! Conventions: a joint's world transform is its parent's world transform times its local
//! transform, where local = translate(t) * rotate(q) (no scale). A chain is given as the world
//! [`Transform`] of the chain root's parent plus the local [`Transform`]s of the chain joints from
//! the root to the effector (last element).
//! The effector's world position is where the last joint sits; its world orientation is the
//! accumulated rotation including its own local rotation.
//!
//! Every solver is deterministic, never panics and never produces NaN for finite input: input
//! rotations are normalized first (a zero or non-finite quaternion counts as the identity), and
//! whenever a step is geometrically undefined (zero-length bone, target on a pivot joint) that step
//! is skipped, so the corresponding input rotations come back unchanged. A chain whose effector
//! already sits on the target is returned untouched ("IK at key times is a no-op"), and every
//! output quaternion is put in the same hemisphere as its input (`dot >= 0`).

use bvh2gltf_core::Transform;
use glam::{DQuat, DVec3, DVec4};
use std::f64::consts::PI;

/// Relative size (times the chain length) under which distances count as zero.
const REL_EPS: f64 = 1e-12;

/// `|sin|` of the current mid-joint angle under which the limb counts as straight or folded and
/// the bend plane is taken from the mid joint's frame instead of the pose.
const STRAIGHT_SIN: f64 = 1e-9;

/// Result of an IK solve: new local rotations for each joint of the chain (same order as input) and the remaining position error.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct IkSolution {
    /// New local rotation of every chain joint, in input order (normalized, same hemisphere as the input).
    pub rotations: Vec<DQuat>,
    /// Distance from the effector's solved world position to the target position.
    pub position_error: f64,
}

/// Analytic two-bone IK (e.g. shoulder-elbow-wrist): moves the effector (`locals[2]`) onto `target_pos`, keeping the bend plane (swivel/pole) of the input pose; then, if `target_rot` is Some, sets the effector's local rotation so its world orientation equals target_rot.
///
/// Algorithm: the mid joint is rotated about the bend-plane normal until the upper-to-effector
/// distance equals the (clamped) upper-to-target distance (interior angle from a numerically
/// stable law of cosines), then the upper joint is rotated by the minimal rotation taking the
/// upper-to-effector direction onto the upper-to-target direction. A target inside the inner
/// radius `|l1 - l2|` or beyond `l1 + l2` gets the fully folded / stretched limb aimed at it. The
/// bend-plane normal is `(mid - upper) x (end - mid)`; for a straight or folded limb it is taken
/// from the mid joint's own frame (its local basis axis least aligned with the lower bone), so the
/// choice is deterministic and follows the joint smoothly from frame to frame.
pub fn two_bone(
    parent: Transform,
    locals: &[Transform; 3],
    target_pos: DVec3,
    target_rot: Option<DQuat>,
) -> IkSolution {
    let inputs = [
        sanitize(locals[0].rotation),
        sanitize(locals[1].rotation),
        sanitize(locals[2].rotation),
    ];
    let parent_rot = sanitize(parent.rotation);
    let parent_pos = parent.translation;
    let finite = parent_pos.is_finite()
        && target_pos.is_finite()
        && locals.iter().all(|l| l.translation.is_finite());
    if !finite {
        return IkSolution {
            rotations: inputs.to_vec(),
            position_error: f64::INFINITY,
        };
    }

    let [t0, t1, t2] = [
        locals[0].translation,
        locals[1].translation,
        locals[2].translation,
    ];
    let l1 = norm(t1);
    let l2 = norm(t2);
    let tiny = REL_EPS * (l1 + l2);

    // Current pose, with the bone vectors computed directly from the rotations (independent of
    // how far from the origin the chain sits); the sums run in `chain_world`'s order, so a target
    // taken from `chain_world` matches the current effector bit for bit.
    let r0 = parent_rot * inputs[0];
    let a = parent_pos + parent_rot * t0;
    let upper_bone = r0 * t1;
    let r1 = r0 * inputs[1];
    let lower_bone = r1 * t2;
    let current = a + upper_bone + lower_bone;
    let start_error = norm(current - target_pos);
    // "Already there": within the relative epsilon of the chain, or within the rounding of the
    // world coordinates themselves when the chain sits far from the origin.
    let already_there = REL_EPS * (l1 + l2) + 16.0 * f64::EPSILON * (norm(a) + norm(target_pos));

    let mut q = inputs;
    // World rotation of the mid joint for the rotations in `q`.
    let mut mid_world = r1;
    let to_target = target_pos - a;
    let target_dist = norm(to_target);
    let solvable = l1.is_finite() && l2.is_finite() && target_dist.is_finite();
    if solvable && start_error > already_there && target_dist > tiny {
        let mut solved = inputs;
        let mut solved_mid = r1;
        let mut lower = lower_bone;
        let mut bend_axis = DVec3::X;
        if let (true, Some(u), Some(v)) = (l1 > tiny && l2 > tiny, unit(-upper_bone), unit(lower)) {
            // Bend the mid joint about the bend-plane normal until |end - upper| is right.
            let cross = u.cross(v);
            let sin = cross.length();
            bend_axis = if sin > STRAIGHT_SIN {
                cross / sin
            } else {
                perpendicular(u, mid_frame_hinge(r1, t2))
            };
            let current_angle = sin.atan2(u.dot(v));
            let wanted = clamp(target_dist, (l1 - l2).abs(), l1 + l2);
            let delta = triangle_angle(l1, l2, wanted) - current_angle;
            if delta != 0.0 {
                let bend = DQuat::from_axis_angle(bend_axis, delta);
                solved[1] = (r0.inverse() * bend * r1).normalize();
                solved_mid = bend * r1;
                lower = bend * lower;
            }
        }
        // Swing the upper joint so the effector direction meets the target direction.
        let reach = upper_bone + lower;
        if norm(reach) > tiny {
            let swing = arc(reach, to_target, bend_axis);
            solved[0] = (parent_rot.inverse() * swing * r0).normalize();
            solved_mid = swing * solved_mid;
        }
        // Keep the input pose if the solve did not improve it (only in degenerate geometry).
        let new_error = effector_error(parent_rot, parent_pos, locals, &solved, target_pos);
        if new_error <= start_error {
            q = solved;
            mid_world = solved_mid;
        }
    }
    if let Some(rot) = valid_rotation(target_rot) {
        q[2] = (mid_world.inverse() * rot).normalize();
    }

    for (out, input) in q.iter_mut().zip(inputs.iter()) {
        *out = same_hemisphere(*out, *input);
    }
    let position_error = effector_error(parent_rot, parent_pos, locals, &q, target_pos);
    IkSolution {
        rotations: q.to_vec(),
        position_error: not_nan(position_error),
    }
}

/// Cyclic coordinate descent for chains of any length (>= 2 joints): iterates from the joint before the effector back to the chain root, rotating each so the effector approaches target_pos; stops at `tolerance` or `max_iterations`; then matches target_rot on the effector as above.
///
/// A pass that no longer reduces the error also stops the iteration (CCD's error never grows, so
/// this only ends passes that would change nothing, e.g. for an unreachable target). A chain of
/// one joint can only get its orientation matched; for an empty chain the error is measured from
/// the parent position.
pub fn ccd(
    parent: Transform,
    locals: &[Transform],
    target_pos: DVec3,
    target_rot: Option<DQuat>,
    tolerance: f64,
    max_iterations: usize,
) -> IkSolution {
    let inputs: Vec<DQuat> = locals.iter().map(|l| sanitize(l.rotation)).collect();
    let parent = Transform {
        rotation: sanitize(parent.rotation),
        translation: parent.translation,
    };
    let finite = parent.translation.is_finite()
        && target_pos.is_finite()
        && locals.iter().all(|l| l.translation.is_finite());
    if !finite {
        return IkSolution {
            rotations: inputs,
            position_error: f64::INFINITY,
        };
    }
    let n = locals.len();
    if n == 0 {
        return IkSolution {
            rotations: inputs,
            position_error: not_nan(norm(parent.translation - target_pos)),
        };
    }

    let translations: Vec<DVec3> = locals.iter().map(|l| l.translation).collect();
    let scale: f64 = translations.iter().skip(1).map(|t| norm(*t)).sum();
    let tiny = REL_EPS * scale;
    let tolerance = if tolerance.is_nan() {
        0.0
    } else {
        tolerance.max(0.0)
    };
    let mut q = inputs.clone();
    let mut world = compose(parent, &translations, &q);
    let mut error = norm(world[n - 1].translation - target_pos);
    // As in `two_bone`: "already there" also covers the rounding of far-from-origin coordinates.
    let rounding = 16.0 * f64::EPSILON * (norm(world[0].translation) + norm(target_pos));
    let stop = tolerance.max(tiny + rounding);
    if n >= 2 && error > stop {
        let root = world[0].translation;
        let mut best = (q.clone(), error);
        let mut kicked = false;
        for _ in 0..max_iterations {
            // Joints before `i` do not move while joint `i` turns, so one world pass serves
            // the whole sweep; only the effector position needs tracking.
            let mut effector = world[n - 1].translation;
            for i in (0..n - 1).rev() {
                let pivot = world[i].translation;
                let to_effector = effector - pivot;
                let to_target = target_pos - pivot;
                if norm(to_effector) <= tiny || norm(to_target) <= tiny {
                    continue;
                }
                let turn = arc(to_effector, to_target, DVec3::X);
                let parent_world = if i == 0 {
                    parent.rotation
                } else {
                    world[i - 1].rotation
                };
                q[i] = (parent_world.inverse() * turn * world[i].rotation).normalize();
                effector = pivot + turn * to_effector;
            }
            world = compose(parent, &translations, &q);
            let new_error = norm(world[n - 1].translation - target_pos);
            let progressed = new_error < error - tiny;
            error = new_error;
            if error < best.1 {
                best = (q.clone(), error);
            }
            if error <= stop {
                break;
            }
            if !progressed {
                // Stuck. The one case worth a second start is a straight chain aimed along the
                // line of a nearer target (every joint sees effector and target in line): bend
                // it once, deterministically, and go on. The best pose seen is what is returned.
                let reachable = norm(target_pos - root) < scale - tiny;
                if kicked || n < 3 || !reachable {
                    break;
                }
                kicked = true;
                kick(&mut q, &world, &translations);
                world = compose(parent, &translations, &q);
                error = norm(world[n - 1].translation - target_pos);
            }
        }
        if best.1 < error {
            q = best.0;
            world = compose(parent, &translations, &q);
            error = best.1;
        }
    }
    if let Some(rot) = valid_rotation(target_rot) {
        let parent_world = if n >= 2 {
            world[n - 2].rotation
        } else {
            parent.rotation
        };
        q[n - 1] = (parent_world.inverse() * rot).normalize();
    }
    for (out, input) in q.iter_mut().zip(inputs.iter()) {
        *out = same_hemisphere(*out, *input);
    }
    IkSolution {
        rotations: q,
        position_error: not_nan(error),
    }
}

/// World position and rotation of every joint of a chain (helper for callers and tests).
///
/// Returns the world transform of every joint, in input order; rotations are normalized first
/// (a zero or non-finite quaternion counts as the identity).
pub fn chain_world(parent: Transform, locals: &[Transform]) -> Vec<Transform> {
    let translations: Vec<DVec3> = locals.iter().map(|l| l.translation).collect();
    let rotations: Vec<DQuat> = locals.iter().map(|l| sanitize(l.rotation)).collect();
    let parent = Transform {
        rotation: sanitize(parent.rotation),
        translation: parent.translation,
    };
    compose(parent, &translations, &rotations)
}

/// Angle by which [`ccd`] bends a stuck (straight) chain before iterating on.
const KICK_ANGLE: f64 = 0.5;

/// Bends the middle movable joint of a chain (not the root, whose turn cannot change the chain's
/// reach) by [`KICK_ANGLE`] about an axis perpendicular to its bone, taken from its own frame.
fn kick(q: &mut [DQuat], world: &[Transform], translations: &[DVec3]) {
    let n = q.len();
    if n < 3 {
        return;
    }
    let k = ((n - 1) / 2).max(1);
    let rot = world[k].rotation;
    let Some(bone) = unit(rot * translations[k + 1]) else {
        return;
    };
    let axis = perpendicular(bone, mid_frame_hinge(rot, translations[k + 1]));
    let turn = DQuat::from_axis_angle(axis, KICK_ANGLE);
    q[k] = (world[k - 1].rotation.inverse() * turn * rot).normalize();
}

/// World transforms of a chain from already-sanitized parts.
fn compose(parent: Transform, translations: &[DVec3], rotations: &[DQuat]) -> Vec<Transform> {
    let (mut rot, mut pos) = (parent.rotation, parent.translation);
    translations
        .iter()
        .zip(rotations.iter())
        .map(|(t, r)| {
            pos += rot * *t;
            rot *= *r;
            Transform {
                rotation: rot,
                translation: pos,
            }
        })
        .collect()
}

/// Distance from the effector of a three-joint chain with `rotations` to `target`.
fn effector_error(
    parent_rot: DQuat,
    parent_pos: DVec3,
    locals: &[Transform; 3],
    rotations: &[DQuat; 3],
    target: DVec3,
) -> f64 {
    let translations = [
        locals[0].translation,
        locals[1].translation,
        locals[2].translation,
    ];
    let parent = Transform {
        rotation: parent_rot,
        translation: parent_pos,
    };
    let world = compose(parent, &translations, rotations);
    norm(world[2].translation - target)
}

/// Unit quaternion for `q`; the identity for a zero or non-finite quaternion.
fn sanitize(q: DQuat) -> DQuat {
    if !q.is_finite() {
        return DQuat::IDENTITY;
    }
    // Already unit (to rounding): keep it bit-for-bit, so no-op solves return their input.
    if (q.length_squared() - 1.0).abs() <= 4.0 * f64::EPSILON {
        return q;
    }
    let v = DVec4::from(q);
    let m = v.abs().max_element();
    if m == 0.0 {
        return DQuat::IDENTITY;
    }
    // Pre-scaling keeps tiny or huge quaternions from under/overflowing the length.
    let v = v / m;
    DQuat::from_vec4(v / v.length())
}

/// The caller's target rotation, normalized, if it is usable.
fn valid_rotation(q: Option<DQuat>) -> Option<DQuat> {
    match q {
        Some(q) if q.is_finite() && q.length_squared() > 0.0 => Some(sanitize(q)),
        _ => None,
    }
}

/// `q` or `-q`, whichever lies in the hemisphere of `reference`.
fn same_hemisphere(q: DQuat, reference: DQuat) -> DQuat {
    if q.dot(reference) < 0.0 {
        -q
    } else {
        q
    }
}

/// Length of `v`, without overflow or underflow for huge or tiny components.
fn norm(v: DVec3) -> f64 {
    let m = v.abs().max_element();
    if m > 0.0 && m.is_finite() {
        m * (v / m).length()
    } else if v.is_nan() {
        f64::NAN
    } else {
        m
    }
}

/// Direction of `v`, or `None` when it is zero or not finite (robust against under/overflow).
fn unit(v: DVec3) -> Option<DVec3> {
    let m = v.abs().max_element();
    if !(m > 0.0 && m.is_finite()) || v.is_nan() {
        return None;
    }
    let w = v / m;
    Some(w / w.length())
}

/// `x` limited to `[lo, hi]` (never panics; `lo` wins if the bounds cross).
fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    x.min(hi).max(lo)
}

/// A NaN error (from overflowing coordinates) reported as infinite instead.
fn not_nan(x: f64) -> f64 {
    if x.is_nan() {
        f64::INFINITY
    } else {
        x
    }
}

/// Unit vector perpendicular to the unit vector `dir`, as close to `hint` as possible.
fn perpendicular(dir: DVec3, hint: DVec3) -> DVec3 {
    match unit(hint).and_then(|h| unit(h - dir * dir.dot(h))) {
        Some(p) if (p - dir * dir.dot(p)).length() > 0.5 => p,
        _ => dir.any_orthonormal_vector(),
    }
}

/// Hinge axis suggested by the mid joint's frame (world space): its local basis axis least
/// aligned with the lower bone, made perpendicular to that bone.
fn mid_frame_hinge(mid_world: DQuat, lower_bone_local: DVec3) -> DVec3 {
    let a = lower_bone_local.abs();
    let axis = if a.x <= a.y && a.x <= a.z {
        DVec3::X
    } else if a.y <= a.z {
        DVec3::Y
    } else {
        DVec3::Z
    };
    let b = unit(lower_bone_local).unwrap_or(DVec3::ZERO);
    mid_world * (axis - b * b.dot(axis))
}

/// Minimal rotation taking the direction of `from` onto the direction of `to`; a half turn
/// about (`fallback_axis` made perpendicular to `from`) when they are opposite; the identity when
/// either is zero. Axis-angle with `atan2` keeps it accurate near both 0 and 180 degrees.
fn arc(from: DVec3, to: DVec3, fallback_axis: DVec3) -> DQuat {
    let (Some(f), Some(t)) = (unit(from), unit(to)) else {
        return DQuat::IDENTITY;
    };
    let cross = f.cross(t);
    let sin = cross.length();
    let cos = f.dot(t);
    if sin <= 1e-15 {
        if cos > 0.0 {
            DQuat::IDENTITY
        } else {
            DQuat::from_axis_angle(perpendicular(f, fallback_axis), PI)
        }
    } else {
        DQuat::from_axis_angle(cross / sin, sin.atan2(cos))
    }
}

/// Angle between the sides `a` and `b` of a triangle whose third side is `c` (clamped to a valid
/// triangle), by Kahan's formula, accurate also for needle-like (straight or folded) triangles.
fn triangle_angle(a: f64, b: f64, c: f64) -> f64 {
    let (a, b) = if a >= b { (a, b) } else { (b, a) };
    // The angle is scale-free: bring extreme scales near 1 to avoid under/overflow.
    let m = a.max(c);
    if !(m > 0.0 && m.is_finite()) || b.is_nan() {
        return 0.0;
    }
    let (a, b, c) = if (1e-100..=1e100).contains(&m) {
        (a, b, c)
    } else {
        (a / m, b / m, c / m)
    };
    let c = clamp(c, a - b, a + b);
    let mu = if b >= c { c - (a - b) } else { b - (a - c) };
    let num = ((a - b) + c) * mu.max(0.0);
    let den = (a + (b + c)) * ((a - c) + b);
    if den <= 0.0 {
        return if num > 0.0 { PI } else { 0.0 };
    }
    2.0 * (num / den).max(0.0).sqrt().atan()
}

#[cfg(test)]
mod tests {
    use super::*;

    use bvh2gltf_core::rng::Rng;

    /// Random directions and rotations drawn from the tests' generator.
    trait Draw {
        fn direction(&mut self) -> DVec3;
        fn quat(&mut self, max_angle: f64) -> DQuat;
    }

    impl Draw for Rng {
        fn direction(&mut self) -> DVec3 {
            loop {
                let v = DVec3::new(
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                );
                let l = v.length();
                if l > 0.1 && l <= 1.0 {
                    return v / l;
                }
            }
        }
        /// Random rotation, in either hemisphere (so sign handling is exercised).
        fn quat(&mut self, max_angle: f64) -> DQuat {
            let axis = self.direction();
            let q = DQuat::from_axis_angle(axis, self.range(-max_angle, max_angle));
            if self.unit() < 0.5 {
                -q
            } else {
                q
            }
        }
    }

    /// A local transform: translate by `t`, then rotate by `q`.
    fn local(t: DVec3, q: DQuat) -> Transform {
        Transform {
            rotation: q,
            translation: t,
        }
    }

    /// A world frame: rotation `q` at position `p`.
    fn frame(q: DQuat, p: DVec3) -> Transform {
        Transform {
            rotation: q,
            translation: p,
        }
    }

    type Chain3 = (Transform, [Transform; 3]);

    fn random_limb(rng: &mut Rng) -> Chain3 {
        let parent = frame(rng.quat(PI), rng.direction() * rng.range(0.0, 3.0));
        let locals = [
            local(rng.direction() * rng.range(0.0, 0.5), rng.quat(PI)),
            local(rng.direction() * rng.range(0.3, 0.7), rng.quat(2.5)),
            local(rng.direction() * rng.range(0.3, 0.7), rng.quat(PI)),
        ];
        (parent, locals)
    }

    fn with_rotations(locals: &[Transform], rotations: &[DQuat]) -> Vec<Transform> {
        locals
            .iter()
            .zip(rotations)
            .map(|(l, r)| local(l.translation, *r))
            .collect()
    }

    fn solved_world(parent: Transform, locals: &[Transform], sol: &IkSolution) -> Vec<Transform> {
        chain_world(parent, &with_rotations(locals, &sol.rotations))
    }

    /// Rotation angle between two orientations (sign-insensitive).
    fn angle_between(a: DQuat, b: DQuat) -> f64 {
        let d = a.inverse() * b;
        2.0 * DVec3::new(d.x, d.y, d.z).length().atan2(d.w.abs())
    }

    fn assert_sane(sol: &IkSolution, inputs: &[Transform]) {
        assert_eq!(sol.rotations.len(), inputs.len());
        assert!(!sol.position_error.is_nan());
        for (q, input) in sol.rotations.iter().zip(inputs.iter().map(|l| &l.rotation)) {
            assert!(q.is_finite(), "non-finite rotation {q:?}");
            assert!((q.length() - 1.0).abs() < 1e-12, "not normalized {q:?}");
            if input.is_finite() && input.length() > 0.0 {
                assert!(
                    q.dot(*input) >= 0.0,
                    "hemisphere flipped {q:?} vs {input:?}"
                );
            }
        }
    }

    fn assert_same_rotations(sol: &IkSolution, locals: &[Transform], tol: f64) {
        assert_eq!(sol.rotations.len(), locals.len());
        assert_prefix_rotations(&sol.rotations, locals, tol);
    }

    fn assert_prefix_rotations(rotations: &[DQuat], locals: &[Transform], tol: f64) {
        for (q, input) in rotations.iter().zip(locals.iter().map(|l| &l.rotation)) {
            let diff = DVec4::from(*q) - DVec4::from(*input);
            assert!(
                diff.abs().max_element() <= tol,
                "rotation changed: {q:?} vs {input:?}"
            );
        }
    }

    fn upper_mid_end(world: &[Transform]) -> (DVec3, DVec3, DVec3) {
        (
            world[0].translation,
            world[1].translation,
            world[2].translation,
        )
    }

    #[test]
    fn two_bone_reaches_reachable_targets() {
        let mut rng = Rng::new(0x5eed);
        for case in 0..200 {
            let (parent, locals) = random_limb(&mut rng);
            let (l1, l2) = (
                locals[1].translation.length(),
                locals[2].translation.length(),
            );
            let a = chain_world(parent, &locals)[0].translation;
            let lo = (l1 - l2).abs();
            let hi = l1 + l2;
            let dist = rng.range(lo + 0.02 * (hi - lo), hi - 0.02 * (hi - lo));
            let target = a + rng.direction() * dist;
            let sol = two_bone(parent, &locals, target, None);
            assert_sane(&sol, &locals);
            let end = solved_world(parent, &locals, &sol)[2].translation;
            let err = (end - target).length();
            assert!(err <= 1e-9 * hi, "case {case}: error {err}");
            assert!((sol.position_error - err).abs() <= 1e-15);
            // The effector's local rotation is untouched without a target rotation.
            assert_eq!(sol.rotations[2], locals[2].rotation);
        }
    }

    #[test]
    fn two_bone_is_a_no_op_at_the_current_effector() {
        let mut rng = Rng::new(42);
        for _ in 0..100 {
            let (parent, locals) = random_limb(&mut rng);
            let world = chain_world(parent, &locals);
            let Transform {
                rotation: end_rot,
                translation: end_pos,
            } = world[2];
            let sol = two_bone(parent, &locals, end_pos, None);
            assert_same_rotations(&sol, &locals, 1e-12);
            let sol = two_bone(parent, &locals, end_pos, Some(end_rot));
            assert_same_rotations(&sol, &locals, 1e-12);
            assert!(sol.position_error <= 1e-15);
            // Also with the target a hair off the effector (below the early-exit epsilon).
            let sol = two_bone(
                parent,
                &locals,
                end_pos + DVec3::splat(1e-14),
                Some(end_rot),
            );
            assert_same_rotations(&sol, &locals, 1e-12);
        }
    }

    #[test]
    fn two_bone_small_target_moves_give_small_rotation_changes() {
        let mut rng = Rng::new(7);
        for _ in 0..100 {
            let (parent, locals) = random_limb(&mut rng);
            let end = chain_world(parent, &locals)[2].translation;
            let target = end + rng.direction() * 1e-9;
            let sol = two_bone(parent, &locals, target, None);
            let end_after = solved_world(parent, &locals, &sol)[2].translation;
            assert!((end_after - target).length() <= 1e-12);
            // Near-straight limbs need large angles for tiny moves; elsewhere changes are tiny.
            let w = chain_world(parent, &locals);
            let (a, b, c) = upper_mid_end(&w);
            let sin = (b - a).normalize().cross((c - b).normalize()).length();
            if sin > 0.05 {
                assert_same_rotations(&sol, &locals, 1e-6);
            }
        }
    }

    #[test]
    fn two_bone_unreachable_target_stretches_toward_it() {
        let mut rng = Rng::new(99);
        for case in 0..100 {
            let (parent, locals) = random_limb(&mut rng);
            let (l1, l2) = (
                locals[1].translation.length(),
                locals[2].translation.length(),
            );
            let a = chain_world(parent, &locals)[0].translation;
            let dir = rng.direction();
            let dist = (l1 + l2) * rng.range(1.01, 3.0);
            let target = a + dir * dist;
            let sol = two_bone(parent, &locals, target, None);
            assert_sane(&sol, &locals);
            let (a2, b2, c2) = upper_mid_end(&solved_world(parent, &locals, &sol));
            assert!((a2 - a).length() <= 1e-12);
            let expected = dist - (l1 + l2);
            assert!(
                (sol.position_error - expected).abs() <= 1e-9,
                "case {case}: {} vs {expected}",
                sol.position_error
            );
            // Fully extended and aimed at the target.
            assert!(((c2 - a2).length() - (l1 + l2)).abs() <= 1e-9);
            assert!((b2 - a2).normalize().dot(dir) >= 1.0 - 1e-12);
            assert!((c2 - a2).normalize().dot(dir) >= 1.0 - 1e-12);
        }
    }

    #[test]
    fn two_bone_target_inside_inner_radius_folds_toward_it() {
        let parent = frame(DQuat::IDENTITY, DVec3::ZERO);
        let locals = [
            local(DVec3::ZERO, DQuat::from_rotation_z(0.3)),
            local(DVec3::new(1.0, 0.0, 0.0), DQuat::from_rotation_z(0.8)),
            local(DVec3::new(0.4, 0.0, 0.0), DQuat::IDENTITY),
        ];
        let dir = DVec3::new(0.0, 1.0, 1.0).normalize();
        let target = dir * 0.2;
        let sol = two_bone(parent, &locals, target, None);
        assert_sane(&sol, &locals);
        assert!((sol.position_error - 0.4).abs() <= 1e-9);
        let end = solved_world(parent, &locals, &sol)[2].translation;
        assert!((end - dir * 0.6).length() <= 1e-9);
    }

    #[test]
    fn two_bone_straight_and_folded_limbs_bend_and_reach() {
        let parent = frame(DQuat::from_rotation_y(0.4), DVec3::new(0.1, 1.0, -0.2));
        let straight = [
            local(DVec3::new(0.0, 0.1, 0.0), DQuat::IDENTITY),
            local(DVec3::new(0.0, -0.45, 0.0), DQuat::IDENTITY),
            local(DVec3::new(0.0, -0.42, 0.0), DQuat::IDENTITY),
        ];
        let folded = [
            straight[0],
            local(straight[1].translation, DQuat::from_rotation_x(PI)),
            straight[2],
        ];
        for locals in [straight, folded] {
            let w = chain_world(parent, &locals);
            let (a, _, c) = upper_mid_end(&w);
            let line = (c - a).normalize();
            let targets = [
                // On the limb's line (needs the fallback bend axis) ...
                a + line * 0.6,
                a - line * 0.5,
                // ... and off it.
                a + line * 0.5 + parent.rotation * DVec3::new(0.2, 0.0, 0.1),
            ];
            for target in targets {
                let sol = two_bone(parent, &locals, target, None);
                assert_sane(&sol, &locals);
                let end = solved_world(parent, &locals, &sol)[2].translation;
                assert!(
                    (end - target).length() <= 1e-9 * 0.87,
                    "{end:?} vs {target:?}"
                );
            }
        }
    }

    #[test]
    fn two_bone_matches_target_rotation() {
        let mut rng = Rng::new(2024);
        for _ in 0..100 {
            let (parent, locals) = random_limb(&mut rng);
            let (l1, l2) = (
                locals[1].translation.length(),
                locals[2].translation.length(),
            );
            let a = chain_world(parent, &locals)[0].translation;
            let target = a + rng.direction() * rng.range((l1 - l2).abs() + 0.01, l1 + l2 - 0.01);
            let target_rot = rng.quat(PI);
            let sol = two_bone(parent, &locals, target, Some(target_rot));
            assert_sane(&sol, &locals);
            let Transform {
                rotation: end_rot,
                translation: end_pos,
            } = solved_world(parent, &locals, &sol)[2];
            assert!((end_pos - target).length() <= 1e-9 * (l1 + l2));
            assert!((end_rot.dot(target_rot).abs() - 1.0).abs() <= 1e-9);
            assert!(angle_between(end_rot, target_rot) <= 1e-9);
        }
    }

    #[test]
    fn two_bone_keeps_the_bend_plane_for_in_plane_targets() {
        let mut rng = Rng::new(31337);
        let mut checked = 0;
        for _ in 0..100 {
            let (parent, locals) = random_limb(&mut rng);
            let (a, b, c) = upper_mid_end(&chain_world(parent, &locals));
            let normal = (b - a).cross(c - b).normalize();
            // Move the target within the bend plane.
            let in_plane = (c - a).normalize();
            let across = normal.cross(in_plane);
            let target = c + in_plane * rng.range(-0.1, 0.05) + across * rng.range(-0.1, 0.1);
            let sol = two_bone(parent, &locals, target, None);
            let (a2, b2, c2) = upper_mid_end(&solved_world(parent, &locals, &sol));
            let dist = (target - a).length();
            let (l1, l2) = (
                locals[1].translation.length(),
                locals[2].translation.length(),
            );
            if dist > l1 + l2 - 1e-3 || dist < (l1 - l2).abs() + 1e-3 {
                continue; // stretched or folded: the bend plane is undefined
            }
            assert!((c2 - target).length() <= 1e-9);
            let normal2 = (b2 - a2).cross(c2 - b2).normalize();
            assert!(
                normal.dot(normal2) >= 1.0 - 1e-9,
                "{normal:?} vs {normal2:?}"
            );
            checked += 1;
        }
        assert!(checked >= 50, "only {checked} cases checked");
    }

    #[test]
    fn two_bone_keeps_the_mid_joint_on_its_side() {
        let mut rng = Rng::new(8);
        let mut checked = 0;
        for _ in 0..100 {
            let (parent, locals) = random_limb(&mut rng);
            let (a, b, c) = upper_mid_end(&chain_world(parent, &locals));
            let pole = |a: DVec3, b: DVec3, end: DVec3| {
                let axis = (end - a).normalize();
                let ab = b - a;
                ab - axis * axis.dot(ab)
            };
            let before = pole(a, b, c);
            let target = c + rng.direction() * 0.1;
            let (l1, l2) = (
                locals[1].translation.length(),
                locals[2].translation.length(),
            );
            let dist = (target - a).length();
            if dist > l1 + l2 - 1e-3 || dist < (l1 - l2).abs() + 1e-3 {
                continue; // stretched or folded: no side to keep
            }
            let sol = two_bone(parent, &locals, target, None);
            let (a2, b2, c2) = upper_mid_end(&solved_world(parent, &locals, &sol));
            let after = pole(a2, b2, c2);
            assert!(
                before.dot(after) > 0.0,
                "mid joint switched sides: {before:?} -> {after:?}"
            );
            checked += 1;
        }
        assert!(checked >= 50, "only {checked} cases checked");
    }

    #[test]
    fn two_bone_survives_degenerate_input() {
        let parent = frame(DQuat::IDENTITY, DVec3::ZERO);
        let good = [
            local(DVec3::new(0.0, 0.0, 0.0), DQuat::from_rotation_x(0.2)),
            local(DVec3::new(0.5, 0.0, 0.0), DQuat::from_rotation_z(0.7)),
            local(DVec3::new(0.5, 0.0, 0.0), DQuat::from_rotation_y(-0.3)),
        ];
        // Target on the upper joint: nothing to do, inputs returned.
        let sol = two_bone(parent, &good, DVec3::ZERO, None);
        assert_sane(&sol, &good);
        assert_same_rotations(&sol, &good, 1e-15);
        // Zero-length bones everywhere.
        let zero = [
            local(DVec3::ZERO, good[0].rotation),
            local(DVec3::ZERO, good[1].rotation),
            local(DVec3::ZERO, good[2].rotation),
        ];
        let sol = two_bone(parent, &zero, DVec3::ONE, Some(DQuat::IDENTITY));
        assert_sane(&sol, &zero);
        assert_prefix_rotations(&sol.rotations[..2], &zero[..2], 1e-15);
        assert!((sol.position_error - 3f64.sqrt()).abs() < 1e-12);
        // One zero-length bone: the remaining bone is still aimed at the target.
        let one = [good[0], local(DVec3::ZERO, good[1].rotation), good[2]];
        let sol = two_bone(parent, &one, DVec3::new(0.0, 2.0, 0.0), None);
        assert_sane(&sol, &one);
        let end = solved_world(parent, &one, &sol)[2].translation;
        assert!((end - DVec3::new(0.0, 0.5, 0.0)).length() < 1e-12);
        // Zero, non-normalized and negative-w quaternions.
        let odd = [
            local(good[0].translation, DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0)),
            local(good[1].translation, DQuat::from_xyzw(0.0, 0.0, 3.0, -4.0)),
            local(
                good[2].translation,
                DQuat::from_xyzw(0.0, 0.0, 0.0, -1e-200),
            ),
        ];
        for target in [DVec3::new(0.3, 0.4, 0.1), DVec3::new(5.0, 0.0, 0.0)] {
            let sol = two_bone(
                parent,
                &odd,
                target,
                Some(DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0)),
            );
            assert_eq!(sol.rotations.len(), 3);
            assert!(!sol.position_error.is_nan());
            for q in &sol.rotations {
                assert!(q.is_finite() && (q.length() - 1.0).abs() < 1e-12);
            }
            assert!(sol.rotations[1].dot(odd[1].rotation) >= 0.0);
            assert!(sol.rotations[2].dot(odd[2].rotation) >= 0.0);
        }
        // Non-finite input is returned as is, never NaN rotations.
        let sol = two_bone(parent, &good, DVec3::new(f64::NAN, 0.0, 0.0), None);
        assert_same_rotations(&sol, &good, 0.0);
        assert_eq!(sol.position_error, f64::INFINITY);
        // Huge and tiny scales.
        for s in [1e-150, 1e-6, 1e6, 1e150] {
            let scaled: [Transform; 3] = [
                local(good[0].translation * s, good[0].rotation),
                local(good[1].translation * s, good[1].rotation),
                local(good[2].translation * s, good[2].rotation),
            ];
            let target = DVec3::new(0.2, 0.5, 0.3) * s;
            let sol = two_bone(parent, &scaled, target, None);
            assert_sane(&sol, &scaled);
            assert!(
                sol.position_error <= 1e-9 * s,
                "scale {s:e}: {:e}",
                sol.position_error
            );
        }
    }

    #[test]
    fn two_bone_is_a_no_op_far_from_the_origin_and_deterministic() {
        let mut rng = Rng::new(4096);
        let mut rounding_seen = false;
        for case in 0..60 {
            let (mut parent, locals) = random_limb(&mut rng);
            let far = if case % 2 == 0 { 1.0e4 } else { 1.0e6 };
            parent.translation = DVec3::new(1.0, -0.3, 2.5) * far + rng.direction() * 100.0;
            // The target comes from a differently ordered (nested) composition, so it differs
            // from the effector by world-coordinate rounding only.
            let (t0, t1, t2) = (
                locals[0].translation,
                locals[1].translation,
                locals[2].translation,
            );
            let (q0, q1) = (locals[0].rotation, locals[1].rotation);
            let target = parent.translation + parent.rotation * (t0 + q0 * (t1 + q1 * t2));
            let end = chain_world(parent, &locals)[2].translation;
            assert!((end - target).length() < 1e-12 * far);
            rounding_seen |= end != target;
            let sol = two_bone(parent, &locals, target, None);
            assert_same_rotations(&sol, &locals, 1e-12);
            // A real move far from the origin is still solved, and solving is deterministic.
            let moved = target + rng.direction() * 0.05;
            let sol = two_bone(parent, &locals, moved, None);
            assert_eq!(sol, two_bone(parent, &locals, moved, None));
            let end = solved_world(parent, &locals, &sol)[2].translation;
            let reach = locals[1].translation.length() + locals[2].translation.length();
            let dist = (moved - chain_world(parent, &locals)[0].translation).length();
            if dist < reach
                && dist > (locals[1].translation.length() - locals[2].translation.length()).abs()
            {
                assert!((end - moved).length() <= 1e-14 * far);
            }
        }
        assert!(rounding_seen);
    }

    #[test]
    fn two_bone_is_frame_independent_including_straight_limbs() {
        // Turning and moving the whole chain (its parent) must not change the local solution:
        // the bend plane, also the fallback one of a straight limb, comes from the chain itself.
        let mut rng = Rng::new(555);
        let straight = [
            local(DVec3::new(0.0, 0.1, 0.0), rng.quat(PI)),
            local(DVec3::new(0.0, -0.45, 0.0), DQuat::IDENTITY),
            local(DVec3::new(0.0, -0.42, 0.0), rng.quat(PI)),
        ];
        for case in 0..40 {
            let (parent, locals) = if case % 2 == 0 {
                (frame(rng.quat(PI), rng.direction()), straight)
            } else {
                random_limb(&mut rng)
            };
            let w = chain_world(parent, &locals);
            let a = w[0].translation;
            // On the limb's line for the straight limb (fallback axis), anywhere otherwise.
            let target = if case % 2 == 0 {
                a + (w[2].translation - a) * 0.7
            } else {
                a + rng.direction() * 0.5
            };
            let g = frame(rng.quat(PI), rng.direction() * 2.0);
            let moved_parent = frame(
                g.rotation * parent.rotation,
                g.rotation * parent.translation + g.translation,
            );
            let sol = two_bone(parent, &locals, target, None);
            let sol2 = two_bone(
                moved_parent,
                &locals,
                g.rotation * target + g.translation,
                None,
            );
            assert!((sol.position_error - sol2.position_error).abs() <= 1e-9);
            for (q, q2) in sol.rotations.iter().zip(&sol2.rotations) {
                assert!(
                    angle_between(*q, *q2) <= 1e-9,
                    "case {case}: {q:?} vs {q2:?}"
                );
            }
        }
    }

    fn spine(rng: &mut Rng) -> (Transform, Vec<Transform>) {
        let parent = frame(rng.quat(0.5), DVec3::new(0.0, 1.0, 0.0));
        let locals = (0..4)
            .map(|i| {
                let t = if i == 0 {
                    DVec3::ZERO
                } else {
                    DVec3::new(0.0, 0.25, 0.0)
                };
                local(t, rng.quat(0.4))
            })
            .collect();
        (parent, locals)
    }

    #[test]
    fn ccd_reaches_reachable_targets_on_a_spine() {
        let mut rng = Rng::new(12345);
        for case in 0..50 {
            let (parent, locals) = spine(&mut rng);
            // A target reachable by construction: the effector of another pose of the chain.
            let other: Vec<Transform> = locals
                .iter()
                .map(|l| local(l.translation, rng.quat(0.8)))
                .collect();
            let mut target = chain_world(parent, &other)[3].translation;
            // CCD crawls near full stretch; keep the target inside 90% of the reach.
            let base = chain_world(parent, &locals)[0].translation;
            let offset = target - base;
            if offset.length() > 0.9 * 0.75 {
                target = base + offset * (0.9 * 0.75 / offset.length());
            }
            let sol = ccd(parent, &locals, target, None, 1e-7, 10_000);
            assert_sane(&sol, &locals);
            let end = solved_world(parent, &locals, &sol)[3].translation;
            let err = (end - target).length();
            assert!(err <= 1e-6, "case {case}: error {err}");
            assert!((sol.position_error - err).abs() <= 1e-15);
            assert_eq!(sol.rotations[3], locals[3].rotation);
        }
    }

    #[test]
    fn ccd_is_a_no_op_at_the_current_effector() {
        let mut rng = Rng::new(5);
        for _ in 0..20 {
            let (parent, locals) = spine(&mut rng);
            let Transform {
                rotation: end_rot,
                translation: end_pos,
            } = chain_world(parent, &locals)[3];
            let sol = ccd(parent, &locals, end_pos, Some(end_rot), 1e-9, 100);
            assert_same_rotations(&sol, &locals, 1e-12);
            let sol = ccd(parent, &locals, end_pos, None, 0.0, 100);
            assert_same_rotations(&sol, &locals, 0.0);
        }
    }

    #[test]
    fn ccd_matches_target_rotation_and_handles_edge_cases() {
        let mut rng = Rng::new(77);
        let (parent, locals) = spine(&mut rng);
        let target = DVec3::new(0.2, 1.6, 0.1);
        let target_rot = rng.quat(PI);
        let sol = ccd(parent, &locals, target, Some(target_rot), 1e-9, 10_000);
        assert_sane(&sol, &locals);
        let Transform {
            rotation: end_rot,
            translation: end_pos,
        } = solved_world(parent, &locals, &sol)[3];
        assert!((end_pos - target).length() <= 1e-8);
        assert!(angle_between(end_rot, target_rot) <= 1e-9);

        // Unreachable: the chain ends up stretched toward the target.
        let far = DVec3::new(3.0, 2.0, 0.0);
        let sol = ccd(parent, &locals, far, None, 1e-9, 10_000);
        assert_sane(&sol, &locals);
        let base = chain_world(parent, &locals)[0].translation;
        let expected = (far - base).length() - 0.75;
        assert!((sol.position_error - expected).abs() <= 1e-6);

        // Two joints: a single swing aims the bone at the target.
        let two = &locals[2..];
        let base = chain_world(parent, two)[0].translation;
        let sol = ccd(
            parent,
            two,
            base + DVec3::new(0.0, 0.0, 0.25),
            None,
            1e-12,
            10,
        );
        assert_sane(&sol, two);
        assert!(sol.position_error <= 1e-12);

        // One joint and empty chains; zero iterations; NaN tolerance.
        let sol = ccd(parent, &locals[..1], target, Some(target_rot), 1e-9, 10);
        assert_eq!(sol.rotations.len(), 1);
        let rot = solved_world(parent, &locals[..1], &sol)[0].rotation;
        assert!(angle_between(rot, target_rot) <= 1e-9);
        let sol = ccd(parent, &[], target, None, 1e-9, 10);
        assert!(sol.rotations.is_empty());
        assert!((sol.position_error - (target - parent.translation).length()).abs() < 1e-15);
        let sol = ccd(parent, &locals, target, None, 1e-9, 0);
        assert_same_rotations(&sol, &locals, 0.0);
        // The tolerance ends the iteration early: within it, but not converged further.
        let loose = ccd(parent, &locals, target, None, 1e-3, 10_000);
        assert!(loose.position_error <= 1e-3);
        assert!(loose.position_error > 1e-8, "{}", loose.position_error);
        let sol = ccd(parent, &locals, target, None, f64::NAN, 50);
        assert_sane(&sol, &locals);

        // Degenerate chains: all joints stacked, target on a pivot.
        let stacked: Vec<Transform> = locals
            .iter()
            .map(|l| local(DVec3::ZERO, l.rotation))
            .collect();
        let sol = ccd(parent, &stacked, target, None, 1e-9, 10);
        assert_same_rotations(&sol, &stacked, 1e-15);
        let pivot = chain_world(parent, &locals)[1].translation;
        let sol = ccd(parent, &locals, pivot, None, 1e-9, 100);
        assert_sane(&sol, &locals);
    }

    #[test]
    fn ccd_bends_a_straight_chain_toward_a_target_on_its_line() {
        let parent = frame(DQuat::from_rotation_z(0.3), DVec3::new(0.5, 1.0, 0.0));
        let straight: Vec<Transform> = (0..4)
            .map(|i| {
                let t = if i == 0 {
                    DVec3::ZERO
                } else {
                    DVec3::new(0.0, 0.25, 0.0)
                };
                local(t, DQuat::IDENTITY)
            })
            .collect();
        let w = chain_world(parent, &straight);
        let dir = (w[3].translation - w[0].translation).normalize();
        for dist in [0.5, 0.1, 0.7] {
            let target = w[0].translation + dir * dist;
            let sol = ccd(parent, &straight, target, None, 1e-8, 10_000);
            assert_sane(&sol, &straight);
            assert!(
                sol.position_error <= 1e-8,
                "dist {dist}: {}",
                sol.position_error
            );
        }
        // Unreachable along the line: stays straight (no kick), error = overshoot.
        let target = w[0].translation + dir * 1.0;
        let sol = ccd(parent, &straight, target, None, 1e-8, 10_000);
        assert_same_rotations(&sol, &straight, 0.0);
        assert!((sol.position_error - 0.25).abs() <= 1e-12);
    }

    #[test]
    fn chain_world_matches_manual_composition() {
        let mut rng = Rng::new(1);
        let parent = frame(rng.quat(PI), DVec3::new(1.0, -2.0, 0.5));
        let locals: Vec<Transform> = (0..4)
            .map(|_| local(rng.direction() * 0.7, rng.quat(PI)))
            .collect();
        let world = chain_world(parent, &locals);
        assert_eq!(world.len(), 4);
        let (mut rot, mut pos) = (parent.rotation, parent.translation);
        for (i, (t, q)) in locals
            .iter()
            .map(|l| (&l.translation, &l.rotation))
            .enumerate()
        {
            // Matrix form: world = parent * translate(t) * rotate(q).
            let m = glam::DMat4::from_rotation_translation(rot, pos)
                * glam::DMat4::from_translation(*t)
                * glam::DMat4::from_quat(*q);
            let (_, m_rot, m_pos) = m.to_scale_rotation_translation();
            pos += rot * *t;
            rot *= *q;
            assert!((world[i].translation - pos).length() <= 1e-12);
            assert!((world[i].translation - m_pos).length() <= 1e-12);
            assert!(angle_between(world[i].rotation, rot) <= 1e-12);
            assert!(angle_between(world[i].rotation, m_rot) <= 1e-7);
        }
        assert!(chain_world(parent, &[]).is_empty());
    }

    #[test]
    fn triangle_angle_is_accurate_for_needle_triangles() {
        assert!((triangle_angle(1.0, 1.0, 2f64.sqrt()) - PI / 2.0).abs() < 1e-15);
        assert!((triangle_angle(1.0, 1.0, 1.0) - PI / 3.0).abs() < 1e-15);
        assert_eq!(triangle_angle(1.0, 0.5, 1.5), PI);
        assert_eq!(triangle_angle(1.0, 0.5, 0.5), 0.0);
        assert_eq!(triangle_angle(1.0, 0.5, 7.0), PI);
        // Nearly straight / folded: c = 2 - h (exact in f64) gives pi - angle = 2 acos(1 - h/2),
        // and c = h gives angle = 2 asin(h/2); both are recovered to full relative precision.
        for k in [20, 30, 40, 50] {
            let h = 2f64.powi(-k);
            let expected = 2.0 * h.sqrt() * (1.0 + h / 24.0);
            let got = PI - triangle_angle(1.0, 1.0, 2.0 - h);
            assert!(
                (got - expected).abs() <= 1e-15,
                "k={k}: {got} vs {expected}"
            );
            let got = triangle_angle(1.0, 1.0, h);
            let expected = 2.0 * (h / 2.0).asin();
            assert!(
                (got - expected).abs() <= 1e-14 * expected,
                "k={k}: {got} vs {expected}"
            );
        }
    }
}
