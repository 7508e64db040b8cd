//! Error type of the metrics crate.

/// Invalid input to a metric or to the noisy-initial-condition sampler.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A trajectory has no samples.
    #[error("{what} is empty")]
    Empty {
        /// Which input.
        what: &'static str,
    },
    /// Two trajectories that must correspond point by point have different lengths or dimensions.
    #[error("{what}: shapes differ ({a_rows} x {a_cols} vs {b_rows} x {b_cols})")]
    ShapeMismatch {
        /// Which metric.
        what: &'static str,
        /// Rows of the first trajectory.
        a_rows: usize,
        /// Columns of the first trajectory.
        a_cols: usize,
        /// Rows of the second trajectory.
        b_rows: usize,
        /// Columns of the second trajectory.
        b_cols: usize,
    },
    /// The metric is only defined for planar (2-D) trajectories.
    #[error("{what} needs 2-D trajectories, got {rows} rows")]
    NotPlanar {
        /// Which metric.
        what: &'static str,
        /// Rows given.
        rows: usize,
    },
    /// The input contains NaN or infinity (classify diverged rollouts before calling metrics).
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// A parameter is out of range.
    #[error("invalid parameter {name} = {value}: {why}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The rejected value, formatted.
        value: String,
        /// What is required.
        why: &'static str,
    },
}

/// Result alias with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
