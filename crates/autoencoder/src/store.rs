//! Saving and loading weights as safetensors, with the architecture embedded in the file's metadata.
//!
//! Layout: one tensor per parameter (`enc0.weight`, `enc0.bias`, ..., `dec0.weight`, ...), F64,
//! little-endian; metadata key [`CONFIG_KEY`] holds the [`AutoencoderConfig`] as JSON and
//! [`FORMAT_KEY`] = [`FORMAT`]. The file is written atomically ([`write_atomic_with`]: a
//! temporary name, synced, then renamed), so a crash never leaves a half-written file under the
//! final name.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use candle_core::{Device, Tensor};

use crate::config::AutoencoderConfig;
use crate::model::Autoencoder;
use crate::{Error, Result};

/// Metadata key of the embedded configuration.
pub const CONFIG_KEY: &str = "kdmp.autoencoder.config";
/// Metadata key of the format tag.
pub const FORMAT_KEY: &str = "kdmp.format";
/// Format tag written by this version.
pub const FORMAT: &str = "kdmp-autoencoder-v1";

/// A parsed safetensors file: its metadata and its (F64) tensors.
#[derive(Debug)]
pub struct StFile {
    /// The `__metadata__` map (empty if absent).
    pub metadata: HashMap<String, String>,
    /// Every tensor, by name.
    pub tensors: HashMap<String, Tensor>,
}

/// Serialises named f64 tensors and metadata into safetensors bytes (names sorted by the format).
pub fn to_safetensors_bytes(
    tensors: &[(String, Tensor)],
    metadata: HashMap<String, String>,
    path_for_errors: &Path,
) -> Result<Vec<u8>> {
    let contiguous: Vec<(String, Tensor)> = tensors
        .iter()
        .map(|(n, t)| Ok((n.clone(), t.contiguous()?)))
        .collect::<Result<_>>()?;
    safetensors::serialize(contiguous, Some(metadata)).map_err(|source| Error::Safetensors {
        path: path_for_errors.to_path_buf(),
        source,
    })
}

/// Parses safetensors bytes; every tensor must be F64.
pub fn from_safetensors_bytes(bytes: &[u8], path: &Path) -> Result<StFile> {
    let st_err = |source| Error::Safetensors {
        path: path.to_path_buf(),
        source,
    };
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).map_err(st_err)?;
    let metadata = meta.metadata().clone().unwrap_or_default();
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(st_err)?;
    let mut tensors = HashMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != safetensors::Dtype::F64 {
            return Err(Error::WrongDtype {
                path: path.to_path_buf(),
                name,
                found: format!("{:?}", view.dtype()),
            });
        }
        let v: Vec<f64> = view
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("chunk of 8")))
            .collect();
        tensors.insert(name, Tensor::from_vec(v, view.shape(), &Device::Cpu)?);
    }
    Ok(StFile { metadata, tensors })
}

/// Counter making each temporary name of [`write_atomic_with`] unique within the process (two
/// threads writing the same file never share a temporary file).
static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh temporary name for a write of `path`: `.<name>.tmp-<pid>-<n>` in the same directory
/// (a hidden name no reader of the workspace ever opens: every file is read under its final
/// name); [`write_atomic_with`] writes there before its rename.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.tmp-{}-{n}", std::process::id()))
}

/// Writes `path` atomically through `write`, the workspace's one implementation of atomic
/// writes (`kdmp_model::write_atomic` and the `kdmp` tool's streamed outputs call it): `write`
/// fills a buffered temporary file in the same directory ([`temp_path`]), which is flushed,
/// synced to disk and renamed over `path` (a rename within a directory is atomic), then the
/// directory is synced. A crash or `kill -9` at any point leaves `path` either as it was (or
/// absent) or complete, never torn; on an error the temporary file is removed. `write` may
/// stream: memory does not grow with the file.
///
/// # Errors
/// The first I/O error (or `write`'s own).
pub fn write_atomic_with<F>(path: &Path, write: F) -> std::io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    let tmp = temp_path(path);
    let result = (|| {
        let mut w = BufWriter::new(File::create(&tmp)?);
        write(&mut w)?;
        let f = w
            .into_inner()
            .map_err(std::io::IntoInnerError::into_error)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return result;
    }
    // The rename itself on disk (best effort: not every platform opens directories).
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    if let Ok(d) = File::open(dir.unwrap_or_else(|| Path::new("."))) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically ([`write_atomic_with`]).
///
/// # Errors
/// [`Error::Io`] naming `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes)).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

impl Autoencoder {
    /// The parameters as named tensors plus the metadata (config JSON, format tag).
    pub fn to_named_tensors(&self) -> (Vec<(String, Tensor)>, HashMap<String, String>) {
        let tensors = self
            .params()
            .iter()
            .map(|p| (p.name.clone(), p.var.as_tensor().clone()))
            .collect();
        let mut meta = HashMap::new();
        meta.insert(
            CONFIG_KEY.to_string(),
            serde_json::to_string(self.config().get()).expect("config serialises"),
        );
        meta.insert(FORMAT_KEY.to_string(), FORMAT.to_string());
        (tensors, meta)
    }

    /// Saves weights and config to `path` (safetensors, atomic).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let (tensors, meta) = self.to_named_tensors();
        write_atomic(path, &to_safetensors_bytes(&tensors, meta, path)?)
    }

    /// Loads a model saved by [`Autoencoder::save`], rebuilding it from the embedded config.
    ///
    /// # Errors
    /// I/O, a file without a readable config ([`Error::MissingConfig`]), an invalid config, or
    /// tensors that do not match it ([`Error::MissingTensor`], [`Error::ShapeMismatch`], ...).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_st_file(&from_safetensors_bytes(&bytes, path)?, path)
    }

    /// Like [`Autoencoder::load`], but the embedded config must equal `expected`
    /// ([`Error::ConfigMismatch`] otherwise).
    pub fn load_expecting(path: impl AsRef<Path>, expected: &AutoencoderConfig) -> Result<Self> {
        let path = path.as_ref();
        let model = Self::load(path)?;
        if model.config().get() != expected {
            return Err(Error::ConfigMismatch {
                path: path.to_path_buf(),
                expected: serde_json::to_string(expected).expect("config serialises"),
                found: serde_json::to_string(model.config().get()).expect("config serialises"),
            });
        }
        Ok(model)
    }

    /// Builds a model from a parsed file: config from the metadata [`CONFIG_KEY`], then every
    /// parameter from `file.tensors` (which must hold exactly the parameter names; filter first if the
    /// file carries other tensors too).
    pub fn from_st_file(file: &StFile, path: &Path) -> Result<Self> {
        let raw = file
            .metadata
            .get(CONFIG_KEY)
            .ok_or_else(|| Error::MissingConfig {
                path: path.to_path_buf(),
                key: CONFIG_KEY,
                reason: "key absent".into(),
            })?;
        let config: AutoencoderConfig =
            serde_json::from_str(raw).map_err(|e| Error::MissingConfig {
                path: path.to_path_buf(),
                key: CONFIG_KEY,
                reason: e.to_string(),
            })?;
        let model = Autoencoder::new(&config.check()?, 0)?;
        model.set_params(&file.tensors, path)?;
        Ok(model)
    }
}
