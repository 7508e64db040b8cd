//! Error type of the protocol crate.

/// Everything that can go wrong when checking the protocol, preparing letters or evaluating.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A protocol parameter is out of range.
    #[error("invalid protocol parameter {name} = {value}: {why}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The rejected value, formatted.
        value: String,
        /// What is required.
        why: &'static str,
    },
    /// A shape named by the protocol is not among the shapes given to `prepare`.
    #[error("shape {name:?} is listed by the protocol but was not given to prepare()")]
    MissingShape {
        /// The missing name.
        name: String,
    },
    /// The protocol's demonstration index does not exist for a shape.
    #[error("shape {name:?} has {available} demonstrations; demo_index {index} (0-based) is out of range")]
    DemoOutOfRange {
        /// Shape name.
        name: String,
        /// Requested 0-based index.
        index: usize,
        /// Number of demonstrations available.
        available: usize,
    },
    /// After subsampling, a letter is too short for the delays (needs `T > delays + 1`).
    #[error("letter {name:?} has {samples} samples after subsampling; need more than {min}")]
    TooShort {
        /// Letter name.
        name: String,
        /// Samples after subsampling.
        samples: usize,
        /// The bound that was not exceeded.
        min: usize,
    },
    /// Subsampling, scaling or embedding failed.
    #[error("letter {name:?}: {source}")]
    Delay {
        /// Letter name.
        name: String,
        /// The underlying error.
        source: delay_coordinates::Error,
    },
    /// Fitting or reconstructing a model failed for a letter.
    #[error("letter {name:?}: polynomial eDMD failed: {source}")]
    PolyEdmd {
        /// Letter name.
        name: String,
        /// The underlying error.
        source: poly_edmd::Error,
    },
    /// A fit, stable fit or rollout of a letter's Koopman operator failed.
    #[error("letter {name:?}: {source}")]
    Linalg {
        /// Letter name.
        name: String,
        /// The underlying error.
        source: koopman_linalg::Error,
    },
    /// A metric or the noisy-IC sampler rejected its input.
    #[error("letter {name:?}: {source}")]
    Metrics {
        /// Letter name (empty for parameter checks).
        name: String,
        /// The underlying error.
        source: metrics::Error,
    },
    /// aDMD's per-demo evaluation of a letter (or the training letters' embedding) failed.
    #[error("letter {name:?}: aDMD evaluation failed: {source}")]
    Training {
        /// Letter name (empty for the training letters' embedding).
        name: String,
        /// The underlying error.
        source: training::Error,
    },
    /// A letter's DMP fit failed.
    #[error("letter {name:?}: DMP fit failed: {source}")]
    Dmp {
        /// Letter name.
        name: String,
        /// The underlying error.
        source: dmp::Error,
    },
    /// The evaluation's thread pool could not be started.
    #[error("cannot start {threads} evaluation threads: {what}")]
    Threads {
        /// Threads asked for.
        threads: usize,
        /// The pool builder's message.
        what: String,
    },
}

/// Result alias with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
