//! The manifest: what `build` wrote, in the output root (`.bvh2gltf-manifest.json`).
//!
//! One entry per output, keyed by the output's path relative to the output root: the input's
//! name, the SHA-256 of its bytes, the effective settings (text and hash), the tool version, the
//! SHA-256 of every output file, and the conversion report. An output is up to date when all of
//! these still match. The entry of a `[[bundle]]` also lists every input with its SHA-256 and its
//! clip (animation name), in animation order; its `input_sha256` is [`bundle_sha256`] of that
//! list and its `report` the list of the clips' reports. The file is JSON with sorted keys (deterministic for the same content) and
//! is written through a temporary file and a rename.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use super::inputs::Input;
use super::paths;
use super::{PipelineError, Result};
use bvh2gltf_convert::write::Format;

/// The manifest's file name in the output root.
pub const FILE_NAME: &str = ".bvh2gltf-manifest.json";

/// Version of the manifest layout; another value is read as an empty manifest.
pub const LAYOUT: u32 = 1;

/// The tool version every entry is compared with (the converter's version and output revision,
/// [`bvh2gltf_convert::OUTPUT_VERSION`]).
pub const TOOL_VERSION: &str = bvh2gltf_convert::OUTPUT_VERSION;

/// Everything built into one output root.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// Layout version ([`LAYOUT`]).
    pub layout: u32,
    /// Outputs by path relative to the output root.
    pub entries: BTreeMap<String, Entry>,
}

impl Default for Manifest {
    fn default() -> Manifest {
        Manifest {
            layout: LAYOUT,
            entries: BTreeMap::new(),
        }
    }
}

/// One built output.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Entry {
    /// The input, relative to the configuration's folder.
    pub input: String,
    /// SHA-256 of the input bytes that were converted.
    pub input_sha256: String,
    /// The effective settings ([`super::config::settings_text`]).
    pub settings: String,
    /// SHA-256 of `settings`.
    pub settings_sha256: String,
    /// Version of the tool that built the output.
    pub version: String,
    /// SHA-256 of every output file, by path relative to the output root.
    pub files: BTreeMap<String, String>,
    /// The conversion report (`convert --report json`); for a bundle, one per clip, in order.
    pub report: serde_json::Value,
    /// For a bundle: its inputs, in animation order (empty for a single file).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<ClipEntry>,
}

/// One input of a bundle's entry.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ClipEntry {
    /// The input, relative to the configuration's folder.
    pub input: String,
    /// SHA-256 of its bytes that were converted.
    pub input_sha256: String,
    /// The animation it became (its file stem).
    pub clip: String,
}

/// The SHA-256 that stands for a bundle's inputs: of every input's name and hash, in order (a
/// clip added, removed, reordered or changed changes it).
pub fn bundle_sha256(clips: &[ClipEntry]) -> String {
    let mut text = String::new();
    for c in clips {
        text.push_str(&format!("{}\0{}\0{}\n", c.input, c.input_sha256, c.clip));
    }
    sha256(text.as_bytes())
}

/// How a bundle's inputs now differ from those it was built from, first difference first.
pub fn clips_difference(built: &[ClipEntry], now: &[ClipEntry]) -> String {
    for c in now {
        match built.iter().find(|b| b.input == c.input) {
            None => return format!("input {} added", c.input),
            Some(b) if b.input_sha256 != c.input_sha256 => {
                return format!("input {} changed", c.input)
            }
            _ => {}
        }
    }
    if let Some(b) = built
        .iter()
        .find(|b| !now.iter().any(|c| c.input == b.input))
    {
        return format!("input {} is no longer in it", b.input);
    }
    "inputs reordered".to_string()
}

/// Hex SHA-256 of bytes.
pub fn sha256(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// Hex SHA-256 of a file's bytes and their count, read a piece at a time: the file is never held
/// whole (a fresh buffer of its size cost more, in the kernel's zeroing of the pages and the
/// copy into them, than the hashing; a mapping could fault if a writer truncated the file).
pub fn sha256_file(path: &Path) -> std::io::Result<(String, u64)> {
    use std::io::Read;
    let mut file = std::fs::File::open(path)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut len = 0u64;
    loop {
        match file.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                hasher.update(&buf[..n]);
                len += n as u64;
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok((hex(&hasher.finalize()), len))
}

/// Lower-case hex of bytes.
fn hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(2 * bytes.len());
    for b in bytes {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

/// The keys that differ between two settings texts (`threshold 30 -> 45, up y -> z`).
pub fn settings_diff(old: &str, new: &str) -> String {
    let pairs = |s: &str| -> BTreeMap<String, String> {
        s.split_whitespace()
            .filter_map(|kv| kv.split_once('='))
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    };
    let (a, b) = (pairs(old), pairs(new));
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let changes: Vec<String> = keys
        .into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| {
            let show = |m: &BTreeMap<String, String>| {
                m.get(k).map_or("(none)", |v| v.as_str()).to_string()
            };
            format!("{k} {} -> {}", show(&a), show(&b))
        })
        .collect();
    if changes.is_empty() {
        "(same keys, other text)".to_string()
    } else {
        changes.join(", ")
    }
}

/// Why an output is not up to date (None when it is): [`source_staleness`], then [`output_staleness`].
pub fn staleness(
    entry: Option<&Entry>,
    input: &Input,
    input_sha256: &str,
    format: Format,
    output_root: &Path,
) -> Option<String> {
    source_staleness(entry, input, input_sha256)
        .or_else(|| entry.and_then(|e| output_staleness(e, input, format, output_root)))
}

/// Why an output was not made from this input, these settings and this tool version (None when it was).
pub fn source_staleness(
    entry: Option<&Entry>,
    input: &Input,
    input_sha256: &str,
) -> Option<String> {
    let Some(e) = entry else {
        return Some("not built yet".into());
    };
    if e.input != input.name {
        return Some(format!("built from another input ({})", e.input));
    }
    if e.version != TOOL_VERSION {
        return Some(format!(
            "built by version {}, this is {TOOL_VERSION}",
            e.version
        ));
    }
    if e.input_sha256 != input_sha256 {
        return Some(if input.is_bundle() {
            // the clips as they are now are not known here: name the first difference by hash
            "inputs changed".into()
        } else {
            "input changed".into()
        });
    }
    if e.settings_sha256 != sha256(input.settings_text.as_bytes()) {
        return Some(format!(
            "settings changed: {}",
            settings_diff(&e.settings, &input.settings_text)
        ));
    }
    None
}

/// Why the output files are not the ones recorded (missing, modified, other files; None when they are).
pub fn output_staleness(
    e: &Entry,
    input: &Input,
    format: Format,
    output_root: &Path,
) -> Option<String> {
    let mut want = input.output_files(format);
    want.sort();
    // A `.bin` is recorded under its content-derived name; compare it as its plain one.
    let mut have: Vec<String> = e.files.keys().map(|k| paths::plain_bin_name(k)).collect();
    have.sort();
    if have != want {
        return Some("output files differ from the settings".into());
    }
    for (f, hash) in &e.files {
        let got = paths::existing(output_root, f)
            .and_then(|p| sha256_file(&p).map_err(|e| format!("{}: {e}", p.display())));
        match got {
            Ok((sha, _)) if &sha == hash => {}
            Ok(_) => return Some(format!("output {f} was modified")),
            Err(_) => return Some(format!("output {f} is missing")),
        }
    }
    None
}

impl Manifest {
    /// The manifest's path in an output root.
    pub fn path(output_root: &Path) -> PathBuf {
        output_root.join(FILE_NAME)
    }

    /// Reads the manifest of an output root: empty when there is none; a damaged or foreign
    /// manifest is read as empty too, with a warning (everything is then rebuilt).
    pub fn load(output_root: &Path) -> (Manifest, Option<String>) {
        let path = Manifest::path(output_root);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return (Manifest::default(), None)
            }
            Err(e) => {
                return (
                    Manifest::default(),
                    Some(format!("cannot read {}: {e}; rebuilding", path.display())),
                )
            }
        };
        match serde_json::from_slice::<Manifest>(&bytes) {
            Ok(m) if m.layout == LAYOUT => (m, None),
            Ok(m) => (
                Manifest::default(),
                Some(format!(
                    "{} has layout {}, this tool writes {LAYOUT}; rebuilding",
                    path.display(),
                    m.layout
                )),
            ),
            Err(e) => (
                Manifest::default(),
                Some(format!(
                    "{} is damaged ({e}); rebuilding everything",
                    path.display()
                )),
            ),
        }
    }

    /// Writes the manifest atomically into the output root.
    pub fn save(&self, output_root: &Path) -> Result<()> {
        let path = Manifest::path(output_root);
        let mut text = serde_json::to_vec_pretty(self).map_err(|e| PipelineError::Io {
            path: path.clone(),
            what: "cannot encode the manifest".into(),
            source: e.into(),
        })?;
        text.push(b'\n');
        bvh2gltf_convert::write::write_atomic(&path, &text).map_err(|e| PipelineError::Io {
            path,
            what: "manifest not saved".into(),
            source: e.into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_diff_names_the_changed_keys() {
        assert_eq!(
            settings_diff("keys=all threshold=30 up=y", "keys=all threshold=45 up=z"),
            "threshold 30 -> 45, up y -> z"
        );
    }

    #[test]
    fn sha256_is_the_standard_one() {
        assert_eq!(
            sha256(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn manifest_round_trips_with_sorted_keys() {
        let t = tempfile::tempdir().unwrap();
        let mut m = Manifest::default();
        for k in ["b/x.glb", "a.glb"] {
            m.entries.insert(
                k.into(),
                Entry {
                    input: k.replace("glb", "bvh"),
                    input_sha256: sha256(k.as_bytes()),
                    settings: "keys=all".into(),
                    settings_sha256: sha256(b"keys=all"),
                    version: TOOL_VERSION.into(),
                    files: BTreeMap::from([(k.to_string(), sha256(b""))]),
                    report: serde_json::json!({"z": 1, "a": 2}),
                    inputs: Vec::new(),
                },
            );
        }
        m.save(t.path()).unwrap();
        let text = std::fs::read_to_string(Manifest::path(t.path())).unwrap();
        assert!(text.find("\"a.glb\"").unwrap() < text.find("\"b/x.glb\"").unwrap());
        assert!(text.find("\"a\": 2").unwrap() < text.find("\"z\": 1").unwrap());
        let (back, warning) = Manifest::load(t.path());
        assert_eq!(back, m);
        assert!(warning.is_none());
        std::fs::write(Manifest::path(t.path()), b"{ not json").unwrap();
        let (back, warning) = Manifest::load(t.path());
        assert!(back.entries.is_empty());
        assert!(warning.unwrap().contains("damaged"));
    }
}
