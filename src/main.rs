//! The `bvh2gltf` command: a thin shell over the library's [`bvh2gltf::cli`].

fn main() {
    std::process::exit(bvh2gltf::cli::main());
}
