//! Helpers shared by the integration tests: the binary, where the shared corpora and tools are,
//! the seeded generator ([`rng`]) and temporary projects ([`project`]).

use std::path::{Path, PathBuf};
use std::process::Command;

pub mod project;
pub mod rng;

/// The `bvh2gltf` binary under test, as a command to add arguments to: the one place the tests
/// start it (`.assert()` from `assert_cmd::assert::OutputAssertExt` works on it too).
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bvh2gltf"))
}

/// Converts `input` to `output` with the real binary and `flags`; returns its JSON report (the
/// conversion must succeed).
pub fn convert_report(input: &Path, output: &Path, flags: &[&str]) -> serde_json::Value {
    let out = bin()
        .arg("convert")
        .arg(input)
        .arg("-o")
        .arg(output)
        .args(["--report", "json"])
        .args(flags)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "convert {}: {}",
        input.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `../shared/<sub>` beside the repository. Panics when it is absent: the tests that call this are
/// `#[ignore = "needs ../shared"]`, so they only run when asked to, and then they must not pass
/// without having checked anything.
pub fn shared(sub: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("shared")
        .join(sub);
    assert!(
        p.is_dir(),
        "{} not found: this test needs ../shared (the corpora and tools beside the repository)",
        p.display()
    );
    p
}

/// A glTF or GLB file's document and buffers (read as the runtime reads them).
pub fn import(path: &Path) -> (gltf::Document, Vec<Vec<u8>>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let g = gltf::Gltf::from_slice(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let buffers = bvh2gltf_runtime::load::load_buffers(&g, path).unwrap();
    (g.document, buffers)
}

/// Every `.bvh` below a folder, sorted.
pub fn bvh_files(dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = walkdir::WalkDir::new(dir)
        .into_iter()
        .filter_map(|e| e.ok())
        .map(|e| e.into_path())
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")))
        .collect();
    out.sort();
    out
}

/// The files of ../shared/corpus (panics when it is absent or empty).
pub fn corpus() -> Vec<PathBuf> {
    let files = bvh_files(&shared("corpus"));
    assert!(!files.is_empty(), "no .bvh files below ../shared/corpus");
    files
}

/// The project's own samples.
pub fn samples() -> Vec<PathBuf> {
    bvh_files(&Path::new(env!("CARGO_MANIFEST_DIR")).join("samples"))
}

/// A short name for a corpus file: `source/file.bvh`.
pub fn short(p: &Path) -> String {
    let parent = p
        .parent()
        .and_then(|d| d.file_name())
        .map(|s| s.to_string_lossy().into_owned());
    let name = p
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    match parent {
        Some(d) => format!("{d}/{name}"),
        None => name,
    }
}

/// Byte ranges `(start, end)` of the lines (terminators excluded). LF, CRLF and lone CR each end a
/// line; whatever follows the last terminator is one more (possibly empty) line.
pub fn line_ranges(text: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let (mut start, mut i) = (0, 0);
    while i < text.len() {
        match text[i] {
            b'\n' => {
                out.push((start, i));
                i += 1;
                start = i;
            }
            b'\r' => {
                out.push((start, i));
                i += if text.get(i + 1) == Some(&b'\n') {
                    2
                } else {
                    1
                };
                start = i;
            }
            _ => i += 1,
        }
    }
    out.push((start, text.len()));
    out
}
