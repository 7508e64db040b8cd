//! `kdmp.train`: the training of `kdmp train`, on numpy demos, with the GIL released.
//!
//! The steps are those of `kdmp train`, one library entry (`kdmp_model::TrainSpec`): check every
//! demo, read the run configuration (`model.input_dim` = `n (d + 1)`), scale by max |x|, write
//! `config.toml` and `kdmp.json`, run the epochs with a checkpoint every `checkpoint_every`, then
//! write the final checkpoint and `model.safetensors`; this module supplies the progress lines
//! and the stop signal, and loads the directory back with `kdmp_model::Model::load` (the CLI's
//! checks), so the model returned is exactly what `kdmp` reads.
//!
//! The model directory is `out` or, without it, a temporary directory removed once the model is
//! loaded. Ctrl-C: the loop re-attaches to the interpreter every [`SIGNAL_EVERY`] to run the
//! Python signal handlers; on `KeyboardInterrupt` it writes a complete checkpoint and raises
//! `KeyboardInterrupt` naming it (a temporary directory is then kept), and
//! `kdmp.train(..., out=DIR, resume=True)` continues bit-identically, as `kdmp train --resume`.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use kdmp_model::{Error, ModelTraining, TrainDemo, TrainEnd, TrainSpec, Trajectory, META_FILE};
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use training::CHECKPOINT_FILE;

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

    /// The directory's path, a temporary one kept on disk (the checkpoint of a stopped run).
    fn keep(self) -> PathBuf {
        match self {
            Dir::Out(p) => p,
            Dir::Temp(t) => t.keep(),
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

/// The library's model-directory refusals in Python's words (its keyword arguments).
fn py_wording(e: Error) -> Error {
    match e {
        Error::ModelExists { dir } => usage(format!(
            "{} already holds a model; pass resume=True to continue it or choose another out",
            dir.display()
        )),
        Error::ResumeDiffers { dir } => Error::ModelDir {
            dir,
            file: META_FILE.into(),
            what: "resume=True needs the same demos, names, delays and subsample as the first run"
                .into(),
        },
        e => e,
    }
}

/// The training proper (no GIL held): [`kdmp_model::TrainSpec`] on the demos, this module's
/// progress lines and Python's signal handlers as the observer, then the directory read back.
fn run(req: TrainRequest) -> Result<ModelInner, Stop> {
    let demos = req
        .demos
        .iter()
        .enumerate()
        .map(|(i, d)| {
            Ok(TrainDemo {
                demo: d.subsampled(req.subsample)?,
                file: PathBuf::from(format!("demos[{i}]")),
                recorded_as: format!("<numpy demos[{i}]>"),
            })
        })
        .collect::<kdmp_model::Result<Vec<_>>>()?;
    let dir = match req.out {
        Some(p) => Dir::Out(p),
        None if req.resume => {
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
    let spec = TrainSpec {
        demos,
        delays: req.delays,
        subsample: req.subsample,
        config: req.config,
        epochs: req.epochs,
        seed: req.seed,
        dir: path.clone(),
        resume: req.resume,
    };
    let mut training = spec.open().map_err(py_wording)?;
    let first = training.trainer().epoch();
    if req.progress {
        py_stderr(&header(&training, spec.demos.len()));
    }
    let started = Instant::now();
    let mut signal = None;
    let epochs = training.config().epochs;
    let end = training.run(&mut observer(req.progress, epochs, first, &mut signal))?;
    if let (TrainEnd::Stopped { epoch, .. }, Some(err)) = (&end, signal) {
        let (epoch, dir) = (*epoch, dir.keep());
        return Err(Stop::Signal { err, epoch, dir });
    }
    if req.progress {
        let clean = training.trainer().clean_loss()?;
        py_stderr(&format!(
            "trained epochs {first} -> {} in {:.1} s; clean loss {:.4e} (lin {:.3e}, pred {:.3e}, \
             recon {:.3e})\n",
            training.trainer().epoch(),
            started.elapsed().as_secs_f64(),
            clean.total,
            clean.lin,
            clean.pred,
            clean.recon,
        ));
    }
    drop(training);
    // Read the directory back with the CLI's loader (and its checks).
    let mut inner = ModelInner::load(&path)?;
    if let Dir::Temp(_) = dir {
        inner.path = None;
        inner.model.dir = PathBuf::from("<unsaved kdmp model>");
    }
    Ok(inner)
}

/// The first progress line: demos, dimensions, model and epochs.
fn header(training: &ModelTraining, demos: usize) -> String {
    let (cfg, meta, trainer) = (training.config(), training.meta(), training.trainer());
    format!(
        "training on {demos} demos (n = {}, d = {}, {} delay states, scale 1/{:.6}), model \
         {}-{:?}-{}, epochs {} -> {}\n",
        meta.state_dim,
        meta.delays,
        trainer.data().total_states(),
        meta.scale_factor,
        cfg.model.input_dim,
        cfg.model.hidden,
        cfg.model.latent_dim,
        trainer.epoch(),
        cfg.epochs,
    )
}

/// The observer of the epochs: a progress line every 10 % of them, and every [`SIGNAL_EVERY`]
/// Python's signal handlers, whose exception (`KeyboardInterrupt`) goes to `signal` and stops
/// the run.
fn observer(
    progress: bool,
    epochs: usize,
    first: usize,
    signal: &mut Option<PyErr>,
) -> impl FnMut(&training::EpochReport) -> ControlFlow<()> + '_ {
    let mut bar = Progress::new(progress, epochs, first);
    let started = Instant::now();
    let mut last_check = Instant::now();
    move |report| {
        if bar.enabled && report.epoch >= bar.next_line {
            bar.next_line += bar.every_line;
            py_stderr(&format!(
                "epoch {}/{epochs} loss {:.4e} ({:.1} s)\n",
                report.epoch,
                report.terms.total,
                started.elapsed().as_secs_f64()
            ));
        }
        if last_check.elapsed() >= SIGNAL_EVERY {
            last_check = Instant::now();
            if let Err(err) = Python::attach(|py| py.check_signals()) {
                *signal = Some(err);
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    }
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
