//! Finding inputs: every file below the input roots that the globs select, with its effective
//! settings and the output path it mirrors to.
//!
//! Walking uses walkdir without following symbolic links to folders (a linked file is read as
//! the file it points to). Names starting with `.` (hidden files and folders, editor temp files)
//! are skipped, and so is the output root when it lies inside an input root. Inputs are sorted by
//! root, then path, so every run sees them in the same order.
//!
//! An input that a `[[bundle]]` lists is not converted on its own: it is a clip of the bundle,
//! which is one job of its own ([`Plan::bundles`]) writing one output.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::config::{settings_text, Config, Root};
use bvh2gltf_convert::write::Format;
use bvh2gltf_convert::Settings;

/// One input file and what becomes of it.
#[derive(Clone, Debug)]
pub struct Input {
    /// The file, as opened and shown (the root joined with `rel`).
    pub path: PathBuf,
    /// The input as recorded in the manifest: `/`-separated, relative to the configuration's folder.
    pub name: String,
    /// Index of its root in [`Config::roots`].
    pub root: usize,
    /// `/`-separated path relative to its root (what globs match).
    pub rel: String,
    /// `/`-separated path of the main output file relative to the output root.
    pub output: String,
    /// Effective conversion settings.
    pub settings: Settings,
    /// Canonical text of the settings and output format (see [`settings_text`]).
    pub settings_text: String,
    /// For a bundle: its clips in animation order, each an input with the bundle's settings
    /// and output; empty for a single file.
    pub clips: Vec<Input>,
    /// For a bundle: its line in the configuration file.
    pub bundle_line: Option<usize>,
}

impl Input {
    /// True for a `[[bundle]]` job (several clips into one output).
    pub fn is_bundle(&self) -> bool {
        self.bundle_line.is_some()
    }

    /// The animation name of a clip: its file stem (as [`bvh2gltf_convert::convert::clip_name`]).
    pub fn clip_name(&self) -> String {
        bvh2gltf_convert::convert::clip_name(&self.path)
    }

    /// The output file(s) relative to the output root: `x.glb`, or `x.gltf` and `x.bin` (see [`output_files`]).
    pub fn output_files(&self, format: Format) -> Vec<String> {
        output_files(&self.output, format)
    }
}

/// The inputs of a configuration, and the files that cannot be inputs (with why).
#[derive(Clone, Debug, Default)]
pub struct Plan {
    /// Inputs to convert, sorted.
    pub inputs: Vec<Input>,
    /// `(input name, message)` for files that were found but cannot be converted, and
    /// `(bundle name, message)` for `[[bundle]]`s that cannot be built.
    pub problems: Vec<(String, String)>,
    /// Inputs that exist but are not converted because another input writes the same output
    /// (each also in `problems`).
    pub clashing: Vec<Input>,
    /// Names (relative to the configuration's folder, `/`-separated; `""` for all) of files and
    /// folders that could not be read: the inputs below them are unknown (each also in `problems`).
    pub unreadable: Vec<String>,
    /// `[[bundle]]` jobs that can be built (their clips found, their output not claimed twice).
    pub bundles: Vec<Input>,
    /// The output of every `[[bundle]]` of the configuration, built or not: claimed, never stale.
    pub bundle_outputs: Vec<String>,
}

impl Plan {
    /// True when an output (relative to the output root) built from `input` still belongs to an
    /// input that exists: one to convert, one that clashes with another, or one below a folder
    /// that could not be read. Such an output is not stale and is never removed.
    pub fn claims(&self, output: &str, input: &str) -> bool {
        self.inputs
            .iter()
            .chain(&self.clashing)
            .any(|i| i.output == output)
            || self.bundle_outputs.iter().any(|o| o == output)
            || self.unreadable.iter().any(|u| within(input, u))
    }

    /// The inputs of a whole build: single files, then bundles.
    pub fn jobs(&self) -> Vec<Input> {
        self.inputs.iter().chain(&self.bundles).cloned().collect()
    }

    /// The problem of an input by its name, if it has one.
    pub fn problem(&self, name: &str) -> Option<&str> {
        self.problems
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m.as_str())
    }

    /// True when the input `name` exists (found by this plan, to convert or held back by a
    /// clash) and writes `output`.
    pub fn writes(&self, name: &str, output: &str) -> bool {
        self.inputs
            .iter()
            .chain(&self.clashing)
            .any(|i| i.name == name && i.output == output)
    }
}

/// True when the `/`-separated `name` is `place` or lies below it (`""` holds everything).
fn within(name: &str, place: &str) -> bool {
    place.is_empty()
        || name == place
        || name
            .strip_prefix(place)
            .is_some_and(|rest| rest.starts_with('/'))
}

/// The main output of an input relative to its root: the same path with the format's extension.
pub fn output_rel(rel: &str, format: Format) -> String {
    let ext = match format {
        Format::Glb => "glb",
        Format::Gltf => "gltf",
    };
    let (dir, file) = match rel.rsplit_once('/') {
        Some((d, f)) => (Some(d), f),
        None => (None, rel),
    };
    let stem = match file.rsplit_once('.') {
        Some((s, _)) if !s.is_empty() => s,
        _ => file,
    };
    match dir {
        Some(d) => format!("{d}/{stem}.{ext}"),
        None => format!("{stem}.{ext}"),
    }
}

/// Every file an output consists of: the main file, plus the `.bin` of a `.gltf` by its plain
/// name (`x.bin`; the file written is named after its content, `x.<16 hex digits>.bin`, and
/// compared as its plain name: [`super::paths::plain_bin_name`]).
pub fn output_files(output: &str, format: Format) -> Vec<String> {
    match format {
        Format::Glb => vec![output.to_string()],
        Format::Gltf => {
            let bin = match output.rsplit_once('.') {
                Some((s, _)) => format!("{s}.bin"),
                None => format!("{output}.bin"),
            };
            vec![output.to_string(), bin]
        }
    }
}

/// The name of `rel` below a root as inputs are named: relative to the configuration's folder
/// (`""` for the root itself when the root is the configuration's folder).
fn name_in(root: &Root, rel: &str) -> String {
    let written = root.written.trim_end_matches('/');
    match (written == "." || written.is_empty(), rel.is_empty()) {
        (true, _) => rel.to_string(),
        (false, true) => written.to_string(),
        (false, false) => format!("{written}/{rel}"),
    }
}

/// The input at `rel` below root `root` (whether or not the file exists).
pub fn input_at(config: &Config, root: usize, rel: &str) -> Input {
    let r = &config.roots[root];
    let settings = config.settings_for(rel);
    let settings_text = settings_text(&settings, config.format);
    let name = name_in(r, rel);
    Input {
        path: if r.path == Path::new(".") {
            PathBuf::from(rel)
        } else {
            r.path.join(rel)
        },
        name,
        root,
        rel: rel.to_string(),
        output: output_rel(rel, config.format),
        settings,
        settings_text,
        clips: Vec::new(),
        bundle_line: None,
    }
}

/// Takes the inputs every `[[bundle]]` lists out of `plan.inputs` and makes each bundle a job:
/// its clips in the order of its `inputs` (a glob's matches sorted by root, then path; an input
/// listed twice once, where it is first listed). An input may be a clip of several bundles (two
/// characters sharing a motion, one file at two settings). A bundle with an entry that matches
/// nothing is a problem (it fails; its output is kept).
fn gather_bundles(config: &Config, plan: &mut Plan) {
    let where_ = |line: usize| match &config.file {
        Some(f) => format!("{}:{line}", f.display()),
        None => format!("line {line}"),
    };
    let mut taken: std::collections::BTreeSet<String> = std::collections::BTreeSet::new();
    for b in &config.bundles {
        plan.bundle_outputs
            .extend(output_files(&b.output, config.format));
        let settings_text = settings_text(&b.settings, config.format);
        let mut clips: Vec<Input> = Vec::new();
        let mut problem = None;
        for (k, written) in b.inputs.iter().enumerate() {
            let mut found = 0;
            for inp in plan.inputs.iter().filter(|i| b.entry_matches(k, &i.rel)) {
                found += 1;
                if clips.iter().any(|c| c.name == inp.name) {
                    continue;
                }
                let mut clip = inp.clone();
                clip.output = b.output.clone();
                clip.settings = b.settings.clone();
                clip.settings_text = settings_text.clone();
                clips.push(clip);
            }
            if found == 0 {
                problem.get_or_insert(format!(
                    "{}: inputs entry `{}` matches no input below the input roots",
                    where_(b.line),
                    super::log::shown(written)
                ));
            }
        }
        taken.extend(clips.iter().map(|c| c.name.clone()));
        match problem {
            Some(m) => plan.problems.push((b.name(), m)),
            None => plan.bundles.push(Input {
                path: config
                    .file
                    .clone()
                    .unwrap_or_else(|| PathBuf::from(super::config::DEFAULT_PATH)),
                name: b.name(),
                root: 0,
                rel: b.output.clone(),
                output: b.output.clone(),
                settings: b.settings.clone(),
                settings_text,
                clips,
                bundle_line: Some(b.line),
            }),
        }
    }
    plan.inputs.retain(|i| !taken.contains(&i.name));
}

/// The `/`-separated form of a path relative to a root, or why it has none.
pub fn rel_string(rel: &Path) -> Result<String, String> {
    let parts: Option<Vec<&str>> = rel.iter().map(|c| c.to_str()).collect();
    match parts {
        Some(p) if !p.is_empty() => Ok(p.join("/")),
        Some(_) => Err("empty path".into()),
        None => Err(format!(
            "{} is not valid UTF-8; rename it",
            rel.to_string_lossy()
        )),
    }
}

/// True for names the walk skips: hidden files and folders.
pub fn hidden(name: &std::ffi::OsStr) -> bool {
    name.to_string_lossy().starts_with('.')
}

/// The output root's place inside an input root (to skip it), if it is strictly inside.
fn output_inside(config: &Config, root: &Path) -> Option<PathBuf> {
    let out = config.output_root.canonicalize().ok()?;
    let real_root = root.canonicalize().ok()?;
    let rel = out.strip_prefix(&real_root).ok()?;
    (!rel.as_os_str().is_empty()).then(|| root.join(rel))
}

/// Finds every input of the configuration; two inputs that would write the same output are
/// both problems (neither is converted).
pub fn discover(config: &Config) -> Plan {
    let mut plan = Plan::default();
    for (i, root) in config.roots.iter().enumerate() {
        let skip = output_inside(config, &root.path);
        let walk = walkdir::WalkDir::new(&root.path)
            .follow_links(false)
            .into_iter()
            .filter_entry(|e| {
                e.depth() == 0
                    || !(hidden(e.file_name()) || skip.as_deref().is_some_and(|s| e.path() == s))
            });
        for entry in walk {
            let entry = match entry {
                Ok(e) => e,
                Err(e) => {
                    let at = e
                        .path()
                        .map_or_else(|| root.written.clone(), |p| p.display().to_string());
                    // What is below an unreadable folder is unknown: its outputs are kept.
                    let place = match e.path().map(|p| p.strip_prefix(&root.path)) {
                        Some(Ok(rel)) if rel.as_os_str().is_empty() => Some(name_in(root, "")),
                        Some(Ok(rel)) => rel_string(rel).ok().map(|r| name_in(root, &r)),
                        _ => Some(name_in(root, "")),
                    };
                    plan.unreadable.extend(place);
                    plan.problems.push((at, format!("cannot read: {e}")));
                    continue;
                }
            };
            if entry.depth() == 0 || !entry.path().is_file() {
                continue;
            }
            let Ok(rel_path) = entry.path().strip_prefix(&root.path) else {
                continue;
            };
            let rel = match rel_string(rel_path) {
                Ok(r) => r,
                Err(m) => {
                    // A name that is not UTF-8 is a problem only for a file that would be an
                    // input (matched as its lossy form); any other file is none of ours.
                    let lossy: Vec<String> = rel_path
                        .iter()
                        .map(|c| c.to_string_lossy().into_owned())
                        .collect();
                    if config.is_input(&lossy.join("/")) {
                        plan.problems.push((entry.path().display().to_string(), m));
                    }
                    continue;
                }
            };
            if config.is_input(&rel) {
                plan.inputs.push(input_at(config, i, &rel));
            }
        }
    }
    plan.inputs
        .sort_by(|a, b| (a.root, &a.rel).cmp(&(b.root, &b.rel)));
    gather_bundles(config, &mut plan);
    // a single input writing a bundle's output: both fail, as two inputs would
    let singles = plan.inputs.len();
    plan.inputs.append(&mut plan.bundles);
    let mut by_output: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (k, inp) in plan.inputs.iter().enumerate() {
        for f in inp.output_files(config.format) {
            by_output.entry(f.to_lowercase()).or_default().push(k);
        }
    }
    let mut clash = vec![false; plan.inputs.len()];
    for (out, ks) in by_output.iter().filter(|(_, ks)| ks.len() > 1) {
        let names: Vec<&str> = ks.iter().map(|&k| plan.inputs[k].name.as_str()).collect();
        for &k in ks {
            if !clash[k] {
                clash[k] = true;
                plan.problems.push((
                    plan.inputs[k].name.clone(),
                    format!(
                        "{} inputs would write the same output `{out}` ({}); rename one or exclude it",
                        ks.len(),
                        names.join(", ")
                    ),
                ));
            }
        }
    }
    for (k, (inp, clashes)) in std::mem::take(&mut plan.inputs)
        .into_iter()
        .zip(clash)
        .enumerate()
    {
        match (clashes, k < singles) {
            (true, true) => plan.clashing.push(inp),
            // a bundle's output is claimed through `bundle_outputs`
            (true, false) => {}
            (false, true) => plan.inputs.push(inp),
            (false, false) => plan.bundles.push(inp),
        }
    }
    plan.problems.sort();
    plan
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(text: &str, dir: &Path) -> Config {
        Config::parse(text, &dir.join("pipeline.toml")).unwrap()
    }

    #[test]
    fn outputs_of_inputs_with_problems_are_claimed() {
        let t = tempfile::tempdir().unwrap();
        for f in ["walk.bvh", "walk.BVH", "a/wave.bvh"] {
            let p = t.path().join("in").join(f);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, b"").unwrap();
        }
        let c = config("[input]\nroots = [\"in\"]\n", t.path());
        let mut plan = discover(&c);
        let names = |v: &[Input]| v.iter().map(|i| i.name.clone()).collect::<Vec<_>>();
        assert_eq!(names(&plan.inputs), ["in/a/wave.bvh"]);
        assert_eq!(names(&plan.clashing), ["in/walk.BVH", "in/walk.bvh"]);
        assert_eq!(plan.problems.len(), 2);
        // Whichever of the two built it, `walk.glb` still has an input.
        assert!(plan.claims("walk.glb", "in/walk.bvh"));
        assert!(plan.claims("walk.glb", "in/walk.BVH"));
        assert!(plan.claims("a/wave.glb", "in/a/wave.bvh"));
        assert!(!plan.claims("gone.glb", "in/gone.bvh"));
        assert!(plan.writes("in/walk.bvh", "walk.glb"));
        assert!(!plan.writes("in/walk.bvh", "other.glb"));
        assert!(plan.problem("in/walk.BVH").unwrap().contains("same output"));
        // Below a folder that could not be read, everything is claimed.
        plan.unreadable.push("in/b".into());
        assert!(plan.claims("b/x.glb", "in/b/x.bvh"));
        assert!(plan.claims("b/c/x.glb", "in/b/c/x.bvh"));
        assert!(!plan.claims("bb/x.glb", "in/bb/x.bvh"));
        plan.unreadable.push(String::new());
        assert!(plan.claims("gone.glb", "in/gone.bvh"));
    }

    #[cfg(unix)]
    #[test]
    fn an_unreadable_folder_is_a_problem_that_claims_what_is_below_it() {
        use std::os::unix::fs::PermissionsExt;
        let t = tempfile::tempdir().unwrap();
        let locked = t.path().join("in/locked");
        std::fs::create_dir_all(&locked).unwrap();
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o000)).unwrap();
        let readable = std::fs::read_dir(&locked).is_ok();
        let plan = discover(&config("[input]\nroots = [\"in\"]\n", t.path()));
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o755)).unwrap();
        if readable {
            eprintln!("skipped: permissions do not stop this user (root?) from reading");
            return;
        }
        assert_eq!(plan.unreadable, ["in/locked"]);
        assert!(plan.claims("locked/x.glb", "in/locked/x.bvh"));
        assert!(!plan.claims("x.glb", "in/x.bvh"));
    }

    #[test]
    fn outputs_mirror_the_input_path() {
        assert_eq!(output_rel("a/b/walk.bvh", Format::Glb), "a/b/walk.glb");
        assert_eq!(output_rel("walk.BVH", Format::Gltf), "walk.gltf");
        assert_eq!(output_rel("a.b/noext", Format::Glb), "a.b/noext.glb");
        assert_eq!(output_rel(".hidden", Format::Glb), ".hidden.glb");
        assert_eq!(
            output_files("a/walk.gltf", Format::Gltf),
            vec!["a/walk.gltf".to_string(), "a/walk.bin".to_string()]
        );
    }
}
