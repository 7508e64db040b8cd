//! `cargo xtask mocap [--quick]`: rhythmic primitives on the DeepMimic walking clips.
//!
//! An autoencoder is trained on [`TRAIN_CLIPS`] (each tiled twice, so the windows that cross the
//! loop join are seen; 28 joint coordinates, `--delays` delays, one scale factor over the
//! training clips); then every one of the six walking clips (trained and unseen) is fitted, one
//! period = all its frames (`docs/mocap.md`), by four methods:
//! - `aDMD`: `primitive::Primitive` of kind rhythmic with the trained encoder;
//! - `Hankel DMD`: the same fit with the identity encoder (observables = the delay window);
//! - `DMP`: the rhythmic DMP (`dmp::Rhythmic`, default parameters);
//! - `aDMD discrete`: the discrete primitive (the failure the rhythmic kind answers).
//!
//! Metrics (rows `{method, clip, metric, value}`; joint angles in rad):
//! - `e_pred_single`: the paper's E_pred (sum over the `P - 1` predicted samples of the MSE over
//!   the 28 joints) of the first generated cycle from the demo's first frame;
//! - `e_pred_noisy`: its mean over noisy starts (the first frame plus `N(0, (0.05 A_i)^2)` on
//!   joint `i`, `A_i` = half the joint's range in the demo; phase known, 0, as the DMP's);
//! - `dtw`: DTW distance (`metrics::dtw_distance`) of the first cycle to the demo;
//! - `amplitude_drift_c{1..10}`: per generated cycle, mean amplitude (mean over joints of half
//!   the range) over the demo's, minus 1; `amplitude_drift_max`: the largest absolute value;
//! - `cycle_error_c{1..10}`: RMS error of each cycle against the demo's (aligned by phase:
//!   sample `k` of every cycle against frame `k`); `cycle_error_ratio_max` = `max_c e_c / e_1`
//!   (errors floored at [`ERROR_FLOOR`] times the amplitude);
//! - `starts_on_cycle` (of `starts_total`): random starts (a demo frame picked uniformly plus
//!   `N(0, (0.05 A_i)^2)`; the Koopman primitives estimate its phase) within 1 % of `|A|` of the
//!   method's own cycle after one period;
//!   `starts_worst_distance`: the largest such distance over `|A|`;
//! - `fit_seconds`: the fit's wall time.
//!
//! Training: `train_seconds_total`, `train_seconds_per_epoch` (median step), and the scaling of
//! the time per epoch with `n` (the first `n` joint coordinates) and `d`.
//! Writes `target/mocap/mocap.{md,json}` and one plot per clip (`<clip>.png`, 4 joints of largest
//! amplitude against time: the demo tiled over 10 cycles and each method's 10 generated cycles).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use dmp::{Length, Period, Rhythmic, RhythmicParams};
use faer::{Mat, MatRef};
use mocap::{ConvertOptions, Mocap, WALKING_CLIPS};
use primitive::{
    mean_amplitude, per_cycle_stats, FrozenEncoder, GenerateOptions, Kind, Primitive,
    PrimitiveParams, Rhythm,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, Uniform};
use serde::Serialize;
use training::{RunConfig, Trainer, TrainingData};

use crate::plots;
use crate::reproduce::workspace_root;

/// The clips the encoder is trained on; the other walking clips are unseen.
pub const TRAIN_CLIPS: [&str; 3] = [
    "humanoid3d_walk",
    "walker/0walk_forward",
    "walker/turn_left0",
];

/// Generated cycles per clip.
pub const CYCLES: usize = 10;
/// Perturbation of starts, relative to each joint's amplitude.
pub const START_SIGMA: f64 = 0.05;
/// Per-cycle errors below this fraction of the demo's amplitude count as this (rounding: the
/// rhythmic default passes through every demo sample), so `cycle_error_ratio_max` is defined.
pub const ERROR_FLOOR: f64 = 1e-9;
/// "On the cycle": distance to the cycle at most this fraction of `|A|`.
pub const ON_CYCLE_TOLERANCE: f64 = 0.01;

/// Options of `cargo xtask mocap`.
#[derive(clap::Args, Debug)]
pub struct MocapArgs {
    /// The CI profile: 20 training epochs, 20 random starts and 10 noisy starts per clip, a 2 x 2
    /// (n, d) timing grid of 3 epochs each.
    #[arg(long)]
    pub quick: bool,
    /// Training epochs (default: 20000, quick 20).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Delays d of the encoder's windows.
    #[arg(long, default_value_t = 8)]
    pub delays: usize,
    /// Output directory (default target/mocap).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of training and of the random starts.
    #[arg(long, default_value_t = 20261217)]
    pub seed: u64,
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Method.
    pub method: String,
    /// Clip (or `training` for the training figures).
    pub clip: String,
    /// Metric name.
    pub metric: String,
    /// Value (NaN = not applicable).
    pub value: f64,
}

/// The JSON output.
#[derive(Debug, Serialize)]
pub struct Report {
    /// `quick` or `full`.
    pub profile: String,
    /// Clips the encoder was trained on.
    pub train_clips: Vec<String>,
    /// Every row.
    pub rows: Vec<Row>,
    /// Time per epoch against `(n, d)`: `(n, d, seconds per epoch)`.
    pub scaling: Vec<(usize, usize, f64)>,
    /// Wall time of the whole task.
    pub seconds: f64,
}

struct ClipData {
    name: String,
    x: Mat<f64>,
    dt: f64,
}

fn load(mocap: &Mocap, name: &str) -> anyhow::Result<ClipData> {
    let js = mocap
        .clip(name)
        .with_context(|| format!("clip {name}"))?
        .to_joint_space(&ConvertOptions::joints_only())
        .with_context(|| format!("clip {name}: joint space"))?;
    Ok(ClipData {
        name: name.into(),
        x: js.data,
        dt: js.dt,
    })
}

fn tiled(x: MatRef<'_, f64>, times: usize) -> Mat<f64> {
    let p = x.ncols();
    Mat::from_fn(x.nrows(), p * times, |i, j| x[(i, j % p)])
}

/// Trains on the first `n` rows of the training clips; returns the trainer and per-step times.
fn train(
    clips: &[&ClipData],
    n: usize,
    delays: usize,
    epochs: usize,
    seed: u64,
) -> anyhow::Result<(Trainer, f64, Vec<f64>)> {
    let tiles: Vec<Mat<f64>> = clips
        .iter()
        .map(|c| tiled(c.x.as_ref().subrows(0, n), 2))
        .collect();
    let scaling =
        delay_coordinates::scale_by_max_abs(&tiles.iter().map(|t| t.as_ref()).collect::<Vec<_>>())
            .context("scaling")?;
    let scaled: Vec<Mat<f64>> = tiles.iter().map(|t| scaling.apply(t.as_ref())).collect();
    let views: Vec<(String, MatRef<'_, f64>)> = clips
        .iter()
        .zip(&scaled)
        .map(|(c, x)| (c.name.clone(), x.as_ref()))
        .collect();
    let data = TrainingData::from_trajectories(&views, delays)?;
    let mut config = RunConfig {
        epochs,
        seed,
        ..RunConfig::default()
    };
    config.model.input_dim = n * (delays + 1);
    let config = config.check()?;
    let mut trainer = Trainer::new(&config, data)?;
    let mut steps = Vec::with_capacity(epochs);
    for _ in 0..epochs {
        let t = Instant::now();
        trainer.step()?;
        steps.push(t.elapsed().as_secs_f64());
    }
    Ok((trainer, scaling.factor, steps))
}

fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

/// A method's generator: `generate(start, samples)` (start `None` = the demo's first frame for
/// the cycle metrics) and its cycle (dense points) for the distance of a state to it.
enum Method {
    Koopman(Box<Primitive>),
    Dmp(Box<Rhythmic>, Mat<f64>),
}

impl Method {
    /// From `start`; `known_phase`: the start is a deviation from the demo's phase 0 (the
    /// DMP's phase always starts at 0), else the Koopman primitive estimates it.
    fn generate(
        &self,
        start: &[f64],
        samples: usize,
        known_phase: bool,
    ) -> anyhow::Result<Mat<f64>> {
        Ok(match self {
            Method::Koopman(p) => match &**p {
                Primitive::Rhythmic(p) => p.generate_with(
                    &GenerateOptions {
                        start: Some(start.to_vec()),
                        ..GenerateOptions::new(samples)
                    },
                    &Rhythm {
                        amplitude: 1.0,
                        phase: known_phase.then_some(0.0),
                    },
                )?,
                Primitive::Discrete(p) => p.generate(&GenerateOptions {
                    start: Some(start.to_vec()),
                    ..GenerateOptions::new(samples)
                })?,
            },
            Method::Dmp(d, _) => {
                let mut o = d.rollout_options(Length::Steps(samples));
                o.start = Some(start.to_vec());
                d.rollout_with(&o)?
            }
        })
    }

    /// Distance of `x` to the method's cycle (`None` for the discrete kind).
    fn distance(&self, x: &[f64]) -> anyhow::Result<Option<f64>> {
        Ok(match self {
            Method::Koopman(p) => match &**p {
                Primitive::Rhythmic(p) => Some(p.distance_to_cycle(x, 1.0, None)?.0),
                Primitive::Discrete(_) => None,
            },
            Method::Dmp(_, cycle) => Some(
                (0..cycle.ncols())
                    .map(|j| {
                        (0..x.len())
                            .map(|i| (x[i] - cycle[(i, j)]).powi(2))
                            .sum::<f64>()
                    })
                    .fold(f64::INFINITY, f64::min)
                    .sqrt(),
            ),
        })
    }
}

/// Runs the task: training and its timing grid, then every method on every clip, then the
/// report.
///
/// # Errors
/// Data, training, fitting or output failures.
pub fn run(args: MocapArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| workspace_root().join("target/mocap"));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mocap = Mocap::open_default().context("the DeepMimic clips")?;
    let clips: Vec<ClipData> = WALKING_CLIPS
        .iter()
        .map(|name| load(&mocap, name))
        .collect::<anyhow::Result<_>>()?;
    let train_set: Vec<&ClipData> = clips
        .iter()
        .filter(|c| TRAIN_CLIPS.contains(&c.name.as_str()))
        .collect();
    let (n, d) = (clips[0].x.nrows(), args.delays);
    let mut rows = Rows::default();
    let (trainer, factor) = train_timed(&args, &train_set, n, &mut rows)?;
    let scaling = timing_grid(&args, &train_set)?;
    let fit = Fits::new(trainer.model(), factor, n * (d + 1))?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    for clip in &clips {
        clip_rows(&args, clip, &fit, &mut rng, &mut rows, &out)?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let report = Report {
        profile: if args.quick { "quick" } else { "full" }.into(),
        train_clips: TRAIN_CLIPS.iter().map(|s| s.to_string()).collect(),
        rows: rows.0,
        scaling,
        seconds,
    };
    let json = serde_json::to_string_pretty(&report)?;
    crate::atomic::write(out.join("mocap.json"), json)?;
    let md = markdown(&report, n, d);
    crate::atomic::write(out.join("mocap.md"), &md)?;
    println!("{md}");
    println!(
        "wrote {} and {} in {seconds:.1} s",
        out.join("mocap.md").display(),
        out.join("mocap.json").display()
    );
    Ok(())
}

/// The report's rows, in the order they are measured.
#[derive(Default)]
struct Rows(Vec<Row>);

impl Rows {
    fn push(&mut self, method: MocapMethod, clip: &str, metric: &str, value: f64) {
        self.0.push(Row {
            method: method.name().into(),
            clip: clip.into(),
            metric: metric.into(),
            value,
        });
    }
}

/// Step 1: the encoder trained on the training clips, its training time recorded; returns the trainer
/// and the scale factor.
fn train_timed(
    args: &MocapArgs,
    train_set: &[&ClipData],
    n: usize,
    rows: &mut Rows,
) -> anyhow::Result<(training::Trainer, f64)> {
    let epochs = args.epochs.unwrap_or(if args.quick { 20 } else { 20_000 });
    let d = args.delays;
    let (trainer, factor, steps) = train(train_set, n, d, epochs, args.seed)?;
    let total: f64 = steps.iter().sum();
    let per_epoch = median(&steps[steps.len().min(1)..]);
    println!(
        "trained {epochs} epochs on {} clips (n = {n}, d = {d}) in {total:.2} s ({:.2} ms per epoch)",
        train_set.len(),
        per_epoch * 1e3
    );
    rows.push(MocapMethod::Admd, "training", "train_seconds_total", total);
    rows.push(
        MocapMethod::Admd,
        "training",
        "train_seconds_per_epoch",
        per_epoch,
    );
    rows.push(MocapMethod::Admd, "training", "epochs", epochs as f64);
    Ok((trainer, factor))
}

/// Step 2: scaling of the time per epoch with n and d: `(n, d, seconds per epoch)`.
fn timing_grid(
    args: &MocapArgs,
    train_set: &[&ClipData],
) -> anyhow::Result<Vec<(usize, usize, f64)>> {
    let (ns, ds, scale_epochs): (Vec<usize>, Vec<usize>, usize) = if args.quick {
        (vec![14, 28], vec![4, 8], 3)
    } else {
        (vec![7, 14, 28], vec![4, 8, 16], 20)
    };
    let mut scaling = Vec::new();
    for &sn in &ns {
        for &sd in &ds {
            let (_, _, st) = train(train_set, sn, sd, scale_epochs, args.seed)?;
            let e = median(&st[1.min(st.len())..]);
            println!("  n = {sn:2}, d = {sd:2}: {:.2} ms per epoch", e * 1e3);
            scaling.push((sn, sd, e));
        }
    }
    Ok(scaling)
}

/// A method of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MocapMethod {
    /// The rhythmic primitive on the trained encoder.
    Admd,
    /// The rhythmic primitive on the identity encoder of the delay windows.
    HankelDmd,
    /// The rhythmic DMP.
    Dmp,
    /// The discrete primitive on the trained encoder (no cycle: its starts are not applicable).
    AdmdDiscrete,
}

impl MocapMethod {
    /// The methods of the table, in its order.
    const ALL: [Self; 4] = [Self::Admd, Self::HankelDmd, Self::Dmp, Self::AdmdDiscrete];

    /// The name in the table and in `mocap.json`'s rows.
    fn name(self) -> &'static str {
        match self {
            Self::Admd => "aDMD",
            Self::HankelDmd => "Hankel DMD",
            Self::Dmp => "DMP",
            Self::AdmdDiscrete => "aDMD discrete",
        }
    }
}

impl std::fmt::Display for MocapMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What every clip's fits share: the trained encoder, the identity encoder of the windows, and
/// the rhythmic and discrete primitive parameters.
struct Fits {
    encoder: FrozenEncoder,
    identity: FrozenEncoder,
    rhythmic: primitive::ValidPrimitiveParams,
    discrete: primitive::ValidPrimitiveParams,
}

impl Fits {
    fn new(model: &autoencoder::Autoencoder, factor: f64, window: usize) -> anyhow::Result<Self> {
        Ok(Self {
            encoder: FrozenEncoder::from_model(model)?,
            identity: FrozenEncoder::identity(window)?,
            rhythmic: PrimitiveParams {
                kind: Kind::Rhythmic,
                scale_factor: factor,
                ..Default::default()
            }
            .check()?,
            discrete: PrimitiveParams {
                scale_factor: factor,
                ..Default::default()
            }
            .check()?,
        })
    }

    /// `method` fitted on `clip`.
    fn fit(&self, method: MocapMethod, clip: &ClipData) -> anyhow::Result<Method> {
        let (x, p) = (clip.x.as_ref(), clip.x.ncols());
        Ok(match method {
            MocapMethod::Admd => Method::Koopman(Box::new(Primitive::fit_frozen(
                self.encoder.clone(),
                x,
                clip.dt,
                &self.rhythmic,
            )?)),
            MocapMethod::HankelDmd => Method::Koopman(Box::new(Primitive::fit_frozen(
                self.identity.clone(),
                x,
                clip.dt,
                &self.rhythmic,
            )?)),
            MocapMethod::Dmp => {
                let dm = Rhythmic::fit(x, clip.dt, Period::Samples(p), &RhythmicParams::default())?;
                let mut o = dm.rollout_options(Length::Cycles(1.0));
                o.tau = 16.0 * dm.tau();
                let cycle = dm.rollout_with(&o)?;
                Method::Dmp(Box::new(dm), cycle)
            }
            MocapMethod::AdmdDiscrete => Method::Koopman(Box::new(Primitive::fit_frozen(
                self.encoder.clone(),
                x,
                clip.dt,
                &self.discrete,
            )?)),
        })
    }
}

/// What every method of one clip is measured from: the clip's amplitudes, its first frame, the
/// noisy first frames and the random starts.
struct ClipStarts {
    amp_norm: f64,
    x0: Vec<f64>,
    noisy: Vec<Vec<f64>>,
    starts: Vec<Vec<f64>>,
}

impl ClipStarts {
    /// Draws the noisy first frames, then the random starts (near a uniformly drawn frame), from
    /// `rng`.
    fn draw(clip: &ClipData, quick: bool, rng: &mut ChaCha8Rng) -> Self {
        let (n_starts, n_noisy) = if quick { (20, 10) } else { (100, 100) };
        let (x, p) = (&clip.x, clip.x.ncols());
        let amp: Vec<f64> = (0..x.nrows())
            .map(|i| mean_amplitude(x.as_ref().subrows(i, 1), 0, p))
            .collect();
        let amp_norm = amp.iter().map(|a| a * a).sum::<f64>().sqrt();
        let x0: Vec<f64> = x.col(0).iter().copied().collect();
        let noisy: Vec<Vec<f64>> = (0..n_noisy).map(|_| perturb(&x0, &amp, rng)).collect();
        let starts: Vec<Vec<f64>> = (0..n_starts)
            .map(|_| {
                let j = Uniform::new(0, p).expect("p > 0").sample(rng);
                let on: Vec<f64> = x.col(j).iter().copied().collect();
                perturb(&on, &amp, rng)
            })
            .collect();
        Self {
            amp_norm,
            x0,
            noisy,
            starts,
        }
    }
}

/// Step 3: every method fitted on `clip` and measured (its rows), and the clip's plot.
fn clip_rows(
    args: &MocapArgs,
    clip: &ClipData,
    fits: &Fits,
    rng: &mut ChaCha8Rng,
    rows: &mut Rows,
    out: &Path,
) -> anyhow::Result<()> {
    let starts = ClipStarts::draw(clip, args.quick, rng);
    let mut generated = Vec::new();
    for name in MocapMethod::ALL {
        let t = Instant::now();
        let method = fits.fit(name, clip)?;
        rows.push(name, &clip.name, "fit_seconds", t.elapsed().as_secs_f64());
        let long = cycle_rows(name, &method, clip, &starts, rows)?;
        start_rows(name, &method, clip, &starts, rows)?;
        if let Method::Koopman(pr) = &method {
            if let Primitive::Rhythmic(pr) = &**pr {
                rows.push(
                    name,
                    &clip.name,
                    "harmonics",
                    pr.cycle().harmonics().len() as f64,
                );
            }
        }
        generated.push((name.name(), long));
    }
    plot_clip(out, clip, &generated)
}

/// The generated cycles from the demo's first frame (single and noisy E_pred, DTW, per-cycle
/// amplitude drift and error); returns the long generation for the plot.
fn cycle_rows(
    name: MocapMethod,
    method: &Method,
    clip: &ClipData,
    starts: &ClipStarts,
    rows: &mut Rows,
) -> anyhow::Result<Mat<f64>> {
    let (x, p, c) = (clip.x.as_ref(), clip.x.ncols(), clip.name.as_str());
    let long = method.generate(&starts.x0, CYCLES * p + 1, true)?;
    let first = long.as_ref().subcols(0, p);
    rows.push(name, c, "e_pred_single", e_pred(first, x));
    let mut e_noisy = 0.0;
    for s in &starts.noisy {
        e_noisy += e_pred(method.generate(s, p, true)?.as_ref(), x);
    }
    rows.push(name, c, "e_pred_noisy", e_noisy / starts.noisy.len() as f64);
    rows.push(name, c, "dtw", metrics::dtw_distance(first, x)?);
    let stats = per_cycle_stats(long.as_ref(), x, p);
    let demo_amp = mean_amplitude(x, 0, p);
    let floor = ERROR_FLOOR * demo_amp;
    let mut drift_max: f64 = 0.0;
    let mut ratio_max: f64 = 0.0;
    for (k, s) in stats.iter().enumerate() {
        let drift = s.amplitude / demo_amp - 1.0;
        drift_max = drift_max.max(drift.abs());
        ratio_max = ratio_max.max(s.error.max(floor) / stats[0].error.max(floor));
        rows.push(name, c, &format!("amplitude_drift_c{}", k + 1), drift);
        rows.push(name, c, &format!("cycle_error_c{}", k + 1), s.error);
    }
    rows.push(name, c, "amplitude_drift_max", drift_max);
    rows.push(name, c, "cycle_error_ratio_max", ratio_max);
    Ok(long)
}

/// The random starts after one period: how many are on the method's cycle, and the worst
/// distance (NaN for the discrete kind, which has no cycle).
fn start_rows(
    name: MocapMethod,
    method: &Method,
    clip: &ClipData,
    starts: &ClipStarts,
    rows: &mut Rows,
) -> anyhow::Result<()> {
    let (p, c) = (clip.x.ncols(), clip.name.as_str());
    let mut on = 0usize;
    let mut worst: f64 = 0.0;
    let mut applicable = true;
    for s in &starts.starts {
        let o = method.generate(s, p + 1, false)?;
        let last: Vec<f64> = o.col(p).iter().copied().collect();
        match method.distance(&last)? {
            Some(dist) => {
                let rel = dist / starts.amp_norm;
                worst = worst.max(rel);
                if rel <= ON_CYCLE_TOLERANCE {
                    on += 1;
                }
            }
            None => applicable = false,
        }
    }
    let na = |v: f64| if applicable { v } else { f64::NAN };
    rows.push(name, c, "starts_on_cycle", na(on as f64));
    rows.push(name, c, "starts_total", starts.starts.len() as f64);
    rows.push(name, c, "starts_worst_distance", na(worst));
    Ok(())
}

fn perturb(x: &[f64], amp: &[f64], rng: &mut ChaCha8Rng) -> Vec<f64> {
    x.iter()
        .zip(amp)
        .map(|(v, a)| {
            let z: f64 = StandardNormal.sample(rng);
            v + START_SIGMA * a * z
        })
        .collect()
}

/// The paper's E_pred of a generated cycle (`P` samples from the demo's first frame) against the
/// demo: the sum over the `P - 1` predicted samples of the MSE over the joints.
fn e_pred(pred: MatRef<'_, f64>, demo: MatRef<'_, f64>) -> f64 {
    let p = demo.ncols().min(pred.ncols());
    metrics::e_pred(pred.subcols(1, p - 1), demo.subcols(1, p - 1))
        .sum()
        .unwrap_or(f64::INFINITY)
}

fn value(report: &Report, method: MocapMethod, clip: &str, metric: &str) -> f64 {
    report
        .rows
        .iter()
        .find(|r| r.method == method.name() && r.clip == clip && r.metric == metric)
        .map_or(f64::NAN, |r| r.value)
}

/// `mocap.md`: the per-clip table, the per-cycle amplitudes and the training time.
fn markdown(report: &Report, n: usize, d: usize) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Rhythmic primitives on the DeepMimic walking clips (`cargo xtask mocap{}`)\n",
        if report.profile == "quick" {
            " --quick"
        } else {
            ""
        }
    );
    let _ = writeln!(
        s,
        "Encoder trained on {} (n = {n} joints, d = {d}). Per clip, one period = all frames; \
         {CYCLES} generated cycles from the demo's first frame. `drift` = max over cycles of \
         |amplitude / demo's - 1|; `ratio` = max over cycles of the cycle's RMS error over the \
         first cycle's; `on cycle` = random starts ({START_SIGMA} x amplitude off) within \
         {ON_CYCLE_TOLERANCE} |A| of the method's cycle after one period.\n",
        report.train_clips.join(", ")
    );
    clip_table(&mut s, report);
    amplitude_table(&mut s, report);
    training_table(&mut s, report);
    let _ = writeln!(s, "\nWall time of the task: {:.1} s.", report.seconds);
    s
}

/// The per-clip table of [`markdown`]: one line per clip and method.
fn clip_table(s: &mut String, report: &Report) {
    let _ = writeln!(
        s,
        "| clip | split | method | E_pred single | E_pred noisy | DTW | drift | ratio | first-cycle RMS (rad) | on cycle | worst start |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for clip in WALKING_CLIPS {
        let split = if report.train_clips.iter().any(|c| c == clip) {
            "train"
        } else {
            "unseen"
        };
        for m in MocapMethod::ALL {
            let v = |k: &str| value(report, m, clip, k);
            let on = v("starts_on_cycle");
            let _ = writeln!(
                s,
                "| {clip} | {split} | {m} | {:.4e} | {:.4e} | {:.4e} | {:.2e} | {:.4} | {:.4e} | {} | {:.2e} |",
                v("e_pred_single"),
                v("e_pred_noisy"),
                v("dtw"),
                v("amplitude_drift_max"),
                v("cycle_error_ratio_max"),
                v("cycle_error_c1"),
                if on.is_nan() {
                    "n/a".to_string()
                } else {
                    format!("{on:.0}/{:.0}", v("starts_total"))
                },
                v("starts_worst_distance"),
            );
        }
    }
}

/// The per-cycle amplitude table of [`markdown`].
fn amplitude_table(s: &mut String, report: &Report) {
    let _ = writeln!(s, "\n## Per-cycle amplitude (relative to the demo's)\n");
    let _ = writeln!(
        s,
        "| clip | method | {} |",
        (1..=CYCLES)
            .map(|c| format!("c{c}"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(s, "|---|---|{}", "---|".repeat(CYCLES));
    for clip in WALKING_CLIPS {
        for m in MocapMethod::ALL {
            let cells: Vec<String> = (1..=CYCLES)
                .map(|c| {
                    format!(
                        "{:+.4}",
                        value(report, m, clip, &format!("amplitude_drift_c{c}"))
                    )
                })
                .collect();
            let _ = writeln!(s, "| {clip} | {m} | {} |", cells.join(" | "));
        }
    }
}

/// The training-time section of [`markdown`]: the run's, then the (n, d) grid.
fn training_table(s: &mut String, report: &Report) {
    let _ = writeln!(s, "\n## Training time\n");
    let _ = writeln!(
        s,
        "{} epochs: {:.2} s in total, {:.2} ms per epoch (median step).\n",
        value(report, MocapMethod::Admd, "training", "epochs"),
        value(report, MocapMethod::Admd, "training", "train_seconds_total"),
        1e3 * value(
            report,
            MocapMethod::Admd,
            "training",
            "train_seconds_per_epoch"
        )
    );
    let _ = writeln!(s, "| n | d | input n (d + 1) | ms per epoch |");
    let _ = writeln!(s, "|---|---|---|---|");
    for (sn, sd, e) in &report.scaling {
        let _ = writeln!(s, "| {sn} | {sd} | {} | {:.2} |", sn * (sd + 1), e * 1e3);
    }
}

/// `<out>/<clip>.png`: the 4 joints of largest amplitude against time, demo tiled (black) and
/// each method's generated cycles.
fn plot_clip(out: &Path, clip: &ClipData, generated: &[(&str, Mat<f64>)]) -> anyhow::Result<()> {
    let file = out.join(format!("{}.png", clip.name.replace('/', "_")));
    let (x, p) = (&clip.x, clip.x.ncols());
    let mut joints: Vec<(usize, f64)> = (0..x.nrows())
        .map(|i| (i, mean_amplitude(x.as_ref().subrows(i, 1), 0, p)))
        .collect();
    joints.sort_by(|a, b| b.1.total_cmp(&a.1));
    let names = mocap::coordinate_names(&ConvertOptions::joints_only());
    let samples = CYCLES * p + 1;
    let panels: Vec<plots::Panel> = joints
        .iter()
        .take(4)
        .map(|&(joint, _)| {
            let demo = plots::Series {
                label: "demo (tiled)".into(),
                points: (0..samples)
                    .map(|k| (k as f64 * clip.dt, x[(joint, k % p)]))
                    .collect(),
                colour: plots::REFERENCE,
                width: 3,
            };
            let methods = generated
                .iter()
                .zip(plots::PALETTE)
                .map(|((name, g), colour)| plots::Series {
                    label: (*name).to_string(),
                    points: (0..g.ncols().min(samples))
                        .map(|k| (k as f64 * clip.dt, g[(joint, k)]))
                        .collect(),
                    colour,
                    width: 1,
                });
            plots::Panel {
                caption: format!("{}: {}", clip.name, names.get(joint).map_or("?", |s| s)),
                x_desc: "t (s)".into(),
                y_desc: "joint coordinate (rad)".into(),
                series: std::iter::once(demo).chain(methods).collect(),
            }
        })
        .collect();
    plots::draw_panels(&file, &panels)?;
    Ok(())
}
