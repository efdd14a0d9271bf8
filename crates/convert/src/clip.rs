//! The clip a conversion writes, made from the parsed BVH before keys are chosen: the position
//! convention (`--positions`). Every later stage (keys, model, measurement) reads the clip's
//! [`Bvh`], which always uses this crate's convention (position channels replace the OFFSET), so
//! the measurement compares the file with the forward kinematics of the clip as the user asked
//! for it.
//!
//! Decisions that depend on the skeleton's size (units, height) are taken from the source
//! before anything is changed.

use std::borrow::Cow;

use glam::DVec3;

use crate::units::UpAxis;
use bvh2gltf_bvh::fk as skeleton;
use bvh2gltf_bvh::{Bvh, Channel};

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
    skeleton::world_transforms(bvh, bvh.frame(0), &mut scratch);
    low.0 = scratch
        .iter()
        .map(|t| t.translation[up])
        .fold(f64::INFINITY, f64::min);
    skeleton::world_transforms(&added, added.frame(0), &mut scratch);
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
        let t = skeleton::local_translation(bvh, j, frame);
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
    out.motion = vec![0.0; first * bvh.frames];
    for i in 0..bvh.frames {
        let old = bvh.frame(i);
        let row = &mut out.motion[i * first..(i + 1) * first];
        for (j, (oj, nj)) in bvh.joints.iter().zip(&out.joints).enumerate() {
            let o = &old[oj.first_channel..oj.first_channel + oj.channels.len()];
            let n = &mut row[nj.first_channel..nj.first_channel + nj.channels.len()];
            fill(j, o, &nj.channels, n);
        }
    }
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
}

/// The longest `Frame Time` taken without a warning, in seconds: slower clips are most likely a
/// placeholder (some research tools write 1.0).
pub const SLOWEST_FRAME_TIME: f64 = 0.5;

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
}

/// Makes the clip of `bvh`: position convention, then frame rate.
pub fn prepare<'a>(bvh: &'a Bvh, settings: &ClipSettings) -> Source<'a> {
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
        None if bvh.frame_time > SLOWEST_FRAME_TIME && bvh.frames > 2 => warnings.push(format!(
            "Frame Time {} s ({:.3} fps) makes the {} frames last {:.1} s: if that is not the capture rate, give it with --source-fps",
            bvh.frame_time,
            1.0 / bvh.frame_time,
            bvh.frames,
            bvh.duration()
        )),
        None => {}
    }
    Source {
        bvh: clip,
        height,
        body_size,
        full_body,
        positions: choice,
        warnings,
    }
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
