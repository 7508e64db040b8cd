//! `kdmp.Model` and `kdmp.load`: the CLI's model directory (`kdmp_cli::model`), loaded and
//! written through the CLI's own types, constants and checks.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use kdmp_cli::model::{CONFIG_FILE, META_FILE};
use kdmp_cli::output::write_atomic;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::{exists, guard, to_py};
use crate::primitive::{FitArgs, Primitive};

/// A model plus what `save` needs besides it.
pub(crate) struct ModelInner {
    /// The loaded, checked model (`kdmp_cli::Model::load`).
    pub(crate) model: kdmp_cli::Model,
    /// The bytes of `checkpoint.safetensors` (training state for `--resume`), if there was one.
    pub(crate) checkpoint: Option<Vec<u8>>,
    /// The directory it was loaded from or trained into; `None` for a model trained without
    /// `out=` (not yet saved).
    pub(crate) path: Option<PathBuf>,
}

impl ModelInner {
    /// Loads `dir` with the CLI's loader and keeps its checkpoint's bytes.
    pub(crate) fn load(dir: &Path) -> kdmp_cli::Result<Self> {
        let model = kdmp_cli::Model::load(dir)?;
        let checkpoint = std::fs::read(dir.join(training::CHECKPOINT_FILE)).ok();
        Ok(Self {
            model,
            checkpoint,
            path: Some(dir.to_path_buf()),
        })
    }

    /// Writes the model directory: `config.toml`, `checkpoint.safetensors` (when known),
    /// `model.safetensors`, then `kdmp.json`, each to a temporary name and renamed.
    fn save(&self, dir: &Path, overwrite: bool) -> PyResult<()> {
        if !overwrite && (dir.join(META_FILE).exists() || dir.join(training::MODEL_FILE).exists()) {
            return Err(exists(format!(
                "{} already holds a model; pass overwrite=True or choose another directory",
                dir.display()
            )));
        }
        let write = |e: std::io::Error| {
            to_py(&kdmp_cli::Error::Write {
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
            .map_err(|e| to_py(&kdmp_cli::Error::Autoencoder(e)))?;
        let meta = serde_json::to_string_pretty(&m.meta)
            .map_err(|e| crate::errors::KdmpError::new_err(e.to_string()))?;
        write_atomic(&dir.join(META_FILE), meta.as_bytes()).map_err(|e| to_py(&e))?;
        Ok(())
    }
}

/// A trained model: the frozen encoder (and decoder) of `kdmp.train`, or a model directory
/// written by `kdmp train` / `Model.save` and read by `kdmp.load`.
#[pyclass(module = "kdmp", frozen)]
pub struct Model {
    pub(crate) inner: Arc<ModelInner>,
}

#[pymethods]
impl Model {
    /// State dimension `n` of the demonstrations.
    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.model.meta.state_dim
    }

    /// Delay coordinates `d` (the encoder reads `n (d + 1)` values).
    #[getter]
    fn delays(&self) -> usize {
        self.inner.model.meta.delays
    }

    /// Latent dimension `m` (number of learnt observables).
    #[getter]
    fn latent_dim(&self) -> usize {
        self.inner.model.config.model.latent_dim
    }

    /// Scale divisor: max |x| over the training demos; every demo is divided by it.
    #[getter]
    fn scale_factor(&self) -> f64 {
        self.inner.model.meta.scale_factor
    }

    /// Subsampling step of the training (the default of `fit` and `eval`).
    #[getter]
    fn subsample(&self) -> usize {
        self.inner.model.meta.subsample
    }

    /// Sampling step of the first training demo (after subsampling).
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.model.meta.dt
    }

    /// State column names of the first training demo.
    #[getter]
    fn columns(&self) -> Vec<String> {
        self.inner.model.meta.columns.clone()
    }

    /// Names of the training demonstrations.
    #[getter]
    fn training_demos(&self) -> Vec<String> {
        self.inner
            .model
            .meta
            .demos
            .iter()
            .map(|d| d.name.clone())
            .collect()
    }

    /// The exact run configuration of the training, as TOML (`config.toml`).
    #[getter]
    fn config(&self) -> String {
        self.inner.model.config.to_toml()
    }

    /// The directory the model was loaded from or trained into (`None` if never saved).
    #[getter]
    fn path(&self) -> Option<PathBuf> {
        self.inner.path.clone()
    }

    /// Writes the model directory `dir` (the layout of `kdmp train --out dir`): `kdmp.json`,
    /// `config.toml`, `model.safetensors` and, when the training state is known,
    /// `checkpoint.safetensors`. Refuses a directory that already holds a model unless
    /// `overwrite=True`.
    #[pyo3(signature = (dir, *, overwrite = false))]
    fn save(&self, dir: PathBuf, overwrite: bool) -> PyResult<()> {
        guard(|| self.inner.save(&dir, overwrite))
    }

    /// Fits a demonstration's movement primitive with the frozen encoder (its own `K`, one
    /// least-squares fit) and returns it. The options are `name`, `dt`, `subsample` and the
    /// fields of `primitive::PrimitiveParams` (see the stubs, `kdmp/_kdmp.pyi`).
    #[pyo3(signature = (demo, **options))]
    fn fit(
        &self,
        py: Python<'_>,
        demo: &Bound<'_, PyAny>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Primitive> {
        let args = FitArgs::from_kwargs(options)?;
        let traj = crate::arrays::demo(
            demo,
            "demo",
            &args.name,
            args.dt,
            Some(&self.inner.model.meta.columns),
        )?;
        let inner = Arc::clone(&self.inner);
        py.detach(move || guard(|| Primitive::fit(inner, &traj, &args)))
    }

    fn __repr__(&self) -> String {
        let m = &self.inner.model;
        format!(
            "kdmp.Model(state_dim={}, delays={}, latent_dim={}, training_demos={}, path={})",
            m.meta.state_dim,
            m.meta.delays,
            m.config.model.latent_dim,
            m.meta.demos.len(),
            self.inner.path.as_ref().map_or_else(
                || "None".into(),
                |p| format!("{:?}", p.display().to_string())
            )
        )
    }
}

/// Loads a model directory written by `kdmp train` or `Model.save` (every file checked against
/// the others, as the CLI does).
#[pyfunction]
pub(crate) fn load(py: Python<'_>, dir: PathBuf) -> PyResult<Model> {
    let inner = py.detach(move || guard(|| ModelInner::load(&dir).map_err(|e| to_py(&e))))?;
    Ok(Model {
        inner: Arc::new(inner),
    })
}
