// build.rs of a game crate: converts the BVH clips that pipeline.toml names into glTF below
// OUT_DIR, with the same manifest as `bvh2gltf build` (only what changed is converted again).
// Failures are cargo warnings with file:line:column, and the build fails.
fn main() {
    bvh2gltf_pipeline::build_script::run("pipeline.toml");
}
