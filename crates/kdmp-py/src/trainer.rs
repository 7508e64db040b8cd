//! `kdmp.train`: the training of `kdmp train`, on numpy demos, with the GIL released.
//!
//! The steps are those of `kdmp train` (`kdmp_cli::cli`): check every demo, read the run
//! configuration (`model.input_dim` = `n (d + 1)`), scale by max |x|, write `config.toml` and
//! `kdmp.json` (`kdmp_model::ModelMeta`), run the `training::Trainer` epoch by epoch with a
//! checkpoint every `checkpoint_every` epochs, then write the final checkpoint and
//! `model.safetensors`, and load the directory back with `kdmp_model::Model::load` (the CLI's
//! checks), so the model returned is exactly what `kdmp` reads.
//!
//! The model directory is `out` or, without it, a temporary directory removed once the model is
//! loaded. Ctrl-C: the loop re-attaches to the interpreter every [`SIGNAL_EVERY`] to run the
//! Python signal handlers; on `KeyboardInterrupt` it writes a complete checkpoint and raises
//! `KeyboardInterrupt` naming it (a temporary directory is then kept), and
//! `kdmp.train(..., out=DIR, resume=True)` continues bit-identically, as `kdmp train --resume`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use kdmp_model::{
    write_atomic, DemoRecord, Error, ModelMeta, Trajectory, CONFIG_FILE, META_FILE, MODEL_FORMAT,
};
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use training::{RunConfig, Trainer, TrainingData, CHECKPOINT_FILE, MODEL_FILE};

use crate::errors::{guard, to_py};
use crate::model::Model;
use crate::model_dir::ModelInner;

/// How often the training loop lets Python run its signal handlers (Ctrl-C).
pub(crate) const SIGNAL_EVERY: Duration = Duration::from_millis(100);

/// What `kdmp.train` was asked for, checked and converted while holding the GIL.
pub(crate) struct TrainRequest {
    pub(crate) demos: Vec<Trajectory>,
    pub(crate) delays: usize,
    pub(crate) subsample: usize,
    pub(crate) epochs: Option<usize>,
    pub(crate) seed: Option<u64>,
    pub(crate) config: Option<PathBuf>,
    pub(crate) progress: bool,
    pub(crate) out: Option<PathBuf>,
    pub(crate) resume: bool,
}

/// Why the training loop stopped early.
enum Stop {
    /// A library error.
    Kdmp(Error),
    /// A Python exception from a signal handler (`KeyboardInterrupt`), after the checkpoint.
    Signal {
        err: PyErr,
        epoch: usize,
        dir: PathBuf,
    },
}

impl From<Error> for Stop {
    fn from(e: Error) -> Self {
        Stop::Kdmp(e)
    }
}

impl From<training::Error> for Stop {
    fn from(e: training::Error) -> Self {
        Stop::Kdmp(e.into())
    }
}

/// Where the model directory lives.
enum Dir {
    Out(PathBuf),
    Temp(tempfile::TempDir),
}

impl Dir {
    fn path(&self) -> &Path {
        match self {
            Dir::Out(p) => p,
            Dir::Temp(t) => t.path(),
        }
    }
}

/// Python-side progress: one line per 10 % of the epochs through `sys.stderr` (so terminals,
/// notebooks and captured output all see it).
struct Progress {
    enabled: bool,
    next_line: usize,
    every_line: usize,
}

impl Progress {
    fn new(enabled: bool, epochs: usize, first: usize) -> Self {
        let every_line = (epochs / 10).max(1);
        Self {
            enabled,
            next_line: (first / every_line + 1) * every_line,
            every_line,
        }
    }
}

/// Writes `text` to Python's `sys.stderr` (ignoring failures: progress is best effort).
fn py_stderr(text: &str) {
    Python::attach(|py| {
        if let Ok(err) = py.import("sys").and_then(|s| s.getattr("stderr")) {
            let _ = err.call_method1("write", (text,));
            let _ = err.call_method0("flush");
        }
    });
}

fn usage(what: impl Into<String>) -> Error {
    Error::Usage { what: what.into() }
}

/// The training proper (no GIL held).
fn run(req: TrainRequest) -> Result<ModelInner, Stop> {
    crate::prefer_single_threaded_candle();
    let TrainRequest {
        demos,
        delays,
        subsample,
        epochs,
        seed,
        config,
        progress,
        out,
        resume,
    } = req;
    // 1. The demos, as `kdmp train` checks them.
    let demos: Vec<Trajectory> = demos
        .iter()
        .map(|d| d.subsampled(subsample))
        .collect::<kdmp_model::Result<_>>()?;
    let n = demos[0].dim();
    for (i, demo) in demos.iter().enumerate() {
        let file = PathBuf::from(format!("demos[{i}]"));
        if demo.dim() != n {
            return Err(Error::DimMismatch {
                file,
                found: demo.dim(),
                expected: n,
                expected_from: "demos[0]".into(),
            }
            .into());
        }
        if demo.len() < delays + 2 {
            return Err(Error::TooShort {
                file,
                samples: demo.len(),
                subsample,
                delays,
                need: delays + 2,
            }
            .into());
        }
    }
    // 2. The configuration.
    let mut cfg = match &config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|source| Error::Read {
                file: path.clone(),
                source,
            })?;
            RunConfig::from_toml(&text).map_err(|e| Error::Input {
                file: path.clone(),
                what: e.to_string(),
            })?
        }
        None => RunConfig::default(),
    };
    if let Some(e) = epochs {
        cfg.epochs = e;
    }
    if let Some(s) = seed {
        cfg.seed = s;
    }
    cfg.model.input_dim = n * (delays + 1);
    let cfg = cfg.check().map_err(|e| match &config {
        Some(p) => Error::Input {
            file: p.clone(),
            what: e.to_string(),
        },
        None => usage(e.to_string()),
    })?;
    // 3. Scaling, data and metadata.
    let views: Vec<_> = demos.iter().map(|d| d.x.as_ref()).collect();
    let scaling = delay_coordinates::scale_by_max_abs(&views)
        .map_err(|e| usage(format!("scaling the demos: {e}")))?;
    let scaled: Vec<_> = demos.iter().map(|d| scaling.apply(d.x.as_ref())).collect();
    let named: Vec<(String, faer::MatRef<'_, f64>)> = demos
        .iter()
        .zip(&scaled)
        .map(|(d, x)| (d.name.clone(), x.as_ref()))
        .collect();
    let data = TrainingData::from_trajectories(&named, delays)?;
    let meta = ModelMeta {
        format: MODEL_FORMAT.into(),
        state_dim: n,
        delays,
        scale_factor: scaling.factor,
        scale_factor_bits: scaling.factor.to_bits(),
        subsample,
        dt: demos[0].dt,
        columns: demos[0].columns.clone(),
        demos: demos
            .iter()
            .enumerate()
            .map(|(i, d)| DemoRecord {
                name: d.name.clone(),
                path: format!("<numpy demos[{i}]>"),
                samples: d.len(),
            })
            .collect(),
    };
    // 4. The directory and the trainer.
    let dir = match out {
        Some(p) => Dir::Out(p),
        None if resume => {
            return Err(usage("resume=True needs out=DIR, the directory to continue").into())
        }
        None => Dir::Temp(
            tempfile::Builder::new()
                .prefix("kdmp-train-")
                .tempdir()
                .map_err(|source| Error::Write {
                    file: std::env::temp_dir(),
                    source,
                })?,
        ),
    };
    let path = dir.path().to_path_buf();
    let ck_path = path.join(CHECKPOINT_FILE);
    let mut trainer = if resume {
        let old = ModelMeta::read(&path)?;
        let same = old.state_dim == meta.state_dim
            && old.delays == meta.delays
            && old.subsample == meta.subsample
            && old.scale_factor == meta.scale_factor
            && old.demos == meta.demos;
        if !same {
            return Err(Error::ModelDir {
                dir: path.clone(),
                file: META_FILE.into(),
                what: "resume=True needs the same demos, names, delays and subsample as the \
                       first run"
                    .into(),
            }
            .into());
        }
        Trainer::resume(&cfg, data, &ck_path)?
    } else {
        if path.join(META_FILE).exists() || ck_path.exists() {
            return Err(usage(format!(
                "{} already holds a model; pass resume=True to continue it or choose another out",
                path.display()
            ))
            .into());
        }
        Trainer::new(&cfg, data)?
    };
    std::fs::create_dir_all(&path).map_err(|source| Error::Write {
        file: path.clone(),
        source,
    })?;
    write_atomic(&path.join(CONFIG_FILE), cfg.to_toml().as_bytes())?;
    let meta_json = serde_json::to_string_pretty(&meta).map_err(|e| usage(e.to_string()))?;
    write_atomic(&path.join(META_FILE), meta_json.as_bytes())?;
    // 5. The loop.
    let epochs = cfg.epochs;
    let first = trainer.epoch();
    if progress {
        py_stderr(&format!(
            "training on {} demos (n = {n}, d = {delays}, {} delay states, scale 1/{:.6}), model \
             {}-{:?}-{}, epochs {first} -> {epochs}\n",
            demos.len(),
            trainer.data().total_states(),
            scaling.factor,
            cfg.model.input_dim,
            cfg.model.hidden,
            cfg.model.latent_dim,
        ));
    }
    let mut bar = Progress::new(progress, epochs, first);
    let started = Instant::now();
    let mut last_check = Instant::now();
    let every = cfg.checkpoint_every;
    while trainer.epoch() < epochs {
        let report = trainer.step()?;
        if bar.enabled && report.epoch >= bar.next_line {
            bar.next_line += bar.every_line;
            py_stderr(&format!(
                "epoch {}/{epochs} loss {:.4e} ({:.1} s)\n",
                report.epoch,
                report.terms.total,
                started.elapsed().as_secs_f64()
            ));
        }
        if every > 0 && report.epoch % every == 0 && report.epoch < epochs {
            trainer.save_checkpoint(&ck_path)?;
        }
        if last_check.elapsed() >= SIGNAL_EVERY {
            last_check = Instant::now();
            if let Err(err) = Python::attach(|py| py.check_signals()) {
                trainer.save_checkpoint(&ck_path)?;
                let dir = match dir {
                    Dir::Out(p) => p,
                    Dir::Temp(t) => t.keep(),
                };
                return Err(Stop::Signal {
                    err,
                    epoch: report.epoch,
                    dir,
                });
            }
        }
    }
    trainer.save_checkpoint(&ck_path)?;
    trainer
        .model()
        .save(path.join(MODEL_FILE))
        .map_err(Error::Autoencoder)?;
    if progress {
        let clean = trainer.clean_loss()?;
        py_stderr(&format!(
            "trained epochs {first} -> {} in {:.1} s; clean loss {:.4e} (lin {:.3e}, pred {:.3e}, \
             recon {:.3e})\n",
            trainer.epoch(),
            started.elapsed().as_secs_f64(),
            clean.total,
            clean.lin,
            clean.pred,
            clean.recon,
        ));
    }
    drop(trainer);
    // 6. Read the directory back with the CLI's loader (and its checks).
    let mut inner = ModelInner::load(&path)?;
    if let Dir::Temp(_) = dir {
        inner.path = None;
        inner.model.dir = PathBuf::from("<unsaved kdmp model>");
    }
    Ok(inner)
}

/// Runs a checked request with the GIL released; maps the outcome to Python.
pub(crate) fn train(py: Python<'_>, req: TrainRequest) -> PyResult<Model> {
    let outcome = py.detach(move || guard(|| Ok(run(req))))?;
    match outcome {
        Ok(inner) => Ok(Model {
            inner: Arc::new(inner),
        }),
        Err(Stop::Kdmp(e)) => Err(to_py(&e)),
        Err(Stop::Signal { err, epoch, dir }) => {
            if err.is_instance_of::<PyKeyboardInterrupt>(py) {
                Err(PyKeyboardInterrupt::new_err(format!(
                    "interrupted at epoch {epoch}: checkpoint {} is complete; continue with \
                     kdmp.train(<the same demos and options>, out='{}', resume=True)",
                    dir.join(CHECKPOINT_FILE).display(),
                    dir.display()
                )))
            } else {
                Err(err)
            }
        }
    }
}
