//! Shared ground of the bvh2gltf crates: the rigid [`Transform`] every stage speaks, and the
//! joint-tree helpers of [`tree`]; [`rng`] is the tests' deterministic random generator.

#![warn(missing_docs)]

pub mod paths;
pub mod rng;
pub mod transform;
pub mod tree;

pub use transform::Transform;
