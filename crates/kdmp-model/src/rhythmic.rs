//! The rhythmic kind (`kdmp fit --kind rhythmic`, `kdmp generate --cycles`,
//! `kdmp eval --kind rhythmic`): a `primitive::Primitive` of kind rhythmic fitted with the
//! model's frozen encoder, stored in its own file format ([`RHYTHMIC_FORMAT`]).

use std::path::Path;

use faer::Mat;
use primitive::{
    mean_amplitude, per_cycle_stats, CycleParams, CyclePeriod, GenerateOptions, Kind, Primitive,
    PrimitiveParams, Rhythm,
};
use serde::{Deserialize, Serialize};

use crate::dir::Model;
use crate::motion::prim;
use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// `format` field of a rhythmic K file.
pub const RHYTHMIC_FORMAT: &str = "kdmp-rhythmic-1";

/// Cycles `kdmp eval --kind rhythmic` generates per demo.
pub const EVAL_CYCLES: usize = 10;

/// Per-cycle errors below this fraction of the demo's amplitude count as this (rounding), so the
/// error ratio is defined when the cycle passes through the demo's samples.
pub const ERROR_FLOOR: f64 = 1e-9;

/// A rhythmic K file: the demo's name, columns and start time, and the self-contained
/// `primitive::Primitive` (frozen encoder included).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RhythmicFile {
    /// [`RHYTHMIC_FORMAT`].
    pub format: String,
    /// The demonstration's name.
    pub demo: String,
    /// State column names.
    pub columns: Vec<String>,
    /// Time of the demo's first sample.
    pub t0: f64,
    /// Subsampling step used.
    pub subsample: usize,
    /// The fitted primitive.
    pub primitive: Primitive,
}

impl RhythmicFile {
    /// Parses a rhythmic K file.
    ///
    /// # Errors
    /// [`Error::KFile`] naming the problem.
    pub fn from_json(text: &str, file: &Path) -> Result<Self> {
        let f: RhythmicFile = serde_json::from_str(text).map_err(|e| Error::KFile {
            file: file.to_path_buf(),
            what: format!("invalid rhythmic K file: {e}"),
        })?;
        if f.format != RHYTHMIC_FORMAT || f.primitive.kind() != Kind::Rhythmic {
            return Err(Error::KFile {
                file: file.to_path_buf(),
                what: format!(
                    "field `format` must be `{RHYTHMIC_FORMAT}` with a rhythmic primitive"
                ),
            });
        }
        // A hand-edited or truncated file is an error, not a panic.
        f.primitive.validate().map_err(|e| Error::KFile {
            file: file.to_path_buf(),
            what: e.to_string(),
        })?;
        Ok(f)
    }

    /// The file as JSON text.
    #[must_use]
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("rhythmic K file serialises")
    }

    /// Checks that this file was fitted with `model` (state dimension, delays, scale factor).
    ///
    /// # Errors
    /// [`Error::KFile`] naming the mismatching field and both values.
    pub fn check_model(&self, model: &Model, file: &Path) -> Result<()> {
        crate::motion::check_primitive_model(&self.primitive, model, file)
    }
}

/// Whether the JSON text is a rhythmic K file (its `format` field).
#[must_use]
pub fn is_rhythmic(text: &str) -> bool {
    serde_json::from_str::<serde_json::Value>(text)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str()).map(str::to_owned))
        .is_some_and(|f| f == RHYTHMIC_FORMAT)
}

/// The rhythmic parameters for `model` (its scale factor) and an optional period.
fn params(model: &Model, period: Option<usize>) -> Result<primitive::ValidPrimitiveParams> {
    PrimitiveParams {
        kind: Kind::Rhythmic,
        scale_factor: model.meta.scale_factor,
        cycle: CycleParams {
            period: period.map_or(CyclePeriod::Demo, CyclePeriod::Samples),
            ..Default::default()
        },
        ..Default::default()
    }
    .check()
    .map_err(|e| Error::usage(e.to_string()))
}

/// Fits the rhythmic primitive of `demo` (one period = all its samples, or `period`).
///
/// # Errors
/// [`Error::DimMismatch`] / [`Error::TooShort`] against the model; [`Error::Input`] for a demo
/// the fit refuses (too short a period, constant demo).
pub fn fit_rhythmic(
    model: &Model,
    demo: &Trajectory,
    file: &Path,
    subsample: usize,
    period: Option<usize>,
) -> Result<RhythmicFile> {
    model.check_demo(file, demo, subsample)?;
    let p = params(model, period)?;
    let primitive = Primitive::fit(&model.autoencoder, demo.x.as_ref(), demo.dt, &p)
        .map_err(|e| prim(file, e))?;
    Ok(RhythmicFile {
        format: RHYTHMIC_FORMAT.into(),
        demo: demo.name.clone(),
        columns: demo.columns.clone(),
        t0: demo.t.first().copied().unwrap_or(0.0),
        subsample,
        primitive,
    })
}

/// How long and how a rhythmic motion is generated.
#[derive(Debug, Clone, PartialEq)]
pub struct RhythmicGenerate {
    /// Start state (`None`: on the cycle at `phase`).
    pub start: Option<Vec<f64>>,
    /// Samples (`None`: `cycles`).
    pub steps: Option<usize>,
    /// Cycles (used when `steps` is `None`; default 1).
    pub cycles: Option<f64>,
    /// Time scale (period `tau P dt`).
    pub tau: f64,
    /// Amplitude factor.
    pub amplitude: f64,
    /// Phase at the start (radians; `None`: the start's, estimated, or 0).
    pub phase: Option<f64>,
}

/// Generates from a rhythmic K file.
///
/// # Errors
/// [`Error::Input`] (naming the K file) for bad options (lengths, tau, amplitude).
pub fn generate_rhythmic(
    f: &RhythmicFile,
    file: &Path,
    g: &RhythmicGenerate,
) -> Result<Trajectory> {
    let p = &f.primitive;
    let samples = match g.steps {
        Some(s) => s,
        None => p
            .cycle_samples(g.cycles.unwrap_or(1.0), g.tau, None)
            .map_err(|e| prim(file, e))?,
    };
    let x = p
        .generate_rhythmic(
            &GenerateOptions {
                start: g.start.clone(),
                tau: g.tau,
                ..GenerateOptions::new(samples)
            },
            &Rhythm {
                amplitude: g.amplitude,
                phase: g.phase,
            },
        )
        .map_err(|e| prim(file, e))?;
    Ok(Trajectory {
        name: format!("{}_generated", f.demo),
        columns: f.columns.clone(),
        t: (0..samples).map(|k| f.t0 + k as f64 * p.dt()).collect(),
        dt: p.dt(),
        x,
    })
}

/// `kdmp eval --kind rhythmic` for one demo.
#[derive(Debug, Clone, Serialize)]
pub struct RhythmicEval {
    /// Demo name.
    pub name: String,
    /// Samples.
    pub samples: usize,
    /// Period (samples).
    pub period: usize,
    /// Harmonics kept.
    pub harmonics: usize,
    /// The paper's E_pred of the first generated cycle from the demo's first sample (sum over
    /// the `P - 1` predicted samples of the MSE, user units).
    pub e_pred: f64,
    /// Per generated cycle ([`EVAL_CYCLES`]): RMS error against the demo's cycle (aligned by
    /// phase), user units.
    pub cycle_errors: Vec<f64>,
    /// Per generated cycle: mean amplitude over the demo's, minus 1.
    pub amplitude_drift: Vec<f64>,
    /// `max_c e_c / e_1` (errors floored at [`ERROR_FLOOR`] times the amplitude).
    pub error_ratio_max: f64,
    /// `max_c |amplitude_drift_c|`.
    pub drift_max: f64,
}

/// Fits and evaluates the rhythmic primitive of one demo over [`EVAL_CYCLES`] cycles.
///
/// # Errors
/// As [`fit_rhythmic`].
pub fn evaluate_rhythmic(
    model: &Model,
    demo: &Trajectory,
    file: &Path,
    subsample: usize,
    period: Option<usize>,
) -> Result<RhythmicEval> {
    let f = fit_rhythmic(model, demo, file, subsample, period)?;
    let p = &f.primitive;
    let per = p.cycle().map_or(demo.len(), primitive::Cycle::period);
    let x0: Vec<f64> = demo.x.col(0).iter().copied().collect();
    let out: Mat<f64> = p
        .generate_rhythmic(
            &GenerateOptions {
                start: Some(x0),
                ..GenerateOptions::new(EVAL_CYCLES * per + 1)
            },
            &Rhythm {
                amplitude: 1.0,
                phase: Some(0.0),
            },
        )
        .map_err(|e| prim(file, e))?;
    let stats = per_cycle_stats(out.as_ref(), demo.x.as_ref(), per);
    let amp = mean_amplitude(demo.x.as_ref(), 0, per);
    let floor = ERROR_FLOOR * amp;
    let cycle_errors: Vec<f64> = stats.iter().map(|s| s.error).collect();
    let amplitude_drift: Vec<f64> = stats.iter().map(|s| s.amplitude / amp - 1.0).collect();
    let e1 = cycle_errors[0].max(floor);
    let error_ratio_max = cycle_errors
        .iter()
        .map(|e| e.max(floor) / e1)
        .fold(0.0, f64::max);
    let drift_max = amplitude_drift.iter().map(|d| d.abs()).fold(0.0, f64::max);
    let e_pred = metrics::e_pred(
        out.as_ref().subcols(1, per - 1),
        demo.x.as_ref().subcols(1, per - 1),
    )
    .sum()
    .unwrap_or(f64::INFINITY);
    Ok(RhythmicEval {
        name: demo.name.clone(),
        samples: demo.len(),
        period: per,
        harmonics: p.cycle().map_or(0, |c| c.harmonics().len()),
        e_pred,
        cycle_errors,
        amplitude_drift,
        error_ratio_max,
        drift_max,
    })
}
