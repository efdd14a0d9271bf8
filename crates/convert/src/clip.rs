//! The clip a conversion writes, made from the parsed BVH before keys are chosen: the position
//! convention (`--positions`), the frame rate (`--source-fps`), trimming (`--frames`, `--start`,
//! `--end`), resampling (`--fps`) and root motion (`--root-motion`). Every later stage (keys, model, measurement) reads the clip's
//! [`Bvh`], which always uses this crate's convention (position channels replace the OFFSET), so
//! the measurement compares the file with the forward kinematics of the clip as the user asked
//! for it.
//!
//! Decisions that depend on the skeleton's size (units, height) are taken from the source
//! before anything is changed.

use std::borrow::Cow;

use glam::{DQuat, DVec3};

use crate::error::{Error, Result};
use crate::units::UpAxis;
use bvh2gltf_bvh::fk::{self as skeleton, Poses, Reference};
use bvh2gltf_bvh::{Bvh, Channel, Motion};

/// How position channels relate to the OFFSET of their joint.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Positions {
    /// Decide from the data (see [`choose_positions`]).
    #[default]
    Auto,
    /// The channel values are the joint's local translation; the OFFSET is only the rest pose
    /// (Blender, MotionBuilder, CMU).
    Replace,
    /// The channel values are added to the OFFSET (iClone, three.js's BVHLoader).
    Add,
}

impl Positions {
    /// The name used on the command line, in pipeline.toml and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Positions::Auto => "auto",
            Positions::Replace => "replace",
            Positions::Add => "add",
        }
    }
}

/// The position convention a conversion used, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct PositionsChoice {
    /// `Replace` or `Add`, never `Auto`.
    pub mode: Positions,
    /// Why: shown in reports.
    pub reason: String,
}

/// The index of the up axis in BVH space.
fn up_index(up: UpAxis) -> usize {
    match up {
        UpAxis::Y => 1,
        UpAxis::Z => 2,
    }
}

/// Joints whose position channels and OFFSET would disagree between the two conventions.
fn ambiguous_joints(bvh: &Bvh) -> Vec<usize> {
    (0..bvh.joints.len())
        .filter(|&j| {
            let joint = &bvh.joints[j];
            joint.has_position() && joint.offset.iter().any(|&o| o != 0.0)
        })
        .collect()
}

/// The lowest point (along the up axis) of the clip's first frame under each convention:
/// `(replace, add)`.
fn lowest_points(bvh: &Bvh, up: usize) -> (f64, f64) {
    let mut low = (f64::INFINITY, f64::INFINITY);
    if bvh.frames == 0 {
        return low;
    }
    let added = to_replace(bvh);
    let mut scratch = Vec::new();
    skeleton::world_transforms(bvh, &bvh.frame(0), &mut scratch);
    low.0 = scratch
        .iter()
        .map(|t| t.translation[up])
        .fold(f64::INFINITY, f64::min);
    skeleton::world_transforms(&added, &added.frame(0), &mut scratch);
    low.1 = scratch
        .iter()
        .map(|t| t.translation[up])
        .fold(f64::INFINITY, f64::min);
    low
}

/// Decides the position convention of a file.
///
/// Only joints that have position channels *and* a non-zero OFFSET tell the conventions apart;
/// without one, both give the same motion and `replace` is used. Otherwise:
/// - a non-root joint whose channels in the first frame hold about its OFFSET (within 1% of the
///   height) is written for `replace`; one whose channels are about zero while its OFFSET is not
///   would collapse its bone under `replace`: `add`;
/// - for a root, the first frame is posed both ways: `add` is chosen when `replace` puts the
///   body's lowest point more than a quarter of its height under the floor (up = 0) and `add`
///   puts it within a quarter of the height of the floor; otherwise `replace`.
pub fn choose_positions(bvh: &Bvh, up: UpAxis, height: f64) -> PositionsChoice {
    let joints = ambiguous_joints(bvh);
    if joints.is_empty() || bvh.frames == 0 {
        return PositionsChoice {
            mode: Positions::Replace,
            reason:
                "auto: no joint with position channels has an OFFSET, so both conventions agree"
                    .to_string(),
        };
    }
    let near = 0.01 * height.max(f64::MIN_POSITIVE);
    let frame = bvh.frame(0);
    let (mut like_offset, mut like_zero) = (0usize, 0usize);
    for &j in joints.iter().filter(|&&j| bvh.joints[j].parent.is_some()) {
        let joint = &bvh.joints[j];
        let t = skeleton::local_translation(bvh, j, &frame);
        let o = DVec3::from(joint.offset);
        if (t - o).length() <= near {
            like_offset += 1;
        } else if t.length() <= near {
            like_zero += 1;
        }
    }
    if like_offset + like_zero > 0 {
        let (mode, why) = if like_zero > like_offset {
            (Positions::Add, format!("{like_zero} joint(s) hold about 0 in their position channels while their OFFSET does not (their bones would vanish when replaced)"))
        } else {
            (
                Positions::Replace,
                format!(
                    "{like_offset} joint(s) hold about their OFFSET in their position channels"
                ),
            )
        };
        return PositionsChoice {
            mode,
            reason: format!("auto: {why}: {}", mode.name()),
        };
    }
    let (replace, add) = lowest_points(bvh, up_index(up));
    let quarter = 0.25 * height;
    let r = format!("lowest point in the first frame at {replace:.4} units when replacing, {add:.4} when adding (height {height:.4})");
    if replace < -quarter && add.abs() <= quarter {
        PositionsChoice {
            mode: Positions::Add,
            reason: format!(
                "auto: {r}: replacing puts the body under the floor, adding stands it on it: add"
            ),
        }
    } else {
        PositionsChoice {
            mode: Positions::Replace,
            reason: format!("auto: {r}: replace"),
        }
    }
}

/// A copy of `bvh` in the `replace` convention whose motion is that of `bvh` read with position
/// channels added to the OFFSET: each position channel gets its OFFSET component added, and a
/// joint with some but not all position channels gets the missing ones (holding the OFFSET).
pub fn to_replace(bvh: &Bvh) -> Bvh {
    let layouts: Vec<Vec<Channel>> = bvh
        .joints
        .iter()
        .map(|j| {
            if !j.has_position() {
                return j.channels.clone();
            }
            let mut c: Vec<Channel> = [Channel::Xposition, Channel::Yposition, Channel::Zposition]
                .into_iter()
                .filter(|p| !j.channels.contains(p) && j.offset[p.axis()] != 0.0)
                .collect();
            c.extend_from_slice(&j.channels);
            c
        })
        .collect();
    relayout(bvh, layouts, |j, old, new_channels, out| {
        let joint = &bvh.joints[j];
        for (k, c) in new_channels.iter().enumerate() {
            out[k] = match joint.channels.iter().position(|x| x == c) {
                Some(at) if c.is_position() => old[at] + joint.offset[c.axis()],
                Some(at) => old[at],
                None => joint.offset[c.axis()],
            };
        }
    })
}

/// A copy of `bvh` with new channel lists per joint; `fill(joint, old values, new channels, out)`
/// writes one joint's new values of one frame.
fn relayout(
    bvh: &Bvh,
    layouts: Vec<Vec<Channel>>,
    mut fill: impl FnMut(usize, &[f64], &[Channel], &mut [f64]),
) -> Bvh {
    let mut out = bvh.clone();
    let mut first = 0;
    for (j, c) in out.joints.iter_mut().zip(layouts) {
        j.first_channel = first;
        first += c.len();
        j.channels = c;
    }
    out.channels = first;
    let mut motion = vec![0.0; first * bvh.frames];
    for i in 0..bvh.frames {
        let old = bvh.frame(i);
        let row = &mut motion[i * first..(i + 1) * first];
        for (j, (oj, nj)) in bvh.joints.iter().zip(&out.joints).enumerate() {
            let o = &old[oj.first_channel..oj.first_channel + oj.channels.len()];
            let n = &mut row[nj.first_channel..nj.first_channel + nj.channels.len()];
            fill(j, o, &nj.channels, n);
        }
    }
    out.motion = Motion::new(first, motion);
    out
}

/// A parsed BVH made into the clip to write, with the decisions taken on the source.
#[derive(Clone, Debug)]
pub struct Source<'a> {
    /// The clip (borrowed when nothing changed).
    pub bvh: Cow<'a, Bvh>,
    /// Skeleton height of the source in BVH units ([`skeleton::height`]).
    pub height: f64,
    /// Body size of the source for guessing units ([`skeleton::body_size`]).
    pub body_size: f64,
    /// True when the source has a head and a foot found by name ([`full_body`]).
    pub full_body: bool,
    /// The position convention used.
    pub positions: PositionsChoice,
    /// Oddities of the source or of the clip made from it, one line each (no file name).
    pub warnings: Vec<String>,
    /// What was done to the source (trim, resampling, root motion), one note each.
    pub notes: Vec<String>,
    /// The clip's world positions, computed the first time a stage asks ([`Source::poses`]).
    poses: std::sync::OnceLock<Poses>,
}

impl Source<'_> {
    /// World positions of the clip at every frame, computed once for the stages that read them
    /// (the feature detection and the measurement's reference).
    pub fn poses(&self) -> &Poses {
        self.poses.get_or_init(|| Poses::new(&self.bvh))
    }

    /// The clip's world positions for a stage that reads them: [`Source::poses`] when the clip
    /// is short enough to hold them ([`Poses::fit`]), else computed again where they are read.
    pub fn reference(&self) -> Reference<'_> {
        if Poses::fit(&self.bvh) {
            Reference::Held(self.poses().world_positions())
        } else {
            Reference::Computed(&self.bvh)
        }
    }

    /// [`Source::poses`], computed now with per frame what `keep` makes of the frame's local
    /// transforms (see [`Poses::with_locals`]); None when the poses were already computed.
    pub fn poses_with<T: Send>(
        &self,
        keep: impl Fn(usize, &[bvh2gltf_bvh::fk::Transform]) -> T + Sync,
    ) -> Option<Vec<T>> {
        if self.poses.get().is_some() {
            return None;
        }
        let (poses, kept) = Poses::with_locals(&self.bvh, keep);
        self.poses.set(poses).ok()?;
        Some(kept)
    }
}

/// The most channel values a resampled clip may hold (`--fps` far above the source's rate
/// would otherwise fill the memory).
pub const MAX_RESAMPLED_VALUES: usize = 200_000_000;

/// The frames `--frames` or `--start`/`--end` keep, both included; None to keep all.
fn trim_range(bvh: &Bvh, s: &ClipSettings) -> Result<Option<(usize, usize)>> {
    let n = bvh.frames;
    if s.frames.is_some() && (s.start.is_some() || s.end.is_some()) {
        return Err(Error::Usage(
            "give --frames or --start/--end, not both".to_string(),
        ));
    }
    if n == 0 {
        return Ok(None);
    }
    let ft = bvh.frame_time;
    let (first, last) = if let Some(r) = s.frames {
        let last = r.last.unwrap_or(n - 1);
        if last >= n || r.first >= n {
            return Err(Error::Usage(format!(
                "--frames {r}: the clip has {n} frames (0..{})",
                n - 1
            )));
        }
        (r.first, last)
    } else if s.start.is_some() || s.end.is_some() {
        let duration = bvh.duration();
        let start = s.start.unwrap_or(0.0);
        let end = s.end.unwrap_or(duration);
        if s.end.is_some() && end < start {
            return Err(Error::Usage(format!(
                "--end {end} is before --start {start}"
            )));
        }
        // Frames at or after start and at or before end (a nanosecond of slack for rounding).
        let first = ((start / ft) - 1e-9).ceil().max(0.0) as usize;
        let last = (((end / ft) + 1e-9).floor() as usize).min(n - 1);
        if first > last || start > duration + 1e-9 {
            return Err(Error::Usage(format!(
                "--start {start} --end {end} keeps no frame: the clip lasts {duration:.3} s ({n} frames at {:.4} fps)",
                1.0 / ft
            )));
        }
        (first, last)
    } else {
        return Ok(None);
    };
    Ok(Some((first, last)))
}

/// Rotation channels a resampled joint gets: `R = Rx * Ry * Rz`, as [`glam::DQuat::to_euler`] with
/// [`glam::EulerRot::XYZ`] decomposes.
const XYZ: [Channel; 3] = [Channel::Xrotation, Channel::Yrotation, Channel::Zrotation];

/// The clip resampled at `fps`: frame `k` is the source at `k / fps` seconds as a LINEAR player
/// shows it (translations interpolated linearly, local rotations by slerp along the shorter arc
/// between the two source frames around it). Frames run to the last one within the source's
/// duration. Rotating joints get `Xrotation Yrotation Zrotation` channels.
pub fn resample(bvh: &Bvh, fps: f64) -> Bvh {
    let n = bvh.frames;
    let duration = bvh.duration();
    let m = resampled_frames(duration, fps);
    let layouts: Vec<Vec<Channel>> = bvh
        .joints
        .iter()
        .map(|j| {
            let mut c: Vec<Channel> = j
                .channels
                .iter()
                .copied()
                .filter(|c| c.is_position())
                .collect();
            if j.has_rotation() {
                c.extend_from_slice(&XYZ);
            }
            c
        })
        .collect();
    let mut out = relayout(bvh, layouts, |_, _, _, _| {});
    out.frames = m;
    out.frame_time = 1.0 / fps;
    let mut motion = vec![0.0; m * out.channels];
    for k in 0..m {
        let s = (k as f64 / fps) / bvh.frame_time;
        let mut i = (s + 1e-9).floor() as usize;
        let mut u = s - i as f64;
        if i >= n - 1 {
            i = n - 1;
            u = 0.0;
        }
        let u = u.clamp(0.0, 1.0);
        let a = bvh.frame(i);
        let b = bvh.frame((i + 1).min(n - 1));
        let row = &mut motion[k * out.channels..(k + 1) * out.channels];
        for (oj, nj) in bvh.joints.iter().zip(&out.joints) {
            let va = &a[oj.first_channel..oj.first_channel + oj.channels.len()];
            let vb = &b[oj.first_channel..oj.first_channel + oj.channels.len()];
            let mut w = nj.first_channel;
            for (c, (&x, &y)) in oj.channels.iter().zip(va.iter().zip(vb)) {
                if c.is_position() {
                    row[w] = x + (y - x) * u;
                    w += 1;
                }
            }
            if oj.has_rotation() {
                let qa = skeleton::rotation_of(&oj.channels, va);
                let qb = skeleton::rotation_of(&oj.channels, vb);
                let q = if u == 0.0 {
                    qa
                } else {
                    bvh2gltf_runtime::slerp_quat(qa, qb, u)
                };
                let (x, y, z) = q.to_euler(glam::EulerRot::XYZ);
                row[w] = x.to_degrees();
                row[w + 1] = y.to_degrees();
                row[w + 2] = z.to_degrees();
            }
        }
    }
    out.motion = Motion::new(out.channels, motion);
    out
}

/// Frames of a clip of `duration` seconds resampled at `fps`: up to the last within the duration.
fn resampled_frames(duration: f64, fps: f64) -> usize {
    ((duration * fps) + 1e-9).floor() as usize + 1
}

/// The horizontal axes (BVH space) of an up axis: glTF x and z.
fn horizontal(up: UpAxis) -> [usize; 2] {
    match up {
        UpAxis::Y => [0, 2],
        UpAxis::Z => [0, 1],
    }
}

/// The up axis in BVH space.
fn up_vector(up: UpAxis) -> DVec3 {
    match up {
        UpAxis::Y => DVec3::Y,
        UpAxis::Z => DVec3::Z,
    }
}

/// The angle (radians) of a rotation's twist about the unit axis `u` (swing-twist decomposition).
pub fn twist_angle(q: DQuat, u: DVec3) -> f64 {
    2.0 * DVec3::new(q.x, q.y, q.z).dot(u).atan2(q.w)
}

/// The clip with the root's heading turn since the first frame removed from its rotation
/// (`R' = Rup(-delta) * R`, written as `Xrotation Yrotation Zrotation`), and that turn per frame
/// in degrees; None when the root does not rotate.
fn without_heading(bvh: &Bvh, root: usize, up: UpAxis) -> Option<(Bvh, Vec<f64>)> {
    let joint = &bvh.joints[root];
    if !joint.has_rotation() || bvh.frames == 0 {
        return None;
    }
    let u = up_vector(up);
    let rot = |i: usize| {
        let f = bvh.frame(i);
        skeleton::rotation_of(
            &joint.channels,
            &f[joint.first_channel..joint.first_channel + joint.channels.len()],
        )
    };
    let first = twist_angle(rot(0), u);
    let deltas: Vec<f64> = (0..bvh.frames)
        .map(|i| twist_angle(rot(i), u) - first)
        .collect();
    let layouts: Vec<Vec<Channel>> = bvh
        .joints
        .iter()
        .enumerate()
        .map(|(j, x)| {
            if j != root {
                return x.channels.clone();
            }
            let mut c: Vec<Channel> = x
                .channels
                .iter()
                .copied()
                .filter(|c| c.is_position())
                .collect();
            c.extend_from_slice(&XYZ);
            c
        })
        .collect();
    let mut out = relayout(bvh, layouts, |j, old, new_channels, out| {
        let old_channels = &bvh.joints[j].channels;
        for (k, c) in new_channels.iter().enumerate() {
            out[k] = match old_channels.iter().position(|x| x == c) {
                Some(at) if j != root || c.is_position() => old[at],
                _ => 0.0,
            };
        }
    });
    let at = out.joints[root].first_channel + out.joints[root].channels.len() - 3;
    for (i, d) in deltas.iter().enumerate() {
        let q = DQuat::from_axis_angle(u, -d) * rot(i);
        let (x, y, z) = q.to_euler(glam::EulerRot::XYZ);
        let row = &mut out.motion.plain_mut()[i * out.channels..(i + 1) * out.channels];
        row[at..at + 3].copy_from_slice(&[x.to_degrees(), y.to_degrees(), z.to_degrees()]);
    }
    Some((out, deltas.iter().map(|d| d.to_degrees()).collect()))
}

/// Removes the first root's horizontal travel (and with `heading` its turn about the up axis;
/// with `Extract` both go on a new root joint); returns the clip (None: unchanged) and a note.
fn root_motion(bvh: &Bvh, mode: RootMotion, up: UpAxis, heading: bool) -> (Option<Bvh>, String) {
    let Some(root) = bvh.roots().next() else {
        return (None, "root motion: no root".to_string());
    };
    let axes = horizontal(up);
    let turned = if heading {
        without_heading(bvh, root, up)
    } else {
        None
    };
    let (bvh, turns) = match &turned {
        Some((b, t)) => (b, Some(t)),
        None => (bvh, None),
    };
    let joint = &bvh.joints[root];
    let travels = joint
        .channels
        .iter()
        .any(|c| c.is_position() && axes.contains(&c.axis()));
    if !travels && turns.is_none() {
        return (
            None,
            format!(
                "root motion {}: {} has no horizontal position channel{}, nothing to remove",
                mode.name(),
                joint.name,
                if heading { " and no rotation" } else { "" }
            ),
        );
    }
    let what = if turns.is_some() {
        "horizontal travel and heading"
    } else {
        "horizontal travel"
    };
    let mut out = bvh.clone();
    // The horizontal part of the root's translation per frame, zeroed in the clip.
    let mut travel = Vec::with_capacity(bvh.frames);
    for i in 0..bvh.frames {
        let row = &mut out.motion.plain_mut()[i * bvh.channels..(i + 1) * bvh.channels];
        let mut t = DVec3::ZERO;
        for (k, c) in joint.channels.iter().enumerate() {
            if c.is_position() && axes.contains(&c.axis()) {
                t[c.axis()] = row[joint.first_channel + k];
                row[joint.first_channel + k] = 0.0;
            }
        }
        travel.push(t);
    }
    if mode == RootMotion::InPlace {
        return (
            Some(out),
            format!("root motion in-place: the {what} of {} removed", joint.name),
        );
    }
    // Extract: a new ROOT before the first root (joint 0: a parent comes before its children),
    // with position channels holding the travel; its channels come first in every frame.
    let mut name = ROOT_MOTION_NODE.to_string();
    let mut k = 2;
    while bvh.joints.iter().any(|j| j.name == name) {
        name = format!("{ROOT_MOTION_NODE}{k}");
        k += 1;
    }
    let node = bvh2gltf_bvh::Joint {
        name: name.clone(),
        parent: None,
        offset: [0.0; 3],
        channels: {
            let mut c = vec![Channel::Xposition, Channel::Yposition, Channel::Zposition];
            if turns.is_some() {
                c.push(match up {
                    UpAxis::Y => Channel::Yrotation,
                    UpAxis::Z => Channel::Zrotation,
                });
            }
            c
        },
        first_channel: 0,
        end_site: false,
        line: joint.line,
    };
    let mut joints = Vec::with_capacity(bvh.joints.len() + 1);
    for (j, mut x) in out.joints.into_iter().enumerate() {
        if j == root {
            joints.push(node.clone());
        }
        x.parent = match x.parent {
            Some(p) if p >= root => Some(p + 1),
            Some(p) => Some(p),
            None if j == root => Some(root),
            None => None,
        };
        x.first_channel += node.channels.len();
        joints.push(x);
    }
    let channels = bvh.channels + node.channels.len();
    let mut motion = Vec::with_capacity(channels * bvh.frames);
    for (i, t) in travel.iter().enumerate() {
        motion.extend_from_slice(&[t.x, t.y, t.z]);
        if let Some(turns) = turns {
            motion.push(turns[i]);
        }
        motion.extend_from_slice(&out.motion.row(i));
    }
    let clip = Bvh {
        joints,
        channels,
        motion: Motion::new(channels, motion),
        ..out
    };
    (
        Some(clip),
        format!(
            "root motion extract: the {what} of {} on node {name}",
            joint.name
        ),
    )
}

/// The longest `Frame Time` taken without a warning, in seconds: slower clips are most likely a
/// placeholder (some research tools write 1.0).
pub const SLOWEST_FRAME_TIME: f64 = 0.5;

/// The warning for a `Frame Time` above [`SLOWEST_FRAME_TIME`] on a clip of more than two
/// frames (`convert`'s report and `info` both give it).
pub fn slow_frame_time(bvh: &Bvh) -> Option<String> {
    (bvh.frame_time > SLOWEST_FRAME_TIME && bvh.frames > 2).then(|| {
        format!(
            "Frame Time {} s ({:.3} fps) makes the {} frames last {:.1} s: if that is not the capture rate, give it with --source-fps",
            bvh.frame_time,
            1.0 / bvh.frame_time,
            bvh.frames,
            bvh.duration()
        )
    })
}

/// What happens to the root's horizontal travel.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum RootMotion {
    /// The root moves as captured.
    #[default]
    Keep,
    /// The root's horizontal translation (glTF x and z) is removed: the hips stay above the
    /// origin; the vertical motion and every rotation are kept.
    InPlace,
    /// As `in-place`, and the removed travel is written on a new root node
    /// ([`ROOT_MOTION_NODE`]) above the hips, so node and hips together move exactly as captured.
    Extract,
}

impl RootMotion {
    /// The name used on the command line, in pipeline.toml and in reports.
    pub fn name(self) -> &'static str {
        match self {
            RootMotion::Keep => "keep",
            RootMotion::InPlace => "in-place",
            RootMotion::Extract => "extract",
        }
    }
}

/// The name of the node `--root-motion extract` adds (with a number appended if a joint has it).
pub const ROOT_MOTION_NODE: &str = "root_motion";

/// A range of frames, 0-based, both ends included (`10..250`, `10..`, `..250`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    /// The first frame kept.
    pub first: usize,
    /// The last frame kept (None: the clip's last).
    pub last: Option<usize>,
}

impl std::fmt::Display for FrameRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.last {
            Some(l) => write!(f, "{}..{l}", self.first),
            None => write!(f, "{}..", self.first),
        }
    }
}

impl std::str::FromStr for FrameRange {
    type Err = String;
    /// `A..B` (frames A to B, both kept), `A..` or `..B`.
    fn from_str(s: &str) -> std::result::Result<FrameRange, String> {
        let bad = || {
            format!("frames must be FIRST..LAST (0-based, both kept; either may be left out), not '{s}'")
        };
        let (a, b) = s.trim().split_once("..").ok_or_else(bad)?;
        let num = |x: &str| -> std::result::Result<Option<usize>, String> {
            let x = x.trim();
            if x.is_empty() {
                Ok(None)
            } else {
                x.parse::<usize>().map(Some).map_err(|_| bad())
            }
        };
        let r = FrameRange {
            first: num(a)?.unwrap_or(0),
            last: num(b)?,
        };
        match r.last {
            Some(l) if l < r.first => {
                Err(format!("frames {s}: the last frame is before the first"))
            }
            _ => Ok(r),
        }
    }
}

impl<'de> serde::Deserialize<'de> for FrameRange {
    /// The text form (`"10..250"`).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// What [`prepare`] makes of a source.
#[derive(Clone, Debug, Default, PartialEq)]
#[non_exhaustive]
pub struct ClipSettings {
    /// The position convention.
    pub positions: Positions,
    /// The source's up axis (for the floor test of [`choose_positions`]).
    pub up: UpAxis,
    /// The source's frame rate, replacing its `Frame Time`.
    pub source_fps: Option<f64>,
    /// Frames to keep (source frames, after `source_fps`).
    pub frames: Option<FrameRange>,
    /// Seconds: keep frames at or after this time.
    pub start: Option<f64>,
    /// Seconds: keep frames at or before this time.
    pub end: Option<f64>,
    /// Resample to this frame rate.
    pub fps: Option<f64>,
    /// What happens to the root's travel.
    pub root_motion: RootMotion,
    /// With `root_motion` in-place or extract, also remove the root's heading (its turn about
    /// the up axis since the first frame).
    pub remove_heading: bool,
}

/// Makes the clip of `bvh`: position convention, frame rate, trim, resampling, root motion.
/// Fails (a usage error) on a trim outside the clip.
pub fn prepare<'a>(bvh: &'a Bvh, settings: &ClipSettings) -> Result<Source<'a>> {
    let (positions, up) = (settings.positions, settings.up);
    let height = skeleton::height(bvh);
    let body_size = skeleton::body_size(bvh);
    let full_body = full_body(bvh);
    let choice = match positions {
        Positions::Auto => choose_positions(bvh, up, height),
        Positions::Replace => PositionsChoice {
            mode: Positions::Replace,
            reason: "given: replace".to_string(),
        },
        Positions::Add => PositionsChoice {
            mode: Positions::Add,
            reason: "given: add".to_string(),
        },
    };
    let mut clip = if choice.mode == Positions::Add && !ambiguous_joints(bvh).is_empty() {
        Cow::Owned(to_replace(bvh))
    } else {
        Cow::Borrowed(bvh)
    };
    let mut warnings = Vec::new();
    match settings.source_fps {
        Some(fps) => clip.to_mut().frame_time = 1.0 / fps,
        None => warnings.extend(slow_frame_time(bvh)),
    }
    let mut notes = Vec::new();
    if let Some((first, last)) = trim_range(&clip, settings)? {
        if (first, last) != (0, clip.frames.saturating_sub(1)) {
            notes.push(format!(
                "frames {first}..{last} of {} ({:.3} s to {:.3} s)",
                clip.frames,
                first as f64 * clip.frame_time,
                last as f64 * clip.frame_time
            ));
            let c = clip.to_mut();
            c.motion = c.motion.frames(first..last + 1);
            c.frames = last + 1 - first;
        }
    }
    if let Some(fps) = settings.fps {
        let from = 1.0 / clip.frame_time;
        if (from - fps).abs() > 1e-9 * fps && clip.frames > 0 {
            let frames = resampled_frames(clip.duration(), fps);
            if frames.saturating_mul(clip.channels.max(1)) > MAX_RESAMPLED_VALUES {
                return Err(Error::Usage(format!(
                    "--fps {fps}: {frames} frames of {} channels is more than this tool holds ({MAX_RESAMPLED_VALUES} values)",
                    clip.channels
                )));
            }
            let resampled = resample(&clip, fps);
            notes.push(format!(
                "resampled from {from:.4} fps ({} frames) to {fps} fps ({} frames)",
                clip.frames, resampled.frames
            ));
            clip = Cow::Owned(resampled);
        }
    }
    match settings.root_motion {
        RootMotion::Keep if settings.remove_heading => {
            return Err(Error::Usage(
                "--remove-heading needs --root-motion in-place or extract".to_string(),
            ))
        }
        RootMotion::Keep => {}
        mode => {
            let (out, note) = root_motion(&clip, mode, up, settings.remove_heading);
            notes.push(note);
            if let Some(b) = out {
                clip = Cow::Owned(b);
            }
        }
    }
    Ok(Source {
        bvh: clip,
        height,
        body_size,
        full_body,
        positions: choice,
        warnings,
        notes,
        poses: std::sync::OnceLock::new(),
    })
}

/// True when the skeleton has a head and at least one foot found by name: its height is a body
/// height (for guessing units, see [`crate::units::auto_scale`]).
pub fn full_body(bvh: &Bvh) -> bool {
    use crate::effectors::Part;
    let parts: Vec<Part> = crate::effectors::detect(bvh)
        .iter()
        .map(|e| e.part)
        .collect();
    parts.contains(&Part::Head)
        && (parts.contains(&Part::LeftFoot) || parts.contains(&Part::RightFoot))
}
