//! bvh2gltf: motion-capture BVH to small, valid glTF 2.0 animations.
//!
//! The modules follow the pipeline:
//! [`parse`] (BVH text) -> [`bvh`] (data model) -> [`skeleton`] (forward kinematics) ->
//! [`units`] (scale, up axis) -> [`effectors`] (head, hands, feet) -> [`keys`] (key selection, [`features`]) -> [`animation`] (scene model) ->
//! [`write`](mod@write) (glTF bytes) -> [`restore`] (runtime sampling, [`ik`]) -> [`measure`] (error vs the BVH).
//! [`convert`] runs one file through all of it; [`sweep`] runs many at many settings; the binary's [`cli`] sits on top.
//! [`pipeline`] runs folder trees for game builds and CI (`pipeline.toml`, `build`, `watch`, `check`).

#![warn(missing_docs)]

pub mod animation;
pub mod bvh;
pub mod cli;
pub mod convert;
pub mod effectors;
pub mod error;
pub mod features;
pub mod ik;
pub mod keys;
pub mod measure;
pub mod parse;
pub mod pipeline;
pub mod restore;
pub mod skeleton;
pub mod sweep;
pub mod units;
pub mod write;

pub use error::{Error, Result};
