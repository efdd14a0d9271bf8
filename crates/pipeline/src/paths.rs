//! Output paths that cannot leave the output root, and cleanup of what an interrupted run left.
//!
//! An output is named by a `/`-separated path relative to the output root. It is refused when it
//! has anything but plain names (`..`, `.`, a root, a drive), when a folder on the way is a
//! symbolic link or not a folder, or when the folder it lands in does not resolve (canonicalized)
//! to a place inside the resolved output root. The same checks guard removals, so a tampered
//! manifest cannot delete files elsewhere.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use bvh2gltf_core::paths::is_plain_relative;

/// Splits a relative output path into plain names, refusing anything that could point elsewhere
/// (the rule of [`bvh2gltf_core::paths::is_plain_relative`], which the runtime applies to buffer URIs).
pub fn components(rel: &str) -> Result<Vec<&str>, String> {
    if rel.is_empty() {
        return Err("empty output path".into());
    }
    match rel.split('/').find(|part| !is_plain_relative(part)) {
        Some(part) => Err(format!(
            "output path `{rel}` is not a plain relative path (`{part}`)"
        )),
        None => Ok(rel.split('/').collect()),
    }
}

/// The name of an output file with a content-derived `.bin` name made plain (`a/walk.0123456789abcdef.bin`
/// -> `a/walk.bin`); any other name as it is.
pub fn plain_bin_name(rel: &str) -> String {
    let (dir, file) = match rel.rsplit_once('/') {
        Some((d, f)) => (Some(d), f),
        None => (None, rel),
    };
    let plain = file
        .strip_suffix(".bin")
        .and_then(|r| r.rsplit_once('.'))
        .filter(|(stem, _)| bvh2gltf_convert::write::is_bin_name_of(stem, file))
        .map(|(stem, _)| format!("{stem}.bin"));
    match (dir, plain) {
        (Some(d), Some(p)) => format!("{d}/{p}"),
        (None, Some(p)) => p,
        _ => rel.to_string(),
    }
}

/// Resolves `root/rel` for writing: creates missing folders below the root, and refuses symbolic
/// links, non-folders and anything that resolves outside the root.
pub fn prepare(root: &Path, rel: &str) -> Result<PathBuf, String> {
    locate(root, rel, true)
}

/// Resolves `root/rel` of an existing output for removal or reading, with the same checks as
/// [`prepare`] and without creating anything.
pub fn existing(root: &Path, rel: &str) -> Result<PathBuf, String> {
    locate(root, rel, false)
}

fn locate(root: &Path, rel: &str, create: bool) -> Result<PathBuf, String> {
    let parts = components(rel)?;
    let (file, dirs) = parts
        .split_last()
        .ok_or_else(|| "empty output path".to_string())?;
    let escape = |why: String| format!("output `{rel}` would leave the output root: {why}");
    let mut dir = root.to_path_buf();
    for d in dirs {
        dir.push(d);
        match std::fs::symlink_metadata(&dir) {
            Ok(m) if m.file_type().is_symlink() => {
                return Err(escape(format!("{} is a symbolic link", dir.display())))
            }
            Ok(m) if !m.is_dir() => {
                return Err(format!(
                    "cannot write `{rel}`: {} is not a folder",
                    dir.display()
                ))
            }
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && create => {
                std::fs::create_dir(&dir)
                    .or_else(|e| match e.kind() {
                        // Another worker created it meanwhile.
                        std::io::ErrorKind::AlreadyExists => Ok(()),
                        _ => Err(e),
                    })
                    .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
                if std::fs::symlink_metadata(&dir).is_ok_and(|m| m.file_type().is_symlink()) {
                    return Err(escape(format!("{} is a symbolic link", dir.display())));
                }
            }
            Err(e) => return Err(format!("cannot use {}: {e}", dir.display())),
        }
    }
    let real_root = root
        .canonicalize()
        .map_err(|e| format!("output root {}: {e}", root.display()))?;
    let real_dir = dir
        .canonicalize()
        .map_err(|e| format!("cannot resolve {}: {e}", dir.display()))?;
    if !real_dir.starts_with(&real_root) {
        return Err(escape(format!(
            "{} resolves to {}",
            dir.display(),
            real_dir.display()
        )));
    }
    Ok(dir.join(file))
}

/// Removes folders left empty below the root on the way to `rel` (deepest first).
pub fn remove_empty_parents(root: &Path, rel: &str) {
    let Ok(parts) = components(rel) else { return };
    for depth in (1..parts.len()).rev() {
        let dir = parts[..depth]
            .iter()
            .fold(root.to_path_buf(), |p, c| p.join(c));
        if std::fs::remove_dir(&dir).is_err() {
            break;
        }
    }
}

/// Parses a temporary file name of [`bvh2gltf_convert::write::write_atomic`], `.<name>.<pid>.tmp`, into the
/// final file name and the process id.
fn temp_owner(file_name: &str) -> Option<(&str, u32)> {
    let inner = file_name.strip_prefix('.')?.strip_suffix(".tmp")?;
    let (name, pid) = inner.rsplit_once('.')?;
    (!name.is_empty()).then_some(())?;
    Some((name, pid.parse().ok()?))
}

/// True when the process that owns a temporary file is certainly gone.
fn owner_gone(pid: u32, path: &Path) -> bool {
    if pid == std::process::id() {
        return false;
    }
    if cfg!(target_os = "linux") {
        return !Path::new(&format!("/proc/{pid}")).exists();
    }
    // Elsewhere there is no cheap liveness test: only files untouched for an hour are leftovers.
    std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_some_and(|age| age.as_secs() > 3600)
}

/// Deletes the temporary files that an interrupted run (killed before its rename) left for the
/// given outputs (`/`-separated paths relative to the output root): `.NAME.PID.tmp` in the folder
/// of an output named NAME, whose process is gone. Nothing else is looked at: no other folder,
/// no other name, no folder that [`existing`] refuses. Returns what was removed.
pub fn remove_leftover_temps(root: &Path, outputs: &BTreeSet<String>) -> Vec<PathBuf> {
    // Output file names by folder, so each folder is listed once.
    let mut by_dir: BTreeMap<PathBuf, BTreeSet<String>> = BTreeMap::new();
    for rel in outputs {
        let Ok(path) = existing(root, rel) else {
            continue;
        };
        if let (Some(dir), Some(name)) = (path.parent(), path.file_name()) {
            by_dir
                .entry(dir.to_path_buf())
                .or_default()
                .insert(name.to_string_lossy().into_owned());
        }
    }
    let mut removed = Vec::new();
    for (dir, names) in by_dir {
        let Ok(list) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in list.filter_map(|e| e.ok()) {
            let file_name = e.file_name();
            let Some((name, pid)) = file_name.to_str().and_then(temp_owner) else {
                continue;
            };
            let path = e.path();
            let is_file = std::fs::symlink_metadata(&path).is_ok_and(|m| m.is_file());
            // A `.bin` of a `.gltf` has a content-derived name: it belongs to its plain name.
            let listed = names.contains(name) || names.contains(&plain_bin_name(name));
            if is_file && listed && owner_gone(pid, &path) && std::fs::remove_file(&path).is_ok() {
                removed.push(path);
            }
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn content_named_bins_compare_as_their_plain_names() {
        assert_eq!(plain_bin_name("a/walk.0123456789abcdef.bin"), "a/walk.bin");
        assert_eq!(plain_bin_name("walk.0123456789ABCDEF.bin"), "walk.bin");
        assert_eq!(plain_bin_name("walk.bin"), "walk.bin");
        assert_eq!(plain_bin_name("a/walk.glb"), "a/walk.glb");
        assert_eq!(plain_bin_name("walk.0123.bin"), "walk.0123.bin");
        assert_eq!(plain_bin_name("a.b.0123456789abcdef.bin"), "a.b.bin");
    }

    #[test]
    fn only_plain_relative_paths_pass() {
        assert_eq!(components("a/b.glb").unwrap(), vec!["a", "b.glb"]);
        for bad in [
            "",
            "../x.glb",
            "a/../../x.glb",
            "/etc/x.glb",
            "a//b.glb",
            "./a.glb",
            "a\\..\\b",
        ] {
            assert!(components(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn symlinked_folders_cannot_take_outputs_outside() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path().join("out");
        let outside = t.path().join("elsewhere");
        std::fs::create_dir_all(&root).unwrap();
        std::fs::create_dir_all(&outside).unwrap();
        let p = prepare(&root, "a/b/c.glb").unwrap();
        assert_eq!(p, root.join("a/b/c.glb"));
        assert!(root.join("a/b").is_dir());
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&outside, root.join("link")).unwrap();
            let e = prepare(&root, "link/c.glb").unwrap_err();
            assert!(e.contains("symbolic link"), "{e}");
            assert!(existing(&root, "link/c.glb").is_err());
        }
        assert!(prepare(&root, "../elsewhere/c.glb").is_err());
    }

    #[test]
    fn temp_names_are_recognized() {
        assert_eq!(temp_owner(".walk.glb.1234.tmp"), Some(("walk.glb", 1234)));
        assert_eq!(
            temp_owner("..bvh2gltf-manifest.json.77.tmp"),
            Some((".bvh2gltf-manifest.json", 77))
        );
        assert_eq!(temp_owner("walk.glb"), None);
        assert_eq!(temp_owner("..5.tmp"), None);
        assert_eq!(temp_owner(".walk.glb.x.tmp"), None);
    }

    #[test]
    #[cfg(target_os = "linux")] // elsewhere only hour-old temporary files count as leftovers
    fn only_temps_of_listed_outputs_are_removed() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        // A process id that cannot be running (Linux's pid_max is at most 2^22).
        let dead = u32::MAX;
        let ours = [".walk.glb", "a/.wave.bin", "..bvh2gltf-manifest.json"];
        let theirs = [
            ".notes.txt",      // another tool's, in a folder of outputs
            "a/.wave.glb",     // not an output (the outputs there are wave.gltf and wave.bin)
            "a/.walk.glb",     // the name of an output, in another output's folder
            "other/.walk.glb", // a folder without outputs
            "a/b/.jump.glb",   // below a folder of outputs
        ];
        for f in ours.iter().chain(&theirs) {
            let p = root.join(format!("{f}.{dead}.tmp"));
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(&p, b"partial").unwrap();
        }
        // A live owner (this process) keeps its file.
        let live = root.join(format!(".walk.glb.{}.tmp", std::process::id()));
        std::fs::write(&live, b"writing").unwrap();
        let outputs: BTreeSet<String> = [
            "walk.glb",
            "a/wave.gltf",
            "a/wave.bin",
            "gone/x.glb",
            ".bvh2gltf-manifest.json",
        ]
        .into_iter()
        .map(String::from)
        .collect();
        let mut removed = remove_leftover_temps(root, &outputs);
        removed.sort();
        let mut want: Vec<PathBuf> = ours
            .iter()
            .map(|f| root.join(format!("{f}.{dead}.tmp")))
            .collect();
        want.sort();
        assert_eq!(removed, want);
        for f in theirs {
            assert!(root.join(format!("{f}.{dead}.tmp")).is_file(), "{f}");
        }
        assert!(live.is_file());
    }
}
