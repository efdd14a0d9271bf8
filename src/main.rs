//! The `bvh2gltf` command: argument parsing and terminal output over the bvh2gltf crates.

mod cli;

fn main() {
    std::process::exit(cli::main());
}
