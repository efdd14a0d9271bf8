//! A game that embeds the clips its build script converted (see build.rs and pipeline.toml).

/// The walk clip, converted at build time into `$OUT_DIR/bvh2gltf/walk.glb`.
const WALK: &[u8] = include_bytes!(concat!(env!("BVH2GLTF_OUT_DIR"), "/walk.glb"));

fn main() {
    let glb = WALK.starts_with(b"glTF");
    println!("walk.glb: {} bytes, GLB header: {glb}", WALK.len());
}
