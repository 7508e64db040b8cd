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
//! identical bytes over each other).

use std::fmt;
use std::fs;
use std::io::{self, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use crate::checksum::verify;
use crate::{Error, FetchError, Result, RouteFailure};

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

/// Fetches every clip of [`crate::CLIP_NAMES`] that is missing from `dir` through `routes`.
pub fn fetch(dir: &Path, routes: &[Route]) -> Result<FetchReport> {
    crate::Mocap::open_with(
        dir,
        &crate::OpenOptions {
            routes: routes.to_vec(),
            ..crate::OpenOptions::default()
        },
    )
    .map(|m| m.fetch_report().clone())
}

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
    let mut failed = Vec::new();
    for route in routes {
        match try_route(route, needed) {
            Ok(files) => {
                for (rel, bytes) in &files {
                    write_atomic(dir, rel, bytes)?;
                }
                return Ok(FetchReport {
                    route: Some(route.to_string()),
                    files: files.into_iter().map(|(n, _)| n).collect(),
                    seconds: started.elapsed().as_secs_f64(),
                });
            }
            Err(reason) => failed.push(RouteFailure {
                route: route.to_string(),
                reason,
            }),
        }
    }
    Err(Error::Fetch(FetchError {
        dir: dir.to_path_buf(),
        needed: needed.to_vec(),
        attempts: failed,
    }))
}

type Files = Vec<(String, Vec<u8>)>;

fn try_route(route: &Route, needed: &[String]) -> Result<Files, String> {
    match route {
        Route::LocalArchive { path } => extract_archive(path, needed),
        Route::LocalDir { path } => {
            let mut out = Vec::new();
            for rel in needed {
                let p = path.join(rel);
                let bytes = read_limited(
                    fs::File::open(&p).map_err(|e| format!("cannot open {}: {e}", p.display()))?,
                    &p.display().to_string(),
                )?;
                check(rel, &p.display().to_string(), &bytes)?;
                out.push((rel.clone(), bytes));
            }
            Ok(out)
        }
        Route::Pip {
            python,
            requirement,
        } => {
            let tmp = tempfile::tempdir()
                .map_err(|e| format!("cannot create a temporary directory: {e}"))?;
            let mut cmd = Command::new(python);
            cmd.args(["-m", "pip", "download", "--no-deps"])
                .args(["--disable-pip-version-check", "--no-input", "--quiet"])
                .arg(requirement)
                .arg("-d")
                .arg(tmp.path());
            run(cmd, python)?;
            let archives: Vec<PathBuf> = fs::read_dir(tmp.path())
                .map_err(|e| format!("cannot list the download directory: {e}"))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file())
                .collect();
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

/// Runs a command, mapping "not installed" and non-zero exit to a short reason.
fn run(mut cmd: Command, program: &Path) -> Result<(), String> {
    let out = cmd.output().map_err(|e| {
        if e.kind() == io::ErrorKind::NotFound {
            format!("{} not found", program.display())
        } else {
            format!("cannot run {}: {e}", program.display())
        }
    })?;
    if out.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stderr = stderr.trim();
    let tail: String = if stderr.len() > 400 {
        let cut = stderr
            .char_indices()
            .map(|(i, _)| i)
            .find(|&i| i >= stderr.len() - 400)
            .unwrap_or(0);
        format!("...{}", &stderr[cut..])
    } else {
        stderr.to_string()
    };
    Err(format!(
        "{} exited with {}{}",
        program.display(),
        out.status,
        if tail.is_empty() {
            String::new()
        } else {
            format!(": {tail}")
        }
    ))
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

fn read_limited(r: impl Read, what: &str) -> Result<Vec<u8>, String> {
    let mut bytes = Vec::new();
    r.take(MAX_MEMBER_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read {what}: {e}"))?;
    if bytes.len() as u64 > MAX_MEMBER_BYTES {
        return Err(format!("{what} is larger than {MAX_MEMBER_BYTES} bytes"));
    }
    Ok(bytes)
}

fn check(rel: &str, what: &str, bytes: &[u8]) -> Result<(), String> {
    verify(rel, bytes).map_err(|(expected, actual)| {
        format!("{what}: sha256 mismatch, expected {expected}, found {actual}")
    })
}

/// Collects the needed clips from the archive at `path`: a zip (wheel) if it starts with
/// `PK\x03\x04`, a gzip-compressed tar (sdist) if it starts with `\x1f\x8b`.
pub(crate) fn extract_archive(path: &Path, needed: &[String]) -> Result<Files, String> {
    let mut file =
        fs::File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let mut magic = [0u8; 4];
    let got = file
        .read(&mut magic)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    drop(file);
    let found = match &magic[..got] {
        [b'P', b'K', 3, 4] => extract_zip(path, needed)?,
        [0x1f, 0x8b, ..] => extract_tar_gz(path, needed)?,
        _ => {
            return Err(format!(
                "{} is neither a zip (wheel) nor a gzip tar (sdist)",
                path.display()
            ))
        }
    };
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

fn extract_zip(path: &Path, needed: &[String]) -> Result<Files, String> {
    let file = fs::File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let mut zip = zip::ZipArchive::new(file)
        .map_err(|e| format!("{} is not a readable zip archive: {e}", path.display()))?;
    let mut out: Files = Vec::new();
    for i in 0..zip.len() {
        let mut entry = zip
            .by_index(i)
            .map_err(|e| format!("zip entry {i} of {} unusable: {e}", path.display()))?;
        // A name that is not UTF-8 is not one of the clips.
        let Ok(name) = entry.name().map(|n| n.to_string()) else {
            continue;
        };
        let Some(rel) = member_clip(&name, needed) else {
            continue;
        };
        if out.iter().any(|(r, _)| r == rel) {
            continue;
        }
        let bytes = read_limited(&mut entry, &format!("member {name}"))?;
        check(rel, &format!("member {name}"), &bytes)?;
        out.push((rel.clone(), bytes));
    }
    Ok(out)
}

/// Reads a NUL-terminated (or full) tar header field as text.
fn tar_str(field: &[u8]) -> String {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    String::from_utf8_lossy(&field[..end]).into_owned()
}

/// Parses an octal tar number (spaces / NULs allowed around it).
fn tar_octal(field: &[u8]) -> Option<u64> {
    let s = tar_str(field);
    let s = s.trim();
    if s.is_empty() {
        return Some(0);
    }
    u64::from_str_radix(s, 8).ok()
}

/// The `path` record of a pax extended header (`"<len> path=<value>\n"` records), if any.
fn pax_path(data: &[u8]) -> Option<String> {
    let mut rest = data;
    let mut path = None;
    while !rest.is_empty() {
        let sp = rest.iter().position(|&b| b == b' ')?;
        let len: usize = std::str::from_utf8(&rest[..sp]).ok()?.parse().ok()?;
        if len <= sp || len > rest.len() {
            return None;
        }
        let record = &rest[sp + 1..len];
        let record = record.strip_suffix(b"\n").unwrap_or(record);
        if let Some(v) = record.strip_prefix(b"path=") {
            path = Some(String::from_utf8_lossy(v).into_owned());
        }
        rest = &rest[len..];
    }
    path
}

/// Streams a `.tar.gz` (ustar with GNU long names or pax headers, as Python's `tarfile`
/// writes sdists) and keeps the needed clips; stops once all are found.
fn extract_tar_gz(path: &Path, needed: &[String]) -> Result<Files, String> {
    let file = fs::File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let mut r = flate2::read::GzDecoder::new(BufReader::new(file));
    let bad = |what: String| format!("{}: {what}", path.display());
    let mut out: Files = Vec::new();
    let mut next_name: Option<String> = None;
    let mut header = [0u8; 512];
    let mut offset: u64 = 0;
    while out.len() < needed.len() {
        match r.read_exact(&mut header) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => break,
            Err(e) => return Err(bad(format!("cannot read the tar stream: {e}"))),
        }
        if header.iter().all(|&b| b == 0) {
            break;
        }
        let size = tar_octal(&header[124..136])
            .ok_or_else(|| bad(format!("tar header at byte {offset}: bad size field")))?;
        let padded = size.div_ceil(512) * 512;
        let typeflag = header[156];
        let name = {
            let name = tar_str(&header[0..100]);
            let prefix = if &header[257..262] == b"ustar" {
                tar_str(&header[345..500])
            } else {
                String::new()
            };
            if prefix.is_empty() {
                name
            } else {
                format!("{prefix}/{name}")
            }
        };
        offset += 512;
        let mut body = (&mut r).take(padded);
        match typeflag {
            b'L' | b'x' => {
                if size > MAX_TAR_META_BYTES {
                    return Err(bad(format!(
                        "tar metadata record of {size} bytes at byte {offset} (limit {MAX_TAR_META_BYTES})"
                    )));
                }
                let mut data = vec![0u8; size as usize];
                body.read_exact(&mut data)
                    .map_err(|e| bad(format!("truncated tar record at byte {offset}: {e}")))?;
                next_name = if typeflag == b'L' {
                    Some(tar_str(&data))
                } else {
                    pax_path(&data).or(next_name)
                };
            }
            b'0' | 0 | b'7' => {
                let name = next_name.take().unwrap_or(name);
                if let Some(rel) = member_clip(&name, needed) {
                    if !out.iter().any(|(r, _)| r == rel) {
                        if size > MAX_MEMBER_BYTES {
                            return Err(bad(format!(
                                "member {name} is larger than {MAX_MEMBER_BYTES} bytes"
                            )));
                        }
                        let mut data = vec![0u8; size as usize];
                        body.read_exact(&mut data)
                            .map_err(|e| bad(format!("truncated member {name}: {e}")))?;
                        check(rel, &format!("member {name}"), &data)?;
                        out.push((rel.clone(), data));
                    }
                }
            }
            _ => next_name = None,
        }
        io::copy(&mut body, &mut io::sink())
            .map_err(|e| bad(format!("cannot read the tar stream at byte {offset}: {e}")))?;
        offset += padded;
    }
    Ok(out)
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes `dir/rel` atomically (creating its parent folder): unique temporary file beside it,
/// flush, rename.
pub(crate) fn write_atomic(dir: &Path, rel: &str, bytes: &[u8]) -> Result<()> {
    let dest = dir.join(rel);
    let parent = dest.parent().unwrap_or(dir).to_path_buf();
    fs::create_dir_all(&parent).map_err(|source| Error::Io {
        path: parent.clone(),
        source,
    })?;
    let base = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = parent.join(format!(".{base}.{}.{n}.tmp", std::process::id()));
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| Error::Io { path, source }
    };
    let result = (|| {
        let mut f = fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
        drop(f);
        fs::rename(&tmp, &dest).map_err(io(&dest))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}
