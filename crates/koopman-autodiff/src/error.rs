//! Error type of the crate.
//!
//! The candle-facing functions return [`candle_core::Result`]; our errors are wrapped into
//! [`candle_core::Error::Wrapped`] there (use `to_string()` to read them).

/// What can go wrong in the differentiable eDMD.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A truncation parameter is out of range.
    #[error("invalid truncation {what}: {value} (must be {expected})")]
    InvalidTruncation {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// The admissible range.
        expected: &'static str,
    },
    /// `gram_max_cond` is out of range.
    #[error("invalid gram_max_cond {value}: must be finite and > 1")]
    InvalidGramMaxCond {
        /// The offending value.
        value: f64,
    },
    /// The snapshot matrices do not have matching 2-D shapes.
    #[error("shape mismatch: {what}")]
    Shape {
        /// Description of the shapes involved.
        what: String,
    },
    /// A tensor has a dtype other than f64.
    #[error("{what}: expected dtype f64, got {got} (convert with .to_dtype(DType::F64))")]
    DType {
        /// Which argument.
        what: &'static str,
        /// The dtype found.
        got: String,
    },
    /// A tensor is not on the CPU.
    #[error("{what}: only CPU tensors are supported")]
    Device {
        /// Which argument.
        what: &'static str,
    },
    /// An input contains NaN or infinity.
    #[error("{what} contains a non-finite value")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// The truncation keeps no singular value (Y1 is zero or the tolerance is too large).
    #[error(
        "truncation {truncation} keeps no singular value (largest singular value {sigma_max:e})"
    )]
    RankZero {
        /// The truncation used.
        truncation: String,
        /// Largest singular value of Y1.
        sigma_max: f64,
    },
    /// A forced solver cannot be used on this input.
    #[error("solver {solver} cannot be used: {why}")]
    SolverUnavailable {
        /// The solver requested.
        solver: &'static str,
        /// Why it cannot be used.
        why: String,
    },
    /// faer's SVD or eigen-solver did not converge.
    #[error("{what} did not converge")]
    NoConvergence {
        /// Which decomposition.
        what: &'static str,
    },
    /// `rollout` was asked for zero steps.
    #[error("rollout needs steps >= 1, got 0")]
    ZeroSteps,
    /// The backward pass ran before the forward pass stored its factorisation (internal misuse).
    #[error("backward of {op} called without a stored forward pass")]
    MissingForward {
        /// Which op.
        op: &'static str,
    },
}

/// Result alias of the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<Error> for candle_core::Error {
    fn from(e: Error) -> Self {
        candle_core::Error::wrap(e)
    }
}
