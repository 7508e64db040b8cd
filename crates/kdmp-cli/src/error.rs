//! The CLI's error type: the library's ([`kdmp_model::Error`]: every message names the file, and
//! where it applies the line, column or field) plus what only the command line fails with;
//! [`Error::exit_code`] maps user-input problems to exit code 2.

use std::path::PathBuf;

/// Everything `kdmp` can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// From the model library: input files, the model directory, K files, options, writes,
    /// fitting, generating, evaluating and training.
    #[error(transparent)]
    Model(#[from] kdmp_model::Error),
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
}

/// The errors of the libraries below, through the model library's.
macro_rules! from_library {
    ($($t:ty),*) => {$(
        impl From<$t> for Error {
            fn from(e: $t) -> Self {
                Error::Model(e.into())
            }
        }
    )*};
}
from_library!(
    training::Error,
    koopman_linalg::Error,
    autoencoder::Error,
    primitive::Error,
    delay_coordinates::Error
);

impl Error {
    /// Process exit code: 2 for input the user can fix (files, flags, model directory, run
    /// configuration; [`kdmp_model::Error::is_caller_error`]), 130 for an interrupted training,
    /// 1 for everything else.
    #[must_use]
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Model(e) if e.is_caller_error() => 2,
            Error::UnknownChannel { .. } => 2,
            Error::Interrupted { .. } => 130,
            Error::Model(_) => 1,
        }
    }

    pub(crate) fn input(file: &std::path::Path, what: impl Into<String>) -> Self {
        Error::Model(kdmp_model::Error::input(file, what))
    }

    pub(crate) fn usage(what: impl Into<String>) -> Self {
        Error::Model(kdmp_model::Error::usage(what))
    }
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
