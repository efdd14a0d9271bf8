//! The build-script helper: a game's cargo `build.rs` runs [`build`] over
//! its `pipeline.toml`, with the same manifest and the same rules as `bvh2gltf build`.
//!
//! A build script's `main` (examples/build-script/build.rs is a complete one):
//!
//! ```no_run
//! bvh2gltf_pipeline::build_script::run("pipeline.toml");
//! ```
//!
//! or, with an output root of its own and the errors in hand:
//!
//! ```no_run
//! use bvh2gltf_pipeline::build_script::BuildScript;
//! let summary = BuildScript::new("pipeline.toml").output_root("assets/anim").run();
//! if let Err(e) = summary {
//!     panic!("BVH conversion failed: {e}");
//! }
//! ```
//!
//! What it does for cargo:
//! - outputs go to `$OUT_DIR/bvh2gltf` (the config's `[output] root` is not used, and nothing
//!   outside `OUT_DIR` is written) unless [`BuildScript::output_root`] names another folder;
//!   the folder is passed to the crate as the environment variable [`OUT_ENV`]
//!   (`include_bytes!(concat!(env!("BVH2GLTF_OUT_DIR"), "/walk.glb"))`);
//! - `cargo:rerun-if-changed=` for the configuration, every input and every input root (cargo
//!   looks through a folder recursively, so new files are seen);
//! - every failure (a configuration error, an input that does not convert) becomes a
//!   `cargo:warning=` line naming the file, line and column, and the build script fails;
//!   conversion warnings become `cargo:warning=` lines too.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::build::{build, BuildOptions, Summary};
use super::config::Config;
use super::log::{shown, Log, Verbosity};
use super::PipelineError;

/// The environment variable, set for the crate being built, that holds the output root.
pub const OUT_ENV: &str = "BVH2GLTF_OUT_DIR";

/// The folder below `OUT_DIR` that holds the outputs by default.
pub const OUT_SUBDIR: &str = "bvh2gltf";

/// Why a build script's conversion failed (the `cargo:warning=` lines say where).
#[derive(Debug, thiserror::Error)]
pub enum BuildScriptError {
    /// Neither `OUT_DIR` (set by cargo for build scripts) nor an explicit output root is there.
    #[error("OUT_DIR is not set: run this from a cargo build script, or give an output root")]
    NoOutDir,
    /// The configuration or the output root cannot be used.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// Some inputs did not convert.
    #[error("{failed} of {inputs} BVH inputs failed to convert (see the warnings above)")]
    Failed {
        /// Inputs that failed.
        failed: usize,
        /// Inputs found.
        inputs: usize,
    },
    /// The cargo directives could not be written to stdout.
    #[error("cannot write to stdout: {0}")]
    Stdout(#[from] std::io::Error),
}

/// A build-script conversion: the configuration file and where outputs go.
#[derive(Clone, Debug)]
pub struct BuildScript {
    config: PathBuf,
    output_root: Option<PathBuf>,
    jobs: Option<usize>,
    force: bool,
}

impl BuildScript {
    /// A conversion of the inputs of `config` (a `pipeline.toml`, relative to the crate's folder).
    pub fn new(config: impl Into<PathBuf>) -> BuildScript {
        BuildScript {
            config: config.into(),
            output_root: None,
            jobs: None,
            force: false,
        }
    }

    /// Writes the outputs below `root` instead of `$OUT_DIR/bvh2gltf` (opt-in: cargo expects
    /// build scripts to write only below `OUT_DIR`).
    pub fn output_root(mut self, root: impl Into<PathBuf>) -> BuildScript {
        self.output_root = Some(root.into());
        self
    }

    /// Worker threads (default: cargo's `NUM_JOBS`, else one per core).
    pub fn jobs(mut self, jobs: usize) -> BuildScript {
        self.jobs = Some(jobs);
        self
    }

    /// Converts every input, up to date or not.
    pub fn force(mut self, force: bool) -> BuildScript {
        self.force = force;
        self
    }

    /// Converts what is out of date, printing cargo's directives and warnings on stdout and the
    /// build's lines on stderr (shown by `cargo build -vv`).
    pub fn run(&self) -> Result<Summary, BuildScriptError> {
        let out_dir = std::env::var_os("OUT_DIR").map(PathBuf::from);
        let jobs = self
            .jobs
            .or_else(|| std::env::var("NUM_JOBS").ok().and_then(|n| n.parse().ok()));
        let stdout = std::io::stdout();
        self.run_with(out_dir.as_deref(), jobs, &mut stdout.lock())
    }

    /// [`BuildScript::run`] with `OUT_DIR`, the jobs and stdout given.
    fn run_with(
        &self,
        out_dir: Option<&Path>,
        jobs: Option<usize>,
        out: &mut dyn Write,
    ) -> Result<Summary, BuildScriptError> {
        writeln!(out, "cargo:rerun-if-changed={}", self.config.display())?;
        let result = self.build(out_dir, jobs, out);
        match &result {
            Err(BuildScriptError::Pipeline(PipelineError::ConfigErrors(list))) => {
                for e in list {
                    warning(out, &e.to_string())?;
                }
            }
            // the failures were printed one by one
            Err(BuildScriptError::Stdout(_) | BuildScriptError::Failed { .. }) => {}
            Err(e) => warning(out, &e.to_string())?,
            Ok(_) => {}
        }
        result
    }

    fn build(
        &self,
        out_dir: Option<&Path>,
        jobs: Option<usize>,
        out: &mut dyn Write,
    ) -> Result<Summary, BuildScriptError> {
        let root = match (&self.output_root, out_dir) {
            (Some(r), _) => r.clone(),
            (None, Some(o)) => o.join(OUT_SUBDIR),
            (None, None) => return Err(BuildScriptError::NoOutDir),
        };
        let config = Config::load(Some(&self.config))?.with_output_root(root)?;
        for r in &config.roots {
            writeln!(out, "cargo:rerun-if-changed={}", r.path.display())?;
        }
        let plan = super::inputs::discover(&config);
        for inp in plan
            .inputs
            .iter()
            .chain(plan.bundles.iter().flat_map(|b| &b.clips))
        {
            writeln!(out, "cargo:rerun-if-changed={}", inp.path.display())?;
        }
        writeln!(
            out,
            "cargo:rustc-env={OUT_ENV}={}",
            config.output_root.display()
        )?;
        let log = Log::new(Verbosity::Normal, false);
        let opts = BuildOptions {
            jobs,
            force: self.force,
            ..BuildOptions::default()
        };
        let summary = build(&config, &opts, &log)?;
        for line in summary.lines() {
            eprintln!("{}", shown(&line));
        }
        for c in &summary.outcome.converted {
            for w in c.reports().iter().flat_map(|r| &r.warnings) {
                warning(out, &format!("{}: {w}", c.input))?;
            }
        }
        for f in &summary.outcome.failures {
            // Parse errors already start with the file (`assets/x.bvh:12:5: ...`).
            let path = config.base_dir.join(&f.input);
            let located = f.message.starts_with(&f.input)
                || f.message.starts_with(&path.display().to_string());
            if located {
                warning(out, &f.message)?;
            } else {
                warning(out, &format!("{}: {}", f.input, f.message))?;
            }
        }
        if summary.ok() {
            Ok(summary)
        } else {
            Err(BuildScriptError::Failed {
                failed: summary.outcome.failures.len(),
                inputs: summary.inputs,
            })
        }
    }
}

/// One `cargo:warning=` line (control characters escaped: a directive is one line).
fn warning(out: &mut dyn Write, message: &str) -> std::io::Result<()> {
    writeln!(out, "cargo:warning={}", shown(message))
}

/// Converts the inputs of `config` from a build script, as [`BuildScript::run`] does, and ends
/// the build script with exit code 1 when anything failed (after the `cargo:warning=` lines).
pub fn run(config: impl Into<PathBuf>) -> Summary {
    match BuildScript::new(config).run() {
        Ok(summary) => summary,
        Err(e) => {
            eprintln!("bvh2gltf: error: {}", shown(&e.to_string()));
            std::process::exit(1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn directives(out: &[u8]) -> Vec<String> {
        String::from_utf8_lossy(out)
            .lines()
            .map(str::to_string)
            .collect()
    }

    #[test]
    fn outputs_go_below_out_dir_and_failures_are_located_warnings() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path();
        std::fs::create_dir(base.join("assets")).unwrap();
        std::fs::create_dir(base.join("out_dir")).unwrap();
        std::fs::write(
            base.join("pipeline.toml"),
            "[input]\nroots = [\"assets\"]\n[output]\nroot = \"out\"\n",
        )
        .unwrap();
        let walk = concat!(env!("CARGO_MANIFEST_DIR"), "/../../samples/walk.bvh");
        std::fs::copy(walk, base.join("assets/walk.bvh")).unwrap();
        std::fs::write(
            base.join("assets/bad.bvh"),
            "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n",
        )
        .unwrap();
        let config = base.join("pipeline.toml");
        let mut out = Vec::new();
        let r = BuildScript::new(&config).run_with(Some(&base.join("out_dir")), Some(1), &mut out);
        let lines = directives(&out);
        assert!(
            matches!(
                r,
                Err(BuildScriptError::Failed {
                    failed: 1,
                    inputs: 2
                })
            ),
            "{r:?}"
        );
        let bad = base.join("assets/bad.bvh");
        let rerun = |p: &Path| format!("cargo:rerun-if-changed={}", p.display());
        for want in [rerun(&config), rerun(&base.join("assets")), rerun(&bad)] {
            assert!(lines.contains(&want), "{want} not in {lines:#?}");
        }
        let warned: Vec<&String> = lines
            .iter()
            .filter(|l| l.starts_with("cargo:warning="))
            .collect();
        assert_eq!(warned.len(), 1, "{lines:#?}");
        let at = format!("cargo:warning={}:5:1: ", bad.display());
        assert!(
            warned[0].starts_with(&at),
            "{} does not start with {at}",
            warned[0]
        );
        let root = base.join("out_dir").join(OUT_SUBDIR);
        assert!(lines.contains(&format!("cargo:rustc-env={OUT_ENV}={}", root.display())));
        assert!(root.join("walk.glb").is_file());
        assert!(
            !base.join("out").exists(),
            "the config's own output root was written"
        );
        // Without OUT_DIR or an explicit root nothing is written.
        let r = BuildScript::new(&config).run_with(None, Some(1), &mut Vec::new());
        assert!(matches!(r, Err(BuildScriptError::NoOutDir)), "{r:?}");
    }

    #[test]
    fn an_explicit_output_root_that_holds_an_input_root_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path();
        std::fs::create_dir(base.join("assets")).unwrap();
        std::fs::write(
            base.join("pipeline.toml"),
            "[input]\nroots = [\"assets\"]\n",
        )
        .unwrap();
        let mut out = Vec::new();
        let r = BuildScript::new(base.join("pipeline.toml"))
            .output_root(base)
            .run_with(None, Some(1), &mut out);
        assert!(
            matches!(
                &r,
                Err(BuildScriptError::Pipeline(PipelineError::OutputRoot { .. }))
            ),
            "{r:?}"
        );
        let text = String::from_utf8_lossy(&out);
        assert!(text.contains("cargo:warning=output root"), "{text}");
    }
}
