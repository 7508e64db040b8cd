//! Atomic file writes in this crate's error type: `atomic_file` (the workspace's one
//! implementation: a temporary file in the same directory, synced, then a rename) with its I/O
//! errors as [`Error::Write`] naming the file.

use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::Path;

use crate::{Error, Result};

/// Writes `bytes` to `path` atomically ([`write_atomic_with`]).
///
/// # Errors
/// [`Error::Write`] naming `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes `path` atomically through `write`, which may stream (constant memory): a temporary
/// file `.<name>.tmp-<pid>-<n>` in the same directory, flushed and synced, then renamed over
/// `path`. On failure the temporary file is removed and `path` keeps its previous content (or
/// stays absent); a crash leaves `path` either as it was or complete.
///
/// # Errors
/// [`Error::Write`] naming `path` (an I/O error, or `write`'s own).
pub fn write_atomic_with<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    atomic_file::write_with(path, write).map_err(|e| Error::Write {
        file: path.to_path_buf(),
        source: e.into_source(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_leaves_no_temp_and_keeps_old_content_on_failure() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("k.json");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
        // A destination that is a directory: the rename fails, the temp file is removed.
        let sub = dir.path().join("sub.json");
        std::fs::create_dir(&sub).unwrap();
        std::fs::write(sub.join("keep"), b"x").unwrap();
        let e = write_atomic(&sub, b"data").unwrap_err();
        assert!(e.to_string().contains("sub.json"), "{e}");
        assert!(!e.is_caller_error(), "{e}");
        assert!(sub.join("keep").exists());
        let count = std::fs::read_dir(dir.path()).unwrap().count();
        assert_eq!(count, 2, "temp file left behind");
    }
}
