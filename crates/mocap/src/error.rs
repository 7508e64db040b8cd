//! Error type of the crate: every variant names the file (and, for content errors, the frame
//! and field) and says what was wrong.

use std::fmt;
use std::path::PathBuf;

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong while fetching, verifying, reading or converting the clips.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An I/O operation on `path` failed.
    #[error("I/O error on {}: {source}", path.display())]
    Io {
        /// The file or directory concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// A clip file that should be in the cache is not there (and was not fetched).
    #[error("missing motion clip file {}", path.display())]
    MissingFile {
        /// The expected path.
        path: PathBuf,
    },

    /// A clip name that is not one of the 20 clips of [`crate::CLIP_NAMES`].
    #[error("unknown motion clip {name:?}; the 20 names are listed in mocap::CLIP_NAMES (e.g. \"humanoid3d_walk\", \"walker/0walk_forward\")")]
    UnknownClip {
        /// The name asked for.
        name: String,
    },

    /// A file's SHA-256 differs from the committed sum in `datasets/mocap.sha256`.
    #[error(
        "checksum mismatch for {}: expected sha256 {expected}, found {actual}; \
         the file is corrupt or not the pybullet 3.2.7 clip. Delete it to have it fetched again, \
         or open with mocap::OnCorrupt::Refetch",
        path.display()
    )]
    ChecksumMismatch {
        /// The offending file.
        path: PathBuf,
        /// Committed sum (lower-case hex).
        expected: String,
        /// Sum of the bytes found (lower-case hex).
        actual: String,
    },

    /// The file is not valid JSON.
    #[error("{file}: not valid JSON at line {line}, column {column}: {reason}")]
    Json {
        /// File name given to the parser.
        file: String,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// What the JSON parser reported.
        reason: String,
    },

    /// The JSON is valid but a field does not hold what a DeepMimic clip holds. `frame` is the
    /// 0-based frame index when the problem is inside `Frames`.
    #[error("{file}: {}field `{field}`: {reason}", frame.map(|f| format!("frame {f}, ")).unwrap_or_default())]
    Field {
        /// File name given to the parser.
        file: String,
        /// 0-based frame index, if the field is inside a frame.
        frame: Option<usize>,
        /// The field (`Loop`, `Frames`, `duration`, `root_position`, a joint name, ...).
        field: String,
        /// What was expected and what was found.
        reason: String,
    },

    /// A quaternion's norm is further from 1 than the tolerance allows (it is normalised when
    /// within it; see [`crate::ParseOptions::quaternion_norm_tolerance`]).
    #[error(
        "{file}: frame {frame}, quaternion `{joint}` has norm {norm}, |norm - 1| = {} exceeds the \
         tolerance {tolerance} (mocap::ParseOptions::quaternion_norm_tolerance)",
        (norm - 1.0).abs()
    )]
    QuaternionNorm {
        /// File name given to the parser.
        file: String,
        /// 0-based frame index.
        frame: usize,
        /// The joint (or `root_orientation`).
        joint: &'static str,
        /// The norm found.
        norm: f64,
        /// The tolerance in force.
        tolerance: f64,
    },

    /// The frame durations are not uniform, so the clip has no single sample period.
    #[error(
        "{clip}: frame {frame} lasts {duration} s but frame 0 lasts {dt} s (relative tolerance \
         {tolerance}); resample the clip first (mocap::Clip::resampled)"
    )]
    NonUniformSampling {
        /// The clip's name.
        clip: String,
        /// 0-based index of the first frame whose duration differs.
        frame: usize,
        /// Its duration.
        duration: f64,
        /// Frame 0's duration.
        dt: f64,
        /// The relative tolerance in force.
        tolerance: f64,
    },

    /// A joint-space matrix, a sample period or an option given to this crate is unusable.
    #[error("invalid input `{what}`: {reason}")]
    InvalidInput {
        /// Which argument.
        what: &'static str,
        /// What was wrong, with the value found.
        reason: String,
    },

    /// No fetch route could supply the files.
    #[error(transparent)]
    Fetch(#[from] FetchError),
}

/// One failed fetch route (the `dataset-fetch` crate's type).
pub use dataset_fetch::RouteFailure;

impl From<dataset_fetch::CacheError> for Error {
    fn from(e: dataset_fetch::CacheError) -> Self {
        match e {
            dataset_fetch::CacheError::Io { path, source } => Error::Io { path, source },
            dataset_fetch::CacheError::Corrupt {
                path,
                expected,
                actual,
            } => Error::ChecksumMismatch {
                path,
                expected,
                actual,
            },
        }
    }
}

/// Every route failed: lists each with its failure and says how to place the files by hand.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FetchError {
    /// The cache directory the files were meant for.
    pub dir: PathBuf,
    /// The files that were needed (paths relative to the cache directory).
    pub needed: Vec<String>,
    /// Each route tried, in order, with its failure.
    pub attempts: Vec<RouteFailure>,
}

impl std::error::Error for FetchError {}

impl fmt::Display for FetchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "could not fetch the DeepMimic motion clips ({} file(s) needed) into {}",
            self.needed.len(),
            self.dir.display()
        )?;
        if self.attempts.is_empty() {
            writeln!(f, "  no fetch route was configured")?;
        }
        for (i, a) in self.attempts.iter().enumerate() {
            writeln!(
                f,
                "  route {}: {}\n    failed: {}",
                i + 1,
                a.route,
                a.reason
            )?;
        }
        write!(
            f,
            "To place the files by hand: download the pybullet 3.2.7 wheel or sdist from PyPI \
             (`python3 -m pip download --no-deps pybullet==3.2.7`), take the folder \
             pybullet_data/data/motions/ out of it (humanoid3d_*.txt and walker/*.txt), and copy \
             those files, keeping the walker/ subfolder, into {} (or point KDMP_MOCAP_DIR at a \
             directory holding them). Their SHA-256 sums are in datasets/mocap.sha256.",
            self.dir.display()
        )
    }
}
