//! The rhythmic kind (`kdmp fit --kind rhythmic`, `kdmp generate --cycles`,
//! `kdmp eval --kind rhythmic`): a `primitive::RhythmicPrimitive` fitted with the model's frozen
//! encoder, stored in the K file ([`KFile`], format [`crate::RHYTHMIC_FORMAT`]).

use std::path::Path;

use faer::Mat;
use primitive::{
    mean_amplitude, per_cycle_stats, CycleParams, CyclePeriod, GenerateOptions, Kind, Primitive,
    PrimitiveParams, Rhythm, RhythmicPrimitive,
};
use serde::Serialize;

use crate::dir::Model;
use crate::kfile::KFile;
use crate::motion::prim;
use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// Cycles `kdmp eval --kind rhythmic` generates per demo.
pub const EVAL_CYCLES: usize = 10;

/// Per-cycle errors below this fraction of the demo's amplitude count as this (rounding), so the
/// error ratio is defined when the cycle passes through the demo's samples.
pub const ERROR_FLOOR: f64 = 1e-9;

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
) -> Result<KFile> {
    let primitive = fit_cycle(model, demo, file, subsample, period)?;
    Ok(KFile::new(demo, subsample, primitive.into()))
}

/// The rhythmic primitive of [`fit_rhythmic`].
fn fit_cycle(
    model: &Model,
    demo: &Trajectory,
    file: &Path,
    subsample: usize,
    period: Option<usize>,
) -> Result<RhythmicPrimitive> {
    model.check_demo(file, demo, subsample)?;
    let p = params(model, period)?;
    RhythmicPrimitive::fit(&model.autoencoder, demo.x.as_ref(), demo.dt, &p)
        .map_err(|e| prim(file, e))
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
/// [`Error::Usage`] for a K file of the discrete kind; [`Error::Input`] (naming the K file) for
/// bad options (lengths, tau, amplitude).
pub fn generate_rhythmic(f: &KFile, file: &Path, g: &RhythmicGenerate) -> Result<Trajectory> {
    let Primitive::Rhythmic(p) = &f.primitive else {
        return Err(Error::usage(format!(
            "--cycles, --amplitude and --phase need a rhythmic K file (`kdmp fit --kind \
             rhythmic`); {} is a discrete one",
            file.display()
        )));
    };
    let samples = match g.steps {
        Some(s) => {
            // Refused before anything is allocated (one line, exit code 2).
            primitive::check_samples(s, p.state_dim())
                .map_err(|e| Error::usage(format!("--steps {s}: {e}")))?;
            s
        }
        None => p
            .cycle_samples(g.cycles.unwrap_or(1.0), g.tau, None)
            .map_err(|e| prim(file, e))?,
    };
    let x = p
        .generate_with(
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
    let p = fit_cycle(model, demo, file, subsample, period)?;
    let per = p.cycle().period();
    let x0: Vec<f64> = demo.x.col(0).iter().copied().collect();
    let out: Mat<f64> = p
        .generate_with(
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
        harmonics: p.cycle().harmonics().len(),
        e_pred,
        cycle_errors,
        amplitude_drift,
        error_ratio_max,
        drift_max,
    })
}
