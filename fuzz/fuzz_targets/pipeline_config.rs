//! Any text: pipeline.toml parsing gives a configuration or located errors, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = bvh2gltf_pipeline::config::Config::parse(text, std::path::Path::new("pipeline.toml"));
    }
});
