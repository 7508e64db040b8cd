//! Writing a file atomically, the workspace's one implementation (model weights and checkpoints,
//! the model directory and K files, the `kdmp` tool's trajectories, the dataset caches, the task
//! runner's tables and logs).
//!
//! # The protocol
//! [`write_with`] fills a temporary file in the target's own directory, under a hidden name no
//! reader opens ([`temp_path`]: `.<name>.tmp-<pid>-<n>`, unique within the machine's processes
//! and within this one), through a buffer; the buffer is flushed, the file synced to disk and
//! renamed over the target (a rename within one directory is atomic on POSIX file systems),
//! then the directory is synced so that the rename itself is on disk. So whatever happens in
//! between (an error, a panic, Ctrl-C, `kill -9`, a power cut after the sync), the target holds
//! either its previous content (or is absent) or the complete new one, never a torn file. On an
//! error the temporary file is removed; after a `kill -9` it stays, hidden, and the next write
//! uses another name. The writer may stream: memory does not grow with the file.
//!
//! ```
//! use std::io::Write as _;
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("table.csv");
//! atomic_file::write(&path, b"t,x\n0,1\n").unwrap();
//! atomic_file::write_with(&path, |w| {
//!     for j in 0..3 {
//!         writeln!(w, "{j},{}", j * j)?;
//!     }
//!     Ok(())
//! })
//! .unwrap();
//! assert_eq!(std::fs::read_to_string(&path).unwrap(), "0,0\n1,1\n2,4\n");
//! // Nothing else is left beside it.
//! assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
//! ```
#![deny(missing_docs)]

use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// What an atomic write can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An I/O error creating, writing, syncing or renaming the temporary file of `path` (or the
    /// writer's own error); `path` keeps its previous content, or stays absent.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file being written (its final name).
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

impl Error {
    /// The underlying I/O error.
    #[must_use]
    pub fn into_source(self) -> std::io::Error {
        match self {
            Self::Io { source, .. } => source,
        }
    }
}

/// This crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// Counter making each temporary name unique within the process (two threads writing the same
/// file never share a temporary file).
static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh temporary name for a write of `path`: `.<name>.tmp-<pid>-<n>` in the same directory.
#[must_use]
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.tmp-{}-{n}", std::process::id()))
}

/// Writes `path` atomically through `write`, which fills a buffered temporary file (see the
/// crate docs for the protocol).
///
/// # Errors
/// [`Error::Io`] naming `path`: the first I/O error, or `write`'s own.
pub fn write_with<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    let tmp = temp_path(path);
    let result = (|| {
        let mut w = BufWriter::new(File::create(&tmp)?);
        write(&mut w)?;
        let f = w
            .into_inner()
            .map_err(std::io::IntoInnerError::into_error)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if let Err(source) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::Io {
            path: path.to_path_buf(),
            source,
        });
    }
    // The rename itself on disk (best effort: not every platform opens directories).
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    if let Ok(d) = File::open(dir.unwrap_or_else(|| Path::new("."))) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically ([`write_with`]).
///
/// # Errors
/// [`Error::Io`] naming `path`.
pub fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_write_replaces_the_file_and_leaves_nothing_beside_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write(&path, b"first").unwrap();
        write(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        assert_eq!(names(dir.path()), ["a.json"]);
    }

    #[test]
    fn a_failing_writer_keeps_the_old_content_and_removes_its_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.csv");
        write(&path, b"old").unwrap();
        let e = write_with(&path, |w| {
            w.write_all(b"partial new content")?;
            Err(std::io::Error::other("the writer failed"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("a.csv") && e.to_string().contains("the writer failed"));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(names(dir.path()), ["a.csv"]);
        assert_eq!(e.into_source().to_string(), "the writer failed");
    }

    #[test]
    fn a_missing_directory_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no/such/dir/a.txt");
        let e = write(&path, b"x").unwrap_err();
        assert!(e.to_string().contains("a.txt"), "{e}");
        assert!(!path.exists());
    }

    #[test]
    fn temporary_names_are_hidden_unique_and_beside_the_file() {
        let p = Path::new("/some/dir/model.safetensors");
        let (a, b) = (temp_path(p), temp_path(p));
        assert_ne!(a, b);
        assert_eq!(a.parent(), p.parent());
        let name = a.file_name().unwrap().to_string_lossy().into_owned();
        let prefix = format!(".model.safetensors.tmp-{}-", std::process::id());
        assert!(name.starts_with(&prefix), "{name}");
    }
}
