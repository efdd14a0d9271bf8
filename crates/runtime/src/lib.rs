//! The bvh2gltf playback runtime: what an engine embeds to play the converter's files.
//!
//! Reading order: [`load`] (a `.glb`/`.gltf` into a [`Rig`]) -> [`sample`] (LINEAR sampling as the
//! glTF 2.0 spec defines it; a [`Playhead`] for times that move forward) -> [`ik_pass`] (effectors
//! onto their IK targets) using the solvers of [`ik`]; [`extras`] is the typed IK description the
//! converter writes. With the `meshopt` feature, `meshopt` reads and writes
//! `EXT_meshopt_compression`, and [`Rig`] loads such files.
//!
//! ```no_run
//! use bvh2gltf_runtime::Rig;
//! let rig = Rig::load(std::path::Path::new("walk.glb"))?;
//! let (mut pose, mut positions) = (bvh2gltf_runtime::Pose::new(), Vec::new());
//! rig.world_positions(0.5, &mut pose, &mut positions); // every node's world position at t = 0.5 s
//! # Ok::<(), bvh2gltf_runtime::LoadError>(())
//! ```

#![warn(missing_docs)]

pub mod error;
pub mod extras;
pub mod glb;
pub mod ik;
pub mod ik_pass;
pub mod load;
#[cfg(feature = "meshopt")]
pub mod meshopt;
pub mod sample;

pub use error::LoadError;
pub use extras::{IkChain, Solver};
pub use load::{decompressed, load_buffers, strictly_increasing, Channel, Rig, RigNode, Target};
pub use sample::{slerp_quat, Cursor, KeyPairSlerp, NodePose, Playhead, Pose, Slerp};
