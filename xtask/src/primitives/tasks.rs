//! The tasks of one letter for one method (arrival, starts, goals, tau and rate, push), and the
//! methods as generators of motions.

use faer::{Mat, MatRef};
use primitive::{GenerateOptions, Primitive, PrimitiveParams};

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
pub(super) struct LetterOut {
    pub(super) end_distance: f64,
    pub(super) peak_speed_ratio: f64,
    pub(super) overshoot: f64,
    pub(super) distance_10x: f64,
    pub(super) e_pred: f64,
    pub(super) e_pred_79: f64,
    pub(super) start_failures: usize,
    pub(super) start_trials: usize,
    pub(super) start_final: f64,
    pub(super) goal_final: f64,
    pub(super) goal_shape: f64,
    pub(super) goal_shape_ratio: f64,
    pub(super) tau_err: [f64; 4],
    pub(super) push_closed_steps: f64,
    pub(super) push_closed_final: f64,
    pub(super) push_open_steps: f64,
    pub(super) push_open_final: f64,
    pub(super) arrival_plot: Vec<(f64, f64)>,
    pub(super) goal_plots: Vec<Vec<(f64, f64)>>,
    pub(super) push_plots: Vec<Vec<(f64, f64)>>,
}

/// Steps back within 2 %, final distance, the plotted path.
type PushOutcome = (f64, f64, Vec<(f64, f64)>);

/// A letter's plotted paths.
pub(super) type Paths = Vec<Vec<(f64, f64)>>;

/// The methods as generators of motions.
pub(super) enum Generator {
    Admd(Box<Primitive>, Box<PrimitiveParams>),
    Dmp(Box<dmp::Dmp>),
    Pedmd(Box<poly_edmd::PolyEdmdModel>),
}

impl Generator {
    /// The method it is (its rows' name).
    pub(super) fn method(&self) -> protocol::Method {
        match self {
            Generator::Admd(..) => protocol::Method::Admd(protocol::AdmdLabel::Default),
            Generator::Dmp(_) => protocol::Method::Dmp,
            Generator::Pedmd(_) => protocol::Method::Pedmd {
                degree: 3,
                noisy_fit: false,
            },
        }
    }

    /// `samples` samples from `start` to the demo goal at the demo's rate (column 0 = start).
    fn run_from(&self, start: &[f64], goal: &[f64], samples: usize) -> anyhow::Result<Mat<f64>> {
        Ok(match self {
            Generator::Admd(p, _) => {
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
            Generator::Dmp(d) => d.rollout(start, goal, samples),
            Generator::Pedmd(m) => {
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

pub(super) fn points(x: MatRef<'_, f64>, scale: f64) -> Vec<(f64, f64)> {
    (0..x.ncols())
        .map(|j| (scale * x[(0, j)], scale * x[(1, j)]))
        .collect()
}

/// What every task of one letter reads: the demo, its start, goal and scale.
struct Task<'a> {
    demo: MatRef<'a, f64>,
    dt: f64,
    x0: Vec<f64>,
    g: Vec<f64>,
    /// Distance from start to goal: every distance is reported in this unit.
    unit: f64,
    /// Samples of the long rollouts (10 demo durations).
    horizon: usize,
    /// Plot scale.
    scale: f64,
}

impl<'a> Task<'a> {
    fn new(demo: MatRef<'a, f64>, dt: f64, scale: f64) -> Self {
        let t = demo.ncols();
        let x0 = col(demo, 0);
        let g = col(demo, t - 1);
        let unit = dist(&x0, &g);
        Self {
            demo,
            dt,
            x0,
            g,
            unit,
            horizon: 10 * (t - 1) + 1,
            scale,
        }
    }
}

/// Distance of sample `j` of `x` from `goal`.
fn d_at(x: MatRef<'_, f64>, j: usize, goal: &[f64]) -> f64 {
    dist(&col(x, j), goal)
}

/// Root mean square distance of the first `t` samples of `x` from those of `y`.
fn rms_distance(x: MatRef<'_, f64>, y: MatRef<'_, f64>, t: usize) -> f64 {
    ((0..t)
        .map(|j| dist(&col(x, j), &col(y, j)).powi(2))
        .sum::<f64>()
        / t as f64)
        .sqrt()
}

pub(super) fn evaluate(
    method: &Generator,
    demo: MatRef<'_, f64>,
    dt: f64,
    starts: &[Vec<f64>],
    scale: f64,
) -> anyhow::Result<LetterOut> {
    let task = Task::new(demo, dt, scale);
    let mut out = LetterOut::default();
    let rec = method.run_from(&task.x0, &task.g, task.horizon)?;
    let base_shape = arrival(&task, rec.as_ref(), &mut out);
    start_task(method, &task, starts, &mut out)?;
    goal_task(method, &task, rec.as_ref(), base_shape, &mut out)?;
    tau_task(method, &task, &mut out)?;
    push_task(method, &task, &mut out)?;
    Ok(out)
}

/// Arrival: the reconstruction `rec` from the demo's start (end distance, peak speed,
/// overshoot, `E_pred`, the plotted path); returns its shape error (RMS distance to the demo).
fn arrival(task: &Task<'_>, rec: MatRef<'_, f64>, out: &mut LetterOut) -> f64 {
    let (demo, g, unit, horizon) = (task.demo, &task.g, task.unit, task.horizon);
    let (n, t) = (demo.nrows(), demo.ncols());
    out.end_distance = d_at(rec, t - 1, g) / unit;
    // Largest step of the motion over the largest step of the demo (a blend or fit that
    // rushes to the goal shows here).
    let peak = |x: MatRef<'_, f64>, len: usize| -> f64 {
        (1..len)
            .map(|j| dist(&col(x, j), &col(x, j - 1)))
            .fold(0.0, f64::max)
    };
    out.peak_speed_ratio = peak(rec, horizon) / peak(demo, t);
    out.overshoot = (t - 1..horizon)
        .map(|j| d_at(rec, j, g))
        .fold(0.0, f64::max)
        / unit;
    out.distance_10x = d_at(rec, horizon - 1, g) / unit;
    let mse = |j: usize| -> f64 {
        (0..n)
            .map(|i| (rec[(i, j)] - demo[(i, j)]).powi(2))
            .sum::<f64>()
            / n as f64
    };
    out.e_pred = (1..t).map(mse).sum();
    out.e_pred_79 = (1..t.saturating_sub(20)).map(mse).sum();
    out.arrival_plot = points(rec, task.scale);
    rms_distance(rec, demo, t) / unit
}

/// Starts: every one of `starts` rolled out to the demo's goal; failures (final distance above
/// 1 %) and the largest final distance.
fn start_task(
    method: &Generator,
    task: &Task<'_>,
    starts: &[Vec<f64>],
    out: &mut LetterOut,
) -> anyhow::Result<()> {
    let mut fails = 0;
    let mut finals = Vec::new();
    for s in starts {
        let x = method.run_from(s, &task.g, task.horizon)?;
        let d = d_at(x.as_ref(), task.horizon - 1, &task.g) / task.unit;
        if d.is_nan() || d > 0.01 {
            fails += 1;
        }
        finals.push(d);
    }
    out.start_failures = fails;
    out.start_trials = starts.len();
    out.start_final = finals.iter().copied().fold(0.0, f64::max);
    Ok(())
}

/// Goals: the goal moved (distance scaled by 0.1 .. 1.5, rotated by -30 / 30 degrees about the
/// start); final distance and shape error against the demo's similarity transform.
fn goal_task(
    method: &Generator,
    task: &Task<'_>,
    rec: MatRef<'_, f64>,
    base_shape: f64,
    out: &mut LetterOut,
) -> anyhow::Result<()> {
    let (demo, x0, g) = (task.demo, &task.x0, &task.g);
    let t = demo.ncols();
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
            let new_unit = dist(x0, &g2);
            let x = match method {
                Generator::Admd(p, _) => p.generate(&GenerateOptions {
                    goal: Some(g2.clone()),
                    ..GenerateOptions::new(t)
                })?,
                Generator::Dmp(d) => d.rollout(x0, &g2, t),
                Generator::Pedmd(_) => {
                    // No goal mechanism of its own: the same similarity transform of its
                    // reconstruction.
                    similarity_apply(rec.subcols(0, t), x0, g, x0, &g2)
                }
            };
            let target = similarity_apply(demo, x0, g, x0, &g2);
            gf.push(d_at(x.as_ref(), t - 1, &g2) / new_unit);
            gs.push(rms_distance(x.as_ref(), target.as_ref(), t) / new_unit);
            if s == 0.5 || s == 1.5 {
                out.goal_plots.push(points(x.as_ref(), task.scale));
            }
        }
    }
    out.goal_final = gf.iter().copied().fold(0.0, f64::max);
    out.goal_shape = gs.iter().copied().fold(0.0, f64::max);
    out.goal_shape_ratio = out.goal_shape / base_shape;
    Ok(())
}

/// Tau and rate: the RMS distance to the demo resampled at the motion's time of each case
/// `[tau 1, tau 0.5, tau 2, 10x rate]` (NaN where the method has no such option).
fn tau_task(method: &Generator, task: &Task<'_>, out: &mut LetterOut) -> anyhow::Result<()> {
    let (demo, dt, unit) = (task.demo, task.dt, task.unit);
    let t = demo.ncols();
    out.tau_err = [f64::NAN; 4];
    let cases: [(f64, f64); 4] = [(1.0, 1.0), (0.5, 1.0), (2.0, 1.0), (1.0, 0.1)];
    for (q, &(tau, rate)) in cases.iter().enumerate() {
        let h = rate / tau; // demo samples per output sample
        let samples = ((t - 1) as f64 / h).round() as usize + 1;
        let x = match method {
            Generator::Admd(p, _) => Some(p.generate(&GenerateOptions {
                tau,
                dt: Some(rate * dt),
                ..GenerateOptions::new(samples)
            })?),
            Generator::Dmp(_) if rate == 1.0 => {
                // The DMP's own time constant: fitted at period tau dt, rolled out at it.
                let d = dmp::Dmp::fit(demo, tau * dt, &dmp::DmpParams::new().check()?)?;
                // Output sample k is at demo sample k: compare with every demo sample.
                let r = d.rollout(&task.x0, &task.g, t);
                out.tau_err[q] = rms_distance(r.as_ref(), demo, t) / unit;
                None
            }
            Generator::Dmp(d) => Some(dmp_at_rate(d, task, rate * dt, samples)),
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
    Ok(())
}

/// The same DMP integrated with output period `period`: `samples` samples from the demo's start.
fn dmp_at_rate(d: &dmp::Dmp, task: &Task<'_>, period: f64, samples: usize) -> Mat<f64> {
    let n = task.x0.len();
    let mut run = d.run(&task.x0, &task.g, period);
    let mut x = Mat::<f64>::zeros(n, samples);
    for i in 0..n {
        x[(i, 0)] = task.x0[i];
    }
    for k in 1..samples {
        let y = run.step();
        for i in 0..n {
            x[(i, k)] = y[i];
        }
    }
    x
}

/// Push: a push of 10 % of the demo's extent across its direction at mid-motion, in closed loop
/// (re-lifting the measured window) and open loop (no re-lift; aDMD only).
fn push_task(method: &Generator, task: &Task<'_>, out: &mut LetterOut) -> anyhow::Result<()> {
    out.push_closed_steps = f64::NAN;
    out.push_closed_final = f64::NAN;
    out.push_open_steps = f64::NAN;
    out.push_open_final = f64::NAN;
    let push = Push::of(task);
    if let Some((b, f, pts)) = run_push(method, task, &push, true)? {
        out.push_closed_steps = b;
        out.push_closed_final = f;
        out.push_plots.push(pts);
    }
    if let Some((b, f, pts)) = run_push(method, task, &push, false)? {
        out.push_open_steps = b;
        out.push_open_final = f;
        out.push_plots.push(pts);
    }
    Ok(())
}

/// The push of [`push_task`]: when (sample `mid`) and by how much.
struct Push {
    mid: usize,
    by: [f64; 2],
}

impl Push {
    fn of(task: &Task<'_>) -> Self {
        let demo = task.demo;
        let (n, t) = (demo.nrows(), demo.ncols());
        let extent = (0..t)
            .map(|j| dist(&col(demo, j), &task.g))
            .fold(0.0, f64::max);
        let mid = (t - 1) / 2;
        let vel: Vec<f64> = (0..n)
            .map(|i| demo[(i, mid + 1)] - demo[(i, mid - 1)])
            .collect();
        let vn = vel.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
        Self {
            mid,
            by: [-vel[1] / vn * 0.1 * extent, vel[0] / vn * 0.1 * extent],
        }
    }

    /// Adds the push to `cur` if `j` is its sample; returns whether it did.
    fn apply(&self, j: usize, cur: &mut [f64]) -> bool {
        if j == self.mid {
            cur[0] += self.by[0];
            cur[1] += self.by[1];
        }
        j == self.mid
    }
}

/// Records `cur` as sample `j` of `traj`.
fn record(traj: &mut Mat<f64>, j: usize, cur: &[f64]) {
    for (i, v) in cur.iter().enumerate() {
        traj[(i, j)] = *v;
    }
}

/// One pushed run (`closed`: closed loop), `None` where the method has no such loop: steps back
/// within 2 % of the demo's path, final distance, plotted path.
fn run_push(
    method: &Generator,
    task: &Task<'_>,
    push: &Push,
    closed: bool,
) -> anyhow::Result<Option<PushOutcome>> {
    let (demo, g, unit, horizon) = (task.demo, &task.g, task.unit, task.horizon);
    let (n, t) = (demo.nrows(), demo.ncols());
    let mut cur = task.x0.clone();
    let mut traj = Mat::<f64>::zeros(n, horizon);
    match method {
        Generator::Admd(p, params) => {
            let p = if closed {
                (**p).clone()
            } else {
                let open = PrimitiveParams {
                    relift_tolerance: f64::INFINITY,
                    ..(**params).clone()
                };
                Primitive::fit_frozen(p.frozen_encoder().clone(), demo, task.dt, &open.check()?)?
            };
            let mut s = p.stepper(&GenerateOptions::new(0))?;
            for j in 0..horizon {
                record(&mut traj, j, &cur);
                cur = s.step(&cur).unwrap_or_else(|_| vec![f64::NAN; n]);
                push.apply(j, &mut cur);
            }
        }
        Generator::Dmp(d) if closed => {
            // The DMP's own state is pushed; phase and velocity carry on.
            let mut run = d.run(&task.x0, g, task.dt);
            for j in 0..horizon {
                record(&mut traj, j, &cur);
                cur = run.step().to_vec();
                if push.apply(j, &mut cur) {
                    run.set_position(&cur);
                }
            }
        }
        Generator::Pedmd(m) if closed => {
            for j in 0..horizon {
                record(&mut traj, j, &cur);
                let r = m.reconstruct(&cur, 1, koopman_linalg::FilterPolicy::None);
                cur = match r {
                    Ok(r) => col(r.measurement.as_ref(), 0),
                    Err(_) => vec![f64::NAN; n],
                };
                push.apply(j, &mut cur);
            }
        }
        _ => return Ok(None),
    }
    // Steps after the push (sample mid + 1 is the pushed one) until within 2 %.
    let back = (push.mid + 1..horizon)
        .find(|&j| path_distance(demo, &col(traj.as_ref(), j)) <= 0.02 * unit)
        .map_or(f64::NAN, |j| (j - (push.mid + 1)) as f64);
    let fin = dist(&col(traj.as_ref(), horizon - 1), g) / unit;
    Ok(Some((
        back,
        fin,
        points(traj.as_ref().subcols(0, 2 * t), task.scale),
    )))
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
}
