//! The asset pipeline: `pipeline.toml`, and the `build`, `watch` and `check` commands on top of
//! [`bvh2gltf_convert`].
//!
//! Reading order, one job per module:
//! [`config`] (the TOML schema, its errors with file:line, the effective settings per input) ->
//! [`inputs`] (finding inputs with walkdir and globs, mapping them to outputs) ->
//! [`paths`] (output paths that cannot leave the output root; leftover temporary files) ->
//! [`manifest`] (hashes and reports of what was built, in the output root) ->
//! [`log`] (progress bar or plain lines) -> [`lock`] (one process per output root) -> [`build`] (incremental, parallel conversion) ->
//! [`watch`] (file events, settling, re-conversion) -> [`validate`] (structural glTF checks) ->
//! [`check`] (the CI gate: freshness, structure, budgets) -> [`junit`] (its JUnit XML);
//! [`sweep`] runs many files at many settings (the measured trade-offs of the feature keys);
//! [`build_script`] runs [`build`] from a game's cargo `build.rs`.

#![warn(missing_docs)]

pub mod build;
pub mod build_script;
pub mod check;
pub mod config;
pub mod inputs;
pub mod junit;
pub mod lock;
pub mod log;
pub mod manifest;
pub mod paths;
pub mod report;
pub mod svg;
pub mod sweep;
pub mod validate;
pub mod watch;

use std::path::PathBuf;

/// Everything that can stop a pipeline command as a whole (single-file problems are failures in
/// the summary instead, so that one bad input never stops the others).
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The configuration is invalid: a syntax error, an unknown key or a bad value.
    #[error("{}:{line}:{column}: {message}", log::shown(&path.display().to_string()))]
    Config {
        /// The configuration file.
        path: PathBuf,
        /// 1-based line of the offending key or value.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong, naming the key.
        message: String,
    },
    /// Several configuration errors of one file ([`PipelineError::Config`] each), in file order.
    #[error("{}", .0.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("; "))]
    ConfigErrors(Vec<PipelineError>),
    /// The configuration file exists but cannot be read.
    #[error("cannot read {}: {source}", log::shown(&path.display().to_string()))]
    ConfigRead {
        /// The configuration file.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A file or folder of the pipeline (output root, manifest) cannot be read or written.
    #[error("{}: {what}: {source}", log::shown(&path.display().to_string()))]
    Io {
        /// The path concerned.
        path: PathBuf,
        /// What was being done (`cannot create the output root`).
        what: String,
        /// The underlying error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Another process holds the lock of the output root, and `--no-wait` said not to wait.
    #[error(
        "another bvh2gltf is working on the output root {} (it holds {}); run again when it is done, or without --no-wait to wait for it",
        log::shown(&root.display().to_string()),
        log::shown(&lock.display().to_string())
    )]
    Locked {
        /// The output root.
        root: PathBuf,
        /// Its lock file.
        lock: PathBuf,
    },
    /// An output root given in place of `[output] root` (a build script's) cannot be used.
    #[error("output root {}: {message}", log::shown(&root.display().to_string()))]
    OutputRoot {
        /// The output root given.
        root: PathBuf,
        /// Why it cannot be used.
        message: String,
    },
    /// The file watcher could not be started or failed.
    #[error("file watcher: {0}")]
    Watch(String),
}

impl PipelineError {
    /// True for errors of the user's configuration (exit code 2), false for failures of the work (1).
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            PipelineError::Config { .. }
                | PipelineError::ConfigErrors(_)
                | PipelineError::ConfigRead { .. }
                | PipelineError::Locked { .. }
                | PipelineError::OutputRoot { .. }
        )
    }
}

/// Shorthand for results of the pipeline.
pub type Result<T, E = PipelineError> = std::result::Result<T, E>;
