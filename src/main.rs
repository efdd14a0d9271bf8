//! The `bvh2gltf` command: argument parsing and terminal output over the bvh2gltf crates.

mod cli;

/// mimalloc keeps freed memory for the next allocation instead of returning it to the system, so
/// the large buffers a conversion allocates one after the other do not page-fault again.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    std::process::exit(cli::main());
}
