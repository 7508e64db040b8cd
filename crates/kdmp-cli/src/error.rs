//! The CLI's error type: every message names the file, and where it applies the line, column or
//! field; [`Error::exit_code`] maps user-input problems to exit code 2.

use std::path::PathBuf;

/// Everything `kdmp` can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An input file is malformed (a CSV cell, an MCAP message, a `.mat` file, ...). `what`
    /// names the line/column or the message/field.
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
    /// A named MCAP channel is not in the file.
    #[error("{}: no channel `{channel}`; channels in the file: {available}", file.display())]
    UnknownChannel {
        /// The MCAP file.
        file: PathBuf,
        /// The channel asked for (`--channel`).
        channel: String,
        /// The topics present, comma-separated.
        available: String,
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
    /// A K file is unreadable or does not belong to the model.
    #[error("{}: {what}", file.display())]
    KFile {
        /// The K file.
        file: PathBuf,
        /// What is wrong (the field where it applies).
        what: String,
    },
    /// A command-line value is invalid or two options conflict.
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
    /// Training was interrupted (Ctrl-C); the checkpoint is complete.
    #[error(
        "interrupted at epoch {epoch}: checkpoint {} is complete; continue with `kdmp train ... --resume`",
        checkpoint.display()
    )]
    Interrupted {
        /// Epochs completed.
        epoch: usize,
        /// The checkpoint written.
        checkpoint: PathBuf,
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
    /// From the primitive crate (the rhythmic kind).
    #[error(transparent)]
    Primitive(#[from] primitive::Error),
    /// From delay-coordinates (embedding, scaling).
    #[error(transparent)]
    Delay(#[from] delay_coordinates::Error),
}

impl Error {
    /// Process exit code: 2 for input the user can fix (files, flags, model directory, run
    /// configuration), 130 for an interrupted training, 1 for everything else.
    #[must_use]
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input { .. }
            | Error::Read { .. }
            | Error::UnknownChannel { .. }
            | Error::DimMismatch { .. }
            | Error::TooShort { .. }
            | Error::ModelDir { .. }
            | Error::KFile { .. }
            | Error::Usage { .. } => 2,
            Error::Training(
                training::Error::InvalidConfig { .. }
                | training::Error::ConfigParse(_)
                | training::Error::ResumeMismatch { .. }
                | training::Error::BadCheckpoint { .. },
            ) => 2,
            Error::Interrupted { .. } => 130,
            _ => 1,
        }
    }

    pub(crate) fn input(file: &std::path::Path, what: impl Into<String>) -> Self {
        Error::Input {
            file: file.to_path_buf(),
            what: what.into(),
        }
    }

    pub(crate) fn usage(what: impl Into<String>) -> Self {
        Error::Usage { what: what.into() }
    }
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
