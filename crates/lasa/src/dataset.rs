//! The cached dataset: [`Lasa`] opens a directory, fetches what is missing, verifies sums.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use dataset_fetch::needed_files;

use crate::checksum::{verify, MANIFEST};
use crate::fetch::{default_routes, fetch_files, FetchReport, Route, FETCH_LOCK};
use crate::{is_shape_name, parse_mat, single_stroke_names, Error, Result, Shape, SHAPE_NAMES};

/// Environment variable naming the cache directory (used by [`Lasa::open_default`]).
pub const DATA_DIR_ENV: &str = "KDMP_DATA_DIR";

/// The default cache directory: `$KDMP_DATA_DIR` if set and non-empty, else
/// `<workspace>/datasets/lasa` (resolved at compile time from the workspace's location).
pub fn default_dir() -> PathBuf {
    dataset_fetch::env_dir(DATA_DIR_ENV)
        .unwrap_or_else(|| dataset_fetch::workspace_datasets_dir("lasa"))
}

/// What [`Lasa::open_with`] does with a cached file whose SHA-256 is wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OnCorrupt {
    /// Fail with [`Error::ChecksumMismatch`] naming the file and both sums (the default: a
    /// wrong file can only come from outside, since fetches write atomically, and it may be a
    /// file the user placed by hand, so it is not deleted silently).
    #[default]
    Error,
    /// Delete the file and fetch it again through the routes.
    Refetch,
}

/// Options of [`Lasa::open_with`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OpenOptions {
    /// Routes tried in order for missing files; empty = never fetch (missing files are an
    /// error). Default: [`default_routes`].
    pub routes: Vec<Route>,
    /// Policy for files with a wrong sum. Default: [`OnCorrupt::Error`].
    pub on_corrupt: OnCorrupt,
}

impl Default for OpenOptions {
    fn default() -> Self {
        Self {
            routes: default_routes(),
            on_corrupt: OnCorrupt::Error,
        }
    }
}

/// An opened, verified cache directory holding the 30 LASA files.
#[derive(Debug, Clone)]
pub struct Lasa {
    dir: PathBuf,
    report: FetchReport,
}

impl Lasa {
    /// Opens `dir` with the default options: creates it if needed, fetches missing files
    /// through [`default_routes`], verifies every file's SHA-256 (no network if all 30 are
    /// present and verify) and fails on a file with a wrong sum ([`OnCorrupt::Error`]).
    pub fn open(dir: impl AsRef<Path>) -> Result<Lasa> {
        Self::open_with(dir, &OpenOptions::default())
    }

    /// Opens [`default_dir`] (`$KDMP_DATA_DIR`, else `<workspace>/datasets/lasa`).
    pub fn open_default() -> Result<Lasa> {
        Self::open(default_dir())
    }

    /// Opens `dir` with explicit routes and corrupt-file policy.
    pub fn open_with(dir: impl AsRef<Path>, options: &OpenOptions) -> Result<Lasa> {
        let dir = dir.as_ref().to_path_buf();
        let start = Instant::now();
        let files = SHAPE_NAMES.iter().map(|name| format!("{name}.mat"));
        let refetch = options.on_corrupt == OnCorrupt::Refetch;
        // The guard is held until the fetch is done, so that threads of one process fetch once.
        let (needed, _guard) = needed_files(&dir, files, &MANIFEST, refetch, &FETCH_LOCK)?;
        let report = fetch_files(&dir, &needed, &options.routes, start)?;
        Ok(Lasa { dir, report })
    }

    /// The cache directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// What opening did (route used, files written, seconds), printable with `Display`.
    pub fn fetch_report(&self) -> &FetchReport {
        &self.report
    }

    /// Reads shape `name` (one of [`SHAPE_NAMES`]), re-verifying its SHA-256.
    pub fn shape(&self, name: &str) -> Result<Shape> {
        if !is_shape_name(name) {
            return Err(Error::UnknownShape {
                name: name.to_string(),
            });
        }
        let file = format!("{name}.mat");
        let path = self.dir.join(&file);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(Error::MissingFile { path })
            }
            Err(source) => return Err(Error::Io { path, source }),
        };
        if let Err((expected, actual)) = verify(&file, &bytes) {
            return Err(Error::ChecksumMismatch {
                path,
                expected,
                actual,
            });
        }
        let mut shape = parse_mat(&bytes, &path.display().to_string())?;
        shape.name = name.to_string();
        Ok(shape)
    }

    /// The 26 single-stroke shapes, in file-name order.
    pub fn single_stroke(&self) -> Result<Vec<Shape>> {
        single_stroke_names()
            .into_iter()
            .map(|n| self.shape(n))
            .collect()
    }

    /// All 30 shapes, in file-name order.
    pub fn all(&self) -> Result<Vec<Shape>> {
        SHAPE_NAMES.iter().map(|n| self.shape(n)).collect()
    }
}
