//! The one pseudo-random generator of the tests (xorshift64*, fixed seed per use), shared with
//! the crates' unit tests: [`bvh2gltf_core::rng::Rng`].

pub use bvh2gltf_core::rng::Rng;
