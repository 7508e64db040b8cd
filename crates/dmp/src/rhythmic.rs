//! Rhythmic (limit-cycle) DMPs, Ijspeert et al. 2013, section 2.2: fit one period of a
//! periodic demo, roll it out for any number of cycles at any frequency and amplitude.
//!
//! The equations, per dimension `y` (centre `g`, amplitude scale `r`):
//!
//! ```text
//! tau dz/dt   = alpha_z (beta_z (g - y) - z) + f(phi)     transformation system
//! tau dy/dt   = z
//! tau dphi/dt = 1                                          phase, one cycle per 2 pi
//! f(phi)      = r sum_i psi_i(phi) w_i / sum_i psi_i(phi),  psi_i = exp(h (cos(phi - c_i) - 1))
//! ```
//!
//! See the crate doc ("Rhythmic DMPs") for the fit, the parameters and the rollout.

use std::f64::consts::PI;

use faer::{Mat, MatRef};

use crate::dmp::{check_demo, ridge_solve};
use crate::error::{Error, Result};
use crate::integrate::{rk4_step, Rk4Scratch, Transformation, RK4_NODES};

/// Default number of von Mises basis functions per dimension.
pub const DEFAULT_RHYTHMIC_N_BASIS: usize = 50;
/// Default number of phases, evenly spaced over one cycle, at which the target forcing term is
/// evaluated (from the demo's trigonometric interpolant) for the regression.
pub const DEFAULT_FIT_POINTS: usize = 512;
/// Default threshold of the period detector on the cumulative-mean-normalised difference.
pub const DEFAULT_DETECT_THRESHOLD: f64 = 0.1;
/// Fewest samples in one period (the fit and the detector's smallest lag).
pub const MIN_PERIOD_SAMPLES: usize = 4;

/// How [`Rhythmic::fit`] finds the demo's period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Period {
    /// The period is this many samples (`>= MIN_PERIOD_SAMPLES`, at most the demo length):
    /// the fit uses the first `P` samples, one full cycle, sample `P` (if any) being the start
    /// of the next cycle. For a clip whose last frame repeats its first, `P = T - 1`.
    Samples(usize),
    /// Detect it (crate doc, "Period detection"); the demo must hold at least two periods.
    Detect,
}

/// How long a rhythmic rollout is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Length {
    /// This many output samples (column 0 is the start).
    Steps(usize),
    /// This many cycles (finite, `>= 0`): `round(cycles * 2 pi tau / dt) + 1` samples, so
    /// that the last sample closes the last cycle.
    Cycles(f64),
}

/// Hyper-parameters of a rhythmic DMP (plain struct; [`Rhythmic::fit`] validates it).
#[derive(Debug, Clone, PartialEq)]
pub struct RhythmicParams {
    /// Number of von Mises basis functions `N >= 1`, centres `c_i = 2 pi i / N`. Default
    /// [`DEFAULT_RHYTHMIC_N_BASIS`].
    pub n_basis: usize,
    /// Width `h > 0` of the basis; `None` (the default) = `1 / (1 - cos(2 pi / N))`, so each
    /// basis function has fallen to `exp(-1)` at the next centre (for `N = 1`, `h = 1`).
    pub width: Option<f64>,
    /// Gain `alpha_z > 0`. Default 25 (as the discrete DMP).
    pub alpha_z: f64,
    /// Gain `beta_z > 0`. Default `alpha_z / 4` (critical damping).
    pub beta_z: f64,
    /// RK4 substeps per sample period (`>= 1`). Default 4.
    pub substeps: usize,
    /// Relative ridge parameter `>= 0` of the weight regression: `lambda = regularisation *
    /// sigma_max(Phi)^2`. Default 1e-8 (as the discrete DMP).
    pub regularisation: f64,
    /// Phases over one cycle at which the regression is done (`>= n_basis`). Default
    /// [`DEFAULT_FIT_POINTS`].
    pub fit_points: usize,
    /// Threshold in `(0, 1)` of the period detector ([`Period::Detect`]). Default
    /// [`DEFAULT_DETECT_THRESHOLD`].
    pub detect_threshold: f64,
}

impl Default for RhythmicParams {
    fn default() -> Self {
        Self {
            n_basis: DEFAULT_RHYTHMIC_N_BASIS,
            width: None,
            alpha_z: 25.0,
            beta_z: 25.0 / 4.0,
            substeps: 4,
            regularisation: 1e-8,
            fit_points: DEFAULT_FIT_POINTS,
            detect_threshold: DEFAULT_DETECT_THRESHOLD,
        }
    }
}

impl RhythmicParams {
    /// Checks every field; the error names the first bad one.
    pub fn check(&self) -> Result<()> {
        let bad = |field: &'static str, value: String, reason: &'static str| {
            Err(Error::InvalidParam {
                field,
                value,
                reason,
            })
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.n_basis == 0 {
            return bad(
                "n_basis",
                "0".into(),
                "at least one basis function is needed",
            );
        }
        if let Some(h) = self.width {
            if !pos(h) {
                return bad("width", h.to_string(), "must be finite and > 0");
            }
        }
        if !pos(self.alpha_z) {
            return bad(
                "alpha_z",
                self.alpha_z.to_string(),
                "must be finite and > 0",
            );
        }
        if !pos(self.beta_z) {
            return bad("beta_z", self.beta_z.to_string(), "must be finite and > 0");
        }
        if self.substeps == 0 {
            return bad(
                "substeps",
                "0".into(),
                "at least one RK4 step per sample is needed",
            );
        }
        if !(self.regularisation.is_finite() && self.regularisation >= 0.0) {
            return bad(
                "regularisation",
                self.regularisation.to_string(),
                "must be finite and >= 0",
            );
        }
        if self.fit_points < self.n_basis {
            return bad(
                "fit_points",
                self.fit_points.to_string(),
                "must be at least n_basis",
            );
        }
        if !(self.detect_threshold > 0.0 && self.detect_threshold < 1.0) {
            return bad(
                "detect_threshold",
                self.detect_threshold.to_string(),
                "must be in (0, 1)",
            );
        }
        Ok(())
    }

    /// The basis width in force: [`RhythmicParams::width`] or the default rule.
    pub fn basis_width(&self) -> f64 {
        self.width.unwrap_or_else(|| {
            if self.n_basis == 1 {
                1.0
            } else {
                1.0 / (1.0 - (2.0 * PI / self.n_basis as f64).cos())
            }
        })
    }
}

/// Options of [`Rhythmic::rollout_with`].
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutOptions {
    /// How long.
    pub length: Length,
    /// Time constant `tau > 0`: the period is `2 pi tau` seconds. Default: the demo's.
    pub tau: f64,
    /// Amplitude factor (finite): the forcing term's `r` is `amplitude` times the demo's, and
    /// the limit cycle is `g + amplitude (y_demo - g)`. 1 = the demo's.
    pub amplitude: f64,
    /// New cycle centre `g` (one entry per dimension); `None` = the demo's mean.
    pub centre: Option<Vec<f64>>,
    /// Phase at the start, radians. Default 0 (the demo's first sample).
    pub phase: f64,
    /// Start position; `None` = on the limit cycle at [`RolloutOptions::phase`].
    pub start: Option<Vec<f64>>,
    /// Start velocity `dy/dt`; `None` = the limit cycle's at the start phase (scaled by the
    /// amplitude and by the demo's tau over the new one).
    pub start_velocity: Option<Vec<f64>>,
}

/// A rhythmic DMP fitted to one period of a demonstration (module doc for the equations).
#[derive(Debug, Clone)]
pub struct Rhythmic {
    params: RhythmicParams,
    width: f64,
    dt: f64,
    tau: f64,
    period: usize,
    centre: Vec<f64>,
    amplitude: Vec<f64>,
    centres: Vec<f64>,
    /// n x N: row d = dimension d's weights, in units of `amplitude[d]`.
    weights: Mat<f64>,
    /// Per dimension, the trigonometric interpolant of the period: (cos, sin) coefficients
    /// for harmonics 0..=P/2.
    fourier: Vec<Vec<(f64, f64)>>,
}

/// The trigonometric interpolant of the `p` samples `y` over one cycle: coefficients `(a_m,
/// b_m)` of `y(phi) = sum_m a_m cos(m phi) + b_m sin(m phi)`, `m = 0..=p/2`, exact at
/// `phi_k = 2 pi k / p` (the Nyquist term, for even `p`, carries half weight and no sine).
fn fourier(y: &[f64]) -> Vec<(f64, f64)> {
    let p = y.len();
    let half = p / 2;
    (0..=half)
        .map(|m| {
            let (mut a, mut b) = (0.0, 0.0);
            for (k, &v) in y.iter().enumerate() {
                // Reduce m k mod p before the angle, for accuracy.
                let ang = 2.0 * PI * ((m * k) % p) as f64 / p as f64;
                a += v * ang.cos();
                b += v * ang.sin();
            }
            let scale = if m == 0 || (p.is_multiple_of(2) && m == half) {
                1.0 / p as f64
            } else {
                2.0 / p as f64
            };
            let b = if p.is_multiple_of(2) && m == half {
                0.0
            } else {
                b
            };
            (a * scale, b * scale)
        })
        .collect()
}

/// Value and first two phase derivatives of the interpolant at `phi`.
fn eval_fourier(c: &[(f64, f64)], phi: f64) -> (f64, f64, f64) {
    let (mut y, mut y1, mut y2) = (0.0, 0.0, 0.0);
    for (m, &(a, b)) in c.iter().enumerate() {
        let mf = m as f64;
        let (s, co) = (mf * phi).sin_cos();
        y += a * co + b * s;
        y1 += mf * (b * co - a * s);
        y2 -= mf * mf * (a * co + b * s);
    }
    (y, y1, y2)
}

/// Fills `out[i] = psi_i(phi) / sum_j psi_j(phi)`; the exponents are shifted by their maximum
/// so the ratio cannot underflow to 0/0.
fn normalised_von_mises(phi: f64, centres: &[f64], h: f64, out: &mut [f64]) {
    let mut max_e = f64::NEG_INFINITY;
    for (o, &c) in out.iter_mut().zip(centres) {
        let e = h * ((phi - c).cos() - 1.0);
        *o = e;
        max_e = max_e.max(e);
    }
    let mut sum = 0.0;
    for o in out.iter_mut() {
        *o = (*o - max_e).exp();
        sum += *o;
    }
    for o in out.iter_mut() {
        *o /= sum;
    }
}

/// The period (in samples) of `demo` by a YIN-style detector (crate doc).
pub fn detect_period(demo: MatRef<'_, f64>, threshold: f64) -> Result<usize> {
    let (n, t) = (demo.nrows(), demo.ncols());
    let max_lag = t / 2;
    if max_lag < MIN_PERIOD_SAMPLES {
        return Err(Error::PeriodNotFound {
            reason: format!(
                "the demo has {t} samples; detection needs at least {} (two periods of at least \
                 {MIN_PERIOD_SAMPLES})",
                2 * MIN_PERIOD_SAMPLES
            ),
        });
    }
    let means: Vec<f64> = (0..n)
        .map(|i| (0..t).map(|k| demo[(i, k)]).sum::<f64>() / t as f64)
        .collect();
    // d(L): mean squared difference between the demo and itself shifted by L.
    let d: Vec<f64> = (0..=max_lag)
        .map(|lag| {
            if lag == 0 {
                return 0.0;
            }
            let mut s = 0.0;
            for k in 0..t - lag {
                for (i, m) in means.iter().enumerate() {
                    let diff = (demo[(i, k + lag)] - m) - (demo[(i, k)] - m);
                    s += diff * diff;
                }
            }
            s / (t - lag) as f64
        })
        .collect();
    // Cumulative-mean-normalised difference d'(L) = d(L) L / sum_{j=1..L} d(j).
    let mut cum = 0.0;
    let mut dn = vec![1.0; max_lag + 1];
    for lag in 1..=max_lag {
        cum += d[lag];
        dn[lag] = if cum > 0.0 {
            d[lag] * lag as f64 / cum
        } else {
            1.0
        };
    }
    let mut lag = MIN_PERIOD_SAMPLES;
    while lag <= max_lag {
        if dn[lag] < threshold {
            while lag < max_lag && dn[lag + 1] < dn[lag] {
                lag += 1;
            }
            return Ok(lag);
        }
        lag += 1;
    }
    let best = (MIN_PERIOD_SAMPLES..=max_lag)
        .min_by(|&a, &b| dn[a].total_cmp(&dn[b]))
        .unwrap_or(MIN_PERIOD_SAMPLES);
    Err(Error::PeriodNotFound {
        reason: format!(
            "no lag in {MIN_PERIOD_SAMPLES}..={max_lag} samples has a normalised difference \
             below {threshold} (the best, lag {best}, has {:.3}); give the period with \
             Period::Samples",
            dn[best]
        ),
    })
}

/// The period in samples: `period`'s (at least [`MIN_PERIOD_SAMPLES`] and at most the demo's
/// length) or the detected one.
fn period_samples(demo: MatRef<'_, f64>, period: Period, params: &RhythmicParams) -> Result<usize> {
    let t = demo.ncols();
    Ok(match period {
        Period::Samples(p) => {
            if p < MIN_PERIOD_SAMPLES {
                return Err(Error::InvalidParam {
                    field: "period",
                    value: p.to_string(),
                    reason: "a period needs at least MIN_PERIOD_SAMPLES = 4 samples",
                });
            }
            if p > t {
                return Err(Error::DemoTooShort { samples: t, min: p });
            }
            p
        }
        Period::Detect => detect_period(demo, params.detect_threshold)?,
    })
}

impl Rhythmic {
    /// Fits a rhythmic DMP to one period of `demo` (n x T, rows = dimensions, columns =
    /// samples `dt` seconds apart): the period from `period`, then the centre, amplitudes and
    /// weights as in the crate doc ("Rhythmic DMPs").
    ///
    /// Errors: [`Error::EmptyDemo`], [`Error::InvalidDt`], [`Error::NonFiniteDemo`],
    /// [`Error::DemoTooShort`] (fewer samples than the period or than
    /// [`MIN_PERIOD_SAMPLES`]), [`Error::InvalidParam`], [`Error::PeriodNotFound`],
    /// [`Error::FitFailed`].
    pub fn fit(
        demo: MatRef<'_, f64>,
        dt: f64,
        period: Period,
        params: &RhythmicParams,
    ) -> Result<Self> {
        params.check()?;
        let n = demo.nrows();
        // No length check here: the period's own checks bound the samples.
        check_demo(demo, dt, 0)?;
        let p = period_samples(demo, period, params)?;
        let tau = p as f64 * dt / (2.0 * PI);
        let nb = params.n_basis;
        let h = params.basis_width();
        let centres: Vec<f64> = (0..nb).map(|i| 2.0 * PI * i as f64 / nb as f64).collect();
        let m = params.fit_points;

        let mut design = Mat::<f64>::zeros(m, nb);
        let mut row = vec![0.0; nb];
        for j in 0..m {
            normalised_von_mises(2.0 * PI * j as f64 / m as f64, &centres, h, &mut row);
            for (i, &v) in row.iter().enumerate() {
                design[(j, i)] = v;
            }
        }
        let (az, bz) = (params.alpha_z, params.beta_z);
        let mut fourier_c = Vec::with_capacity(n);
        let mut centre = Vec::with_capacity(n);
        let mut amplitude = Vec::with_capacity(n);
        let mut rhs = Mat::<f64>::zeros(m, n);
        for d in 0..n {
            let y: Vec<f64> = (0..p).map(|k| demo[(d, k)]).collect();
            let c = fourier(&y);
            let g = c[0].0;
            let (lo, hi) = y
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            let r = if hi > lo { (hi - lo) / 2.0 } else { 1.0 };
            for j in 0..m {
                let (yv, y1, y2) = eval_fourier(&c, 2.0 * PI * j as f64 / m as f64);
                // In phase: dy/dphi = z, dz/dphi = alpha_z (beta_z (g - y) - z) + f.
                rhs[(j, d)] = (y2 - az * (bz * (g - yv) - y1)) / r;
            }
            fourier_c.push(c);
            centre.push(g);
            amplitude.push(r);
        }
        let w = ridge_solve(design.as_ref(), rhs.as_ref(), params.regularisation)?;
        let weights = w.transpose().to_owned();
        for d in 0..n {
            if (0..nb).any(|i| !weights[(d, i)].is_finite()) {
                return Err(Error::FitFailed {
                    dim: d,
                    reason: "non-finite weights".into(),
                });
            }
        }
        Ok(Self {
            params: params.clone(),
            width: h,
            dt,
            tau,
            period: p,
            centre,
            amplitude,
            centres,
            weights,
            fourier: fourier_c,
        })
    }

    /// Rolls out from the limit cycle at phase 0 (the demo's first sample) with time constant
    /// `tau` (`2 pi tau` seconds per cycle; [`Rhythmic::tau`] for the demo's speed) and
    /// amplitude factor `amplitude` (1 = the demo's), for `length`. Returns n x steps samples
    /// `dt` apart ([`Rhythmic::dt`]), column 0 = the start.
    ///
    /// Errors: [`Error::InvalidParam`] for a `tau` that is not finite and `> 0`, a non-finite
    /// `amplitude` or a bad `length`.
    pub fn rollout(&self, length: Length, tau: f64, amplitude: f64) -> Result<Mat<f64>> {
        self.rollout_with(&RolloutOptions {
            length,
            tau,
            amplitude,
            ..self.rollout_options(length)
        })
    }

    /// Default [`RolloutOptions`] for `length`: the demo's tau, amplitude 1, the demo's
    /// centre, phase 0, start on the cycle.
    pub fn rollout_options(&self, length: Length) -> RolloutOptions {
        RolloutOptions {
            length,
            tau: self.tau,
            amplitude: 1.0,
            centre: None,
            phase: 0.0,
            start: None,
            start_velocity: None,
        }
    }

    /// The general rollout ([`RolloutOptions`]): RK4 on `(y, z)` with `substeps` steps per
    /// `dt`, the phase `phi(t) = phase + t / tau` exact at every stage.
    ///
    /// Errors: as [`Rhythmic::rollout`]. Panics if `centre`, `start` or `start_velocity` does
    /// not have one entry per dimension (caller shape misuse).
    #[track_caller]
    pub fn rollout_with(&self, o: &RolloutOptions) -> Result<Mat<f64>> {
        let n = self.dims();
        let steps = self.rollout_steps(o)?;
        let tau = o.tau;
        let a = o.amplitude;
        let g: Vec<f64> = o.centre.clone().unwrap_or_else(|| self.centre.clone());
        let mut y = vec![0.0; n];
        let mut z = vec![0.0; n];
        for d in 0..n {
            let (yv, y1, _) = eval_fourier(&self.fourier[d], o.phase);
            y[d] = match &o.start {
                Some(s) => s[d],
                None => g[d] + a * (yv - self.centre[d]),
            };
            z[d] = match &o.start_velocity {
                Some(v) => tau * v[d],
                None => a * y1,
            };
        }
        let nb = self.params.n_basis;
        let scale: Vec<f64> = self.amplitude.iter().map(|r| a * r).collect();
        let mut out = Mat::<f64>::zeros(n, steps);
        if steps == 0 {
            return Ok(out);
        }
        for d in 0..n {
            out[(d, 0)] = y[d];
        }
        let sub = self.params.substeps;
        let hstep = self.dt / sub as f64;
        let mut basis = vec![0.0; nb];
        let mut scratch = Rk4Scratch::new(n);
        let sys = Transformation {
            alpha_z: self.params.alpha_z,
            beta_z: self.params.beta_z,
            tau,
            goal: &g,
        };
        let mut step = 0usize;
        for col in 1..steps {
            for _ in 0..sub {
                let t0 = step as f64 * hstep;
                rk4_step(&sys, hstep, &mut y, &mut z, &mut scratch, |stage, f| {
                    let phi = o.phase + (t0 + RK4_NODES[stage] * hstep) / tau;
                    normalised_von_mises(phi, &self.centres, self.width, &mut basis);
                    for d in 0..n {
                        let mut acc = 0.0;
                        for (i, b) in basis.iter().enumerate() {
                            acc += b * self.weights[(d, i)];
                        }
                        f[d] = scale[d] * acc;
                    }
                });
                step += 1;
            }
            for d in 0..n {
                out[(d, col)] = y[d];
            }
        }
        Ok(out)
    }

    /// The checks of [`Rhythmic::rollout_with`]'s options (shape asserts first), and the number
    /// of samples it returns.
    #[track_caller]
    fn rollout_steps(&self, o: &RolloutOptions) -> Result<usize> {
        let n = self.dims();
        for (what, v) in [
            ("centre", &o.centre),
            ("start", &o.start),
            ("start_velocity", &o.start_velocity),
        ] {
            if let Some(v) = v {
                assert!(
                    v.len() == n,
                    "`{what}` has {} entries, the DMP has {n} dimensions",
                    v.len()
                );
            }
        }
        if !(o.tau.is_finite() && o.tau > 0.0) {
            return Err(Error::InvalidParam {
                field: "tau",
                value: o.tau.to_string(),
                reason: "must be finite and > 0",
            });
        }
        if !o.amplitude.is_finite() || !o.phase.is_finite() {
            return Err(Error::InvalidParam {
                field: "amplitude / phase",
                value: format!("{} / {}", o.amplitude, o.phase),
                reason: "must be finite",
            });
        }
        let steps = match o.length {
            Length::Steps(s) => s,
            Length::Cycles(c) => {
                if !(c.is_finite() && c >= 0.0) {
                    return Err(Error::InvalidParam {
                        field: "length",
                        value: c.to_string(),
                        reason: "cycles must be finite and >= 0",
                    });
                }
                (c * 2.0 * PI * o.tau / self.dt).round() as usize + 1
            }
        };
        Ok(steps)
    }

    /// The demo's cycle (its trigonometric interpolant) at `phase` radians, per dimension:
    /// the fit's target, exact at the demo samples `phase = 2 pi k / P`.
    pub fn demo_cycle(&self, phase: f64) -> Vec<f64> {
        self.fourier
            .iter()
            .map(|c| eval_fourier(c, phase).0)
            .collect()
    }

    /// The forcing term of dimension `d` at `phase` (amplitude factor 1). Panics if `d` is out
    /// of range.
    #[track_caller]
    pub fn forcing(&self, phase: f64, d: usize) -> f64 {
        assert!(
            d < self.dims(),
            "dimension {d} out of range 0..{}",
            self.dims()
        );
        let mut b = vec![0.0; self.params.n_basis];
        normalised_von_mises(phase, &self.centres, self.width, &mut b);
        self.amplitude[d]
            * b.iter()
                .enumerate()
                .map(|(i, v)| v * self.weights[(d, i)])
                .sum::<f64>()
    }

    /// The period in samples `P` (given or detected).
    pub fn period_samples(&self) -> usize {
        self.period
    }
    /// The demo's time constant `tau = P dt / (2 pi)`.
    pub fn tau(&self) -> f64 {
        self.tau
    }
    /// The sample period `dt` of the demo and of rollouts.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// The cycle centre `g` per dimension: the mean of the period's samples.
    pub fn centre(&self) -> &[f64] {
        &self.centre
    }
    /// The demo's amplitude `r` per dimension: half the peak-to-peak range of the period's
    /// samples (1 for a constant dimension); the weights are in these units.
    pub fn amplitudes(&self) -> &[f64] {
        &self.amplitude
    }
    /// The n x N weights (row d = dimension d, in units of `amplitudes()[d]`).
    pub fn weights(&self) -> MatRef<'_, f64> {
        self.weights.as_ref()
    }
    /// The basis width `h` in force.
    pub fn width(&self) -> f64 {
        self.width
    }
    /// Number of dimensions n.
    pub fn dims(&self) -> usize {
        self.centre.len()
    }
    /// The hyper-parameters.
    pub fn params(&self) -> &RhythmicParams {
        &self.params
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A band-limited 2-D periodic signal of `p` samples per period, phase `phi`.
    fn signal(phi: f64) -> [f64; 2] {
        [
            0.3 + 0.8 * phi.sin() + 0.2 * (2.0 * phi + 0.4).cos(),
            -1.0 + 0.5 * phi.cos() - 0.15 * (3.0 * phi).sin(),
        ]
    }

    fn demo(p: usize, periods: f64) -> Mat<f64> {
        let t = (p as f64 * periods).round() as usize;
        Mat::from_fn(2, t, |i, k| signal(2.0 * PI * k as f64 / p as f64)[i])
    }

    fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        let mut m = 0.0f64;
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                m = m.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        m
    }

    #[test]
    fn fourier_interpolant_is_exact_at_samples_and_recovers_harmonics() {
        for p in [7, 8, 38, 100] {
            let y: Vec<f64> = (0..p)
                .map(|k| signal(2.0 * PI * k as f64 / p as f64)[0])
                .collect();
            let c = fourier(&y);
            for (k, v) in y.iter().enumerate() {
                let (e, _, _) = eval_fourier(&c, 2.0 * PI * k as f64 / p as f64);
                assert!((e - v).abs() < 1e-12, "p {p} k {k}");
            }
            if p >= 8 {
                // y = 0.3 + 0.8 sin + 0.2 cos(2 phi + 0.4): a0 = 0.3, b1 = 0.8,
                // a2 = 0.2 cos 0.4, b2 = -0.2 sin 0.4; derivative at 0 = 0.8 - 0.4 sin 0.4.
                assert!((c[0].0 - 0.3).abs() < 1e-12 && (c[1].1 - 0.8).abs() < 1e-12);
                assert!((c[2].0 - 0.2 * 0.4f64.cos()).abs() < 1e-12);
                let (_, d1, _) = eval_fourier(&c, 0.0);
                assert!((d1 - (0.8 - 0.4 * 0.4f64.sin())).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn reproduces_a_synthetic_periodic_signal() {
        // Measured 3.2e-6 with the defaults at 100 samples per period (docs/mocap.md): the
        // forcing-term fit dominates (4 RK4 substeps are as good as 64).
        let p = 100;
        let dmp = Rhythmic::fit(
            demo(p, 1.0).as_ref(),
            0.01,
            Period::Samples(p),
            &RhythmicParams::default(),
        )
        .unwrap();
        assert!((dmp.centre()[0] - 0.3).abs() < 1e-12 && (dmp.centre()[1] + 1.0).abs() < 1e-12);
        let out = dmp.rollout(Length::Cycles(1.0), dmp.tau(), 1.0).unwrap();
        assert_eq!(out.ncols(), p + 1);
        let want = Mat::from_fn(2, p + 1, |i, k| signal(2.0 * PI * k as f64 / p as f64)[i]);
        let err = max_abs_diff(out.as_ref(), want.as_ref());
        assert!(err < 1e-5, "max error {err:e}");
    }

    #[test]
    fn stays_periodic_over_ten_cycles() {
        let p = 100;
        let dmp = Rhythmic::fit(
            demo(p, 1.0).as_ref(),
            0.01,
            Period::Samples(p),
            &RhythmicParams::default(),
        )
        .unwrap();
        let out = dmp.rollout(Length::Cycles(10.0), dmp.tau(), 1.0).unwrap();
        assert_eq!(out.ncols(), 10 * p + 1);
        let first = out.subcols(0, p);
        let last = out.subcols(9 * p, p);
        let want = Mat::from_fn(2, p, |i, k| signal(2.0 * PI * k as f64 / p as f64)[i]);
        assert!(max_abs_diff(last, want.as_ref()) < 1e-5);
        for c in 1..10 {
            let cyc = out.subcols(c * p, p);
            // From cycle 1 on the start transient (of the size of the fit error) has decayed
            // by exp(-alpha_z pi) = 1e-34: every cycle is the limit cycle.
            let drift = max_abs_diff(cyc, last);
            assert!(drift < 1e-12, "cycle {c}: drift {drift:e}");
            assert!(max_abs_diff(cyc, first) < 1e-5);
            // Amplitude per cycle (half peak-to-peak of dimension 0) equal to the first's.
            let amp = |m: MatRef<'_, f64>| {
                let v: Vec<f64> = (0..p).map(|k| m[(0, k)]).collect();
                (v.iter().cloned().fold(f64::MIN, f64::max)
                    - v.iter().cloned().fold(f64::MAX, f64::min))
                    / 2.0
            };
            assert!((amp(cyc) / amp(first) - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn converges_onto_the_cycle_from_a_perturbed_start() {
        let p = 100;
        let dmp = Rhythmic::fit(
            demo(p, 1.0).as_ref(),
            0.01,
            Period::Samples(p),
            &RhythmicParams::default(),
        )
        .unwrap();
        let on = dmp.rollout(Length::Cycles(3.0), dmp.tau(), 1.0).unwrap();
        let mut o = dmp.rollout_options(Length::Cycles(3.0));
        o.start = Some(vec![0.3 + 0.8 * 0.5, -1.0 - 0.4]);
        o.start_velocity = Some(vec![-3.0, 2.0]);
        let off = dmp.rollout_with(&o).unwrap();
        let d0 = max_abs_diff(off.subcols(0, 1), on.subcols(0, 1));
        assert!(d0 > 0.3);
        // Critically damped at alpha_z / 2 = 12.5 per radian of phase: after one cycle the
        // perturbation has decayed by far more than 1e-6.
        let d1 = max_abs_diff(off.subcols(p, 2 * p + 1), on.subcols(p, 2 * p + 1));
        assert!(d1 < 1e-6, "distance after one cycle {d1:e}");
    }

    #[test]
    fn tau_scales_time_and_amplitude_scales_about_the_centre() {
        let p = 100;
        let dmp = Rhythmic::fit(
            demo(p, 1.0).as_ref(),
            0.01,
            Period::Samples(p),
            &RhythmicParams::default(),
        )
        .unwrap();
        // Twice as slow: one cycle takes 2 P samples, sample k is at phase 2 pi k / (2 P).
        let slow = dmp
            .rollout(Length::Cycles(1.0), 2.0 * dmp.tau(), 1.0)
            .unwrap();
        assert_eq!(slow.ncols(), 2 * p + 1);
        let want = Mat::from_fn(2, 2 * p + 1, |i, k| signal(PI * k as f64 / p as f64)[i]);
        assert!(max_abs_diff(slow.as_ref(), want.as_ref()) < 1e-5);
        // Amplitude 2: y - g doubles; a new centre moves the cycle.
        let mut o = dmp.rollout_options(Length::Cycles(1.0));
        o.amplitude = 2.0;
        o.centre = Some(vec![1.0, 2.0]);
        let big = dmp.rollout_with(&o).unwrap();
        let want = Mat::from_fn(2, p + 1, |i, k| {
            let s = signal(2.0 * PI * k as f64 / p as f64)[i];
            [1.0, 2.0][i] + 2.0 * (s - dmp.centre()[i])
        });
        assert!(max_abs_diff(big.as_ref(), want.as_ref()) < 2e-5);
    }

    #[test]
    fn detects_the_period() {
        for p in [20, 38, 50] {
            let got = detect_period(demo(p, 3.5).as_ref(), DEFAULT_DETECT_THRESHOLD).unwrap();
            assert_eq!(got, p);
            let dmp = Rhythmic::fit(
                demo(p, 3.5).as_ref(),
                0.02,
                Period::Detect,
                &RhythmicParams::default(),
            )
            .unwrap();
            assert_eq!(dmp.period_samples(), p);
            assert!((dmp.tau() - p as f64 * 0.02 / (2.0 * PI)).abs() < 1e-15);
        }
        // Less than two periods: an error, not a guess.
        assert!(matches!(
            detect_period(demo(50, 1.2).as_ref(), DEFAULT_DETECT_THRESHOLD),
            Err(Error::PeriodNotFound { .. })
        ));
    }

    #[test]
    fn bad_input_is_an_error() {
        let d = demo(20, 1.0);
        let p = RhythmicParams::default();
        assert!(matches!(
            Rhythmic::fit(d.as_ref(), 0.0, Period::Samples(20), &p),
            Err(Error::InvalidDt(_))
        ));
        assert!(matches!(
            Rhythmic::fit(d.as_ref(), 0.1, Period::Samples(21), &p),
            Err(Error::DemoTooShort { .. })
        ));
        assert!(matches!(
            Rhythmic::fit(d.as_ref(), 0.1, Period::Samples(3), &p),
            Err(Error::InvalidParam {
                field: "period",
                ..
            })
        ));
        let mut nan = d.clone();
        nan[(1, 4)] = f64::NAN;
        assert!(matches!(
            Rhythmic::fit(nan.as_ref(), 0.1, Period::Samples(20), &p),
            Err(Error::NonFiniteDemo { row: 1, col: 4, .. })
        ));
        let empty = Mat::<f64>::zeros(0, 20);
        assert!(matches!(
            Rhythmic::fit(empty.as_ref(), 0.1, Period::Samples(20), &p),
            Err(Error::EmptyDemo)
        ));
        for (bad, field) in [
            (
                RhythmicParams {
                    n_basis: 0,
                    ..p.clone()
                },
                "n_basis",
            ),
            (
                RhythmicParams {
                    width: Some(-1.0),
                    ..p.clone()
                },
                "width",
            ),
            (
                RhythmicParams {
                    fit_points: 10,
                    ..p.clone()
                },
                "fit_points",
            ),
            (
                RhythmicParams {
                    detect_threshold: 1.0,
                    ..p.clone()
                },
                "detect_threshold",
            ),
            (
                RhythmicParams {
                    substeps: 0,
                    ..p.clone()
                },
                "substeps",
            ),
        ] {
            match Rhythmic::fit(d.as_ref(), 0.1, Period::Samples(20), &bad) {
                Err(Error::InvalidParam { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        let dmp = Rhythmic::fit(d.as_ref(), 0.1, Period::Samples(20), &p).unwrap();
        assert!(dmp.rollout(Length::Steps(5), 0.0, 1.0).is_err());
        assert!(dmp.rollout(Length::Steps(5), 1.0, f64::NAN).is_err());
        assert!(dmp.rollout(Length::Cycles(-1.0), 1.0, 1.0).is_err());
        assert_eq!(dmp.rollout(Length::Steps(0), 1.0, 1.0).unwrap().ncols(), 0);
    }
}
