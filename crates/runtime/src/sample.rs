//! Sampling: the local pose of a [`Rig`] at any time, exactly as the glTF 2.0 spec defines LINEAR
//! interpolation (lerp for translations, shortest-path slerp for rotations), and the world
//! transforms and positions of a pose.

use bvh2gltf_core::Transform;
use glam::{DQuat, DVec3};

use crate::load::{Rig, Target};

/// One node's local pose: its rigid transform and its scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodePose {
    /// Local rotation and translation.
    pub transform: Transform,
    /// Local scale.
    pub scale: DVec3,
}

/// The local pose of every node of a rig, indexed by node (a buffer the caller reuses).
pub type Pose = Vec<NodePose>;

impl Rig {
    /// Local pose of every node at time `t` (LINEAR sampling, no IK).
    pub fn local_pose(&self, t: f64, out: &mut Pose) {
        out.clear();
        out.extend(self.nodes.iter().map(|n| NodePose {
            transform: n.rest,
            scale: n.scale,
        }));
        // channels of one sampler input share their times: located once for a run of them
        let mut last: Option<(*const f32, bool, (usize, f64))> = None;
        for c in &self.channels {
            let key = (c.times.as_ptr(), c.step);
            let (k, u) = match last {
                Some((p, s, found)) if (p, s) == key => found,
                _ => {
                    let found = locate(&c.times, t, c.step);
                    last = Some((key.0, key.1, found));
                    found
                }
            };
            let slot = &mut out[c.node];
            match c.target {
                Target::Translation => slot.transform.translation = lerp3(&c.values, k, u),
                Target::Scale => slot.scale = lerp3(&c.values, k, u),
                Target::Rotation => slot.transform.rotation = slerp(&c.values, k, u),
            }
        }
    }

    /// World transforms of every node for a local pose (scales ignored).
    pub fn world_transforms(&self, pose: &[NodePose], out: &mut Vec<Transform>) {
        out.clear();
        out.resize(self.nodes.len(), Transform::IDENTITY);
        for &i in &self.order {
            let local = pose[i].transform;
            out[i] = match self.nodes[i].parent {
                Some(p) => out[p].compose(&local),
                None => local,
            };
        }
    }

    /// World positions at time `t` after the IK pass (see [`Rig::local_pose_ik`]).
    pub fn world_positions_ik(&self, t: f64, scratch: &mut Pose, out: &mut Vec<DVec3>) {
        self.local_pose_ik(t, scratch);
        self.positions_of(scratch, out);
    }

    /// World positions of every node at time `t` (LINEAR sampling, no IK).
    pub fn world_positions(&self, t: f64, scratch: &mut Pose, out: &mut Vec<DVec3>) {
        self.local_pose(t, scratch);
        self.positions_of(scratch, out);
    }

    /// World positions of every node for a local pose (node scales included).
    pub fn positions_of(&self, pose: &[NodePose], out: &mut Vec<DVec3>) {
        out.clear();
        if pose.iter().all(|p| p.scale == DVec3::ONE) {
            // No scale anywhere (what this converter writes): rigid transforms suffice.
            let mut world = Vec::with_capacity(self.nodes.len());
            self.world_transforms(pose, &mut world);
            out.extend(world.iter().map(|w| w.translation));
            return;
        }
        let mut world = vec![glam::DMat4::IDENTITY; self.nodes.len()];
        for &i in &self.order {
            let NodePose { transform, scale } = pose[i];
            let local = glam::DMat4::from_scale_rotation_translation(
                scale,
                transform.rotation,
                transform.translation,
            );
            world[i] = match self.nodes[i].parent {
                Some(p) => world[p] * local,
                None => local,
            };
        }
        out.extend(world.iter().map(|m| m.w_axis.truncate()));
    }
}

/// A rig sampled at times that mostly move forward (a game's frames, a measurement's): each
/// channel's key is looked for from where the sample before found it ([`Cursor`]), and a
/// rotation's slerp between two keys is set up once for all the times between them
/// ([`KeyPairSlerp`]). Every pose is the one [`Rig::local_pose`] gives at the same time, bit for
/// bit (key times strictly increasing, as every loaded rig's are).
#[derive(Clone, Debug)]
pub struct Playhead<'r> {
    rig: &'r Rig,
    /// Per channel: where its keys were found last, and its current key pair's slerp.
    at: Vec<(Cursor, KeyPairSlerp)>,
}

impl<'r> Playhead<'r> {
    /// A playhead on `rig`, before its first key.
    pub fn new(rig: &'r Rig) -> Playhead<'r> {
        Playhead {
            rig,
            at: vec![Default::default(); rig.channels.len()],
        }
    }

    /// Local pose of every node at time `t` ([`Rig::local_pose`]).
    pub fn local_pose(&mut self, t: f64, out: &mut Pose) {
        let rig = self.rig;
        out.clear();
        out.extend(rig.nodes.iter().map(|n| NodePose {
            transform: n.rest,
            scale: n.scale,
        }));
        for (c, (cursor, slerp)) in rig.channels.iter().zip(self.at.iter_mut()) {
            let (k, u) = cursor.locate(&c.times, t, c.step);
            let slot = &mut out[c.node];
            match c.target {
                Target::Translation => slot.transform.translation = lerp3(&c.values, k, u),
                Target::Scale => slot.scale = lerp3(&c.values, k, u),
                Target::Rotation => {
                    slot.transform.rotation =
                        slerp.at(k, quat_at(&c.values, k), || quat_at(&c.values, k + 1), u)
                }
            }
        }
    }

    /// Local pose at time `t` after the IK pass ([`Rig::local_pose_ik`]).
    pub fn local_pose_ik(&mut self, t: f64, out: &mut Pose) {
        self.local_pose(t, out);
        self.rig.ik_pass(out);
    }

    /// World positions of every node at time `t` ([`Rig::world_positions`]).
    pub fn world_positions(&mut self, t: f64, scratch: &mut Pose, out: &mut Vec<DVec3>) {
        self.local_pose(t, scratch);
        self.rig.positions_of(scratch, out);
    }

    /// World positions at time `t` after the IK pass ([`Rig::world_positions_ik`]).
    pub fn world_positions_ik(&mut self, t: f64, scratch: &mut Pose, out: &mut Vec<DVec3>) {
        self.local_pose_ik(t, scratch);
        self.rig.positions_of(scratch, out);
    }
}

/// [`locate`] for times that mostly move forward from one call to the next: the same key and
/// factor, found from the key of the call before (a time behind it, or several keys ahead,
/// is searched for).
#[derive(Clone, Copy, Debug, Default)]
pub struct Cursor(usize);

/// Keys a [`Cursor`] steps forward before it searches instead.
const STEPS_BEFORE_SEARCH: usize = 4;

impl Cursor {
    /// Key index and factor for time `t` over `times`, exactly as [`locate`] gives them.
    pub fn locate(&mut self, times: &[f32], t: f64, step: bool) -> (usize, f64) {
        let n = times.len();
        // inside the keys (else locate clamps), from a key at or before t: step to the last such
        if n >= 2 && t > times[0] as f64 && t < times[n - 1] as f64 {
            let mut k = self.0.min(n - 2);
            if times[k] as f64 <= t {
                for _ in 0..STEPS_BEFORE_SEARCH {
                    // times[k] <= t < times[k + 1]: the key partition_point finds in locate
                    if t < times[k + 1] as f64 {
                        self.0 = k;
                        if step {
                            return (k, 0.0);
                        }
                        let (a, b) = (times[k] as f64, times[k + 1] as f64);
                        return (k, (t - a) / (b - a));
                    }
                    k += 1;
                }
            }
        }
        let found = locate(times, t, step);
        self.0 = found.0;
        found
    }
}

/// The spec slerp of a rotation track's current key pair, set up once for all the times that
/// play between the two keys: the values of [`slerp_quat`] (or the key alone, normalized, at
/// factor 0) bit for bit.
#[derive(Clone, Copy, Debug, Default)]
pub struct KeyPairSlerp(Option<(usize, Slerp)>);

impl KeyPairSlerp {
    /// The rotation at factor `u` from key `k` (value `a`) to key `k + 1` (value `next()`, read
    /// only when the pair's slerp is set up).
    pub fn at(&mut self, k: usize, a: DQuat, next: impl FnOnce() -> DQuat, u: f64) -> DQuat {
        if u == 0.0 {
            return a.normalize();
        }
        let s = match self.0 {
            Some((from, s)) if from == k => s,
            _ => {
                let s = Slerp::new(a, next());
                self.0 = Some((k, s));
                s
            }
        };
        s.at(u)
    }
}

/// Key index and interpolation factor for time `t` (clamped to the first/last key).
pub fn locate(times: &[f32], t: f64, step: bool) -> (usize, f64) {
    let n = times.len();
    if n == 1 || t <= times[0] as f64 {
        return (0, 0.0);
    }
    if t >= times[n - 1] as f64 {
        return (n - 1, 0.0);
    }
    // times[k] <= t < times[k + 1]
    let k = times.partition_point(|&x| (x as f64) <= t) - 1;
    if step {
        return (k, 0.0);
    }
    let (a, b) = (times[k] as f64, times[k + 1] as f64);
    (k, (t - a) / (b - a))
}

fn vec3_at(v: &[f32], k: usize) -> DVec3 {
    DVec3::new(v[3 * k] as f64, v[3 * k + 1] as f64, v[3 * k + 2] as f64)
}

fn quat_at(v: &[f32], k: usize) -> DQuat {
    DQuat::from_xyzw(
        v[4 * k] as f64,
        v[4 * k + 1] as f64,
        v[4 * k + 2] as f64,
        v[4 * k + 3] as f64,
    )
}

fn lerp3(v: &[f32], k: usize, u: f64) -> DVec3 {
    let a = vec3_at(v, k);
    if u == 0.0 {
        return a;
    }
    a + (vec3_at(v, k + 1) - a) * u
}

/// The glTF spec's slerp: shortest path, normalized result.
fn slerp(v: &[f32], k: usize, u: f64) -> DQuat {
    let a = quat_at(v, k);
    if u == 0.0 {
        return a.normalize();
    }
    slerp_quat(a, quat_at(v, k + 1), u)
}

/// Spherical linear interpolation from `a` to `b` along the shorter arc, as the glTF spec writes it.
pub fn slerp_quat(a: DQuat, b: DQuat, u: f64) -> DQuat {
    Slerp::new(a, b).at(u)
}

/// [`slerp_quat`] from `a` to `b` prepared once for many factors (the same values bit for bit).
#[derive(Clone, Copy, Debug)]
pub struct Slerp {
    a: DQuat,
    /// `b` on `a`'s side of the sphere.
    b: DQuat,
    /// Angle between them and its sine; `None` where they are so close that a normalized lerp is
    /// used.
    arc: Option<(f64, f64)>,
}

impl Slerp {
    /// The interpolation from `a` to `b`.
    pub fn new(a: DQuat, b: DQuat) -> Slerp {
        let d = a.dot(b);
        let (b, d) = if d < 0.0 { (-b, -d) } else { (b, d) };
        let arc = (d <= 1.0 - 1e-12).then(|| {
            let theta = d.min(1.0).acos();
            (theta, theta.sin())
        });
        Slerp { a, b, arc }
    }

    /// The normalized rotation at factor `u` (0 at `a`, 1 at `b`).
    pub fn at(&self, u: f64) -> DQuat {
        let (a, b) = (self.a, self.b);
        match self.arc {
            None => (a + (b - a) * u).normalize(),
            Some((theta, s)) => {
                let wa = ((1.0 - u) * theta).sin() / s;
                let wb = (u * theta).sin() / s;
                (a * wa + b * wb).normalize()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_clamps_and_interpolates() {
        let t = [0.0f32, 1.0, 3.0];
        assert_eq!(locate(&t, -1.0, false), (0, 0.0));
        assert_eq!(locate(&t, 0.5, false), (0, 0.5));
        assert_eq!(locate(&t, 2.0, false), (1, 0.5));
        assert_eq!(locate(&t, 1.0, false), (1, 0.0));
        assert_eq!(locate(&t, 5.0, false), (2, 0.0));
        assert_eq!(locate(&t, 2.0, true), (1, 0.0));
    }

    #[test]
    fn a_prepared_slerp_gives_the_spec_formula_bit_for_bit() {
        // the spec slerp written out at every factor (what the converter's error figures and
        // the bounded keys were computed with before the angle was prepared once per segment)
        fn direct(a: DQuat, b: DQuat, u: f64) -> DQuat {
            let d = a.dot(b);
            let (b, d) = if d < 0.0 { (-b, -d) } else { (b, d) };
            if d > 1.0 - 1e-12 {
                return (a + (b - a) * u).normalize();
            }
            let theta = d.min(1.0).acos();
            let s = theta.sin();
            let wa = ((1.0 - u) * theta).sin() / s;
            let wb = (u * theta).sin() / s;
            (a * wa + b * wb).normalize()
        }
        let bits = |q: DQuat| q.to_array().map(f64::to_bits);
        for i in 0..20_000u32 {
            let x = i as f64;
            let a = DQuat::from_euler(glam::EulerRot::ZYX, x * 0.37, x * 0.11, x * 0.05);
            // far apart, close, within the lerp threshold, and in the other hemisphere
            let step = [1.3, 1e-3, 1e-7, 0.0][(i % 4) as usize];
            let mut b = a * DQuat::from_rotation_x(step * (1.0 + x * 1e-4));
            if i % 3 == 0 {
                b = -b;
            }
            let s = Slerp::new(a, b);
            for u in [0.0, 1e-3, 0.25, 0.5, 0.37 + x * 1e-5, 0.999, 1.0] {
                assert_eq!(bits(s.at(u)), bits(direct(a, b, u)), "{a} {b} {u}");
            }
        }
    }

    #[test]
    fn slerp_takes_the_short_way_and_halves_the_angle() {
        let a = DQuat::IDENTITY;
        let b = -DQuat::from_rotation_y(1.0); // same rotation, other hemisphere
        let m = slerp_quat(a, b, 0.5);
        let want = DQuat::from_rotation_y(0.5);
        assert!(m.dot(want).abs() > 1.0 - 1e-12, "{m:?}");
    }
}
