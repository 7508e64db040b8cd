//! The training crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong while configuring, training, checkpointing or evaluating.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A run-configuration value is out of range.
    #[error("invalid run config: `{field}` = {value}: {reason}")]
    InvalidConfig {
        /// Dotted field name (`optimizer.lr`).
        field: &'static str,
        /// The value, printed.
        value: String,
        /// What would be accepted.
        reason: &'static str,
    },
    /// The TOML text could not be parsed into a [`crate::RunConfig`] (unknown key, wrong type, ...).
    #[error("cannot parse run config: {0}")]
    ConfigParse(#[from] toml::de::Error),
    /// A loss term became NaN or infinite; training stopped before the optimiser step, so the last
    /// checkpoint written is the last good state.
    #[error("non-finite loss at epoch {epoch}: term {term} = {value}")]
    NonFiniteLoss {
        /// 1-based epoch being computed.
        epoch: usize,
        /// `L_lin`, `L_pred`, `L_recon` or `||W||^2`.
        term: &'static str,
        /// The value found.
        value: f64,
    },
    /// A gradient entry became NaN or infinite (the loss was finite).
    #[error("non-finite gradient at epoch {epoch} for parameter {param}")]
    NonFiniteGradient {
        /// 1-based epoch being computed.
        epoch: usize,
        /// Parameter name (`enc0.weight`, ...).
        param: String,
    },
    /// Training data do not fit the model.
    #[error("training data: {what}")]
    Data {
        /// What is wrong, with the values.
        what: String,
    },
    /// A checkpoint cannot be used to resume this run.
    #[error("checkpoint {path} does not match this run: {what}")]
    ResumeMismatch {
        /// The checkpoint file.
        path: PathBuf,
        /// The mismatching setting, with both values.
        what: String,
    },
    /// A checkpoint file lacks a field or has an unreadable one.
    #[error("checkpoint {path} is malformed: {what}")]
    BadCheckpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What is missing or wrong.
        what: String,
    },
    /// Creating the output directory or another file operation failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Evaluating a letter failed.
    #[error("evaluation of {name}: {what}")]
    Eval {
        /// Letter name (empty for an anonymous demo).
        name: String,
        /// What failed.
        what: String,
    },
    /// From the autoencoder crate (weights, config, save/load).
    #[error(transparent)]
    Autoencoder(#[from] autoencoder::Error),
    /// From koopman-linalg (fit, eigen-decomposition, filtering).
    #[error(transparent)]
    Linalg(#[from] koopman_linalg::Error),
    /// From delay-coordinates (embedding).
    #[error(transparent)]
    Delay(#[from] delay_coordinates::Error),
    /// From the noisy initial-condition sampler.
    #[error(transparent)]
    Metrics(#[from] metrics::Error),
    /// A candle operation failed (including the differentiable fit).
    #[error(transparent)]
    Candle(#[from] candle_core::Error),

    /// An error of the differentiable fit on the native engine's path.
    #[error(transparent)]
    Autodiff(#[from] koopman_autodiff::Error),
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
