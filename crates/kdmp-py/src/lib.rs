//! `kdmp-py`: the `kdmp` Python package, PyO3 bindings over the libraries' public API, built
//! with maturin (`pip install ./crates/kdmp-py`, or `maturin develop` in that directory).
//!
//! The native module is `kdmp._kdmp`; the package `kdmp` (`python/kdmp/`) re-exports it and adds
//! `kdmp.lasa`. Type stubs with the full documentation are in `python/kdmp/_kdmp.pyi`.
//!
//! ```python
//! import kdmp
//! t, x = kdmp.lasa.load("GShape", demo=1)             # fetched and checksummed like the CLI
//! model = kdmp.train([(t, x)], delays=20, subsample=10, epochs=2000, seed=1)
//! model.save("model/")                                 # the directory `kdmp fit --model` reads
//! prim = model.fit((t, x), name="GShape#1")            # a movement primitive, its own K
//! y = prim.generate(start=x[0] + [1.0, -2.0], goal=[3.0, 0.0], tau=0.5)  # (steps, 2) float64
//! cmd = prim.step(x[0])                                # closed loop: measured -> next command
//! print(prim.spectral_radius, prim.eigenvalues[:3], prim.K.shape)
//! print(kdmp.eval(model, [(t, x)], names=["GShape#1"])["demos"][0]["single_pred"])
//! ```
//!
//! # Design
//! - **One model directory.** `kdmp.train` runs `kdmp train`'s steps on arrays and writes the
//!   CLI's directory (`kdmp_model`: `kdmp.json`, `config.toml`, `model.safetensors`,
//!   `checkpoint.safetensors`), then reads it back with `kdmp_model::Model::load`; `kdmp.load` is
//!   that loader; `Model.save` writes the same files from memory. A model trained by either tool
//!   is used by the other.
//! - **The movement primitive.** `Model.fit` is `primitive::Primitive::fit` with the model's
//!   encoder and scale factor (module `primitive`, the one layer that knows it; its options are
//!   `PrimitiveParams`' fields through serde); `generate`, `step` (a `primitive::Stepper` kept in
//!   the object, restarted by `reset`), `K`, `eigenvalues`, `spectral_radius`; pickled through
//!   its JSON. `kdmp.eval` is the CLI's `kdmp_model::evaluate_demo` (the protocol's metrics with
//!   `kdmp eval`'s options).
//! - **Input checks at the boundary** (module `arrays`): a demo is a `(T, n)` float64 array or a
//!   `(t, x)` pair; wrong type `TypeError`, wrong shape, dtype, non-finite value or non-uniform
//!   time `ValueError` naming the argument and index. Library errors keep their one-line
//!   messages (module `errors`): exit-code-2 errors of the CLI are `ValueError`.
//! - **No panic crosses the boundary**: every entry point runs inside `errors::guard`
//!   (`catch_unwind`), which raises `kdmp.KdmpError` instead.
//! - **GIL**: released while training, fitting, evaluating and loading; the training loop
//!   re-attaches every 100 ms to run Python's signal handlers, so Ctrl-C writes a checkpoint and
//!   raises `KeyboardInterrupt` naming it (`kdmp.train(..., out=DIR, resume=True)` continues).
//! - **Threads**: importing sizes rayon's global pool once, `training::init_global_pool` (one
//!   thread unless `RAYON_NUM_THREADS` is set, as the CLI; no environment change); training uses the run
//!   configuration's `threads`, and `Model.eval` a pool of `training::eval::FIT_THREADS` (2)
//!   threads built per call (`kdmp_model::evaluate_demos`, as `kdmp eval`).
//!
//! # Build
//! Inside the workspace the crate is an rlib (no libpython needed to build or lint it); maturin
//! builds the cdylib with the `extension-module` feature and the workspace's `dev` profile (which
//! is optimised) into the workspace's `target/`, so it reuses the compiled faer and candle.
#![deny(missing_docs)]

mod arrays;
mod errors;
mod model;
mod model_dir;
mod options;
mod primitive;
mod trainer;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub use errors::KdmpError;
pub use model::Model;
pub use primitive::Primitive;

use errors::{guard, lasa_to_py, to_py, value};
use options::FitRequest;

/// Trains the observables on `demos` (see the stubs for every argument) and returns the model.
#[pyfunction]
#[pyo3(signature = (
    demos, delays = 20, subsample = 1, epochs = None, seed = None, config = None, progress = true,
    *, dt = None, names = None, out = None, resume = false
))]
#[allow(clippy::too_many_arguments)]
fn train(
    py: Python<'_>,
    demos: &Bound<'_, PyAny>,
    delays: usize,
    subsample: usize,
    epochs: Option<usize>,
    seed: Option<u64>,
    config: Option<PathBuf>,
    progress: bool,
    dt: Option<f64>,
    names: Option<Vec<String>>,
    out: Option<PathBuf>,
    resume: bool,
) -> PyResult<Model> {
    if subsample == 0 {
        return Err(value("subsample = 0: must be >= 1"));
    }
    let demos = arrays::demos(demos, "demos", names, |i| format!("demo{i}"), dt, None)?;
    trainer::train(
        py,
        trainer::TrainRequest {
            demos,
            delays,
            subsample,
            epochs,
            seed,
            config,
            progress,
            out,
            resume,
        },
    )
}

/// The protocol's error metrics of each demo under `model` (the JSON of `kdmp eval --json`).
#[pyfunction]
#[pyo3(signature = (model, demos, **options))]
fn eval<'py>(
    py: Python<'py>,
    model: &Model,
    demos: &Bound<'py, PyAny>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let req = FitRequest::from_kwargs(options, &["names", "dt"])?;
    let columns = model.inner.model.meta.columns.clone();
    let trajs = arrays::demos(
        demos,
        "demos",
        req.names.clone(),
        |i| format!("demo{i}"),
        req.dt,
        Some(&columns),
    )?;
    let inner = Arc::clone(&model.inner);
    let text = py.detach(move || {
        guard(|| {
            let m = &inner.model;
            let subsample = req.subsample.unwrap_or(m.meta.subsample);
            let run = || -> kdmp_model::Result<String> {
                let mut demos = Vec::with_capacity(trajs.len());
                for (i, d) in trajs.iter().enumerate() {
                    let d = d.subsampled(subsample)?;
                    m.check_demo(Path::new(&format!("demos[{i}]")), &d, subsample)?;
                    demos.push(d);
                }
                let files: Vec<PathBuf> = (0..demos.len())
                    .map(|i| PathBuf::from(format!("demos[{i}]")))
                    .collect();
                let pairs: Vec<(&Path, &kdmp_model::Trajectory)> =
                    files.iter().map(PathBuf::as_path).zip(&demos).collect();
                let results = kdmp_model::evaluate_demos(m, &pairs, subsample, &req.options)?;
                let v = kdmp_model::eval_report(m, subsample, &req.options, &results);
                Ok(v.to_string())
            };
            run().map_err(|e| to_py(&e))
        })
    })?;
    py.import("json")?.call_method1("loads", (text,))
}

/// The default run configuration as TOML (`kdmp train --config` / `kdmp.train(config=...)`
/// read this format; `model.input_dim` is set from the data).
#[pyfunction]
fn default_config() -> String {
    training::RunConfig::default().to_toml()
}

/// The last LASA cache opened (`Lasa::open` verifies all 30 files; do it once per directory).
static LASA: Mutex<Option<lasa::Lasa>> = Mutex::new(None);

fn lasa_shape(name: &str, dir: Option<PathBuf>) -> PyResult<lasa::Shape> {
    if !lasa::is_shape_name(name) {
        return Err(lasa_to_py(&lasa::Error::UnknownShape {
            name: name.to_string(),
        }));
    }
    let dir = dir.unwrap_or_else(lasa::default_dir);
    let mut cache = LASA
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let fresh = match cache.as_ref() {
        Some(l) if l.dir() == dir => None,
        _ => Some(lasa::Lasa::open(&dir).map_err(|e| lasa_to_py(&e))?),
    };
    if let Some(l) = fresh {
        *cache = Some(l);
    }
    match cache.as_ref() {
        Some(l) => l.shape(name).map_err(|e| lasa_to_py(&e)),
        None => Err(value("no LASA cache")),
    }
}

/// Demo `demo` (1-based) of LASA shape `name` as `(t, x)`: `t` of shape `(1000,)`, `x` of
/// shape `(1000, 2)`, dataset units.
#[pyfunction]
#[pyo3(signature = (name, demo = 1, data_dir = None))]
#[allow(clippy::type_complexity)]
fn lasa_load<'py>(
    py: Python<'py>,
    name: String,
    demo: usize,
    data_dir: Option<PathBuf>,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>)> {
    let shape = py.detach(|| guard(|| lasa_shape(&name, data_dir)))?;
    let count = shape.demos.len();
    if demo == 0 || demo > count {
        return Err(value(format!(
            "demo = {demo} is out of range: {name} has demos 1..={count}"
        )));
    }
    let d = &shape.demos[demo - 1];
    let t0 = d.t.first().copied().unwrap_or(0.0);
    let t: Vec<f64> = (0..d.pos.ncols()).map(|j| t0 + j as f64 * d.dt).collect();
    Ok((PyArray1::from_vec(py, t), arrays::to_numpy(py, &d.pos)))
}

/// The 30 LASA shape names (`single_stroke=True`: the 26 single-stroke ones).
#[pyfunction]
#[pyo3(signature = (single_stroke = false))]
fn lasa_names(single_stroke: bool) -> Vec<&'static str> {
    if single_stroke {
        lasa::single_stroke_names()
    } else {
        lasa::SHAPE_NAMES.to_vec()
    }
}

/// The native module `kdmp._kdmp`.
#[pymodule]
fn _kdmp(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // Before any rayon work of this module (importing runs no other thread of ours).
    training::init_global_pool();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("KdmpError", m.py().get_type::<KdmpError>())?;
    m.add_class::<Model>()?;
    m.add_class::<Primitive>()?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(model::load, m)?)?;
    m.add_function(wrap_pyfunction!(eval, m)?)?;
    m.add_function(wrap_pyfunction!(default_config, m)?)?;
    m.add_function(wrap_pyfunction!(lasa_load, m)?)?;
    m.add_function(wrap_pyfunction!(lasa_names, m)?)?;
    m.add_function(wrap_pyfunction!(primitive::_time_generate, m)?)?;
    m.add_function(wrap_pyfunction!(primitive::_time_step, m)?)?;
    Ok(())
}
