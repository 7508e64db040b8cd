//! Error type of the koopman-linalg crate.

/// Everything that can go wrong in the Koopman linear algebra.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// An iterative faer kernel (SVD, eigendecomposition) did not converge.
    #[error("{what} did not converge")]
    NoConvergence {
        /// Which computation failed.
        what: &'static str,
    },
    /// An input entry is NaN or infinite.
    #[error("non-finite value {value} in {what} at row {row}, column {col}")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Row of the first offending entry.
        row: usize,
        /// Column of the first offending entry.
        col: usize,
        /// The offending value.
        value: f64,
    },
    /// An input has no rows or no columns.
    #[error("empty input: {what} is {rows} x {cols}")]
    EmptyInput {
        /// Which input.
        what: &'static str,
        /// Its rows.
        rows: usize,
        /// Its columns.
        cols: usize,
    },
    /// The truncation kept no singular value (a zero matrix, or an absolute tolerance above sigma_max;
    /// `Rank(0)` and `RelTol(>= 1)` are rejected earlier by [`crate::Truncation::check`]).
    #[error("truncation {truncation:?} keeps rank 0 (largest singular value {sigma_max:e})")]
    RankZero {
        /// The truncation that was applied.
        truncation: crate::Truncation,
        /// The largest singular value of the matrix.
        sigma_max: f64,
    },
    /// Two inputs have incompatible shapes.
    #[error("shape mismatch: {what}")]
    ShapeMismatch {
        /// Description with the shapes involved.
        what: String,
    },
    /// A parameter (tolerance, rank) is invalid.
    #[error("invalid parameter {what} = {value} ({why})")]
    InvalidParameter {
        /// Parameter name.
        what: &'static str,
        /// Its value.
        value: f64,
        /// What is required.
        why: &'static str,
    },
    /// The eigenvector matrix is numerically singular (K is defective or nearly so), so modal
    /// amplitudes are not defined; use the direct `rollout` instead.
    #[error(
        "eigenvector matrix is numerically singular (K defective?): amplitude solve gave {value}"
    )]
    SingularModes {
        /// The first non-finite amplitude component.
        value: f64,
    },
    /// The normal-equation fit rejected the Gram matrix: not positive definite, or its Cholesky pivots
    /// indicate an ill-conditioned `Y1` (use `FitMethod::Svd`).
    #[error("normal equations rejected: {why} (Cholesky pivot ratio^2 = {pivot_ratio_sq:e}); use the SVD fit")]
    IllConditioned {
        /// Reason.
        why: &'static str,
        /// `(min_i L_ii / max_i L_ii)^2`, a lower bound on `1 / cond(Y1 Y1^T)` (0 if not positive definite).
        pivot_ratio_sq: f64,
    },
}

/// Result alias with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Checks that `a` is non-empty and finite.
pub(crate) fn check_matrix(a: faer::MatRef<'_, f64>, what: &'static str) -> Result<()> {
    if a.nrows() == 0 || a.ncols() == 0 {
        return Err(Error::EmptyInput {
            what,
            rows: a.nrows(),
            cols: a.ncols(),
        });
    }
    // Fast path (hot loops): one pass over the columns without locating anything.
    if a.col_iter().all(|c| c.iter().all(|x| x.is_finite())) {
        return Ok(());
    }
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            let value = a[(i, j)];
            if !value.is_finite() {
                return Err(Error::NonFinite {
                    what,
                    row: i,
                    col: j,
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Checks that `z` is non-empty and finite.
pub(crate) fn check_slice(z: &[f64], what: &'static str) -> Result<()> {
    if z.is_empty() {
        return Err(Error::EmptyInput {
            what,
            rows: 0,
            cols: 1,
        });
    }
    if let Some((row, &value)) = z.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Error::NonFinite {
            what,
            row,
            col: 0,
            value,
        });
    }
    Ok(())
}
