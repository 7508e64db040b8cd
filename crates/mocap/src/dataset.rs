//! The cached dataset: [`Mocap`] opens a directory, fetches what is missing, verifies sums.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use crate::checksum::verify;
use crate::clip::{parse_clip, Clip, ParseOptions};
use crate::fetch::{default_routes, fetch_files, FetchReport, Route};
use crate::{clip_file, is_clip_name, Error, Result, CLIP_NAMES, WALKING_CLIPS};

/// Environment variable naming the cache directory of the clips (first choice of
/// [`default_dir`]).
pub const MOCAP_DIR_ENV: &str = "KDMP_MOCAP_DIR";

/// The shared data directory variable (also LASA's); [`default_dir`] uses its `mocap/`
/// subfolder when [`MOCAP_DIR_ENV`] is not set.
pub const DATA_DIR_ENV: &str = "KDMP_DATA_DIR";

/// Serialises fetches within one process (parallel tests share a cache and download once).
static FETCH_LOCK: Mutex<()> = Mutex::new(());

/// The default cache directory: `$KDMP_MOCAP_DIR` if set and non-empty, else
/// `$KDMP_DATA_DIR/mocap` if that is set and non-empty, else `<workspace>/datasets/mocap`
/// (resolved at compile time from this crate's location).
pub fn default_dir() -> PathBuf {
    let var = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
    if let Some(d) = var(MOCAP_DIR_ENV) {
        return PathBuf::from(d);
    }
    if let Some(d) = var(DATA_DIR_ENV) {
        return PathBuf::from(d).join("mocap");
    }
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    // crates/mocap -> workspace root.
    let root = manifest.ancestors().nth(2).unwrap_or(manifest);
    root.join("datasets").join("mocap")
}

/// What [`Mocap::open_with`] does with a cached file whose SHA-256 is wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OnCorrupt {
    /// Fail with [`Error::ChecksumMismatch`] naming the file and both sums (the default: it may
    /// be a file placed by hand, so it is not deleted silently).
    #[default]
    Error,
    /// Fetch it again through the routes (overwriting it).
    Refetch,
}

/// Options of [`Mocap::open_with`].
#[derive(Debug, Clone, PartialEq)]
pub struct OpenOptions {
    /// Routes tried in order for missing files; empty = never fetch. Default:
    /// [`default_routes`].
    pub routes: Vec<Route>,
    /// Policy for files with a wrong sum. Default: [`OnCorrupt::Error`].
    pub on_corrupt: OnCorrupt,
    /// How clips are parsed (quaternion norm tolerance). Default: [`ParseOptions::default`].
    pub parse: ParseOptions,
}

impl Default for OpenOptions {
    fn default() -> Self {
        Self {
            routes: default_routes(),
            on_corrupt: OnCorrupt::Error,
            parse: ParseOptions::default(),
        }
    }
}

/// An opened, verified cache directory holding the 20 clips.
#[derive(Debug, Clone)]
pub struct Mocap {
    dir: PathBuf,
    report: FetchReport,
    parse: ParseOptions,
}

enum Scan {
    Missing,
    Corrupt { expected: String, actual: String },
    Ok,
}

fn scan(dir: &Path, rel: &str) -> Result<Scan> {
    let path = dir.join(rel);
    match fs::read(&path) {
        Ok(bytes) => Ok(match verify(rel, &bytes) {
            Ok(()) => Scan::Ok,
            Err((expected, actual)) => Scan::Corrupt { expected, actual },
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Scan::Missing),
        Err(source) => Err(Error::Io { path, source }),
    }
}

impl Mocap {
    /// Opens `dir` with the default options: creates it if needed, fetches missing files
    /// through [`default_routes`], verifies every file's SHA-256 (no network if all 20 are
    /// present and verify) and fails on a file with a wrong sum.
    pub fn open(dir: impl AsRef<Path>) -> Result<Mocap> {
        Self::open_with(dir, &OpenOptions::default())
    }

    /// Opens [`default_dir`].
    pub fn open_default() -> Result<Mocap> {
        Self::open(default_dir())
    }

    /// Opens `dir` with explicit routes, corrupt-file policy and parse options.
    pub fn open_with(dir: impl AsRef<Path>, options: &OpenOptions) -> Result<Mocap> {
        let dir = dir.as_ref().to_path_buf();
        let start = Instant::now();
        fs::create_dir_all(&dir).map_err(|source| Error::Io {
            path: dir.clone(),
            source,
        })?;
        let mut needed = Vec::new();
        for name in CLIP_NAMES {
            let rel = clip_file(name);
            match scan(&dir, &rel)? {
                Scan::Ok => {}
                Scan::Missing => needed.push(rel),
                Scan::Corrupt { expected, actual } => match options.on_corrupt {
                    OnCorrupt::Error => {
                        return Err(Error::ChecksumMismatch {
                            path: dir.join(&rel),
                            expected,
                            actual,
                        })
                    }
                    OnCorrupt::Refetch => needed.push(rel),
                },
            }
        }
        let _guard = if needed.is_empty() {
            None
        } else {
            let guard = FETCH_LOCK.lock().unwrap_or_else(|p| p.into_inner());
            // Another thread may have fetched while we waited.
            let mut still = Vec::new();
            for rel in needed {
                if !matches!(scan(&dir, &rel)?, Scan::Ok) {
                    still.push(rel);
                }
            }
            needed = still;
            Some(guard)
        };
        let report = fetch_files(&dir, &needed, &options.routes, start)?;
        Ok(Mocap {
            dir,
            report,
            parse: options.parse,
        })
    }

    /// The cache directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// What opening did (route used, files written, seconds), printable with `Display`.
    pub fn fetch_report(&self) -> &FetchReport {
        &self.report
    }

    /// Reads clip `name` (one of [`CLIP_NAMES`]), re-verifying its SHA-256.
    pub fn clip(&self, name: &str) -> Result<Clip> {
        if !is_clip_name(name) {
            return Err(Error::UnknownClip {
                name: name.to_string(),
            });
        }
        let rel = clip_file(name);
        let path = self.dir.join(&rel);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(Error::MissingFile { path })
            }
            Err(source) => return Err(Error::Io { path, source }),
        };
        if let Err((expected, actual)) = verify(&rel, &bytes) {
            return Err(Error::ChecksumMismatch {
                path,
                expected,
                actual,
            });
        }
        let mut clip = parse_clip(&bytes, &path.display().to_string(), &self.parse)?;
        clip.name = name.to_string();
        Ok(clip)
    }

    /// All 20 clips, in [`CLIP_NAMES`] order.
    pub fn clips(&self) -> Result<Vec<Clip>> {
        CLIP_NAMES.iter().map(|n| self.clip(n)).collect()
    }

    /// The 6 walking cycles of [`WALKING_CLIPS`].
    pub fn walking(&self) -> Result<Vec<Clip>> {
        WALKING_CLIPS.iter().map(|n| self.clip(n)).collect()
    }
}
