//! The README's plugin examples are copies of files the test suite compiles: every fenced block
//! right after a `<!-- file: PATH -->` line must equal that file, byte for byte.

use std::path::Path;

/// The files the README must show.
const WANTED: &[&str] = &[
    "examples/build-script/build.rs",
    "crates/bevy_bvh2gltf/examples/play.rs",
];

#[test]
fn readme_blocks_equal_the_files_they_name() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let lines: Vec<&str> = readme.lines().collect();
    let mut checked = Vec::new();
    for (k, line) in lines.iter().enumerate() {
        let Some(path) = line
            .strip_prefix("<!-- file: ")
            .and_then(|r| r.strip_suffix(" -->"))
        else {
            continue;
        };
        let fence = lines.get(k + 1).copied().unwrap_or("");
        assert!(
            fence.starts_with("```"),
            "README line {}: no code block after the marker",
            k + 2
        );
        let body: Vec<&str> = lines[k + 2..]
            .iter()
            .take_while(|l| **l != "```")
            .copied()
            .collect();
        let block = format!("{}\n", body.join("\n"));
        let file = std::fs::read_to_string(root.join(path))
            .unwrap_or_else(|e| panic!("README names {path}: {e}"));
        assert_eq!(
            block,
            file,
            "the README's copy of {path} (line {}) differs from the file",
            k + 3
        );
        checked.push(path.to_string());
    }
    for want in WANTED {
        assert!(
            checked.iter().any(|c| c == want),
            "README has no copy of {want}: {checked:?}"
        );
    }
}
