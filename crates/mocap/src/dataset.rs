//! The cached dataset: [`Mocap`] opens a directory, fetches what is missing, verifies sums.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use dataset_fetch::needed_files;

use crate::checksum::{verify, MANIFEST};
use crate::clip::{parse_clip, Clip, ParseOptions};
use crate::fetch::{default_routes, fetch_files, FetchReport, Route, FETCH_LOCK};
use crate::{clip_file, is_clip_name, Error, Result, CLIP_NAMES, WALKING_CLIPS};

/// Environment variable naming the cache directory of the clips (first choice of
/// [`default_dir`]).
pub const MOCAP_DIR_ENV: &str = "KDMP_MOCAP_DIR";

/// The shared data directory variable (also LASA's); [`default_dir`] uses its `mocap/`
/// subfolder when [`MOCAP_DIR_ENV`] is not set.
pub const DATA_DIR_ENV: &str = "KDMP_DATA_DIR";

/// The default cache directory: `$KDMP_MOCAP_DIR` if set and non-empty, else
/// `$KDMP_DATA_DIR/mocap` if that is set and non-empty, else `<workspace>/datasets/mocap`
/// (resolved at compile time from the workspace's location).
pub fn default_dir() -> PathBuf {
    dataset_fetch::env_dir(MOCAP_DIR_ENV)
        .or_else(|| dataset_fetch::env_dir(DATA_DIR_ENV).map(|d| d.join("mocap")))
        .unwrap_or_else(|| dataset_fetch::workspace_datasets_dir("mocap"))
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

/// Fetches every clip of [`crate::CLIP_NAMES`] that is missing from `dir` through `routes`.
pub fn fetch(dir: &Path, routes: &[Route]) -> Result<FetchReport> {
    Mocap::open_with(
        dir,
        &OpenOptions {
            routes: routes.to_vec(),
            ..OpenOptions::default()
        },
    )
    .map(|m| m.fetch_report().clone())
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
        let files = CLIP_NAMES.iter().map(|name| clip_file(name));
        let refetch = options.on_corrupt == OnCorrupt::Refetch;
        // The guard is held until the fetch is done, so that threads of one process fetch once.
        let (needed, _guard) = needed_files(&dir, files, &MANIFEST, refetch, &FETCH_LOCK)?;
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
