//! Key selection: which BVH frames become glTF keyframes.
//!
//! `all` keeps every frame (exact). `features` keeps the frames where an end-effector's motion
//! direction turns (the paper's method, see [`crate::features`]): whole frames are kept, every
//! joint is keyed at the same times, and the runtime's LINEAR sampler restores the rest.

use glam::DVec3;

use crate::effectors::Effector;
use crate::features::{self, FeatureSettings};
use bvh2gltf_bvh::fk::{local_transform_at, Reference};
use bvh2gltf_bvh::Bvh;
use bvh2gltf_core::tree;

/// How key frames are chosen.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum KeyMode {
    /// Every frame is a key: the output reproduces the BVH exactly (up to float32).
    All,
    /// Only frames where an effector's motion direction changes (plus the first and last).
    #[default]
    Features,
    /// Per-track keys under a world-position error bound (--tolerance; see the `bounded` module).
    Bounded,
}

impl KeyMode {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            KeyMode::All => "all",
            KeyMode::Features => "features",
            KeyMode::Bounded => "bounded",
        }
    }
}

/// The frame in which effector trajectories are measured for feature detection.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Space {
    /// World positions: body motion and travel together.
    #[default]
    World,
    /// Positions relative to the skeleton root (the root's own world path is watched as well,
    /// because in its own frame it never moves).
    Root,
}

/// Effector trajectories (BVH units) in the chosen space: one per effector, plus the root's world
/// path in [`Space::Root`].
pub fn trajectories(
    bvh: &Bvh,
    reference: Reference,
    effectors: &[Effector],
    space: Space,
) -> Vec<Vec<DVec3>> {
    let parents = bvh.parents();
    let frames = reference.frames();
    let first_root = bvh
        .roots()
        .next()
        .filter(|_| space == Space::Root && frames > 0);
    let joints: Vec<usize> = effectors
        .iter()
        .map(|e| e.joint)
        .chain(first_root)
        .collect();
    let mut out = reference.tracks(&joints);
    if space == Space::Root {
        // per frame, each root's world transform (its local transform) inverted once for all
        // the effectors under it
        let roots: Vec<usize> = effectors
            .iter()
            .map(|e| tree::root_of(&parents, e.joint))
            .collect();
        let mut distinct = roots.clone();
        distinct.sort_unstable();
        distinct.dedup();
        let mut inverse = Vec::with_capacity(distinct.len());
        for i in 0..frames {
            inverse.clear();
            inverse.extend(
                distinct
                    .iter()
                    .map(|&r| local_transform_at(bvh, r, i).inverse()),
            );
            for (track, root) in out.iter_mut().zip(&roots) {
                let k = distinct.partition_point(|r| r < root);
                track[i] = inverse[k].apply(track[i]);
            }
        }
    }
    out
}

/// The kept frames (sorted, unique) for a mode.
pub fn select(
    bvh: &Bvh,
    reference: Reference,
    mode: KeyMode,
    effectors: &[Effector],
    space: Space,
    detection: &FeatureSettings,
    height: f64,
) -> Vec<usize> {
    match mode {
        // Bounded keys are chosen per track by `crate::bounded`; as whole frames: all of them.
        KeyMode::All | KeyMode::Bounded => (0..bvh.frames).collect(),
        KeyMode::Features => {
            let traj = trajectories(bvh, reference, effectors, space);
            if traj.is_empty() {
                // No effector to watch: nothing marks a feature; keep the ends.
                return match bvh.frames {
                    0 => vec![],
                    1 => vec![0],
                    n => vec![0, n - 1],
                };
            }
            features::detect(&traj, height, detection).frames
        }
    }
}
