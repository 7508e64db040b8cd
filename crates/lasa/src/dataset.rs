//! The cached dataset: [`Lasa`] opens a directory, fetches what is missing, verifies sums.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use crate::checksum::verify;
use crate::fetch::{default_routes, fetch_files, FetchReport, Route};
use crate::{is_shape_name, parse_mat, single_stroke_names, Error, Result, Shape, SHAPE_NAMES};

/// Environment variable naming the cache directory (used by [`Lasa::open_default`]).
pub const DATA_DIR_ENV: &str = "KDMP_DATA_DIR";

/// Serialises fetches within one process (parallel tests share a cache and download once).
static FETCH_LOCK: Mutex<()> = Mutex::new(());

/// The default cache directory: `$KDMP_DATA_DIR` if set and non-empty, else
/// `<workspace>/datasets/lasa` (resolved at compile time from this crate's location).
pub fn default_dir() -> PathBuf {
    match std::env::var_os(DATA_DIR_ENV) {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ => {
            let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
            // crates/lasa -> workspace root.
            let root = manifest.ancestors().nth(2).unwrap_or(manifest);
            root.join("datasets").join("lasa")
        }
    }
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

enum Scan {
    Missing,
    Corrupt { expected: String, actual: String },
    Ok,
}

fn scan(dir: &Path, file: &str) -> Result<Scan> {
    let path = dir.join(file);
    match fs::read(&path) {
        Ok(bytes) => Ok(match verify(file, &bytes) {
            Ok(()) => Scan::Ok,
            Err((expected, actual)) => Scan::Corrupt { expected, actual },
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Scan::Missing),
        Err(source) => Err(Error::Io { path, source }),
    }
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
        fs::create_dir_all(&dir).map_err(|source| Error::Io {
            path: dir.clone(),
            source,
        })?;
        let mut needed = Vec::new();
        for name in SHAPE_NAMES {
            let file = format!("{name}.mat");
            match scan(&dir, &file)? {
                Scan::Ok => {}
                Scan::Missing => needed.push(file),
                Scan::Corrupt { expected, actual } => match options.on_corrupt {
                    OnCorrupt::Error => {
                        return Err(Error::ChecksumMismatch {
                            path: dir.join(&file),
                            expected,
                            actual,
                        })
                    }
                    OnCorrupt::Refetch => needed.push(file),
                },
            }
        }
        // Held until the fetch is done, so that threads of one process fetch once.
        let _guard = if needed.is_empty() {
            None
        } else {
            let guard = FETCH_LOCK.lock().unwrap_or_else(|p| p.into_inner());
            // Another thread may have fetched while we waited.
            let mut still = Vec::new();
            for file in needed {
                if !matches!(scan(&dir, &file)?, Scan::Ok) {
                    still.push(file);
                }
            }
            needed = still;
            Some(guard)
        };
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
