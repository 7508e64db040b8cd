//! Error type of the polynomial eDMD crate.

/// Everything that can go wrong when building, fitting or running a polynomial eDMD model.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The requested polynomial degree is below 1 (the linear monomials are needed for the
    /// map back to measurement space).
    #[error("polynomial degree must be >= 1 (the map back h needs the linear monomials), got {0}")]
    DegreeTooSmall(usize),
    /// The state dimension is zero.
    #[error("state dimension must be >= 1, got 0")]
    ZeroDimension,
    /// The dictionary would be too large to allocate.
    #[error("dictionary of degree {degree} in {n} variables is too large ({size} monomials, limit {limit})")]
    DictionaryTooLarge {
        /// State dimension.
        n: usize,
        /// Requested degree.
        degree: usize,
        /// C(n+degree, degree), saturated.
        size: usize,
        /// The largest accepted size.
        limit: usize,
    },
    /// The truncation parameter is not usable (negative, non-finite, relative tolerance >= 1, rank 0).
    #[error("invalid truncation {0}")]
    InvalidTruncation(String),
    /// `qr_fit_max_cond` is below 1 or NaN.
    #[error("invalid qr_fit_max_cond {0}: must be >= 1 (not NaN)")]
    InvalidQrFitMaxCond(f64),
    /// The trajectory has fewer than two samples, so there is no snapshot pair to fit.
    #[error("need at least 2 samples to fit a Koopman matrix, got {0}")]
    TooFewSamples(usize),
    /// The trajectory's dimension does not match the dictionary's.
    #[error("trajectory has {got} rows but the model expects state dimension {expected}")]
    DimensionMismatch {
        /// Dimension the model was built for.
        expected: usize,
        /// Rows of the given trajectory / length of the given point.
        got: usize,
    },
    /// The input contains NaN or infinity.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// Error from the Koopman linear algebra (SVD, pseudo-inverse, eigen-decomposition).
    #[error(transparent)]
    Linalg(#[from] koopman_linalg::Error),
}

/// Result alias with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
