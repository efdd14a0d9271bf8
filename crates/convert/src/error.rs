//! The converter's errors: one enum, with the input location where there is one.

use std::path::PathBuf;

pub use bvh2gltf_bvh::{Location, ParseError};
pub use bvh2gltf_runtime::LoadError;

/// Everything that can go wrong in a conversion.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The BVH text is malformed.
    #[error("{}:{}:{}: {}", path.display(), source.location.line, source.location.column, source.message)]
    Parse {
        /// The file that failed to parse.
        path: PathBuf,
        /// The parse error with its location.
        source: ParseError,
    },
    /// A file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file that could not be read.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file that could not be written.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A glTF file is malformed or is not an animation this crate can read.
    #[error("{}: {message}", path.display())]
    Gltf {
        /// The glTF file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A glTF file could not be loaded by the runtime (to measure it, or to check it).
    #[error(transparent)]
    Load(#[from] LoadError),
    /// The model could not be encoded as glTF (an internal error: the model is built to encode).
    #[error("cannot encode glTF: {0}")]
    Encode(String),
    /// A bounded key set played back with more error than its tolerance (an internal error:
    /// nothing is written).
    #[error("{}: internal error: the bounded keys play back with error {measured:.4e} > tolerance {tolerance:.4e} (output units); nothing written", path.display())]
    BoundBroken {
        /// The output that was not written.
        path: PathBuf,
        /// The largest error measured on the encoded bytes.
        measured: f64,
        /// The tolerance.
        tolerance: f64,
    },
    /// No key set with int16 rotations meets a tolerance that small (`--keys bounded`).
    #[error("{0}")]
    ToleranceUnreachable(String),
    /// No compressed file meets the tolerance (`--compress meshopt`), or the chosen one broke it
    /// (an internal error); nothing is written.
    #[error("cannot compress within the tolerance: {0}")]
    Compress(String),
    /// Settings that cannot be used together or are out of range.
    #[error("invalid settings: {0}")]
    Settings(String),
    /// A request that does not fit the input: an unknown effector name, an output that would
    /// overwrite the input (the command line reports these as usage errors, exit code 2).
    #[error("{0}")]
    Usage(String),
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
