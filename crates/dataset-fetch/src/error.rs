//! Error types of the crate: [`Error`], why a route failed (each message the one-line reason a
//! dataset crate shows), and [`CacheError`], a failure on the cache directory.

use std::path::PathBuf;
use std::process::ExitStatus;

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Why a fetch route failed: each message is the one-line reason a dataset crate records.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A temporary download directory could not be created.
    #[error("cannot create a temporary directory: {0}")]
    TempDir(#[source] std::io::Error),

    /// The program of a route is not installed.
    #[error("{} not found", program.display())]
    ProgramNotFound {
        /// The program (a name looked up in `PATH`, or a path).
        program: PathBuf,
    },

    /// The program of a route could not be started.
    #[error("cannot run {}: {source}", program.display())]
    CannotRun {
        /// The program.
        program: PathBuf,
        /// Why it could not be started.
        #[source]
        source: std::io::Error,
    },

    /// The program of a route exited with a failure status.
    #[error("{} exited with {status}{}", program.display(), if stderr_tail.is_empty() { String::new() } else { format!(": {stderr_tail}") })]
    Exited {
        /// The program.
        program: PathBuf,
        /// Its exit status.
        status: ExitStatus,
        /// The last [`crate::STDERR_TAIL_BYTES`] bytes of its trimmed standard error (prefixed
        /// with `...` when cut), or empty.
        stderr_tail: String,
    },

    /// The download directory could not be listed.
    #[error("cannot list the download directory: {0}")]
    ListDownloads(#[source] std::io::Error),

    /// An archive (or a file of a folder route) could not be opened.
    #[error("cannot open {}: {source}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// A file could not be read.
    #[error("cannot read {what}: {source}")]
    Read {
        /// What was read (`member <name>`, or a path).
        what: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// A member (or file) is larger than the cap given.
    #[error("{what} is larger than {limit} bytes")]
    TooLarge {
        /// What was read (`member <name>`, or a path).
        what: String,
        /// The cap, in bytes.
        limit: u64,
    },

    /// A file is not a readable zip archive.
    #[error("{} is not a readable zip archive: {reason}", path.display())]
    NotZip {
        /// The file.
        path: PathBuf,
        /// What the zip reader reported.
        reason: String,
    },

    /// A named zip member is missing or unreadable.
    #[error("member {member} not usable in the archive: {reason}")]
    ZipMember {
        /// The member's full name.
        member: String,
        /// What the zip reader reported.
        reason: String,
    },

    /// A zip entry, by index, is unreadable.
    #[error("zip entry {index} of {} unusable: {reason}", path.display())]
    ZipEntry {
        /// 0-based index of the entry.
        index: usize,
        /// The archive.
        path: PathBuf,
        /// What the zip reader reported.
        reason: String,
    },

    /// A file is neither a zip (wheel) nor a gzip tar (sdist).
    #[error("{} is neither a zip (wheel) nor a gzip tar (sdist)", path.display())]
    UnknownArchive {
        /// The file.
        path: PathBuf,
    },

    /// A `.tar.gz` stream is malformed.
    #[error("{}: {what}", path.display())]
    Tar {
        /// The archive.
        path: PathBuf,
        /// What was wrong, with the byte offset.
        what: String,
    },

    /// A member's SHA-256 differs from the manifest's.
    #[error("{what}: sha256 mismatch, expected {expected}, found {actual}")]
    Checksum {
        /// The member (`member <name>`) or file.
        what: String,
        /// The manifest's sum, or `<not listed in ...>`.
        expected: String,
        /// Sum of the bytes read.
        actual: String,
    },
}

/// A failure on the cache directory itself ([`crate::needed_files`], [`crate::write_atomic`]),
/// which a dataset crate maps to its own variants.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// An I/O operation on a cache file or directory failed.
    #[error("I/O error on {}: {source}", path.display())]
    Io {
        /// The file or directory concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// A cached file's SHA-256 differs from the manifest's (and the caller asked not to refetch).
    #[error("checksum mismatch for {}: expected sha256 {expected}, found {actual}", path.display())]
    Corrupt {
        /// The offending file.
        path: PathBuf,
        /// The manifest's sum (lower-case hex).
        expected: String,
        /// Sum of the bytes found (lower-case hex).
        actual: String,
    },
}
