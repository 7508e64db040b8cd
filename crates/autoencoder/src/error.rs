//! The autoencoder crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong when building, running, saving or loading an [`crate::Autoencoder`].
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value is out of range; `field` names it and `reason` says what is allowed.
    #[error("invalid autoencoder config: `{field}` = {value}: {reason}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// Its value, printed.
        value: String,
        /// What would be accepted.
        reason: &'static str,
    },
    /// The weights file was built by a different configuration than the one the caller expected.
    #[error("config mismatch in {path}: file was built with {found}, expected {expected}")]
    ConfigMismatch {
        /// The file.
        path: PathBuf,
        /// The expected configuration, as JSON.
        expected: String,
        /// The configuration stored in the file, as JSON.
        found: String,
    },
    /// A tensor in the file does not have the shape the configuration implies.
    #[error("tensor `{name}` in {path} has shape {found:?}, the config implies {expected:?}")]
    ShapeMismatch {
        /// The file.
        path: PathBuf,
        /// Tensor name (`enc0.weight`, ...).
        name: String,
        /// Shape implied by the configuration.
        expected: Vec<usize>,
        /// Shape found in the file.
        found: Vec<usize>,
    },
    /// A tensor the configuration needs is absent from the file.
    #[error("tensor `{name}` missing from {path}")]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
    },
    /// The file holds a tensor the configuration does not know.
    #[error("unexpected tensor `{name}` in {path} (not part of this architecture)")]
    UnexpectedTensor {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
    },
    /// A stored tensor is not f64.
    #[error("tensor `{name}` in {path} has dtype {found}, expected F64")]
    WrongDtype {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// The dtype found.
        found: String,
    },
    /// The file has no (or an unreadable) embedded configuration.
    #[error("{path} carries no readable autoencoder config in its metadata key `{key}`: {reason}")]
    MissingConfig {
        /// The file.
        path: PathBuf,
        /// The metadata key looked for.
        key: &'static str,
        /// Why it could not be used.
        reason: String,
    },
    /// Reading or writing a file failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The safetensors container could not be parsed or written.
    #[error("safetensors error on {path}: {source}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: safetensors::SafeTensorError,
    },
    /// An input matrix has non-finite entries.
    #[error("non-finite entry in {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// A candle operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
