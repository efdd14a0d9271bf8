//! Forward kinematics of a [`Bvh`] in f64: local and world transforms of every joint and End Site.
//!
//! This is the reference every error figure of the project is measured against: it reads the BVH
//! channel values directly and shares no code with the glTF writer or sampler.

use glam::{DQuat, DVec3};

pub use bvh2gltf_core::Transform;

use crate::model::{Bvh, Channel, Joint};

/// Rotation of the given channels' values in channel order (intrinsic: `R = R1 * R2 * R3`).
pub fn rotation_of(channels: &[Channel], values: &[f64]) -> DQuat {
    let mut q = DQuat::IDENTITY;
    for (c, &v) in channels.iter().zip(values) {
        let axis = match c {
            Channel::Xrotation => 0,
            Channel::Yrotation => 1,
            Channel::Zrotation => 2,
            _ => continue,
        };
        // glam's from_rotation_{x,y,z}, written out so that the sine and cosine of the half
        // angle are taken in one place: the compiler pairs them into one `sincos` call here
        // (glibc), which it did not through glam's three constructors in a match
        let (s, w) = (v.to_radians() * 0.5).sin_cos();
        let mut xyz = [0.0; 3];
        xyz[axis] = s;
        q *= DQuat::from_xyzw(xyz[0], xyz[1], xyz[2], w);
    }
    q
}

/// Local translation of joint `j` in a frame: the position channels if it has any, else its OFFSET.
pub fn local_translation(bvh: &Bvh, j: usize, frame: &[f64]) -> DVec3 {
    let joint = &bvh.joints[j];
    translation_of(joint, &frame[joint.columns()])
}

/// Local translation of `joint` from its own channel values.
fn translation_of(joint: &Joint, values: &[f64]) -> DVec3 {
    if !joint.has_position() {
        return DVec3::from(joint.offset);
    }
    let mut t = DVec3::ZERO;
    for (c, &v) in joint.channels.iter().zip(values) {
        if c.is_position() {
            t[c.axis()] = v;
        }
    }
    t
}

/// Local transform of joint `j` in a frame (channel values of that frame).
pub fn local_transform(bvh: &Bvh, j: usize, frame: &[f64]) -> Transform {
    let joint = &bvh.joints[j];
    transform_of(joint, &frame[joint.columns()])
}

/// Local transform of `joint` from its own channel values.
fn transform_of(joint: &Joint, values: &[f64]) -> Transform {
    Transform {
        rotation: rotation_of(&joint.channels, values),
        translation: translation_of(joint, values),
    }
}

/// [`local_transform`] of joint `j` at frame `i`, reading only that joint's values.
pub fn local_transform_at(bvh: &Bvh, j: usize, i: usize) -> Transform {
    let joint = &bvh.joints[j];
    bvh.motion
        .with_values(i, joint.columns(), |v| transform_of(joint, v))
}

/// [`local_translation`] of joint `j` at frame `i`, reading only that joint's values.
pub fn local_translation_at(bvh: &Bvh, j: usize, i: usize) -> DVec3 {
    let joint = &bvh.joints[j];
    if !joint.has_position() {
        return DVec3::from(joint.offset);
    }
    bvh.motion
        .with_values(i, joint.columns(), |v| translation_of(joint, v))
}

/// World transforms of every joint in one frame, written into `out` (resized to the joint count).
pub fn world_transforms(bvh: &Bvh, frame: &[f64], out: &mut Vec<Transform>) {
    compose_world(bvh, |j| local_transform(bvh, j, frame), out);
}

/// World transforms of every joint from its local transform `local(joint)`, into `out`.
fn compose_world(bvh: &Bvh, local: impl Fn(usize) -> Transform, out: &mut Vec<Transform>) {
    out.clear();
    for j in 0..bvh.joints.len() {
        let l = local(j);
        let world = match bvh.joints[j].parent {
            Some(p) => out[p].compose(&l),
            None => l,
        };
        out.push(world);
    }
}

/// World positions of every joint and End Site at every frame, computed once (frames on all
/// cores) for every stage that reads them: the same values [`world_transforms`] gives, frame by
/// frame.
#[derive(Clone, Default)]
pub struct Poses {
    world: Vec<Vec<DVec3>>,
}

impl std::fmt::Debug for Poses {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Poses({} frames)", self.frames())
    }
}

impl Poses {
    /// The poses of every frame of `bvh`.
    pub fn new(bvh: &Bvh) -> Poses {
        Poses::with_locals(bvh, |_, _| ()).0
    }

    /// The most world positions (joints x frames, 24 bytes each: 48 MiB) a clip's stages hold;
    /// a longer clip computes them again where they are read ([`Reference::Computed`]), so that
    /// its peak memory stays a small multiple of its motion.
    pub const MAX_HELD: usize = 1 << 21;

    /// True when the positions of `bvh` are few enough to hold ([`Poses::MAX_HELD`]).
    pub fn fit(bvh: &Bvh) -> bool {
        bvh.frames.saturating_mul(bvh.joints.len()) <= Poses::MAX_HELD
    }

    /// The poses of every frame of `bvh`, and per frame what `keep(frame, locals)` makes of the
    /// frame's local transforms (`locals[joint]`, [`local_transform`]): the trigonometry of one
    /// pass serves both.
    pub fn with_locals<T: Send>(
        bvh: &Bvh,
        keep: impl Fn(usize, &[Transform]) -> T + Sync,
    ) -> (Poses, Vec<T>) {
        let (world, kept) = positions_with(bvh, 0..bvh.frames, keep).into_iter().unzip();
        (Poses { world }, kept)
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.world.len()
    }

    /// World positions of every joint at every frame: `[frame][joint]`.
    pub fn world_positions(&self) -> &[Vec<DVec3>] {
        &self.world
    }
}

/// The world positions of every joint at each frame of `range` (frames on all cores), each with
/// what `keep(frame, locals)` makes of the frame's local transforms.
fn positions_with<T: Send>(
    bvh: &Bvh,
    range: std::ops::Range<usize>,
    keep: impl Fn(usize, &[Transform]) -> T + Sync,
) -> Vec<(Vec<DVec3>, T)> {
    use rayon::prelude::*;
    let n = bvh.joints.len();
    range
        .into_par_iter()
        .with_min_len(64)
        .map_init(
            || (Vec::with_capacity(n), Vec::with_capacity(n), Vec::new()),
            |(local, wt, row): &mut (Vec<Transform>, Vec<Transform>, Vec<f64>), i| {
                let frame = bvh.motion.row_in(i, row);
                local.clear();
                local.extend((0..n).map(|j| local_transform(bvh, j, frame)));
                compose_world(bvh, |j| local[j], wt);
                (wt.iter().map(|t| t.translation).collect(), keep(i, local))
            },
        )
        .collect()
}

/// The source's world positions `[frame][joint]` for a stage that reads them: held (see
/// [`Poses`]), or computed again from the clip block by block where they are read.
#[derive(Clone, Copy, Debug)]
pub enum Reference<'a> {
    /// Every frame's positions, held.
    Held(&'a [Vec<DVec3>]),
    /// The positions of this clip, computed (frames on all cores) when read.
    Computed(&'a Bvh),
}

impl<'a> From<&'a [Vec<DVec3>]> for Reference<'a> {
    fn from(held: &'a [Vec<DVec3>]) -> Reference<'a> {
        Reference::Held(held)
    }
}

impl<'a> From<&'a Vec<Vec<DVec3>>> for Reference<'a> {
    fn from(held: &'a Vec<Vec<DVec3>>) -> Reference<'a> {
        Reference::Held(held)
    }
}

impl<'a> Reference<'a> {
    /// Frames read at a time by [`Reference::tracks`] when computed.
    pub const BLOCK: usize = 4096;

    /// Number of frames.
    pub fn frames(&self) -> usize {
        match self {
            Reference::Held(w) => w.len(),
            Reference::Computed(bvh) => bvh.frames,
        }
    }

    /// The positions of frames `range`: `[frame - range.start][joint]` (borrowed when held;
    /// the same values either way).
    pub fn block(&self, range: std::ops::Range<usize>) -> std::borrow::Cow<'a, [Vec<DVec3>]> {
        match *self {
            Reference::Held(w) => std::borrow::Cow::Borrowed(&w[range]),
            Reference::Computed(bvh) => std::borrow::Cow::Owned(
                positions_with(bvh, range, |_, _| ())
                    .into_iter()
                    .map(|(w, ())| w)
                    .collect(),
            ),
        }
    }

    /// The positions of joints `joints` at every frame: `[k][frame]` for `joints[k]` (a joint
    /// out of range reads as the origin).
    pub fn tracks(&self, joints: &[usize]) -> Vec<Vec<DVec3>> {
        let frames = self.frames();
        let mut out: Vec<Vec<DVec3>> = joints.iter().map(|_| Vec::with_capacity(frames)).collect();
        let step = match self {
            Reference::Held(_) => frames.max(1),
            Reference::Computed(_) => Reference::BLOCK,
        };
        for start in (0..frames).step_by(step) {
            let block = self.block(start..(start + step).min(frames));
            for (track, &j) in out.iter_mut().zip(joints) {
                track.extend(
                    block
                        .iter()
                        .map(|row| row.get(j).copied().unwrap_or_default()),
                );
            }
        }
        out
    }
}

/// World positions of every joint at every frame: `result[frame][joint]` (frames computed on all
/// cores; each frame on its own, so the result does not depend on how they are split).
pub fn world_positions(bvh: &Bvh) -> Vec<Vec<DVec3>> {
    Poses::new(bvh).world
}

/// World positions of the rest pose (OFFSETs, no rotation) of every joint.
pub fn rest_positions(bvh: &Bvh) -> Vec<DVec3> {
    let mut out: Vec<DVec3> = Vec::with_capacity(bvh.joints.len());
    for j in &bvh.joints {
        let o = DVec3::from(j.offset);
        let p = match j.parent {
            Some(p) => out[p] + o,
            None => o,
        };
        out.push(p);
    }
    out
}

/// Largest extent (max - min along x, y or z) of a point set.
pub fn extent(points: impl IntoIterator<Item = DVec3>) -> f64 {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    let mut any = false;
    for p in points {
        lo = lo.min(p);
        hi = hi.max(p);
        any = true;
    }
    if any {
        (hi - lo).max_element()
    } else {
        0.0
    }
}

/// Size of the body for guessing units: the rest-pose height with the bones that hang directly
/// off a ROOT collapsed to the root.
///
/// Some exports put a capture-space placement on those bones (Bandai Namco files carry a hips
/// OFFSET of -452 units below a `joint_Root`), which is not body size; elsewhere they are short.
pub fn body_size(bvh: &Bvh) -> f64 {
    let mut out: Vec<DVec3> = Vec::with_capacity(bvh.joints.len());
    for j in &bvh.joints {
        let p = match j.parent {
            None => DVec3::ZERO,
            Some(p) if bvh.joints[p].parent.is_none() => out[p],
            Some(p) => out[p] + DVec3::from(j.offset),
        };
        out.push(p);
    }
    extent(out)
}

/// Skeleton height in BVH units: the largest extent of the rest pose (joints and End Sites).
///
/// When the rest pose is degenerate (all OFFSETs zero), the extent of the animated positions.
pub fn height(bvh: &Bvh) -> f64 {
    let h = extent(rest_positions(bvh));
    if h > 0.0 {
        return h;
    }
    let mut scratch = Vec::new();
    let mut lo_hi = Vec::new();
    for i in 0..bvh.frames {
        world_transforms(bvh, &bvh.frame(i), &mut scratch);
        lo_hi.extend(scratch.iter().map(|t| t.translation));
    }
    extent(lo_hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parse::{parse, ParseOptions};

    const TWO: &str = "HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT B\n {\n  OFFSET 0 1 0\n  CHANNELS 3 Xrotation Yrotation Zrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n1 2 3 0 0 0 0 0 0\n0 0 0 90 0 0 0 0 90\n";

    #[test]
    fn rotations_compose_in_channel_order() {
        // Z then X intrinsic: R = Rz(90) * Rx(90). Applied to +Y: Rx(90) takes +Y to +Z, Rz keeps +Z.
        let q = rotation_of(
            &[Channel::Zrotation, Channel::Xrotation, Channel::Yrotation],
            &[90.0, 90.0, 0.0],
        );
        let v = q * DVec3::Y;
        assert!((v - DVec3::Z).length() < 1e-12, "{v}");
        // The other order gives a different answer: Rx(90) * Rz(90) takes +Y to -X then keeps -X.
        let q = rotation_of(&[Channel::Xrotation, Channel::Zrotation], &[90.0, 90.0]);
        let v = q * DVec3::Y;
        assert!((v + DVec3::X).length() < 1e-12, "{v}");
    }

    #[test]
    fn rotations_are_glams_axis_rotations_bit_for_bit() {
        // rotation_of takes sine and cosine together (a `sincos` call on glibc); the reference
        // takes each on its own (black_box keeps the compiler from pairing them), through glam.
        use std::hint::black_box;
        let separate = |axis: usize, a: f64| {
            let h = a * 0.5;
            let (s, c) = (black_box(h).sin(), black_box(h).cos());
            match axis {
                0 => DQuat::from_xyzw(s, 0.0, 0.0, c),
                1 => DQuat::from_xyzw(0.0, s, 0.0, c),
                _ => DQuat::from_xyzw(0.0, 0.0, s, c),
            }
        };
        let mut rng = bvh2gltf_core::rng::Rng::new(11);
        let axes = [Channel::Xrotation, Channel::Yrotation, Channel::Zrotation];
        for _ in 0..300_000 {
            let axis = rng.below(3);
            // degrees as BVH files hold them: mostly within a turn, some far beyond
            let deg = (rng.below(2_000_001) as f64 - 1_000_000.0)
                * if rng.below(8) == 0 { 1e-1 } else { 3.6e-4 };
            let got = rotation_of(&axes[axis..=axis], &[deg]);
            let want = DQuat::IDENTITY * separate(axis, deg.to_radians());
            assert_eq!(
                got.to_array().map(f64::to_bits),
                want.to_array().map(f64::to_bits),
                "{deg} degrees about axis {axis}"
            );
        }
    }

    #[test]
    fn world_positions_follow_the_hierarchy() {
        let bvh = parse(TWO.as_bytes(), &ParseOptions::default()).unwrap();
        let w = world_positions(&bvh);
        // frame 0: root at (1,2,3) (position channels replace the zero OFFSET), no rotation
        assert!((w[0][0] - DVec3::new(1.0, 2.0, 3.0)).length() < 1e-12);
        assert!((w[0][1] - DVec3::new(1.0, 3.0, 3.0)).length() < 1e-12);
        assert!((w[0][2] - DVec3::new(1.0, 4.0, 3.0)).length() < 1e-12);
        // frame 1: root Rz(90) turns B's +Y offset to -X; B's own Rz(90) turns its End Site to -X... then root turns it to -Y
        assert!(
            (w[1][1] - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12,
            "{}",
            w[1][1]
        );
        assert!(
            (w[1][2] - DVec3::new(-1.0, -1.0, 0.0)).length() < 1e-12,
            "{}",
            w[1][2]
        );
        assert_eq!(height(&bvh), 2.0);
    }
}
