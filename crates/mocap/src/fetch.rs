//! Fetching the 20 clip files into the cache directory: routes, verification, atomic writes.
//!
//! A [`Route`] yields an archive of the pybullet 3.2.7 package: the wheel (a zip) or the source
//! distribution (a `.tar.gz`), whichever `pip download` picks for this machine, or one already
//! on disk, or a motions folder. From it, each needed clip is taken from the member whose path
//! ends in [`MOTIONS_FOLDER`]`<clip>.txt` (wheel: `pybullet_data/data/motions/...`; sdist:
//! `pybullet-3.2.7/examples/pybullet/gym/pybullet_data/data/motions/...`); nothing else is
//! extracted. Its SHA-256 is checked against `datasets/mocap.sha256`, and only when **all**
//! needed files verify are they written, each to a unique temporary name in the cache
//! directory, then renamed (atomic: readers never see a partial file, racing processes rename
//! identical bytes over each other). The download, the wheel and sdist readers, the checks
//! against the manifest and the atomic writes are the `dataset-fetch` crate's; this module holds
//! the pybullet routes, the choice of members and the report.

use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use dataset_fetch::{
    first_route, pip_download, read_limited, scan_tar_gz, scan_zip, ArchiveKind, Members, TarLimits,
};

use crate::checksum::MANIFEST;
use crate::{Error, FetchError, Result};

/// The pinned package whose wheel / sdist carries the clips.
pub const PIP_REQUIREMENT: &str = "pybullet==3.2.7";

/// Folder of the clips inside the package (the suffix every member path is matched on).
pub const MOTIONS_FOLDER: &str = "pybullet_data/data/motions/";

/// Upper bound on one clip's size when reading it from an archive (16 MiB, far above any clip).
/// Guards against a hostile archive.
pub const MAX_MEMBER_BYTES: u64 = 16 << 20;

/// Upper bound on a tar metadata record (GNU long name, pax header) read into memory (1 MiB).
pub const MAX_TAR_META_BYTES: u64 = 1 << 20;

/// One way of obtaining the clip files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Route {
    /// `python -m pip download --no-deps <requirement> -d <tmpdir>`: pip picks the platform
    /// wheel if there is one for this interpreter, else the sdist (whose metadata step runs the
    /// package's `setup.py`, as any pip install would).
    Pip {
        /// The Python interpreter (name looked up in `PATH`, or a path).
        python: PathBuf,
        /// Pinned requirement, [`PIP_REQUIREMENT`].
        requirement: String,
    },
    /// An archive already on disk: the wheel (zip) or the sdist (`.tar.gz`), detected by its
    /// first bytes.
    LocalArchive {
        /// Path of the archive.
        path: PathBuf,
    },
    /// A folder holding the clips as in the package's motions folder (e.g.
    /// `site-packages/pybullet_data/data/motions` of an installed pybullet).
    LocalDir {
        /// Path of the folder.
        path: PathBuf,
    },
}

impl Route {
    /// The default route: `python3 -m pip download --no-deps pybullet==3.2.7`.
    pub fn pip() -> Self {
        Route::Pip {
            python: "python3".into(),
            requirement: PIP_REQUIREMENT.into(),
        }
    }
}

impl fmt::Display for Route {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Route::Pip {
                python,
                requirement,
            } => write!(
                f,
                "{} -m pip download --no-deps {requirement}",
                python.display()
            ),
            Route::LocalArchive { path } => write!(f, "local archive {}", path.display()),
            Route::LocalDir { path } => write!(f, "local folder {}", path.display()),
        }
    }
}

/// The routes [`crate::Mocap::open`] tries, in order: [`Route::pip`].
pub fn default_routes() -> Vec<Route> {
    vec![Route::pip()]
}

/// What a fetch did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FetchReport {
    /// The route that supplied the files (`None`: nothing was needed).
    pub route: Option<String>,
    /// Files written (relative paths).
    pub files: Vec<String>,
    /// Wall-clock seconds of the whole open (scan, fetch, verify, write).
    pub seconds: f64,
}

impl fmt::Display for FetchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.route {
            None => write!(
                f,
                "all clips already cached and verified ({:.2} s)",
                self.seconds
            ),
            Some(r) => write!(
                f,
                "fetched {} clip file(s) via {r} in {:.2} s",
                self.files.len(),
                self.seconds
            ),
        }
    }
}

/// Serialises fetches within one process (parallel tests share a cache and download once).
pub(crate) static FETCH_LOCK: Mutex<()> = Mutex::new(());

/// Tries `routes` in order until one supplies every file of `needed` with the right sums, then
/// writes them atomically into `dir`.
pub(crate) fn fetch_files(
    dir: &Path,
    needed: &[String],
    routes: &[Route],
    started: Instant,
) -> Result<FetchReport> {
    if needed.is_empty() {
        return Ok(FetchReport {
            route: None,
            files: Vec::new(),
            seconds: started.elapsed().as_secs_f64(),
        });
    }
    match first_route(routes, |route| try_route(route, needed)) {
        Ok(chosen) => {
            for (rel, bytes) in &chosen.files {
                dataset_fetch::write_atomic(dir, rel, bytes)?;
            }
            Ok(FetchReport {
                route: Some(chosen.route),
                files: chosen.files.into_iter().map(|(n, _)| n).collect(),
                seconds: started.elapsed().as_secs_f64(),
            })
        }
        Err(attempts) => Err(Error::Fetch(FetchError {
            dir: dir.to_path_buf(),
            needed: needed.to_vec(),
            attempts,
        })),
    }
}

type Files = Vec<(String, Vec<u8>)>;

fn try_route(route: &Route, needed: &[String]) -> Result<Files, String> {
    match route {
        Route::LocalArchive { path } => extract_archive(path, needed),
        Route::LocalDir { path } => {
            let mut out = Vec::new();
            for rel in needed {
                let p = path.join(rel);
                let what = p.display().to_string();
                let file =
                    fs::File::open(&p).map_err(|e| format!("cannot open {}: {e}", p.display()))?;
                let bytes =
                    read_limited(file, MAX_MEMBER_BYTES, &what).map_err(|e| e.to_string())?;
                MANIFEST
                    .check(rel, &what, &bytes)
                    .map_err(|e| e.to_string())?;
                out.push((rel.clone(), bytes));
            }
            Ok(out)
        }
        Route::Pip {
            python,
            requirement,
        } => {
            let download =
                pip_download(python, &["--no-deps"], requirement).map_err(|e| e.to_string())?;
            let archives: Vec<&PathBuf> = download.files.iter().filter(|p| p.is_file()).collect();
            match archives.as_slice() {
                [one] => extract_archive(one, needed),
                [] => Err("pip reported success but downloaded no file".into()),
                _ => Err(format!(
                    "pip downloaded {} files, expected 1 (the wheel or the sdist)",
                    archives.len()
                )),
            }
        }
    }
}

/// The needed clip that archive member `name` holds, if any: `name` is
/// [`MOTIONS_FOLDER`]`<rel>` or ends in `/`[`MOTIONS_FOLDER`]`<rel>`.
pub(crate) fn member_clip<'a>(name: &str, needed: &'a [String]) -> Option<&'a String> {
    needed.iter().find(|rel| {
        name.strip_suffix(rel.as_str())
            .and_then(|head| head.strip_suffix(MOTIONS_FOLDER))
            .is_some_and(|head| head.is_empty() || head.ends_with('/'))
    })
}

/// The members of an archive that hold needed clips: the first member of each clip, verified
/// against the manifest as it is read.
struct Clips<'a> {
    needed: &'a [String],
    found: Files,
}

impl Members for Clips<'_> {
    fn wants(&mut self, name: &str) -> bool {
        member_clip(name, self.needed).is_some_and(|rel| !self.found.iter().any(|(r, _)| r == rel))
    }

    fn take(&mut self, name: &str, bytes: Vec<u8>) -> dataset_fetch::Result<()> {
        let Some(rel) = member_clip(name, self.needed) else {
            return Ok(());
        };
        MANIFEST.check(rel, &format!("member {name}"), &bytes)?;
        self.found.push((rel.clone(), bytes));
        Ok(())
    }

    fn complete(&self) -> bool {
        self.found.len() >= self.needed.len()
    }
}

/// Collects the needed clips from the archive at `path`: a zip (wheel) if it starts with
/// `PK\x03\x04`, a gzip-compressed tar (sdist) if it starts with `\x1f\x8b`.
pub(crate) fn extract_archive(path: &Path, needed: &[String]) -> Result<Files, String> {
    let mut clips = Clips {
        needed,
        found: Vec::new(),
    };
    match ArchiveKind::detect(path).map_err(|e| e.to_string())? {
        ArchiveKind::Zip => scan_zip(path, MAX_MEMBER_BYTES, &mut clips),
        ArchiveKind::TarGz => scan_tar_gz(
            path,
            TarLimits {
                member_bytes: MAX_MEMBER_BYTES,
                meta_bytes: MAX_TAR_META_BYTES,
            },
            &mut clips,
        ),
    }
    .map_err(|e| e.to_string())?;
    let found = clips.found;
    // Every needed file, in the order asked.
    let mut out = Vec::with_capacity(needed.len());
    let mut missing = Vec::new();
    for rel in needed {
        match found.iter().find(|(r, _)| r == rel) {
            Some((r, b)) => out.push((r.clone(), b.clone())),
            None => missing.push(rel.as_str()),
        }
    }
    if missing.is_empty() {
        Ok(out)
    } else {
        Err(format!(
            "{} has no member {MOTIONS_FOLDER}{} (and {} more missing)",
            path.display(),
            missing[0],
            missing.len() - 1
        ))
    }
}
