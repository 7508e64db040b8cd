//! The cache directory: where it is, what it lacks, which route fills it, and atomic writes.

use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use crate::{CacheError, Manifest};

/// The directory named by environment variable `var`, if it is set and non-empty.
pub fn env_dir(var: &str) -> Option<PathBuf> {
    std::env::var_os(var)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
}

/// `<workspace>/datasets/<name>`: the workspace root is resolved at compile time from this
/// crate's location (`crates/dataset-fetch`).
pub fn workspace_datasets_dir(name: &str) -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    // crates/dataset-fetch -> workspace root.
    let root = manifest.ancestors().nth(2).unwrap_or(manifest);
    root.join("datasets").join(name)
}

/// What a cached file holds.
enum Scan {
    Missing,
    Corrupt { expected: String, actual: String },
    Ok,
}

fn scan(dir: &Path, rel: &str, manifest: &Manifest) -> Result<Scan, CacheError> {
    let path = dir.join(rel);
    match fs::read(&path) {
        Ok(bytes) => Ok(match manifest.verify(rel, &bytes) {
            Ok(()) => Scan::Ok,
            Err((expected, actual)) => Scan::Corrupt { expected, actual },
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Scan::Missing),
        Err(source) => Err(CacheError::Io { path, source }),
    }
}

/// The files of `files` (paths relative to `dir`) that `dir` (created if needed) lacks, in the
/// order given, with the guard of `lock` held when any are (so that the threads of one process
/// fetch once: the list is re-scanned after the lock is taken, as another thread may have
/// fetched while this one waited).
///
/// A file whose sum disagrees with `manifest` is [`CacheError::Corrupt`] unless
/// `refetch_corrupt`, which counts it as lacking; an unreadable file or directory is
/// [`CacheError::Io`].
pub fn needed_files(
    dir: &Path,
    files: impl IntoIterator<Item = String>,
    manifest: &Manifest,
    refetch_corrupt: bool,
    lock: &'static Mutex<()>,
) -> Result<(Vec<String>, Option<MutexGuard<'static, ()>>), CacheError> {
    fs::create_dir_all(dir).map_err(|source| CacheError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut needed = Vec::new();
    for rel in files {
        match scan(dir, &rel, manifest)? {
            Scan::Ok => {}
            Scan::Missing => needed.push(rel),
            Scan::Corrupt { expected, actual } => {
                if refetch_corrupt {
                    needed.push(rel);
                } else {
                    return Err(CacheError::Corrupt {
                        path: dir.join(&rel),
                        expected,
                        actual,
                    });
                }
            }
        }
    }
    if needed.is_empty() {
        return Ok((needed, None));
    }
    let guard = lock.lock().unwrap_or_else(|p| p.into_inner());
    let mut still = Vec::new();
    for rel in needed {
        if !matches!(scan(dir, &rel, manifest)?, Scan::Ok) {
            still.push(rel);
        }
    }
    Ok((still, Some(guard)))
}

/// One failed fetch route.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RouteFailure {
    /// Human-readable description of the route (what was run or read).
    pub route: String,
    /// Why it failed.
    pub reason: String,
}

/// The route that supplied the files ([`first_route`]).
#[derive(Debug)]
pub struct Chosen<T> {
    /// Its `Display` text.
    pub route: String,
    /// What it supplied.
    pub files: T,
    /// The routes that failed before it.
    pub failed: Vec<RouteFailure>,
}

/// Tries `routes` in order with `attempt` until one succeeds; `Err` lists every route (its
/// `Display` text) with its failure (the error's `Display` text).
pub fn first_route<R: fmt::Display, T, E: fmt::Display>(
    routes: &[R],
    mut attempt: impl FnMut(&R) -> Result<T, E>,
) -> Result<Chosen<T>, Vec<RouteFailure>> {
    let mut failed = Vec::new();
    for route in routes {
        match attempt(route) {
            Ok(files) => {
                return Ok(Chosen {
                    route: route.to_string(),
                    files,
                    failed,
                })
            }
            Err(e) => failed.push(RouteFailure {
                route: route.to_string(),
                reason: e.to_string(),
            }),
        }
    }
    Err(failed)
}

/// Writes `dir/rel` atomically, creating its parent folder (`atomic_file::write`: a unique
/// hidden temporary file beside it, synced, then renamed over `dir/rel`; the temporary file is
/// removed if any step fails). [`CacheError::Io`] names the path concerned.
pub fn write_atomic(dir: &Path, rel: &str, bytes: &[u8]) -> Result<(), CacheError> {
    let dest = dir.join(rel);
    let parent = dest.parent().unwrap_or(dir).to_path_buf();
    fs::create_dir_all(&parent).map_err(|source| CacheError::Io {
        path: parent.clone(),
        source,
    })?;
    atomic_file::write(&dest, bytes).map_err(|e| CacheError::Io {
        path: dest.clone(),
        source: e.into_source(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{sha256_hex, Error};

    static LOCK: Mutex<()> = Mutex::new(());

    #[test]
    fn needed_files_finds_missing_and_corrupt_files() {
        let dir = tempfile::tempdir().unwrap();
        let text: &'static str = Box::leak(
            format!(
                "{}  a.txt\n{}  sub/b.txt\n",
                sha256_hex(b"a"),
                sha256_hex(b"b")
            )
            .into_boxed_str(),
        );
        let m = Manifest::new(text, "test.sha256");
        let files = || ["a.txt".to_string(), "sub/b.txt".to_string()];
        let (needed, guard) = needed_files(dir.path(), files(), &m, false, &LOCK).unwrap();
        assert_eq!(needed, files());
        drop(guard);
        write_atomic(dir.path(), "a.txt", b"a").unwrap();
        write_atomic(dir.path(), "sub/b.txt", b"wrong").unwrap();
        let e = needed_files(dir.path(), files(), &m, false, &LOCK).unwrap_err();
        assert!(matches!(e, CacheError::Corrupt { ref path, .. } if path.ends_with("sub/b.txt")));
        let (needed, guard) = needed_files(dir.path(), files(), &m, true, &LOCK).unwrap();
        assert_eq!(
            (needed, guard.is_some()),
            (vec!["sub/b.txt".to_string()], true)
        );
        drop(guard);
        write_atomic(dir.path(), "sub/b.txt", b"b").unwrap();
        let (needed, guard) = needed_files(dir.path(), files(), &m, false, &LOCK).unwrap();
        assert!(needed.is_empty() && guard.is_none());
        // No temporary file is left behind.
        let names: Vec<_> = fs::read_dir(dir.path().join("sub")).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn first_route_collects_the_failures_before_the_one_that_works() {
        let routes = ["one", "two", "three"];
        let chosen = first_route(&routes, |r| {
            if *r == "three" {
                Ok(7)
            } else {
                Err(Error::TempDir(std::io::Error::other(format!("{r} failed"))))
            }
        })
        .unwrap();
        assert_eq!((chosen.route.as_str(), chosen.files), ("three", 7));
        assert_eq!(chosen.failed.len(), 2);
        assert_eq!(
            chosen.failed[1].reason,
            "cannot create a temporary directory: two failed"
        );
        let all = first_route(&routes[..1], |_| -> crate::Result<()> {
            Err(Error::UnknownArchive { path: "x".into() })
        })
        .unwrap_err();
        assert_eq!(all[0].route, "one");
    }

    #[test]
    fn env_dir_ignores_empty_values() {
        assert_eq!(env_dir("KDMP_DATASET_FETCH_TEST_SURELY_UNSET"), None);
        assert!(workspace_datasets_dir("lasa").ends_with("datasets/lasa"));
    }
}
