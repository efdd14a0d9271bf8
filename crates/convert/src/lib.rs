//! BVH to glTF 2.0 conversion, stage by stage:
//! [`clip`] (position convention, frame rate, trim, resampling, root motion) ->
//! [`units`] (scale, up axis) -> [`effectors`] (head, hands, feet) and their [`contacts`] -> [`keys`] (which frames are
//! kept: all, or the paper's [`features`]) -> [`animation`] (the glTF-shaped scene model) ->
//! [`write`](mod@write) (glTF bytes; [`bundle`] joins clips of one skeleton) -> [`measure`] (the played-back file against the BVH forward
//! kinematics). [`convert`](mod@convert) runs one file through all of it.
//!
//! Parsing and forward kinematics live in `bvh2gltf-bvh`; sampling and IK in `bvh2gltf-runtime`.

#![warn(missing_docs)]

pub mod animation;
pub mod bounded;
pub mod bundle;
pub mod clip;
#[cfg(feature = "meshopt")]
pub mod compress;
pub mod contacts;
pub mod convert;
pub mod effectors;
pub mod error;
pub mod features;
pub mod keys;
pub mod measure;
pub mod playback;
pub mod preview;
pub mod settings;
pub mod units;
pub mod write;

pub use error::{Error, Result};

/// This converter's version and output revision: the revision goes up whenever the same input and
/// settings give other bytes (so a build remakes what an older release wrote). Revision 2: keys
/// that look ahead (`--effort best`); 3: keys by a search over frames (`--effort best`), and one
/// fit per tolerance share in the meshopt search; 4: meshopt key times on a power-of-two grid;
/// 5: floats in the JSON re-read exactly (shorter where they were re-read one bit off); 6: the
/// meshopt key-time grid at a quarter to a half of a frame; 7: bounded keys' static translations
/// at a decimal step of a thousandth of the tolerance; 8: the same step for every share of a
/// meshopt search, inverse bind matrices of the rounded rest pose; 9: meshopt key times also
/// shared at a compressed file's key costs; 10: bounded keys' static rotations at a decimal step;
/// 11: the greedy fit's segments searched on estimates, their ends then keyed exactly; a point
/// check by the played rotation's matrix and squared distances; small rotation steps (estimates
/// and the compensated targets' Gauss-Newton steps) by their series; the scoring searches (the
/// search over frames and the look-ahead) starting at the reach to beat; the search over frames
/// scoring 24 sets and ending segments up to four frames before the farthest.
pub const OUTPUT_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "+out.11");
pub use settings::{Settings, SettingsPatch};
