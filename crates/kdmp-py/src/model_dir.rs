//! A loaded model directory in memory (`kdmp_model::Model` plus its checkpoint's bytes): what
//! `kdmp.Model`, `Model.fit` and `kdmp.train` share, read and written with the library's types,
//! constants and checks.

use std::path::{Path, PathBuf};

use kdmp_model::{write_atomic, CONFIG_FILE, META_FILE};
use pyo3::prelude::*;

use crate::errors::{exists, to_py};

/// A model plus what `save` needs besides it.
pub(crate) struct ModelInner {
    /// The loaded, checked model (`kdmp_model::Model::load`).
    pub(crate) model: kdmp_model::Model,
    /// The bytes of `checkpoint.safetensors` (training state for `--resume`), if there was one.
    pub(crate) checkpoint: Option<Vec<u8>>,
    /// The directory it was loaded from or trained into; `None` for a model trained without
    /// `out=` (not yet saved).
    pub(crate) path: Option<PathBuf>,
}

impl ModelInner {
    /// Loads `dir` with the CLI's loader and keeps its checkpoint's bytes.
    pub(crate) fn load(dir: &Path) -> kdmp_model::Result<Self> {
        let model = kdmp_model::Model::load(dir)?;
        let checkpoint = std::fs::read(dir.join(training::CHECKPOINT_FILE)).ok();
        Ok(Self {
            model,
            checkpoint,
            path: Some(dir.to_path_buf()),
        })
    }

    /// Writes the model directory: `config.toml`, `checkpoint.safetensors` (when known),
    /// `model.safetensors`, then `kdmp.json`, each to a temporary name and renamed.
    pub(crate) fn save(&self, dir: &Path, overwrite: bool) -> PyResult<()> {
        if !overwrite && (dir.join(META_FILE).exists() || dir.join(training::MODEL_FILE).exists()) {
            return Err(exists(format!(
                "{} already holds a model; pass overwrite=True or choose another directory",
                dir.display()
            )));
        }
        let write = |e: std::io::Error| {
            to_py(&kdmp_model::Error::Write {
                file: dir.to_path_buf(),
                source: e,
            })
        };
        std::fs::create_dir_all(dir).map_err(write)?;
        let m = &self.model;
        write_atomic(&dir.join(CONFIG_FILE), m.config.to_toml().as_bytes())
            .map_err(|e| to_py(&e))?;
        let ck = dir.join(training::CHECKPOINT_FILE);
        match &self.checkpoint {
            Some(bytes) => write_atomic(&ck, bytes).map_err(|e| to_py(&e))?,
            // A stale checkpoint of another run must not be resumed against this model.
            None if ck.exists() => std::fs::remove_file(&ck).map_err(write)?,
            None => {}
        }
        m.autoencoder
            .save(dir.join(training::MODEL_FILE))
            .map_err(|e| to_py(&kdmp_model::Error::Autoencoder(e)))?;
        let meta = serde_json::to_string_pretty(&m.meta)
            .map_err(|e| crate::errors::KdmpError::new_err(e.to_string()))?;
        write_atomic(&dir.join(META_FILE), meta.as_bytes()).map_err(|e| to_py(&e))?;
        Ok(())
    }
}
