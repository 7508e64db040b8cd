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
    #[error("{path}: the weights were built with {found}, expected {expected}")]
    ConfigMismatch {
        /// The file.
        path: PathBuf,
        /// The expected configuration, as JSON.
        expected: String,
        /// The configuration stored in the file, as JSON.
        found: String,
    },
    /// A tensor in the file does not have the shape the configuration implies.
    #[error("{path}: tensor `{name}` has shape {found:?}, the config implies {expected:?}")]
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
    #[error("{path}: tensor `{name}` is missing")]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
    },
    /// The file holds a tensor the configuration does not know.
    #[error("{path}: unexpected tensor `{name}` (not part of this architecture)")]
    UnexpectedTensor {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
    },
    /// A stored tensor is not f64.
    #[error("{path}: tensor `{name}` has dtype {found}, expected F64")]
    WrongDtype {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// The dtype found.
        found: String,
    },
    /// The file has no (or an unreadable) embedded configuration.
    #[error("{path}: no usable autoencoder config in the metadata key `{key}`: {reason}")]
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
    /// A file is not a complete, well-formed safetensors file (truncated, garbled header, offsets
    /// that do not cover the data).
    #[error("{path}: not a readable safetensors file (truncated or garbled?): {source}")]
    NotSafetensors {
        /// The file.
        path: PathBuf,
        /// What the safetensors parser found.
        source: safetensors::SafeTensorError,
    },
    /// A stored tensor holds a NaN or an infinity (the first one, in row-major order).
    #[error("{path}: tensor `{name}` has {value} at {index:?}")]
    NonFiniteTensor {
        /// The file.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// Multi-index of the first non-finite entry.
        index: Vec<usize>,
        /// The entry (NaN, inf or -inf).
        value: f64,
    },
    /// The safetensors container could not be written.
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
