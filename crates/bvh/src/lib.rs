//! BVH (Biovision Hierarchy) motion capture: [`parse()`] the text into the [`Bvh`] data [`model`]
//! (and [`write::to_text`] back), and [`fk`]: f64 forward kinematics, the reference every error figure of bvh2gltf is measured
//! against.
//!
//! ```
//! let text = b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n End Site\n {\n  OFFSET 0 10 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.033333\n0 0 90\n";
//! let bvh = bvh2gltf_bvh::parse(text, &Default::default())?;
//! assert_eq!(bvh.frames, 1);
//! let world = bvh2gltf_bvh::fk::world_positions(&bvh); // [frame][joint or End Site]
//! assert!((world[0][1].y - 10.0).abs() < 1e-9);
//! # Ok::<(), bvh2gltf_bvh::ParseError>(())
//! ```

#![warn(missing_docs)]

pub mod error;
pub mod fk;
pub mod model;
pub mod motion;
pub mod parse;
pub mod write;

pub use error::{Location, ParseError};
pub use model::{Bvh, Channel, Joint, Warning};
pub use motion::Motion;
pub use parse::{parse, ParseOptions};
