//! `pipeline.toml`: the schema, loading with `file:line:column` errors that name the key, and the
//! effective conversion settings of an input (built-in defaults <- `[convert]` <- every matching
//! `[[rule]]`, in file order). A `[[bundle]]` puts several inputs into one output, one animation
//! per input; its settings are `[convert]` <- its own keys (its clips share one set of settings,
//! so `[[rule]]`s do not apply to them).
//!
//! Every table rejects unknown keys. Paths in the file are relative to the file's folder. A
//! missing default file (`pipeline.toml` in the current folder) means built-in defaults; a missing
//! file named with `--config` is an error.
//!
//! The settings keys are those of [`SettingsPatch`]; `tolerance` is the bound of
//! `keys = "bounded"` ([`bvh2gltf_convert::settings::Tolerance`]).

use std::fmt;
use std::path::{Component, Path, PathBuf};

use globset::{Glob, GlobBuilder, GlobSet, GlobSetBuilder};
use serde::de::{self, DeserializeSeed, Deserializer, MapAccess, Visitor};
use serde::Deserialize;
use toml::Spanned;

use super::log::{capped, MAX_ECHO};
use super::{PipelineError, Result};
use bvh2gltf_convert::error::Location;
use bvh2gltf_convert::settings::deserialize_non_negative;
use bvh2gltf_convert::write::Format;
use bvh2gltf_convert::{Settings, SettingsPatch};

/// The configuration file read when `--config` is not given.
pub const DEFAULT_PATH: &str = "pipeline.toml";

/// The whole file as written (every key optional).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    #[serde(default)]
    input: RawInput,
    #[serde(default)]
    output: RawOutput,
    #[serde(default)]
    convert: Layer,
    #[serde(default, rename = "rule")]
    rules: Vec<Spanned<Layer>>,
    #[serde(default, rename = "bundle")]
    bundles: Vec<Spanned<RawBundle>>,
    #[serde(default)]
    check: Budgets,
}

/// A `[[bundle]]` as written: its output, its inputs and the settings keys it overrides.
#[derive(Clone, Debug, Default)]
struct RawBundle {
    output: Option<Spanned<String>>,
    inputs: Option<Spanned<Vec<Spanned<String>>>>,
    /// Where a `name` key is (refused: each clip is named by its file stem).
    name_at: Option<usize>,
    patch: SettingsPatch,
}

impl<'de> Deserialize<'de> for RawBundle {
    /// Key by key, as [`Layer`], so every error is reported at its own key's line.
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = RawBundle;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a bundle: output, inputs and conversion settings")
            }
            fn visit_map<A: MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<RawBundle, A::Error> {
                let mut b = RawBundle::default();
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "output" => b.output = Some(map.next_value()?),
                        "inputs" => b.inputs = Some(map.next_value()?),
                        "name" => {
                            let v: Spanned<toml::Value> = map.next_value()?;
                            b.name_at = Some(v.span().start);
                        }
                        _ => map.next_value_seed(PatchKey {
                            key: &key,
                            patch: &mut b.patch,
                        })?,
                    }
                }
                Ok(b)
            }
        }
        d.deserialize_map(V)
    }
}

/// `[input]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInput {
    roots: Option<Spanned<Vec<Spanned<String>>>>,
    include: Option<Vec<Spanned<String>>>,
    exclude: Option<Vec<Spanned<String>>>,
}

/// `[output]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOutput {
    root: Option<Spanned<String>>,
    format: Option<Format>,
}

/// Conversion settings as written in `[convert]` or a `[[rule]]` (a [`SettingsPatch`], plus the
/// rule's `glob`); absent keys leave the setting as it is.
#[derive(Clone, Debug, Default)]
struct Layer {
    glob: Option<Spanned<String>>,
    patch: SettingsPatch,
}

impl<'de> Deserialize<'de> for Layer {
    /// Key by key, so every error is reported at its own key's line.
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Layer;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a table of conversion settings")
            }
            fn visit_map<A: MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<Layer, A::Error> {
                let mut layer = Layer::default();
                while let Some(key) = map.next_key::<String>()? {
                    if key == "glob" {
                        layer.glob = Some(map.next_value()?);
                    } else {
                        map.next_value_seed(PatchKey {
                            key: &key,
                            patch: &mut layer.patch,
                        })?;
                    }
                }
                Ok(layer)
            }
        }
        d.deserialize_map(V)
    }
}

/// The value of one settings key, read into a patch.
struct PatchKey<'a> {
    key: &'a str,
    patch: &'a mut SettingsPatch,
}

impl<'de> DeserializeSeed<'de> for PatchKey<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
        self.patch.set_key(self.key, d)
    }
}

/// `[check]`: the budgets `bvh2gltf check` enforces; an absent budget is not checked.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Budgets {
    /// Largest allowed restoration error (LINEAR sampler) in % of the skeleton height.
    #[serde(default, deserialize_with = "deserialize_non_negative")]
    pub max_error_pct: Option<f64>,
    /// Largest allowed restoration error in centimetres of the output.
    #[serde(default, deserialize_with = "deserialize_non_negative")]
    pub max_error_cm: Option<f64>,
    /// Smallest allowed share of removed frames, in %.
    #[serde(default, deserialize_with = "percent")]
    pub min_removed_pct: Option<f64>,
    /// Largest allowed output size per second of animation.
    #[serde(default, deserialize_with = "deserialize_non_negative")]
    pub max_bytes_per_second: Option<f64>,
}

fn percent<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Option<f64>, D::Error> {
    let x = f64::deserialize(d)?;
    if (0.0..=100.0).contains(&x) {
        Ok(Some(x))
    } else {
        Err(de::Error::custom(format!(
            "must be a percentage from 0 to 100, not {x}"
        )))
    }
}

/// An input root: as written in the file, and resolved against the file's folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Root {
    /// The root as written (`"samples"`).
    pub written: String,
    /// The root resolved against the configuration's folder.
    pub path: PathBuf,
}

/// A list of globs matched against `/`-separated paths relative to an input root.
#[derive(Clone, Debug)]
pub struct Patterns {
    /// The globs as written.
    pub globs: Vec<String>,
    set: GlobSets,
}

impl Patterns {
    /// True when any glob matches the relative path.
    pub fn matches(&self, rel: &str) -> bool {
        self.set.is_match(rel)
    }
}

/// A `[[rule]]`: a glob and the settings it overrides.
#[derive(Clone, Debug)]
pub struct Rule {
    /// The glob as written.
    pub glob: String,
    /// Line of the rule in the file.
    pub line: usize,
    layer: Layer,
}

/// A `[[bundle]]`: inputs joined into one output, one animation per input (named by its file
/// stem), in the order the inputs are listed.
#[derive(Clone, Debug)]
pub struct Bundle {
    /// The output, `/`-separated, relative to the output root, with the format's extension.
    pub output: String,
    /// The inputs as written: paths or globs relative to an input root.
    pub inputs: Vec<String>,
    /// Line of the bundle in the file.
    pub line: usize,
    /// The settings of every clip: `[convert]` <- the bundle's own keys.
    pub settings: Settings,
    /// The globs of `inputs`, compiled, in the same order.
    sets: Vec<GlobSets>,
}

impl Bundle {
    /// The name the bundle goes by in logs, failures and the manifest (`[[bundle]] hero.glb`).
    pub fn name(&self) -> String {
        format!("[[bundle]] {}", self.output)
    }

    /// Which of the bundle's `inputs` (by index) matches a path relative to an input root.
    pub fn entry_matching(&self, rel: &str) -> Option<usize> {
        self.sets.iter().position(|s| s.is_match(rel))
    }

    /// True when entry `k` of `inputs` matches a path relative to an input root.
    pub fn entry_matches(&self, k: usize, rel: &str) -> bool {
        self.sets.get(k).is_some_and(|s| s.is_match(rel))
    }
}

/// A loaded, validated configuration with its paths resolved.
#[derive(Clone, Debug)]
pub struct Config {
    /// The file read, or None for built-in defaults.
    pub file: Option<PathBuf>,
    /// The folder relative paths are resolved against.
    pub base_dir: PathBuf,
    /// Input roots, searched recursively.
    pub roots: Vec<Root>,
    /// Files (relative to their root) that are inputs.
    pub include: Patterns,
    /// Files (relative to their root) that are not, even when included.
    pub exclude: Patterns,
    /// The output root as written.
    pub output_written: String,
    /// The output root resolved; the input tree is mirrored below it.
    pub output_root: PathBuf,
    /// Output form of every file.
    pub format: Format,
    /// Settings from the built-in defaults and `[convert]`.
    pub convert: Settings,
    /// Per-path overrides, in file order.
    pub rules: Vec<Rule>,
    /// The globs of `rules`, compiled once, in the same order.
    rule_set: GlobSets,
    /// `[[bundle]]`s, in file order.
    pub bundles: Vec<Bundle>,
    /// `[check]` budgets.
    pub budgets: Budgets,
}

/// Parses one glob (syntax only; compiling is [`GlobSets::new`]'s); a glob without `/` matches a file
/// name at any depth (as in `.gitignore`).
fn parse_glob(pattern: &str) -> std::result::Result<Glob, String> {
    let full = if pattern.contains('/') {
        pattern.trim_start_matches("./").to_string()
    } else {
        format!("**/{pattern}")
    };
    GlobBuilder::new(&full)
        .literal_separator(true)
        .case_insensitive(true)
        .build()
        .map_err(|e| format!("bad glob `{}`: {}", capped(pattern, MAX_ECHO), e.kind()))
}

/// Globs compiled together per set: one set of thousands of globs exceeds the regex engine's
/// size limit; sets of this many keep compiling linear in the number of globs.
const GLOBS_PER_SET: usize = 256;

/// Globs compiled once, in sets of [`GLOBS_PER_SET`], matched as one list.
#[derive(Clone, Debug, Default)]
struct GlobSets {
    sets: Vec<GlobSet>,
}

impl GlobSets {
    /// Compiles parsed globs. When a set cannot be compiled (a glob whose regex is too large or
    /// too deeply nested), returns the index of the first glob that cannot be compiled on its own
    /// (None when only several of them together are too large) and why.
    fn new(globs: &[(Glob, &str)]) -> std::result::Result<GlobSets, (Option<usize>, String)> {
        let build = |gs: &[(Glob, &str)]| {
            let mut b = GlobSetBuilder::new();
            for (g, _) in gs {
                b.add(g.clone());
            }
            b.build()
        };
        let mut sets = Vec::with_capacity(globs.len().div_ceil(GLOBS_PER_SET));
        for (c, chunk) in globs.chunks(GLOBS_PER_SET).enumerate() {
            let set = build(chunk).map_err(|all| {
                for (k, one) in chunk.iter().enumerate() {
                    if let Err(e) = build(std::slice::from_ref(one)) {
                        return (
                            Some(c * GLOBS_PER_SET + k),
                            format!(
                                "glob `{}` cannot be compiled ({}); simplify it",
                                capped(one.1, MAX_ECHO),
                                capped(&e.kind().to_string(), MAX_ECHO)
                            ),
                        );
                    }
                }
                (
                    None,
                    format!(
                        "these globs together cannot be compiled ({}); use simpler globs",
                        capped(&all.kind().to_string(), MAX_ECHO)
                    ),
                )
            })?;
            sets.push(set);
        }
        Ok(GlobSets { sets })
    }

    /// True when any glob matches.
    fn is_match(&self, rel: &str) -> bool {
        self.sets.iter().any(|s| s.is_match(rel))
    }

    /// The indices of the globs that match, in ascending order.
    fn matches(&self, rel: &str) -> Vec<usize> {
        let mut out = Vec::new();
        for (c, s) in self.sets.iter().enumerate() {
            let mut m = s.matches(rel);
            m.sort_unstable();
            out.extend(m.into_iter().map(|k| c * GLOBS_PER_SET + k));
        }
        out
    }
}

/// `base/p`, without a leading `./` when `base` is the current folder (paths appear in messages).
pub fn resolve(base: &Path, p: &str) -> PathBuf {
    if base == Path::new(".") {
        PathBuf::from(p)
    } else {
        base.join(p)
    }
}

/// A path made absolute with links resolved, also when it does not exist (yet): its longest
/// existing ancestor canonicalized, then the rest of it (`.` and `..` applied by name).
fn real_path(p: &Path) -> Option<PathBuf> {
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir().ok()?.join(p)
    };
    let mut rest = Vec::new();
    let mut at = abs.as_path();
    loop {
        if let Ok(mut real) = at.canonicalize() {
            for c in rest.iter().rev() {
                match c {
                    Component::ParentDir => {
                        real.pop();
                    }
                    Component::Normal(n) => real.push(n),
                    _ => {}
                }
            }
            return Some(real);
        }
        rest.push(at.components().next_back()?);
        at = at.parent()?;
    }
}

/// True when one folder contains the other (or they are the same), after resolving links.
fn overlap(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a.starts_with(&b) || b.starts_with(&a),
        _ => false,
    }
}

/// The first input root that an output root is (`"is"`) or contains (`"contains"`), by its index
/// in `roots`: outputs there would be mixed with inputs.
fn output_root_clash(roots: &[Root], output_root: &Path) -> Option<(usize, &'static str)> {
    let out = real_path(output_root)?;
    roots.iter().enumerate().find_map(|(k, r)| {
        let real = r.path.canonicalize().ok()?;
        if real == out {
            Some((k, "is"))
        } else if real.starts_with(&out) {
            Some((k, "contains"))
        } else {
            None
        }
    })
}

impl Config {
    /// This configuration with its outputs in another folder (`root`, shown in messages as it is
    /// given), in place of `[output] root`: a build script's `OUT_DIR`. Refused, as the file's own
    /// root would be, when it is an input root or contains one.
    pub fn with_output_root(mut self, root: PathBuf) -> Result<Config> {
        if let Some((k, how)) = output_root_clash(&self.roots, &root) {
            return Err(PipelineError::OutputRoot {
                root,
                message: format!(
                    "{how} the input root `{}`; put outputs in a folder that is not an input root \
                     and does not contain one",
                    capped(&self.roots[k].written, MAX_ECHO)
                ),
            });
        }
        self.output_written = root.display().to_string();
        self.output_root = root;
        Ok(self)
    }

    /// Loads `explicit`, or `pipeline.toml` in the current folder, or the built-in defaults when that is absent.
    pub fn load(explicit: Option<&Path>) -> Result<Config> {
        let path = explicit.unwrap_or(Path::new(DEFAULT_PATH));
        match std::fs::read_to_string(path) {
            Ok(text) => Config::parse(&text, path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && explicit.is_none() => {
                Config::parse("", Path::new(DEFAULT_PATH)).map(|mut c| {
                    c.file = None;
                    c
                })
            }
            Err(source) => Err(PipelineError::ConfigRead {
                path: path.to_path_buf(),
                source,
            }),
        }
    }

    /// Parses configuration text; `path` names the file in errors and anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Config> {
        let first = match Config::parse_once(text, path) {
            Ok(c) => return Ok(c),
            Err(e) => e,
        };
        // Every error in one run: blank the offending line (spaces keep every later line and
        // column where it was) and read again, while the error is on a `key = value` line and
        // each pass finds a new one further down.
        let mut errors = vec![first];
        let mut work = text.as_bytes().to_vec();
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..MAX_CONFIG_ERRORS {
            let Some(PipelineError::Config { line, .. }) = errors.last() else {
                break;
            };
            let line = *line;
            if !seen.insert(line) || !blank_line(&mut work, line) {
                break;
            }
            let Ok(again) = std::str::from_utf8(&work) else {
                break;
            };
            match Config::parse_once_skipping(again, path, &seen) {
                Ok(_) => break,
                // not one at a table header: that may be the blanking's own doing (a
                // `[[rule]]` whose `glob` line was blanked has no glob)
                Err(e @ PipelineError::Config { line: l, .. })
                    if !seen.contains(&l) && !is_header(text.as_bytes(), l) =>
                {
                    errors.push(e)
                }
                Err(_) => break,
            }
        }
        if errors.len() == 1 {
            return Err(errors.remove(0));
        }
        errors.sort_by_key(|e| match e {
            PipelineError::Config { line, column, .. } => (*line, *column),
            _ => (usize::MAX, 0),
        });
        Err(PipelineError::ConfigErrors(errors))
    }

    /// [`Config::parse`] up to the first error.
    fn parse_once(text: &str, path: &Path) -> Result<Config> {
        Config::parse_once_skipping(text, path, &std::collections::BTreeSet::new())
    }

    /// [`Config::parse_once`] of a text whose 1-based lines `blanked` were blanked to find
    /// further errors: a `[[bundle]]` left without its `output` or `inputs` by that is skipped
    /// (its error was reported), so the search goes on below it.
    fn parse_once_skipping(
        text: &str,
        path: &Path,
        blanked: &std::collections::BTreeSet<usize>,
    ) -> Result<Config> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| {
            let at = e.span().map_or(0, |s| s.start);
            config_error(path, text, at, &toml_message(e.message()))
        })?;
        let err = |at: usize, message: String| config_error(path, text, at, &message);
        let base_dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);

        // Where each root is written (None for the default root).
        let mut root_spans: Vec<Option<usize>> = Vec::new();
        let roots = match raw.input.roots {
            Some(list) => {
                if list.get_ref().is_empty() {
                    return Err(err(
                        list.span().start,
                        "[input] roots is empty: list at least one folder".into(),
                    ));
                }
                let mut roots = Vec::new();
                for r in list.into_inner() {
                    let written = r.get_ref().clone();
                    let resolved = resolve(&base_dir, &written);
                    if !resolved.is_dir() {
                        return Err(err(
                            r.span().start,
                            format!(
                                "[input] roots: `{}` is not a folder ({} does not exist or is not a directory)",
                                capped(&written, MAX_ECHO),
                                capped(&resolved.display().to_string(), MAX_ECHO)
                            ),
                        ));
                    }
                    if let Some(other) = roots.iter().find(|o: &&Root| overlap(&o.path, &resolved))
                    {
                        return Err(err(
                            r.span().start,
                            format!(
                                "[input] roots: `{}` and `{}` overlap; list folders that do not contain each other",
                                capped(&written, MAX_ECHO),
                                capped(&other.written, MAX_ECHO)
                            ),
                        ));
                    }
                    root_spans.push(Some(r.span().start));
                    roots.push(Root {
                        written,
                        path: resolved,
                    });
                }
                roots
            }
            None => {
                root_spans.push(None);
                vec![Root {
                    written: ".".into(),
                    path: base_dir.clone(),
                }]
            }
        };
        let patterns = |list: Option<Vec<Spanned<String>>>, default: &[&str], key: &str| {
            let list = list.unwrap_or_else(|| {
                default
                    .iter()
                    .map(|s| Spanned::new(0..0, s.to_string()))
                    .collect()
            });
            let mut parsed = Vec::with_capacity(list.len());
            for g in &list {
                let glob = parse_glob(g.get_ref())
                    .map_err(|m| err(g.span().start, format!("[input] {key}: {m}")))?;
                parsed.push((glob, g.get_ref().as_str()));
            }
            let set = GlobSets::new(&parsed).map_err(|(k, m)| {
                let at = k.map_or_else(
                    || list.first().map_or(0, |g| g.span().start),
                    |k| list[k].span().start,
                );
                err(at, format!("[input] {key}: {m}"))
            })?;
            let globs = list.iter().map(|g| g.get_ref().clone()).collect();
            Ok::<_, PipelineError>(Patterns { globs, set })
        };
        let include = patterns(raw.input.include, &["*.bvh"], "include")?;
        let exclude = patterns(raw.input.exclude, &[], "exclude")?;

        let (output_written, output_root, output_at) = match raw.output.root {
            Some(r) => {
                if r.get_ref().trim().is_empty() {
                    return Err(err(r.span().start, "[output] root is empty".into()));
                }
                let at = r.span().start;
                let w = r.into_inner();
                let p = resolve(&base_dir, &w);
                (w, p, Some(at))
            }
            None => ("out".to_string(), resolve(&base_dir, "out"), None),
        };
        // An output root that is an input root, or holds one, would mix outputs with inputs and
        // make `build` look through the whole tree; one inside an input root is skipped there.
        if let Some((k, how)) = output_root_clash(&roots, &output_root) {
            let written = capped(&output_written, MAX_ECHO);
            let shown = if output_at.is_some() {
                format!("`{written}`")
            } else {
                format!("`{written}` (the default)")
            };
            return Err(err(
                output_at
                    .or(root_spans.get(k).copied().flatten())
                    .unwrap_or(0),
                format!(
                    "[output] root: {shown} {how} the input root `{}`; put outputs in a folder \
                     that is not an input root and does not contain one",
                    capped(&roots[k].written, MAX_ECHO)
                ),
            ));
        }

        if let Some(g) = &raw.convert.glob {
            return Err(err(
                g.span().start,
                "[convert] glob: `glob` belongs in a [[rule]], not in [convert]".into(),
            ));
        }
        let mut convert = Settings::default();
        convert.apply(&raw.convert.patch);

        // One pass over the text for every rule's line (rules are in file order), and one
        // compiled set for all their globs: loading is linear in the number of rules.
        let mut rules = Vec::with_capacity(raw.rules.len());
        let mut parsed = Vec::with_capacity(raw.rules.len());
        let mut glob_at = Vec::with_capacity(raw.rules.len());
        let (mut from, mut line) = (0usize, 1usize);
        for r in &raw.rules {
            let start = r.span().start;
            let layer = r.get_ref();
            let Some(glob) = &layer.glob else {
                return Err(err(
                    start,
                    "[[rule]] has no `glob`: say which inputs it applies to".into(),
                ));
            };
            let g = parse_glob(glob.get_ref())
                .map_err(|m| err(glob.span().start, format!("[[rule]] glob: {m}")))?;
            if start >= from {
                line += Location::of_offset(&text.as_bytes()[from..], start - from).line - 1;
                from = start;
            } else {
                line = Location::of_offset(text.as_bytes(), start).line;
                from = start;
            }
            rules.push(Rule {
                glob: glob.get_ref().clone(),
                line,
                layer: layer.clone(),
            });
            parsed.push(g);
            glob_at.push(glob.span().start);
        }
        let parsed: Vec<(Glob, &str)> = parsed
            .into_iter()
            .zip(rules.iter().map(|r| r.glob.as_str()))
            .collect();
        let rule_set = GlobSets::new(&parsed).map_err(|(k, m)| {
            let at = k
                .and_then(|k| glob_at.get(k).copied())
                .or_else(|| glob_at.first().copied())
                .unwrap_or(0);
            err(at, format!("[[rule]] glob: {m}"))
        })?;

        let format = raw.output.format.unwrap_or(Format::Glb);
        let mut bundles: Vec<Bundle> = Vec::with_capacity(raw.bundles.len());
        // lines counted on from the last bundle, and outputs looked up by name: linear, as rules
        let (mut from, mut line) = (0usize, 1usize);
        let mut outputs = std::collections::HashMap::new();
        for b in &raw.bundles {
            let start = b.span().start;
            if start >= from {
                line += Location::of_offset(&text.as_bytes()[from..], start - from).line - 1;
            } else {
                line = Location::of_offset(text.as_bytes(), start).line;
            }
            from = start;
            let raw = b.get_ref();
            if (raw.output.is_none() || raw.inputs.is_none())
                && blanked
                    .iter()
                    .any(|&l| l > line && !header_between(text, line, l))
            {
                continue;
            }
            bundles.push(bundle(
                raw,
                start,
                line,
                &convert,
                format,
                &mut outputs,
                &err,
            )?);
        }

        Ok(Config {
            file: Some(path.to_path_buf()),
            base_dir,
            roots,
            include,
            exclude,
            output_written,
            output_root,
            format,
            convert,
            rules,
            rule_set,
            bundles,
            budgets: raw.check,
        })
    }

    /// The line said once when no configuration file was found.
    pub fn defaults_notice(&self) -> Option<String> {
        self.file.is_none().then(|| {
            format!(
                "no {DEFAULT_PATH} here: using built-in defaults (every *.bvh below `.` -> `{}`, {})",
                self.output_written,
                settings_text(&self.convert, self.format)
            )
        })
    }

    /// The effective settings of an input, by its `/`-separated path relative to its root.
    pub fn settings_for(&self, rel: &str) -> Settings {
        let mut s = self.convert.clone();
        for k in self.rule_set.matches(rel) {
            if let Some(r) = self.rules.get(k) {
                s.apply(&r.layer.patch);
            }
        }
        s
    }

    /// True when a path relative to an input root is an input (included and not excluded).
    pub fn is_input(&self, rel: &str) -> bool {
        self.include.matches(rel) && !self.exclude.matches(rel)
    }

    /// An output as shown and reported: its path relative to the configuration's folder.
    pub fn output_name(&self, rel: &str) -> String {
        let w = self.output_written.trim_end_matches('/');
        if w == "." || w.is_empty() {
            rel.to_string()
        } else {
            format!("{w}/{rel}")
        }
    }

    /// Where relative paths of the file point, for messages.
    pub fn describe(&self) -> String {
        match &self.file {
            Some(f) => f.display().to_string(),
            None => "built-in defaults".to_string(),
        }
    }
}

/// Checks and compiles one `[[bundle]]` (at byte `start`, line `line`); `earlier` holds the
/// outputs (lower case) of the bundles above it with their lines: it may not repeat one.
fn bundle(
    raw: &RawBundle,
    start: usize,
    line: usize,
    convert: &Settings,
    format: Format,
    earlier: &mut std::collections::HashMap<String, usize>,
    err: &dyn Fn(usize, String) -> PipelineError,
) -> Result<Bundle> {
    if let Some(at) = raw.name_at {
        return Err(err(
            at,
            "[[bundle]] name: each clip of a bundle is named by its input's file stem; rename \
             the input to rename its animation"
                .into(),
        ));
    }
    let Some(output) = &raw.output else {
        return Err(err(
            start,
            "[[bundle]] has no `output`: name the file it writes, relative to the output root"
                .into(),
        ));
    };
    let at = output.span().start;
    let written = output.get_ref().trim_start_matches("./");
    super::paths::components(written)
        .map_err(|m| err(at, format!("[[bundle]] output: {}", capped(&m, MAX_ECHO))))?;
    let want = match format {
        Format::Glb => "glb",
        Format::Gltf => "gltf",
    };
    let file = written.rsplit('/').next().unwrap_or(written);
    let output = match file.rsplit_once('.') {
        Some((stem, ext)) if !stem.is_empty() && ext.eq_ignore_ascii_case(want) => {
            written.to_string()
        }
        Some((stem, ext))
            if !stem.is_empty()
                && (ext.eq_ignore_ascii_case("glb") || ext.eq_ignore_ascii_case("gltf")) =>
        {
            return Err(err(
                at,
                format!(
                    "[[bundle]] output: `{}` is not a .{want} file, and [output] format is \"{want}\"",
                    capped(written, MAX_ECHO)
                ),
            ));
        }
        _ => format!("{written}.{want}"),
    };
    if let Some(other) = earlier.get(&output.to_lowercase()) {
        return Err(err(
            at,
            format!(
                "[[bundle]] output: `{}` is also the output of the [[bundle]] at line {other}",
                capped(&output, MAX_ECHO),
            ),
        ));
    }
    let Some(list) = &raw.inputs else {
        return Err(err(
            start,
            "[[bundle]] has no `inputs`: list its clips (paths or globs relative to an input root)"
                .into(),
        ));
    };
    if list.get_ref().is_empty() {
        return Err(err(
            list.span().start,
            "[[bundle]] inputs is empty: list at least one clip".into(),
        ));
    }
    let mut sets = Vec::with_capacity(list.get_ref().len());
    for g in list.get_ref() {
        let one = parse_glob(g.get_ref())
            .map_err(|m| err(g.span().start, format!("[[bundle]] inputs: {m}")))?;
        let set = GlobSets::new(&[(one, g.get_ref().as_str())])
            .map_err(|(_, m)| err(g.span().start, format!("[[bundle]] inputs: {m}")))?;
        sets.push(set);
    }
    earlier.insert(output.to_lowercase(), line);
    let mut settings = convert.clone();
    settings.apply(&raw.patch);
    // each clip is named by its file stem, also when [convert] names animations
    settings.name = None;
    Ok(Bundle {
        output,
        inputs: list.get_ref().iter().map(|g| g.get_ref().clone()).collect(),
        line,
        settings,
        sets,
    })
}

/// The canonical text of everything that decides an output: the settings' own text
/// ([`Settings::text`]) and the output format. Compared (as a hash) to decide whether an output
/// must be rebuilt, and shown in the manifest.
pub fn settings_text(s: &Settings, format: Format) -> String {
    let format = match format {
        Format::Glb => "glb",
        Format::Gltf => "gltf",
    };
    format!("{} format={format}", s.text())
}

/// Rewords serde's messages for a configuration file (keys, not fields; reserved names), with
/// every value they echo cut to [`MAX_ECHO`] characters (see [`cap_quoted`]).
fn toml_message(m: &str) -> String {
    cap_quoted(
        &m.trim()
            .replace('\n', "; ")
            .replace("unknown field", "unknown key")
            .replace("expected f64", "expected a number"),
    )
}

/// A message with every stretch between quotes (`` ` ``, `'`, `"`) that is longer than
/// [`MAX_ECHO`] characters cut with [`capped`] (a 100 MB string value is not echoed whole).
fn cap_quoted(m: &str) -> String {
    let mut out = String::with_capacity(m.len().min(4 * MAX_ECHO));
    let mut rest = m;
    while !rest.is_empty() {
        let end = rest.find(['`', '\'', '"']).unwrap_or(rest.len());
        out.push_str(&capped(&rest[..end], MAX_ECHO));
        if let Some(q) = rest[end..].chars().next() {
            out.push(q);
            rest = &rest[end + q.len_utf8()..];
        } else {
            rest = "";
        }
    }
    out
}

/// A configuration error at byte `at`, with the key written there (`[convert] threshold: ...`).
/// Most errors one configuration reports.
const MAX_CONFIG_ERRORS: usize = 50;

/// The byte range of 1-based line `line` of `text`, without its line break.
fn line_range(text: &[u8], line: usize) -> Option<std::ops::Range<usize>> {
    let mut start = 0;
    for _ in 1..line {
        start += text[start..].iter().position(|&b| b == b'\n')? + 1;
    }
    let end = text[start..]
        .iter()
        .position(|&b| b == b'\n')
        .map_or(text.len(), |k| start + k);
    Some(start..end)
}

/// True when a table header lies after 1-based line `from` and up to line `to` of `text`.
fn header_between(text: &str, from: usize, to: usize) -> bool {
    (from + 1..=to).any(|l| is_header(text.as_bytes(), l))
}

/// True when 1-based line `line` of `text` is a table header (`[x]` or `[[x]]`).
fn is_header(text: &[u8], line: usize) -> bool {
    line_range(text, line).is_some_and(|r| text[r].trim_ascii_start().starts_with(b"["))
}

/// Replaces the text of 1-based line `line` with spaces when it is a `key = value` line (not a
/// table header, which would move the keys below it); false when it is not.
fn blank_line(text: &mut [u8], line: usize) -> bool {
    let Some(r) = line_range(text, line) else {
        return false;
    };
    let trimmed = text[r.clone()].trim_ascii_start();
    if trimmed.is_empty() || is_header(text, line) || !trimmed.contains(&b'=') {
        return false;
    }
    for b in &mut text[r] {
        if *b != b'\r' {
            *b = b' ';
        }
    }
    true
}

fn config_error(path: &Path, text: &str, at: usize, message: &str) -> PipelineError {
    let loc = Location::of_offset(text.as_bytes(), at);
    let message = match key_at(text, at) {
        Some(key) if !message.starts_with('[') => format!("{}: {message}", capped(&key, MAX_ECHO)),
        _ => message.to_string(),
    };
    PipelineError::Config {
        path: path.to_path_buf(),
        line: loc.line,
        column: loc.column,
        message,
    }
}

/// The table header and key of the line holding byte `at` (`[convert] threshold`), if any.
fn key_at(text: &str, at: usize) -> Option<String> {
    let at = at.min(text.len());
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[at..].find('\n').map_or(text.len(), |i| at + i);
    let line = text[line_start..line_end].trim();
    if line.is_empty() {
        return None;
    }
    if line.starts_with('[') {
        return Some(line.to_string());
    }
    let key = line.split('=').next()?.trim();
    let header = text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|h| h.split('#').next().unwrap_or(h).trim().to_string());
    Some(match header {
        Some(h) => format!("{h} {key}"),
        None => key.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvh2gltf_convert::keys::KeyMode;
    use bvh2gltf_convert::settings::Tolerance;
    use bvh2gltf_convert::units::{ScaleSetting, UpAxis};

    /// A folder with `src/pipeline` in it, holding the configuration files of the tests.
    fn fixture() -> &'static Path {
        static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
        DIR.get_or_init(|| {
            let d = tempfile::tempdir().expect("temp dir");
            std::fs::create_dir_all(d.path().join("src/pipeline")).expect("fixture folders");
            d
        })
        .path()
    }

    fn parse(text: &str) -> Result<Config> {
        Config::parse(text, &fixture().join("pipeline.toml"))
    }

    fn error_of(text: &str) -> (usize, String) {
        match parse(text) {
            Err(PipelineError::Config { line, message, .. }) => (line, message),
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn every_error_of_a_file_is_reported_in_file_order() {
        let text = "[convert]\nkeys = \"bogus\"\nthreshold = -3\n\n[output]\nroot = \"\"\n\
                    [[rule]]\nglob = \"*.bvh\"\nscale = \"huge\"\n";
        let Err(PipelineError::ConfigErrors(list)) = parse(text) else {
            panic!("expected several errors, got {:?}", parse(text));
        };
        let got: Vec<(usize, String)> = list
            .iter()
            .map(|e| match e {
                PipelineError::Config { line, message, .. } => (*line, message.clone()),
                other => panic!("not a located error: {other:?}"),
            })
            .collect();
        let lines: Vec<usize> = got.iter().map(|g| g.0).collect();
        assert_eq!(lines, [2, 3, 6, 9], "{got:?}");
        assert!(
            got[0].1.contains("keys") && got[1].1.contains("threshold"),
            "{got:?}"
        );
        assert!(
            got[2].1.contains("root") && got[3].1.contains("scale"),
            "{got:?}"
        );
        // one error stays one error; a broken table header ends the search (the keys below
        // it would be read into the wrong table)
        assert_eq!(error_of("[convert]\nkeys = \"x\"\n").0, 2);
        assert_eq!(error_of("[convert\nkeys = \"x\"\nthreshold = -1\n").0, 1);
    }

    #[test]
    fn empty_file_is_the_defaults() {
        let c = parse("").unwrap();
        assert_eq!(c.convert, Settings::default());
        assert_eq!(c.format, Format::Glb);
        assert_eq!(c.output_written, "out");
        assert!(c.is_input("walk.bvh") && c.is_input("a/b/WALK.BVH"));
        assert!(!c.is_input("walk.glb"));
    }

    #[test]
    fn unknown_keys_name_the_key_and_line() {
        let (line, m) = error_of("[convert]\nkeys = \"all\"\nthreshhold = 3\n");
        assert_eq!(line, 3);
        assert!(
            m.contains("[convert] threshhold") && m.contains("unknown key"),
            "{m}"
        );
        let (line, m) = error_of("[input]\nroots = [\".\"]\n[outptu]\nroot = \"x\"\n");
        assert_eq!(line, 3, "{m}");
        assert!(m.contains("outptu"), "{m}");
        let (line, m) = error_of("[convert]\ntolerance = \"5 parsecs\"\n");
        assert_eq!(line, 2, "{m}");
        assert!(
            m.contains("[convert] tolerance") && m.contains("0.1%"),
            "{m}"
        );
        let c = parse("[convert]\nkeys = \"bounded\"\ntolerance = \"2mm\"\n").unwrap();
        assert_eq!(c.convert.tolerance, Tolerance::Length(0.002));
    }

    #[test]
    fn bad_values_name_the_key_and_line() {
        let cases = [
            ("[convert]\n\nthreshold = -3\n", 3, "[convert] threshold"),
            ("[convert]\nscale = \"big\"\n", 2, "[convert] scale"),
            ("[convert]\nscale = 0\n", 2, "[convert] scale"),
            ("[convert]\nup = \"x\"\n", 2, "[convert] up"),
            ("[convert]\ndetector = \"nope\"\n", 2, "[convert] detector"),
            ("[convert]\neffectors = []\n", 2, "[convert] effectors"),
            ("[output]\nformat = \"fbx\"\n", 2, "[output] format"),
            (
                "[check]\nmin_removed_pct = 140\n",
                2,
                "[check] min_removed_pct",
            ),
            ("[[rule]]\nglob = \"a/[\"\n", 2, "[[rule]] glob"),
            ("[[rule]]\nup = \"z\"\n", 1, "[[rule]] has no `glob`"),
            ("[convert]\nglob = \"*\"\n", 2, "[convert] glob"),
            (
                "[input]\nroots = [\"does/not/exist\"]\n",
                2,
                "[input] roots",
            ),
            ("[input]\nroots = [\".\", \"src\"]\n", 2, "overlap"),
            (
                "[output]\nroot = \".\"\n",
                2,
                "[output] root: `.` is the input root `.`",
            ),
            (
                "[input]\nroots = [\"src\"]\n[output]\nroot = \".\"\n",
                4,
                "[output] root: `.` contains the input root `src`",
            ),
            (
                "[input]\nroots = [\"src/pipeline\"]\n[output]\nroot = \"src/x/..\"\n",
                4,
                "[output] root: `src/x/..` contains the input root `src/pipeline`",
            ),
            (
                "[input]\nroots = [\"src/pipeline\"]\n[output]\nroot = \"src/pipeline\"\n",
                4,
                "is the input root",
            ),
            (
                "[input]\nroots = [\"src\"]\n[output]\nroot = \"..\"\n",
                4,
                "contains the input root",
            ),
            ("[convert]\nscale = \"-2\"\n", 2, "[convert] scale"),
            ("[convert]\nscale = nan\n", 2, "[convert] scale"),
            ("[convert]\nscale = -inf\n", 2, "[convert] scale"),
        ];
        for (text, want_line, want) in cases {
            let (line, m) = error_of(text);
            assert_eq!(line, want_line, "{text}: {m}");
            assert!(m.contains(want), "{text}: {m}");
        }
    }

    #[test]
    fn an_output_root_inside_an_input_root_is_allowed() {
        // Discovery skips it (see `inputs`).
        let c = parse("[output]\nroot = \"src/pipeline/not-there/out\"\n").unwrap();
        assert_eq!(c.output_written, "src/pipeline/not-there/out");
        let c = parse("[input]\nroots = [\"src\"]\n[output]\nroot = \"src/out\"\n").unwrap();
        assert_eq!(c.roots[0].written, "src");
    }

    #[test]
    fn scale_takes_what_the_command_line_takes() {
        for (text, want) in [
            ("scale = \"auto\"", ScaleSetting::Auto),
            ("scale = \"AUTO\"", ScaleSetting::Auto),
            ("scale = 0.01", ScaleSetting::Factor(0.01)),
            ("scale = 2", ScaleSetting::Factor(2.0)),
            ("scale = 1e-7", ScaleSetting::Factor(1e-7)),
        ] {
            let c = parse(&format!("[convert]\n{text}\n")).unwrap();
            assert_eq!(c.convert.scale, want, "{text}");
        }
        let (_, m) = error_of("[convert]\nscale = 0\n");
        assert!(
            m.contains("scale must be 'auto' or a positive number, not '0'"),
            "{m}"
        );
    }

    #[test]
    fn rules_apply_in_order_over_convert() {
        let c = parse(
            "[convert]\nkeys = \"all\"\nthreshold = 40\n\
             [[rule]]\nglob = \"zup/**\"\nup = \"z\"\nkeys = \"features\"\n\
             [[rule]]\nglob = \"*_fast.bvh\"\nthreshold = 20\nscale = 0.01\neffectors = [\"Head\"]\n",
        )
        .unwrap();
        let plain = c.settings_for("walk.bvh");
        assert_eq!(plain.keys, KeyMode::All);
        assert_eq!(plain.detection.threshold_deg, 40.0);
        let z = c.settings_for("zup/deep/walk_fast.bvh");
        assert_eq!(z.up, UpAxis::Z);
        assert_eq!(z.keys, KeyMode::Features);
        assert_eq!(z.detection.threshold_deg, 20.0);
        assert_eq!(z.scale, ScaleSetting::Factor(0.01));
        assert_eq!(z.effectors, Some(vec!["Head".to_string()]));
        assert_ne!(
            settings_text(&plain, Format::Glb),
            settings_text(&z, Format::Glb)
        );
        assert_ne!(
            settings_text(&plain, Format::Glb),
            settings_text(&plain, Format::Gltf)
        );
    }

    #[test]
    fn bundles_take_convert_and_their_own_keys_not_rules() {
        let c = parse(
            "[convert]\nkeys = \"all\"\nname = \"x\"\n\
             [[rule]]\nglob = \"*.bvh\"\nup = \"z\"\n\
             [[bundle]]\noutput = \"chars/hero\"\ninputs = [\"hero/*.bvh\", \"idle.bvh\"]\nthreshold = 12\n\
             [[bundle]]\noutput = \"b.GLB\"\ninputs = [\"b.bvh\"]\n",
        )
        .unwrap();
        let b = &c.bundles[0];
        assert_eq!((b.output.as_str(), b.line), ("chars/hero.glb", 7));
        assert_eq!(b.name(), "[[bundle]] chars/hero.glb");
        assert_eq!(b.settings.keys, KeyMode::All);
        assert_eq!(b.settings.detection.threshold_deg, 12.0);
        assert_eq!(b.settings.up, UpAxis::Y, "rules do not apply to bundles");
        assert_eq!(b.settings.name, None, "each clip is named by its file");
        assert_eq!(b.entry_matching("hero/walk.bvh"), Some(0));
        assert_eq!(b.entry_matching("a/idle.bvh"), Some(1));
        assert_eq!(b.entry_matching("walk.bvh"), None);
        assert_eq!(c.bundles[1].output, "b.GLB");
        // many bundles: each at its line
        let many: String = (0..5_000)
            .map(|k| format!("[[bundle]]\noutput = \"b{k}.glb\"\ninputs = [\"b{k}/*.bvh\"]\n"))
            .collect();
        let c = parse(&many).unwrap();
        assert_eq!(c.bundles.len(), 5_000);
        assert_eq!(
            (c.bundles[4_321].line, c.bundles[4_321].output.as_str()),
            (12_964, "b4321.glb")
        );
        for (text, want_line, want) in [
            ("[[bundle]]\ninputs = [\"a.bvh\"]\n", 1, "has no `output`"),
            ("[[bundle]]\noutput = \"a.glb\"\n", 1, "has no `inputs`"),
            (
                "[[bundle]]\noutput = \"a.glb\"\ninputs = []\n",
                3,
                "inputs is empty",
            ),
            (
                "[[bundle]]\noutput = \"/a.glb\"\ninputs = [\"a.bvh\"]\n",
                2,
                "[[bundle]] output",
            ),
            (
                "[[bundle]]\noutput = \"a.txt.gltf\"\ninputs = [\"a.bvh\"]\n",
                2,
                ".glb file",
            ),
            (
                "[[bundle]]\noutput = \"a.glb\"\ninputs = [\"a/[\"]\n",
                3,
                "[[bundle]] inputs: bad glob",
            ),
            (
                "[[bundle]]\noutput = \"a.glb\"\ninputs = [\"a.bvh\"]\nkeys = \"some\"\n",
                4,
                "[[bundle]] keys",
            ),
        ] {
            let (line, m) = error_of(text);
            assert_eq!(line, want_line, "{text}: {m}");
            assert!(m.contains(want), "{text}: {m}");
        }
    }

    #[test]
    fn globs_without_a_slash_match_at_any_depth() {
        let c = parse("[input]\nexclude = [\"*_wip.bvh\", \"tmp/**\"]\n").unwrap();
        assert!(c.is_input("a/walk.bvh"));
        assert!(!c.is_input("a/b/walk_wip.bvh"));
        assert!(!c.is_input("tmp/walk.bvh"));
        assert!(c.is_input("a/tmp/walk.bvh"));
    }

    #[test]
    fn globs_that_cannot_be_compiled_are_located_config_errors() {
        let nested = format!("{}b{}", "{a,".repeat(150), "}".repeat(150));
        let stars = format!("{}.bvh", "*".repeat(100_000));
        for (text, want_line, want) in [
            (
                format!("[input]\ninclude = [\"*.bvh\", \"{nested}\"]\n"),
                2,
                "[input] include: glob `{a,{a,",
            ),
            (
                format!("[input]\nexclude = [\"{stars}\"]\n"),
                2,
                "[input] exclude: glob `****",
            ),
            (
                format!("[[rule]]\nglob = \"*.bvh\"\nup = \"z\"\n\n[[rule]]\nglob = \"{stars}\"\nup = \"z\"\n"),
                6,
                "[[rule]] glob: glob `****",
            ),
            (
                format!("[[rule]]\nglob = \"{nested}\"\n"),
                2,
                "cannot be compiled",
            ),
        ] {
            let (line, m) = error_of(&text);
            assert_eq!(line, want_line, "{m}");
            assert!(m.contains(want), "{m}");
            // The glob is echoed cut, not whole.
            assert!(m.len() < 1000, "{} characters: {}", m.len(), &m[..300]);
        }
    }

    #[test]
    fn long_values_are_echoed_cut_and_on_one_line() {
        let long = "x".repeat(1_000_000);
        for text in [
            format!("[input]\nroots = [\"{long}\"]\n"),
            format!("[convert]\nthreshold = \"{long}\"\n"),
            format!("[convert]\nscale = \"{long}\"\n"),
            format!("[convert]\n{long} = 1\n"),
            format!("[output]\nroot = \"a\\n{long}\"\nformat = 3\n"),
        ] {
            let (_, m) = error_of(&text);
            assert!(m.len() < 1000, "{} characters: {}", m.len(), &m[..300]);
            assert!(!m.contains('\n'), "{m}");
        }
        let (_, m) = error_of(&format!("[input]\nroots = [\"a\\nb{long}\"]\n"));
        assert!(
            m.contains("`a\\nbxxx") && m.contains("… (1000003 characters)"),
            "{m}"
        );
    }

    /// Config loading is linear in the number of `[[rule]]` tables (it was quadratic: 20k rules
    /// took 14 s): sixteen times the rules take well under the 256 times a quadratic load would.
    #[test]
    fn loading_is_linear_in_the_number_of_rules() {
        let text = |n: usize| {
            (0..n)
                .map(|k| {
                    format!(
                        "[[rule]]\nglob = \"d{k}/**/*_fast.bvh\"\nthreshold = {}\n",
                        k % 90
                    )
                })
                .collect::<String>()
        };
        let time = |n: usize| {
            let t = text(n);
            (0..3)
                .map(|_| {
                    let start = std::time::Instant::now();
                    let c = parse(&t).unwrap();
                    assert_eq!(c.rules.len(), n);
                    start.elapsed().as_secs_f64()
                })
                .fold(f64::INFINITY, f64::min)
        };
        // Linear: 16 times the time; the quadratic load took 40 times at 8 times the rules
        // (2k 0.24 s, 16k 9.4 s). 48 leaves room for a busy machine either way.
        let (small, large) = (time(2_000), time(32_000));
        eprintln!("2k rules {small:.3} s, 32k rules {large:.3} s");
        assert!(
            large < 48.0 * small.max(0.01),
            "2k rules {small:.3} s, 32k rules {large:.3} s"
        );
        // The rules still apply in file order.
        let c = parse(&text(100)).unwrap();
        assert_eq!(
            c.settings_for("d7/x/a_fast.bvh").detection.threshold_deg,
            7.0
        );
        assert_eq!(c.rules[7].line, 22);
    }
}
