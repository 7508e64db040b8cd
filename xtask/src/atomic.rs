//! The task runner's outputs written atomically: `std::fs::write`'s signature over
//! `atomic_file` (the workspace's one implementation: a temporary name in the same directory,
//! synced, then renamed), so an interrupted or killed task leaves
//! each table, JSON and Markdown file either as it was or complete.

use std::path::Path;

/// Writes `contents` to `path` atomically (`std::fs::write`, but never a torn file).
///
/// # Errors
/// The first I/O error, naming the file (which keeps its old content or stays absent).
pub fn write(path: impl AsRef<Path>, contents: impl AsRef<[u8]>) -> atomic_file::Result<()> {
    atomic_file::write(path.as_ref(), contents.as_ref())
}

/// Renders `path` atomically: `render` draws to a temporary path in the same directory with the
/// same extension (plotting backends choose the image format by it),
/// `.<stem>.tmp-<pid>.<ext>`, which is then renamed over `path` (removed if `render` fails).
///
/// # Errors
/// `render`'s error, or the rename's.
pub fn render(path: &Path, render: impl FnOnce(&Path) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let stem = path
        .file_stem()
        .map_or_else(|| "out".into(), |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(String::new, |e| format!(".{}", e.to_string_lossy()));
    let tmp = path.with_file_name(format!(".{stem}.tmp-{}{ext}", std::process::id()));
    let result = render(&tmp).and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|e| {
            anyhow::anyhow!("cannot rename {} to {}: {e}", tmp.display(), path.display())
        })
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
