//! The BVH data model: the joint hierarchy and the motion table, as read from the file.
//!
//! Conventions (the same ones `../shared/tools/oracle` uses by default):
//! - Joints are stored depth-first in file order, End Sites included, so a parent always comes
//!   before its children.
//! - Rotation channels compose in the order written in CHANNELS, as intrinsic rotations:
//!   `Zrotation Xrotation Yrotation` gives `R = Rz * Rx * Ry`. Angles are degrees.
//! - Position channels *replace* the OFFSET: a joint with any position channel has the local
//!   translation `(Xposition, Yposition, Zposition)` (a missing axis is 0), and its OFFSET only
//!   describes the rest pose. This holds for the root and for every other joint alike (Blender's
//!   reading; three.js's BVHLoader adds OFFSET and channel instead, which differs only where a
//!   joint with position channels also has a non-zero OFFSET).
//! - A joint without position channels has the local translation OFFSET.

pub use crate::motion::Motion;
/// One of the six BVH channel kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Local translation along X.
    Xposition,
    /// Local translation along Y.
    Yposition,
    /// Local translation along Z.
    Zposition,
    /// Rotation about X, degrees.
    Xrotation,
    /// Rotation about Y, degrees.
    Yrotation,
    /// Rotation about Z, degrees.
    Zrotation,
}

impl Channel {
    /// Parses a channel name, case-insensitively (`Xposition`, `zrotation`, ...).
    pub fn from_name(name: &[u8]) -> Option<Channel> {
        const NAMES: [(&[u8], Channel); 6] = [
            (b"xposition", Channel::Xposition),
            (b"yposition", Channel::Yposition),
            (b"zposition", Channel::Zposition),
            (b"xrotation", Channel::Xrotation),
            (b"yrotation", Channel::Yrotation),
            (b"zrotation", Channel::Zrotation),
        ];
        NAMES
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|&(_, c)| c)
    }

    /// The channel's name as written in BVH files.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    /// True for the three position channels.
    pub fn is_position(self) -> bool {
        matches!(
            self,
            Channel::Xposition | Channel::Yposition | Channel::Zposition
        )
    }

    /// The axis index (0 = X, 1 = Y, 2 = Z).
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }
}

/// A joint or End Site of the hierarchy.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// The name as written after ROOT/JOINT (inner spaces kept); End Sites are named `<parent>_end`.
    pub name: String,
    /// Index of the parent joint, `None` for a ROOT.
    pub parent: Option<usize>,
    /// The OFFSET: rest-pose translation relative to the parent.
    pub offset: [f64; 3],
    /// The CHANNELS in file order (empty for End Sites).
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel within a motion frame.
    pub first_channel: usize,
    /// True for an `End Site` block.
    pub end_site: bool,
    /// 1-based line of the ROOT/JOINT/End Site keyword.
    pub line: usize,
}

impl Joint {
    /// True when the joint has at least one position channel.
    pub fn has_position(&self) -> bool {
        self.channels.iter().any(|c| c.is_position())
    }

    /// True when the joint has at least one rotation channel.
    pub fn has_rotation(&self) -> bool {
        self.channels.iter().any(|c| !c.is_position())
    }

    /// The columns of this joint's channel values in a frame.
    pub fn columns(&self) -> std::ops::Range<usize> {
        self.first_channel..self.first_channel + self.channels.len()
    }
}

/// A non-fatal oddity of the input that was accepted by a documented rule.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Warning {
    /// 1-based line where the oddity starts.
    pub line: usize,
    /// What was found and what was done about it.
    pub message: String,
}

/// A parsed BVH file: hierarchy plus motion table.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    /// All joints and End Sites, depth-first in file order.
    pub joints: Vec<Joint>,
    /// Seconds per frame (`Frame Time:`).
    pub frame_time: f64,
    /// Number of frames read (`Frames:`).
    pub frames: usize,
    /// Number of channel values per frame.
    pub channels: usize,
    /// Channel values, frame after frame (`frames * channels` numbers).
    pub motion: Motion,
    /// Oddities accepted while reading.
    pub warnings: Vec<Warning>,
}

impl Bvh {
    /// The channel values of one frame (borrowed unless the motion is held compact).
    pub fn frame(&self, i: usize) -> std::borrow::Cow<'_, [f64]> {
        self.motion.row(i)
    }

    /// Indices of the ROOT joints.
    pub fn roots(&self) -> impl Iterator<Item = usize> + '_ {
        self.joints
            .iter()
            .enumerate()
            .filter(|(_, j)| j.parent.is_none())
            .map(|(i, _)| i)
    }

    /// The parent of every joint, in joint order (see [`bvh2gltf_core::tree`] for walks).
    pub fn parents(&self) -> Vec<Option<usize>> {
        self.joints.iter().map(|j| j.parent).collect()
    }

    /// The children of every joint, in file order.
    pub fn child_lists(&self) -> Vec<Vec<usize>> {
        bvh2gltf_core::tree::child_lists(&self.parents())
    }

    /// Duration in seconds from the first to the last frame.
    pub fn duration(&self) -> f64 {
        self.frames.saturating_sub(1) as f64 * self.frame_time
    }

    /// Number of real joints (End Sites not counted).
    pub fn joint_count(&self) -> usize {
        self.joints.iter().filter(|j| !j.end_site).count()
    }
}
