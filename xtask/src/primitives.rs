//! `cargo xtask primitives [--quick]`: the movement-primitive tasks on the 26 LASA
//! letters, per method (aDMD through `primitive::Primitive`, the DMP baseline, pEDMD-3).
//!
//! Distances are in units of the demo's start-goal distance `|x_0 - g|` (scaled units). Tasks:
//! - `arrival`: the reconstruction from `x_0` for 10 demo durations: distance to the goal at the
//!   demo's end (`end_distance`), the largest distance after it (`overshoot`), after 10x
//!   (`distance_10x`), the largest step of the motion over the demo's (`peak_speed_ratio`), and
//!   `e_pred` (sum over the `T - 1` predicted samples of the MSE against
//!   the demo; `e_pred_79`: over the protocol's `T - d - 1` steps);
//! - `starts`: random starts (uniform in the box of twice the letter's bounding box, same
//!   centre), demo goal, 10 durations; `failures` = starts not within 1 % of the goal;
//! - `goal`: 8 new goals (`x_0 + s R_phi (g - x_0)`, `s` in {0.1, 0.5, 1, 1.5}, `phi` = +-30
//!   degrees; 0.1 = a goal close to the start): `final_error` at the demo's end and
//!   `shape_error` (RMS distance to the similarity-transformed demo, in units of the new
//!   start-goal distance) and its ratio to the unchanged-goal error;
//! - `tau`: tau 0.5 and 2 at the demo's output rate, and 10x the output rate: RMS error against
//!   the time-rescaled demo (Catmull-Rom interpolation of the demo at fractional times), and its
//!   ratio to the tau = 1 error;
//! - `push`: at mid-motion the robot (which follows the commands) is pushed by 10 % of the
//!   letter's extent, perpendicular to its velocity, for one step: steps until it is back
//!   within 2 % of the demo path, and the distance to the goal after 10 durations; closed loop
//!   (re-lifting the measured window) against open loop (the lifted state with only its state
//!   rows corrected, `relift_tolerance = inf`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use faer::{Mat, MatRef};
use primitive::{GenerateOptions, Primitive, PrimitiveParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use crate::config::ReproduceConfig;
use crate::plots::{draw_grid, GridLegend, LetterPlot};
use crate::reproduce::{checked, load_letters, workspace_root};

/// Options of `cargo xtask primitives`.
#[derive(clap::Args, Debug)]
pub struct PrimitivesArgs {
    /// Fewer random starts (50 per letter instead of 1000), for CI.
    #[arg(long)]
    pub quick: bool,
    /// The trained encoder (`model.safetensors`); default: the reproduce-table run's
    /// (`target/reproduce-table/model/model.safetensors`, else the quick run's).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Output directory (default target/primitives).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the random starts.
    #[arg(long, default_value_t = 20260101)]
    pub seed: u64,
    /// Settling horizon of the aDMD primitive in demo durations (`PrimitiveParams::settle_durations`).
    #[arg(long)]
    pub settle_durations: Option<f64>,
    /// Noise sigma of the aDMD primitive's K fit (`PrimitiveParams::noise_sigma`).
    #[arg(long)]
    pub noise_sigma: Option<f64>,
    /// Arrival window of the aDMD primitive, a fraction of the demo's duration
    /// (`PrimitiveParams::arrival_window`; 0 = no blend).
    #[arg(long)]
    pub arrival_window: Option<f64>,
    /// Extra decay per demo sample of a closed-loop deviation (`PrimitiveParams::deviation_decay`;
    /// 1 = by K alone).
    #[arg(long)]
    pub deviation_decay: Option<f64>,
    /// Readout of the aDMD primitive: `rollout` (fitted to the demo's rollout) or `state-rows`
    /// (`PrimitiveParams::readout`).
    #[arg(long)]
    pub readout: Option<String>,
}

/// One JSON row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Method.
    pub method: String,
    /// Task.
    pub task: String,
    /// Metric.
    pub metric: String,
    /// Mean over the letters (finite values).
    pub mean: f64,
    /// Median over the letters.
    pub median: f64,
    /// Max over the letters.
    pub max: f64,
    /// Letters with a finite value.
    pub n: usize,
    /// Letters (or, for `failures`, trials) that failed or diverged.
    pub failed: usize,
}

fn row(method: &str, task: &str, metric: &str, values: &[f64], failed: usize) -> Row {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let mean = if n == 0 {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / n as f64
    };
    let median = if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    Row {
        method: method.into(),
        task: task.into(),
        metric: metric.into(),
        mean,
        median,
        max: v.last().copied().unwrap_or(f64::NAN),
        n,
        failed: failed + (values.len() - n),
    }
}

fn col(x: MatRef<'_, f64>, j: usize) -> Vec<f64> {
    (0..x.nrows()).map(|i| x[(i, j)]).collect()
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Distance from `p` to the polyline of the demo's samples.
fn path_distance(demo: MatRef<'_, f64>, p: &[f64]) -> f64 {
    let n = demo.nrows();
    let mut best = f64::INFINITY;
    for j in 0..demo.ncols() - 1 {
        let a = col(demo, j);
        let b = col(demo, j + 1);
        let ab: Vec<f64> = (0..n).map(|i| b[i] - a[i]).collect();
        let l2: f64 = ab.iter().map(|v| v * v).sum();
        let t = if l2 == 0.0 {
            0.0
        } else {
            ((0..n).map(|i| (p[i] - a[i]) * ab[i]).sum::<f64>() / l2).clamp(0.0, 1.0)
        };
        let q: Vec<f64> = (0..n).map(|i| a[i] + t * ab[i]).collect();
        best = best.min(dist(p, &q));
    }
    best
}

/// Catmull-Rom interpolation of the demo at fractional sample `s` (clamped to the ends).
fn demo_at(demo: MatRef<'_, f64>, s: f64) -> Vec<f64> {
    let t = demo.ncols();
    let s = s.clamp(0.0, (t - 1) as f64);
    let j = (s.floor() as usize).min(t - 2);
    let f = s - j as f64;
    let p = |k: isize| col(demo, k.clamp(0, t as isize - 1) as usize);
    let (p0, p1, p2, p3) = (
        p(j as isize - 1),
        p(j as isize),
        p(j as isize + 1),
        p(j as isize + 2),
    );
    (0..demo.nrows())
        .map(|i| {
            let (a, b, c, d) = (p0[i], p1[i], p2[i], p3[i]);
            0.5 * (2.0 * b
                + (-a + c) * f
                + (2.0 * a - 5.0 * b + 4.0 * c - d) * f * f
                + (-a + 3.0 * b - 3.0 * c + d) * f * f * f)
        })
        .collect()
}

/// The per-letter outcome of every task for one method (NaN = not applicable / diverged).
#[derive(Debug, Clone, Default)]
struct LetterOut {
    end_distance: f64,
    peak_speed_ratio: f64,
    overshoot: f64,
    distance_10x: f64,
    e_pred: f64,
    e_pred_79: f64,
    start_failures: usize,
    start_trials: usize,
    start_final: f64,
    goal_final: f64,
    goal_shape: f64,
    goal_shape_ratio: f64,
    tau_err: [f64; 4],
    push_closed_steps: f64,
    push_closed_final: f64,
    push_open_steps: f64,
    push_open_final: f64,
    arrival_plot: Vec<(f64, f64)>,
    goal_plots: Vec<Vec<(f64, f64)>>,
    push_plots: Vec<Vec<(f64, f64)>>,
}

/// Steps back within 2 %, final distance, the plotted path.
type PushOutcome = (f64, f64, Vec<(f64, f64)>);

/// A letter's plotted paths.
type Paths = Vec<Vec<(f64, f64)>>;

/// The methods as generators of motions.
enum Method {
    Admd(Box<Primitive>, Box<PrimitiveParams>),
    Dmp(Box<dmp::Dmp>),
    Pedmd(Box<poly_edmd::PolyEdmdModel>),
}

impl Method {
    fn name(&self) -> &'static str {
        match self {
            Method::Admd(..) => "aDMD",
            Method::Dmp(_) => "DMP",
            Method::Pedmd(_) => "pEDMD-3",
        }
    }

    /// `samples` samples from `start` to the demo goal at the demo's rate (column 0 = start).
    fn run_from(&self, start: &[f64], goal: &[f64], samples: usize) -> anyhow::Result<Mat<f64>> {
        Ok(match self {
            Method::Admd(p, _) => {
                // Closed loop, robot following the commands: one re-lift at the start, then the
                // linear rollout from the lifted resting window.
                let mut s = p.stepper(&GenerateOptions::new(0))?;
                let mut x = Mat::<f64>::zeros(start.len(), samples);
                let mut cur = start.to_vec();
                for j in 0..samples {
                    for (i, v) in cur.iter().enumerate() {
                        x[(i, j)] = *v;
                    }
                    if j + 1 < samples {
                        cur = match s.step(&cur) {
                            Ok(c) => c,
                            Err(_) => vec![f64::NAN; start.len()],
                        };
                    }
                }
                x
            }
            Method::Dmp(d) => d.rollout(start, goal, samples),
            Method::Pedmd(m) => {
                let r = m.reconstruct(start, samples - 1, koopman_linalg::FilterPolicy::None)?;
                Mat::from_fn(start.len(), samples, |i, j| {
                    if j == 0 {
                        start[i]
                    } else {
                        r.measurement[(i, j - 1)]
                    }
                })
            }
        })
    }
}

fn similarity_apply(x: MatRef<'_, f64>, x0: &[f64], g: &[f64], s: &[f64], g2: &[f64]) -> Mat<f64> {
    let t = primitive::similarity::Similarity::new(x0, g, s, g2);
    let mut out = Mat::<f64>::zeros(x.nrows(), x.ncols());
    let mut y = vec![0.0; x.nrows()];
    for j in 0..x.ncols() {
        t.apply(&col(x, j), &mut y);
        for (i, v) in y.iter().enumerate() {
            out[(i, j)] = *v;
        }
    }
    out
}

fn points(x: MatRef<'_, f64>, scale: f64) -> Vec<(f64, f64)> {
    (0..x.ncols())
        .map(|j| (scale * x[(0, j)], scale * x[(1, j)]))
        .collect()
}

#[allow(clippy::too_many_lines)]
fn evaluate(
    method: &Method,
    demo: MatRef<'_, f64>,
    dt: f64,
    starts: &[Vec<f64>],
    scale: f64,
) -> anyhow::Result<LetterOut> {
    let (n, t) = (demo.nrows(), demo.ncols());
    let x0 = col(demo, 0);
    let g = col(demo, t - 1);
    let unit = dist(&x0, &g);
    let horizon = 10 * (t - 1) + 1;
    let mut out = LetterOut::default();
    // Arrival.
    let rec = method.run_from(&x0, &g, horizon)?;
    let d_at = |x: MatRef<'_, f64>, j: usize, goal: &[f64]| dist(&col(x, j), goal);
    out.end_distance = d_at(rec.as_ref(), t - 1, &g) / unit;
    // Largest step of the motion over the largest step of the demo (a blend or fit that
    // rushes to the goal shows here).
    let peak = |x: MatRef<'_, f64>, len: usize| -> f64 {
        (1..len)
            .map(|j| dist(&col(x, j), &col(x, j - 1)))
            .fold(0.0, f64::max)
    };
    out.peak_speed_ratio = peak(rec.as_ref(), horizon) / peak(demo, t);
    out.overshoot = (t - 1..horizon)
        .map(|j| d_at(rec.as_ref(), j, &g))
        .fold(0.0, f64::max)
        / unit;
    out.distance_10x = d_at(rec.as_ref(), horizon - 1, &g) / unit;
    let mse = |j: usize| -> f64 {
        (0..n)
            .map(|i| (rec[(i, j)] - demo[(i, j)]).powi(2))
            .sum::<f64>()
            / n as f64
    };
    out.e_pred = (1..t).map(mse).sum();
    out.e_pred_79 = (1..t.saturating_sub(20)).map(mse).sum();
    out.arrival_plot = points(rec.as_ref(), scale);
    let base_shape = ((0..t)
        .map(|j| dist(&col(rec.as_ref(), j), &col(demo, j)).powi(2))
        .sum::<f64>()
        / t as f64)
        .sqrt()
        / unit;
    // Starts.
    let mut fails = 0;
    let mut finals = Vec::new();
    for s in starts {
        let x = method.run_from(s, &g, horizon)?;
        let d = d_at(x.as_ref(), horizon - 1, &g) / unit;
        if d.is_nan() || d > 0.01 {
            fails += 1;
        }
        finals.push(d);
    }
    out.start_failures = fails;
    out.start_trials = starts.len();
    out.start_final = finals.iter().copied().fold(0.0, f64::max);
    // Goals.
    let mut gf = Vec::new();
    let mut gs = Vec::new();
    for &s in &[0.1, 0.5, 1.0, 1.5] {
        for &phi in &[-30f64, 30.0] {
            let (c, sn) = (phi.to_radians().cos(), phi.to_radians().sin());
            let v = [g[0] - x0[0], g[1] - x0[1]];
            let g2 = vec![
                x0[0] + s * (c * v[0] - sn * v[1]),
                x0[1] + s * (sn * v[0] + c * v[1]),
            ];
            let new_unit = dist(&x0, &g2);
            let x = match method {
                Method::Admd(p, _) => p.generate(&GenerateOptions {
                    goal: Some(g2.clone()),
                    ..GenerateOptions::new(t)
                })?,
                Method::Dmp(d) => d.rollout(&x0, &g2, t),
                Method::Pedmd(_) => {
                    // No goal mechanism of its own: the same similarity transform of its
                    // reconstruction.
                    similarity_apply(rec.as_ref().subcols(0, t), &x0, &g, &x0, &g2)
                }
            };
            let target = similarity_apply(demo, &x0, &g, &x0, &g2);
            gf.push(d_at(x.as_ref(), t - 1, &g2) / new_unit);
            gs.push(
                ((0..t)
                    .map(|j| dist(&col(x.as_ref(), j), &col(target.as_ref(), j)).powi(2))
                    .sum::<f64>()
                    / t as f64)
                    .sqrt()
                    / new_unit,
            );
            if s == 0.5 || s == 1.5 {
                out.goal_plots.push(points(x.as_ref(), scale));
            }
        }
    }
    out.goal_final = gf.iter().copied().fold(0.0, f64::max);
    out.goal_shape = gs.iter().copied().fold(0.0, f64::max);
    out.goal_shape_ratio = out.goal_shape / base_shape;
    // Tau and rate: [tau 1, tau 0.5, tau 2, 10x rate].
    out.tau_err = [f64::NAN; 4];
    let cases: [(f64, f64); 4] = [(1.0, 1.0), (0.5, 1.0), (2.0, 1.0), (1.0, 0.1)];
    for (q, &(tau, rate)) in cases.iter().enumerate() {
        let h = rate / tau; // demo samples per output sample
        let samples = ((t - 1) as f64 / h).round() as usize + 1;
        let x = match method {
            Method::Admd(p, _) => Some(p.generate(&GenerateOptions {
                tau,
                dt: Some(rate * dt),
                ..GenerateOptions::new(samples)
            })?),
            Method::Dmp(_) if rate == 1.0 => {
                // The DMP's own time constant: fitted at period tau dt, rolled out at it.
                let d = dmp::Dmp::fit(demo, tau * dt, &dmp::DmpParams::new().check()?)?;
                // Output sample k is at demo sample k: compare with every demo sample.
                let r = d.rollout(&x0, &g, t);
                let e = ((0..t)
                    .map(|j| dist(&col(r.as_ref(), j), &col(demo, j)).powi(2))
                    .sum::<f64>()
                    / t as f64)
                    .sqrt()
                    / unit;
                out.tau_err[q] = e;
                None
            }
            Method::Dmp(d) => {
                // Another output rate: the same DMP integrated with output period rate dt.
                let mut run = d.run(&x0, &g, rate * dt);
                let mut x = Mat::<f64>::zeros(n, samples);
                for i in 0..n {
                    x[(i, 0)] = x0[i];
                }
                for k in 1..samples {
                    let y = run.step();
                    for i in 0..n {
                        x[(i, k)] = y[i];
                    }
                }
                Some(x)
            }
            _ => None,
        };
        if let Some(x) = x {
            let e = ((0..samples)
                .map(|k| dist(&col(x.as_ref(), k), &demo_at(demo, k as f64 * h)).powi(2))
                .sum::<f64>()
                / samples as f64)
                .sqrt()
                / unit;
            out.tau_err[q] = e;
        }
    }
    // Push.
    out.push_closed_steps = f64::NAN;
    out.push_closed_final = f64::NAN;
    out.push_open_steps = f64::NAN;
    out.push_open_final = f64::NAN;
    let extent = (0..t).map(|j| dist(&col(demo, j), &g)).fold(0.0, f64::max);
    let mid = (t - 1) / 2;
    let vel: Vec<f64> = (0..n)
        .map(|i| demo[(i, mid + 1)] - demo[(i, mid - 1)])
        .collect();
    let vn = vel.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
    let push = [-vel[1] / vn * 0.1 * extent, vel[0] / vn * 0.1 * extent];
    let run_push = |closed: bool| -> anyhow::Result<Option<PushOutcome>> {
        let mut cur = x0.clone();
        let mut traj = Mat::<f64>::zeros(n, horizon);
        match method {
            Method::Admd(_, params) => {
                let p = if closed {
                    match method {
                        Method::Admd(p, _) => (**p).clone(),
                        _ => unreachable!(),
                    }
                } else {
                    let open = PrimitiveParams {
                        relift_tolerance: f64::INFINITY,
                        ..(**params).clone()
                    };
                    Primitive::fit_frozen(
                        match method {
                            Method::Admd(p, _) => p.frozen_encoder().clone(),
                            _ => unreachable!(),
                        },
                        demo,
                        dt,
                        &open.check()?,
                    )?
                };
                let mut s = p.stepper(&GenerateOptions::new(0))?;
                for j in 0..horizon {
                    for i in 0..n {
                        traj[(i, j)] = cur[i];
                    }
                    cur = s.step(&cur).unwrap_or_else(|_| vec![f64::NAN; n]);
                    if j == mid {
                        cur[0] += push[0];
                        cur[1] += push[1];
                    }
                }
            }
            Method::Dmp(d) if closed => {
                // The DMP's own state is pushed; phase and velocity carry on.
                let mut run = d.run(&x0, &g, dt);
                for j in 0..horizon {
                    for i in 0..n {
                        traj[(i, j)] = cur[i];
                    }
                    cur = run.step().to_vec();
                    if j == mid {
                        cur[0] += push[0];
                        cur[1] += push[1];
                        run.set_position(&cur);
                    }
                }
            }
            Method::Pedmd(m) if closed => {
                for j in 0..horizon {
                    for i in 0..n {
                        traj[(i, j)] = cur[i];
                    }
                    let r = m.reconstruct(&cur, 1, koopman_linalg::FilterPolicy::None);
                    cur = match r {
                        Ok(r) => col(r.measurement.as_ref(), 0),
                        Err(_) => vec![f64::NAN; n],
                    };
                    if j == mid {
                        cur[0] += push[0];
                        cur[1] += push[1];
                    }
                }
            }
            _ => return Ok(None),
        }
        // Steps after the push (sample mid + 1 is the pushed one) until within 2 %.
        let mut back = f64::NAN;
        for j in mid + 1..horizon {
            if path_distance(demo, &col(traj.as_ref(), j)) <= 0.02 * unit {
                back = (j - (mid + 1)) as f64;
                break;
            }
        }
        let fin = dist(&col(traj.as_ref(), horizon - 1), &g) / unit;
        Ok(Some((
            back,
            fin,
            points(traj.as_ref().subcols(0, 2 * t), scale),
        )))
    };
    if let Some((b, f, pts)) = run_push(true)? {
        out.push_closed_steps = b;
        out.push_closed_final = f;
        out.push_plots.push(pts);
    }
    if let Some((b, f, pts)) = run_push(false)? {
        out.push_open_steps = b;
        out.push_open_final = f;
        out.push_plots.push(pts);
    }
    Ok(out)
}

/// The default model path: the full reproduce-table run's, else the quick one's.
fn default_model() -> Option<PathBuf> {
    let root = workspace_root().join("target");
    ["reproduce-table", "reproduce-table-quick"]
        .iter()
        .map(|d| root.join(d).join("model").join(training::MODEL_FILE))
        .find(|p| p.exists())
}

/// Runs the task.
#[allow(clippy::too_many_lines)]
pub fn run(args: PrimitivesArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let config = ReproduceConfig::default();
    let (protocol, training_config) = checked(&config)?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| workspace_root().join("target").join("primitives"));
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let (_lasa, letters) = load_letters(&protocol)?;
    let model_path = match args.model.clone().or_else(default_model) {
        Some(p) => p,
        None => bail!(
            "no trained encoder: run `cargo xtask reproduce-table` (or `--quick`) first, or pass \
             --model FILE (a model.safetensors)"
        ),
    };
    let model = autoencoder::Autoencoder::load_expecting(&model_path, &training_config.get().model)
        .with_context(|| format!("cannot load {}", model_path.display()))?;
    println!(
        "encoder {} ({:.1} s)",
        model_path.display(),
        started.elapsed().as_secs_f64()
    );
    let mut base = PrimitiveParams::default();
    if let Some(s) = args.settle_durations {
        base.settle_durations = s;
    }
    if let Some(a) = args.arrival_window {
        base.arrival_window = a;
    }
    if let Some(g) = args.deviation_decay {
        base.deviation_decay = g;
    }
    if let Some(r) = &args.readout {
        base.readout = match r.as_str() {
            "rollout" => primitive::StateReadout::Rollout,
            "state-rows" => primitive::StateReadout::StateRows,
            other => bail!("--readout {other}: expected `rollout` or `state-rows`"),
        };
    }
    if let Some(s) = args.noise_sigma {
        base.noise_sigma = s;
    }
    let n_starts = if args.quick { 50 } else { 1000 };
    let frozen = primitive::FrozenEncoder::from_model(&model)?;
    let mut methods_out: Vec<(String, Vec<LetterOut>)> = Vec::new();
    for which in 0..3 {
        let per: Vec<anyhow::Result<LetterOut>> = letters
            .par_iter()
            .map(|l| {
                let demo = l.traj.as_ref();
                let method = match which {
                    0 => {
                        let params = PrimitiveParams {
                            noise_stream: metrics::stream_for_name(&l.name),
                            ..base.clone()
                        };
                        let p = Primitive::fit_frozen(frozen.clone(), demo, l.dt, &params.check()?)
                            .with_context(|| format!("{}: aDMD primitive fit", l.name))?;
                        Method::Admd(Box::new(p), Box::new(params))
                    }
                    1 => Method::Dmp(Box::new(dmp::Dmp::fit(
                        demo,
                        l.dt,
                        &dmp::DmpParams::new().check()?,
                    )?)),
                    _ => Method::Pedmd(Box::new(
                        poly_edmd::PolyEdmdParams::new(3)
                            .truncation(protocol.params().truncation)
                            .check()?
                            .fit(demo)?,
                    )),
                };
                // Random starts: uniform in the box of twice the bounding box, same centre.
                let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
                rng.set_stream(metrics::stream_for_name(&l.name));
                let (lo, hi): (Vec<f64>, Vec<f64>) = (0..demo.nrows())
                    .map(|i| {
                        let v: Vec<f64> = (0..demo.ncols()).map(|j| demo[(i, j)]).collect();
                        let (a, b) = (
                            v.iter().copied().fold(f64::INFINITY, f64::min),
                            v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                        );
                        let (c, h) = (0.5 * (a + b), b - a);
                        (c - h, c + h)
                    })
                    .unzip();
                let starts: Vec<Vec<f64>> = (0..n_starts)
                    .map(|_| {
                        (0..lo.len())
                            .map(|i| rng.random_range(lo[i]..hi[i]))
                            .collect()
                    })
                    .collect();
                let scale = l.scaling.factor;
                evaluate(&method, demo, l.dt, &starts, scale)
                    .with_context(|| format!("{}: {}", l.name, method.name()))
            })
            .collect();
        let per = per.into_iter().collect::<anyhow::Result<Vec<_>>>()?;
        let name = ["aDMD", "DMP", "pEDMD-3"][which];
        println!("{name} done ({:.1} s)", started.elapsed().as_secs_f64());
        methods_out.push((name.to_string(), per));
    }
    // Rows.
    let mut rows = Vec::new();
    let unseen: Vec<bool> = letters.iter().map(|l| !l.train).collect();
    for (m, per) in &methods_out {
        let f = |g: &dyn Fn(&LetterOut) -> f64| -> Vec<f64> { per.iter().map(g).collect() };
        let fails_nan = |v: &[f64]| v.iter().filter(|x| !x.is_finite()).count();
        let mut push = |task: &str, metric: &str, v: Vec<f64>| {
            let failed = fails_nan(&v);
            let mut r = row(m, task, metric, &v, 0);
            r.failed = failed;
            rows.push(r);
        };
        push("arrival", "end_distance", f(&|o| o.end_distance));
        push("arrival", "overshoot", f(&|o| o.overshoot));
        push("arrival", "peak_speed_ratio", f(&|o| o.peak_speed_ratio));
        push("arrival", "distance_10x", f(&|o| o.distance_10x));
        push("arrival", "e_pred", f(&|o| o.e_pred));
        push("arrival", "e_pred_79", f(&|o| o.e_pred_79));
        let unseen_e: Vec<f64> = per
            .iter()
            .zip(&unseen)
            .filter(|(_, u)| **u)
            .map(|(o, _)| o.e_pred_79)
            .collect();
        push("arrival", "e_pred_79_unseen", unseen_e);
        push(
            "starts",
            "failures",
            per.iter().map(|o| o.start_failures as f64).collect(),
        );
        push("starts", "worst_final_distance", f(&|o| o.start_final));
        push("goal", "final_error", f(&|o| o.goal_final));
        push("goal", "shape_error", f(&|o| o.goal_shape));
        push("goal", "shape_error_ratio", f(&|o| o.goal_shape_ratio));
        for (q, name) in ["tau_1", "tau_0.5", "tau_2", "rate_10x"].iter().enumerate() {
            push("tau", &format!("{name}_error"), f(&|o| o.tau_err[q]));
            if q > 0 {
                push(
                    "tau",
                    &format!("{name}_ratio"),
                    f(&|o| o.tau_err[q] / o.tau_err[0]),
                );
            }
        }
        push("push", "closed_steps_to_2pct", f(&|o| o.push_closed_steps));
        push("push", "closed_final_distance", f(&|o| o.push_closed_final));
        push("push", "open_steps_to_2pct", f(&|o| o.push_open_steps));
        push("push", "open_final_distance", f(&|o| o.push_open_final));
        // `starts/failures`: `failed` = failed trials of all letters.
        let total: usize = per.iter().map(|o| o.start_failures).sum();
        if let Some(r) = rows
            .iter_mut()
            .rev()
            .find(|r| r.method == *m && r.task == "starts" && r.metric == "failures")
        {
            r.failed = total;
        }
    }
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "model": model_path.display().to_string(),
        "quick": args.quick,
        "starts_per_letter": n_starts,
        "seed": args.seed,
        "primitive_params": base,
        "rows": rows,
    }))?;
    std::fs::write(out_dir.join("primitives.json"), json)?;
    let mut md = String::from(
        "# Movement primitives on LASA (`cargo xtask primitives`)\n\nDistances in units of the \
         demo's start-goal distance; mean / median / max over the 26 letters (finite values, n), \
         failed = letters (for `starts/failures`: trials) failed or not applicable.\n\n\
         | method | task | metric | mean | median | max | n | failed |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {} | {:.4e} | {:.4e} | {:.4e} | {} | {} |\n",
            r.method, r.task, r.metric, r.mean, r.median, r.max, r.n, r.failed
        ));
    }
    md.push_str(&format!(
        "\n{n_starts} random starts per letter; model {}; primitive parameters: {:?}\n",
        model_path.display(),
        base
    ));
    std::fs::write(out_dir.join("primitives.md"), &md)?;
    // Plots (aDMD): arrival over 10 durations, the 4 goals at s = 0.5 and 1.5, the push.
    let admd = &methods_out[0].1;
    let plot = |what: &str, curves: &[&str], pick: &dyn Fn(&LetterOut) -> Paths| {
        let cells: Vec<LetterPlot> = letters
            .iter()
            .zip(admd)
            .map(|(l, o)| LetterPlot {
                name: l.name.clone(),
                train: l.train,
                original: points(l.traj.as_ref(), l.scaling.factor),
                reconstructions: pick(o),
            })
            .collect();
        let legend = GridLegend {
            original: "demo",
            curves,
        };
        draw_grid(
            &out_dir.join(what),
            &format!("aDMD primitive: {what}"),
            &legend,
            &cells,
        )
    };
    plot("arrival", &["generated over 10 demo durations"], &|o| {
        vec![o.arrival_plot.clone()]
    })?;
    plot(
        "goal",
        &["moved to a new goal (goal - start scaled by 0.5 or 1.5, turned by -30 or 30 deg)"],
        &|o| o.goal_plots.clone(),
    )?;
    plot(
        "push",
        &["pushed mid-way, closed loop", "pushed mid-way, open loop"],
        &|o| o.push_plots.clone(),
    )?;
    println!("{md}");
    println!(
        "wrote {} ({:.1} s)",
        out_dir.join("primitives.{md,json}").display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catmull_rom_is_exact_at_samples_and_on_lines() {
        let x = Mat::from_fn(2, 5, |i, j| (i + 1) as f64 * j as f64);
        for j in 0..5 {
            assert_eq!(demo_at(x.as_ref(), j as f64), col(x.as_ref(), j));
        }
        let v = demo_at(x.as_ref(), 1.25);
        assert!((v[0] - 1.25).abs() < 1e-12 && (v[1] - 2.5).abs() < 1e-12);
        assert!((path_distance(x.as_ref(), &[1.0, 0.0]) - (0.8f64).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn rows_aggregate_finite_values_and_count_the_rest() {
        let r = row("m", "t", "x", &[1.0, f64::NAN, 3.0, 2.0], 0);
        assert_eq!(
            (r.mean, r.median, r.max, r.n, r.failed),
            (2.0, 2.0, 3.0, 3, 1)
        );
    }
}
