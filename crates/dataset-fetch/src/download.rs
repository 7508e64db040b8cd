//! Downloads by subprocess: `python -m pip download` and `curl`, into a temporary directory.
//!
//! No HTTP client is linked: a route runs a program the machine already has, and its failure
//! ("not found", or the exit status with the tail of its standard error) becomes one line.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::process::Command;

use tempfile::TempDir;

use crate::{Error, Result};

/// How much of a failed program's trimmed standard error [`run`] keeps: its last 400 bytes
/// (moved forward to a character boundary), enough for pip's or curl's final complaint.
pub const STDERR_TAIL_BYTES: usize = 400;

/// The files a download left in its temporary directory, which lives as long as this value.
#[derive(Debug)]
pub struct Download {
    dir: TempDir,
    /// The entries of the directory, in `read_dir` order.
    pub files: Vec<PathBuf>,
}

impl Download {
    /// The temporary directory.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }
}

/// A new temporary directory ([`Error::TempDir`] if it cannot be made).
fn temp_dir() -> Result<TempDir> {
    tempfile::tempdir().map_err(Error::TempDir)
}

/// Runs `cmd` (whose program is `program`) to completion: [`Error::ProgramNotFound`] if it is
/// not installed, [`Error::CannotRun`] if it cannot start, [`Error::Exited`] (with the last
/// [`STDERR_TAIL_BYTES`] of its standard error) if it fails.
pub fn run(mut cmd: Command, program: &Path) -> Result<()> {
    let out = cmd.output().map_err(|source| {
        if source.kind() == io::ErrorKind::NotFound {
            Error::ProgramNotFound {
                program: program.to_path_buf(),
            }
        } else {
            Error::CannotRun {
                program: program.to_path_buf(),
                source,
            }
        }
    })?;
    if out.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stderr = stderr.trim();
    let stderr_tail: String = if stderr.len() > STDERR_TAIL_BYTES {
        let cut = stderr
            .char_indices()
            .map(|(i, _)| i)
            .find(|&i| i >= stderr.len() - STDERR_TAIL_BYTES)
            .unwrap_or(0);
        format!("...{}", &stderr[cut..])
    } else {
        stderr.to_string()
    };
    Err(Error::Exited {
        program: program.to_path_buf(),
        status: out.status,
        stderr_tail,
    })
}

/// `python -m pip download <flags> --disable-pip-version-check --no-input --quiet <requirement>
/// -d <tmpdir>`; returns every entry pip left in the temporary directory (the caller picks the
/// wheel or sdist it expects).
pub fn pip_download(python: &Path, flags: &[&str], requirement: &str) -> Result<Download> {
    let dir = temp_dir()?;
    let mut cmd = Command::new(python);
    cmd.args(["-m", "pip", "download"])
        .args(flags)
        .args(["--disable-pip-version-check", "--no-input", "--quiet"])
        .arg(requirement)
        .arg("-d")
        .arg(dir.path());
    run(cmd, python)?;
    let files = fs::read_dir(dir.path())
        .map_err(Error::ListDownloads)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    Ok(Download { dir, files })
}

/// `curl --fail --silent --show-error --location --connect-timeout <connect_timeout_s>
/// --max-time <max_time_s> --output <tmpdir>/<file_name> <url>`; returns that one file.
pub fn curl_download(
    curl: &Path,
    url: &str,
    file_name: &str,
    connect_timeout_s: u32,
    max_time_s: u32,
) -> Result<Download> {
    let dir = temp_dir()?;
    let path = dir.path().join(file_name);
    let mut cmd = Command::new(curl);
    cmd.args(["--fail", "--silent", "--show-error", "--location"])
        .arg("--connect-timeout")
        .arg(connect_timeout_s.to_string())
        .arg("--max-time")
        .arg(max_time_s.to_string())
        .arg("--output")
        .arg(&path)
        .arg(url);
    run(cmd, curl)?;
    Ok(Download {
        dir,
        files: vec![path],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_program_is_not_found() {
        let p = Path::new("/nonexistent/kdmp-no-such-program");
        let e = run(Command::new(p), p).unwrap_err();
        assert_eq!(e.to_string(), "/nonexistent/kdmp-no-such-program not found");
        let e = pip_download(p, &["--no-deps"], "x==1").unwrap_err();
        assert!(matches!(e, Error::ProgramNotFound { .. }), "{e}");
    }

    #[test]
    fn a_failing_program_reports_its_status_and_stderr_tail() {
        let sh = Path::new("sh");
        let mut cmd = Command::new(sh);
        cmd.args([
            "-c",
            "printf 'x%.0s' $(seq 1 500) >&2; printf ' the end ' >&2; exit 3",
        ]);
        let msg = run(cmd, sh).unwrap_err().to_string();
        assert!(
            msg.starts_with("sh exited with exit status: 3: ..."),
            "{msg}"
        );
        assert!(msg.ends_with("x the end"), "{msg}");
        let tail = msg.split(": ...").nth(1).unwrap();
        assert!(tail.len() <= STDERR_TAIL_BYTES, "{}", tail.len());
        let mut quiet = Command::new(sh);
        quiet.args(["-c", "exit 1"]);
        assert_eq!(
            run(quiet, sh).unwrap_err().to_string(),
            "sh exited with exit status: 1"
        );
    }
}
