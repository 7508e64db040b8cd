//! The error type of the model directory and of fitting, generating and evaluating with a model:
//! every message names the file, and where it applies the field; [`Error::is_caller_error`] tells
//! input the caller can fix from a failure inside kdmp.

use std::path::{Path, PathBuf};

/// Everything this crate can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An input file is malformed (a run configuration, a parameter file, ...). `what` names the
    /// line/column or the field.
    #[error("{}: {what}", file.display())]
    Input {
        /// The input file.
        file: PathBuf,
        /// What is wrong, where, with the value.
        what: String,
    },
    /// An input file cannot be read.
    #[error("cannot read {}: {source}", file.display())]
    Read {
        /// The input file.
        file: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A demonstration's state dimension differs from the model's (or the first demo's).
    #[error("{}: state dimension {found}, but {expected_from} has {expected}", file.display())]
    DimMismatch {
        /// The demonstration file.
        file: PathBuf,
        /// Its dimension.
        found: usize,
        /// The expected dimension.
        expected: usize,
        /// Where the expectation comes from (`the model`, the first demo's path).
        expected_from: String,
    },
    /// A demonstration is shorter than `d + 2` samples (after subsampling).
    #[error(
        "{}: {samples} samples (after --subsample {subsample}), need at least d + 2 = {need} \
         for {delays} delays",
        file.display()
    )]
    TooShort {
        /// The demonstration file.
        file: PathBuf,
        /// Samples after subsampling.
        samples: usize,
        /// The subsampling step.
        subsample: usize,
        /// The number of delays `d`.
        delays: usize,
        /// `d + 2`.
        need: usize,
    },
    /// The model directory is missing a file or does not match this version or itself.
    #[error("model directory {}: {file}: {what}", dir.display())]
    ModelDir {
        /// The model directory.
        dir: PathBuf,
        /// The file inside it (`kdmp.json`, `config.toml`, ...).
        file: String,
        /// What is wrong (the field and both values where it applies).
        what: String,
    },
    /// A weights file of the model directory (`model.safetensors`; `checkpoint.safetensors` when
    /// resuming) cannot be read, is not a complete safetensors file, or holds a tensor that is
    /// missing, extra, of the wrong dtype or shape, or not finite: the message names the file and
    /// the tensor (for example ``M/model.safetensors: tensor `enc1.weight` has NaN at [3, 7]``).
    #[error(transparent)]
    Weights(autoencoder::Error),
    /// A K file is unreadable or does not belong to the model.
    #[error("{}: {what}", file.display())]
    KFile {
        /// The K file.
        file: PathBuf,
        /// What is wrong (the field where it applies).
        what: String,
    },
    /// Training into a directory that already holds a model (its metadata or a checkpoint)
    /// without resuming it.
    #[error("{} already holds a model; resume it or choose another directory", dir.display())]
    ModelExists {
        /// The model directory.
        dir: PathBuf,
    },
    /// Resuming a model directory with other demos, delays, subsampling or scale than its first
    /// run (its `kdmp.json`).
    #[error(
        "model directory {}: kdmp.json: resuming needs the same demos, delays and subsample as \
         the first run",
        dir.display()
    )]
    ResumeDiffers {
        /// The model directory.
        dir: PathBuf,
    },
    /// An option value is invalid or two options conflict.
    #[error("{what}")]
    Usage {
        /// What is wrong.
        what: String,
    },
    /// Writing an output failed (the destination keeps its previous content, if any).
    #[error("cannot write {}: {source}", file.display())]
    Write {
        /// The output file.
        file: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The generated trajectory is not finite (an unstable Koopman matrix without a filter).
    #[error(
        "the generated trajectory diverged at step {step} (spectral radius {spectral_radius:.4}); \
         try `--filter stabilize` when fitting"
    )]
    Diverged {
        /// First non-finite sample (0-based).
        step: usize,
        /// Spectral radius of the K used.
        spectral_radius: f64,
    },
    /// From the training crate (configuration, training, evaluation).
    #[error(transparent)]
    Training(#[from] training::Error),
    /// From koopman-linalg (eigen-decomposition, filtering).
    #[error(transparent)]
    Linalg(#[from] koopman_linalg::Error),
    /// From the autoencoder crate (encoding, decoding).
    #[error(transparent)]
    Autoencoder(#[from] autoencoder::Error),
    /// From candle (decoding).
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// From the primitive crate.
    #[error(transparent)]
    Primitive(#[from] primitive::Error),
    /// From delay-coordinates (embedding, scaling).
    #[error(transparent)]
    Delay(#[from] delay_coordinates::Error),
}

impl Error {
    /// True for input the caller can fix (files, options, the model directory, the run
    /// configuration): the `kdmp` tool exits with code 2 for these, Python raises `ValueError`.
    #[must_use]
    pub fn is_caller_error(&self) -> bool {
        matches!(
            self,
            Error::Input { .. }
                | Error::Read { .. }
                | Error::DimMismatch { .. }
                | Error::TooShort { .. }
                | Error::ModelDir { .. }
                | Error::Weights(_)
                | Error::ModelExists { .. }
                | Error::ResumeDiffers { .. }
                | Error::KFile { .. }
                | Error::Usage { .. }
                | Error::Training(
                    training::Error::InvalidConfig { .. }
                        | training::Error::ConfigParse(_)
                        | training::Error::ResumeMismatch { .. }
                        | training::Error::BadCheckpoint { .. },
                )
        )
    }

    /// [`Error::Input`] naming `file`.
    pub fn input(file: &Path, what: impl Into<String>) -> Self {
        Error::Input {
            file: file.to_path_buf(),
            what: what.into(),
        }
    }

    /// [`Error::Usage`].
    pub fn usage(what: impl Into<String>) -> Self {
        Error::Usage { what: what.into() }
    }
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
