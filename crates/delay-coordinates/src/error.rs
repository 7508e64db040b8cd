//! Error type of the delay-coordinates crate.

/// Everything that can go wrong when embedding, subsampling or scaling a trajectory.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// The trajectory has no rows (state dimensions) or no columns (samples).
    #[error("empty input: {rows} rows x {cols} columns (need at least one of each)")]
    EmptyInput {
        /// Number of rows given.
        rows: usize,
        /// Number of columns given.
        cols: usize,
    },
    /// The number of delays must be smaller than the number of samples (N_d = N - d >= 1).
    #[error("too many delays: d = {delays} needs more than {delays} samples, got N = {samples}")]
    TooManyDelays {
        /// Requested delays d.
        delays: usize,
        /// Samples N in the trajectory.
        samples: usize,
    },
    /// An entry is NaN or infinite.
    #[error("non-finite value {value} at row {row}, column {col}")]
    NonFinite {
        /// Row of the first offending entry.
        row: usize,
        /// Column of the first offending entry.
        col: usize,
        /// The offending value.
        value: f64,
    },
    /// A subsampling step of zero was requested.
    #[error("subsampling step must be at least 1, got 0")]
    ZeroStep,
    /// The state dimension n given to an inverse does not divide the number of rows of the embedding.
    #[error("state dimension n = {n} does not divide the {rows} rows of the delay embedding (need n >= 1 and rows = n (d + 1))")]
    BadStateDimension {
        /// The state dimension given.
        n: usize,
        /// Rows of the delay-embedded matrix.
        rows: usize,
    },
    /// A scaling factor that is zero, negative or non-finite (e.g. all trajectories are identically zero).
    #[error("invalid scaling factor {factor} (must be finite and > 0; all-zero data cannot be scaled by its max |entry|)")]
    BadScale {
        /// The offending factor.
        factor: f64,
    },
    /// Trajectories to be scaled together have different numbers of rows.
    #[error("trajectory {index} has {rows} rows, but the first has {expected}")]
    RowMismatch {
        /// Index of the offending trajectory.
        index: usize,
        /// Its row count.
        rows: usize,
        /// Row count of the first trajectory.
        expected: usize,
    },
}

/// Result alias with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
