//! The rhythmic kind ([`Kind::Rhythmic`]): a periodic primitive whose Koopman modes sit on the
//! unit circle at the harmonics of the demo's base frequency, with everything else decaying onto
//! the cycle. The maths and the attraction argument are in the crate docs ("Rhythmic kind").

use autoencoder::dense::Tape;
use faer::{Mat, MatRef};
use koopman_linalg::Truncation;
use serde::{Deserialize, Serialize};

use crate::encoder::FrozenEncoder;
use crate::error::check_finite;
use crate::fit::{check_demo, FitReport, FitRoute};
use crate::params::ValidPrimitiveParams;
use crate::primitive::{GenerateOptions, Modal, Primitive};
use crate::similarity::norm;
use crate::{Error, Result};

/// Fewest samples in one period (as the rhythmic DMP's `dmp::rhythmic::MIN_PERIOD_SAMPLES`).
pub const MIN_PERIOD_SAMPLES: usize = dmp::rhythmic::MIN_PERIOD_SAMPLES;

/// Which primitive [`Primitive::fit`] builds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// A point-to-point motion that arrives at its goal (`rho(K) < 1`).
    #[default]
    Discrete,
    /// A periodic motion: the demo is (at least) one cycle; generation repeats it for any number
    /// of cycles and attracts any start onto it.
    Rhythmic,
}

impl Kind {
    /// `"discrete"` or `"rhythmic"`.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Discrete => "discrete",
            Kind::Rhythmic => "rhythmic",
        }
    }
}

/// How the rhythmic fit finds the period `P` (in samples).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CyclePeriod {
    /// The demo is exactly one cycle: `P = T` (the last sample is followed by the first; the
    /// DeepMimic walking clips, which do not repeat their first frame). The default.
    #[default]
    Demo,
    /// `P` samples: the first `P` samples are one cycle.
    Samples(usize),
    /// Detected by the rhythmic DMP's YIN-style detector (`dmp::detect_period`, threshold
    /// [`CycleParams::detect_threshold`]); the demo must hold at least two periods.
    Detect,
}

/// Parameters of the rhythmic kind (the `cycle` field of [`crate::PrimitiveParams`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CycleParams {
    /// How the period is found. Default [`CyclePeriod::Demo`].
    pub period: CyclePeriod,
    /// Threshold of the period detector (cumulative-mean-normalised difference). Default `0.1`
    /// (`dmp::rhythmic::DEFAULT_DETECT_THRESHOLD`).
    pub detect_threshold: f64,
    /// Fraction of the cycle's state variance (about its centre) the kept harmonics must carry:
    /// harmonics `k = 1, 2, ..` (up to Nyquist, `P / 2`) are kept in order until their share
    /// reaches it. In `(0, 1]`. Default `1`: every harmonic, so the generated cycle passes
    /// through every demo sample (trigonometric interpolation of the lifted cycle); lower values
    /// smooth it (on the DeepMimic walking clips `0.9995` keeps 12-18 of 19 harmonics and costs
    /// a first-cycle RMS error of 3e-3 to 1e-2 rad, `docs/mocap.md`).
    pub harmonic_energy: f64,
    /// Largest number of harmonics kept (`None`: no cap beyond Nyquist). Default `None`.
    pub max_harmonics: Option<usize>,
    /// Settling horizon of the deviation from the cycle, in periods: every non-periodic mode has
    /// modulus `rho = settle_residual^(1 / (settle_cycles P))` per demo sample, so a deviation
    /// has shrunk by `settle_residual` ([`crate::PrimitiveParams::settle_residual`]) after
    /// `settle_cycles` periods. Default `0.25` (a start 5 % off the cycle is within `5e-5` of
    /// it after a quarter period and `5e-17` after one; the target is "back within one
    /// period"; a longer horizon is a gentler return, measured in `docs/mocap.md`).
    pub settle_cycles: f64,
    /// Resolution of the phase search of a start, in grid points per demo sample (the start's
    /// phase is the nearest point of the cycle on this grid). Default 16 (phase error at most
    /// `1/32` of a sample).
    pub phase_grid: usize,
}

impl Default for CycleParams {
    fn default() -> Self {
        Self {
            period: CyclePeriod::Demo,
            detect_threshold: dmp::rhythmic::DEFAULT_DETECT_THRESHOLD,
            harmonic_energy: 1.0,
            max_harmonics: None,
            settle_cycles: 0.25,
            phase_grid: 16,
        }
    }
}

impl CycleParams {
    /// Validates every field.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad field.
    pub fn check(&self) -> Result<()> {
        let bad = |field: &'static str, value: String, reason: &'static str| {
            Err(Error::InvalidParameter {
                field,
                value,
                reason,
            })
        };
        if let CyclePeriod::Samples(p) = self.period {
            if p < MIN_PERIOD_SAMPLES {
                return bad("cycle.period", p.to_string(), "must be >= 4 samples");
            }
        }
        if !(self.detect_threshold.is_finite() && self.detect_threshold > 0.0) {
            return bad(
                "cycle.detect_threshold",
                self.detect_threshold.to_string(),
                "must be finite and > 0",
            );
        }
        if !(self.harmonic_energy > 0.0 && self.harmonic_energy <= 1.0) {
            return bad(
                "cycle.harmonic_energy",
                self.harmonic_energy.to_string(),
                "must be in (0, 1]",
            );
        }
        if self.max_harmonics == Some(0) {
            return bad("cycle.max_harmonics", "0".into(), "must be >= 1 (or none)");
        }
        if !(self.settle_cycles.is_finite() && self.settle_cycles > 0.0) {
            return bad(
                "cycle.settle_cycles",
                self.settle_cycles.to_string(),
                "must be finite and > 0",
            );
        }
        if self.phase_grid == 0 {
            return bad("cycle.phase_grid", "0".into(), "must be >= 1");
        }
        Ok(())
    }
}

/// Amplitude and phase of a rhythmic generation ([`Primitive::generate_rhythmic`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rhythm {
    /// Amplitude factor (finite, `> 0`): the cycle is `centre + amplitude (x_demo - centre)`
    /// (the nominal moduli of the periodic modes scaled). Default 1.
    pub amplitude: f64,
    /// Phase at the start, radians (`0` = the demo's first sample, `2 pi` = one period later).
    /// `None` (the default): the phase of the given start, estimated as that of the nearest
    /// point of the cycle, or 0 without a start. With `Some`, a given start is a deviation from
    /// the cycle's point at this phase (the phase is known, e.g. a noisy initial condition).
    pub phase: Option<f64>,
}

impl Default for Rhythm {
    fn default() -> Self {
        Self {
            amplitude: 1.0,
            phase: None,
        }
    }
}

/// The fitted cycle of a rhythmic [`Primitive`]: the periodic Koopman modes (harmonics of the
/// base frequency) of the lifted, centred cycle and the decay rate of everything else.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cycle {
    period: usize,
    harmonics: Vec<usize>,
    /// Per kept harmonic, the `r` complex entries of its mode `z_hat_k` (scaled units).
    modes: Vec<Vec<[f64; 2]>>,
    rho: f64,
    energy_kept: f64,
    ls_harmonic_gap: f64,
    /// Per state row, half the demo cycle's range (user units).
    joint_amplitude: Vec<f64>,
}

impl Cycle {
    /// Checks a stored cycle against `r` observables and `n` state rows
    /// ([`crate::Primitive::validate`]).
    pub(crate) fn check_shape(&self, r: usize, n: usize) -> crate::Result<()> {
        let ok = self.period >= 2
            && self.harmonics.len() == self.modes.len()
            && self
                .harmonics
                .iter()
                .all(|&k| k >= 1 && 2 * k <= self.period)
            && self.modes.iter().all(|m| m.len() == r)
            && self.joint_amplitude.len() == n
            && self.rho.is_finite()
            && self.rho < 1.0;
        if ok {
            Ok(())
        } else {
            Err(crate::Error::Inconsistent(format!(
                "the cycle (period {}, {} harmonics) does not fit r = {r} observables and n = {n} states",
                self.period,
                self.harmonics.len()
            )))
        }
    }

    /// The period `P` in demo samples.
    #[must_use]
    pub fn period(&self) -> usize {
        self.period
    }

    /// The kept harmonics `k` (base frequency `2 pi / P` per sample; harmonic `k` at `k` times it).
    #[must_use]
    pub fn harmonics(&self) -> &[usize] {
        &self.harmonics
    }

    /// The per-sample modulus `rho < 1` of every non-periodic mode.
    #[must_use]
    pub fn rho(&self) -> f64 {
        self.rho
    }

    /// Share of the cycle's state variance the kept harmonics carry.
    #[must_use]
    pub fn energy_kept(&self) -> f64 {
        self.energy_kept
    }

    /// The least-squares check: `max_k min_j |lambda_j - exp(i 2 pi k / P)|` over the kept
    /// harmonics, `lambda_j` the eigenvalues of the unconstrained least-squares `K` of the
    /// circular snapshot pairs (0 when those pairs determine `K` on the cycle exactly).
    #[must_use]
    pub fn ls_harmonic_gap(&self) -> f64 {
        self.ls_harmonic_gap
    }

    /// Per state row, half the demo cycle's range `(max - min) / 2` (user units).
    #[must_use]
    pub fn joint_amplitude(&self) -> &[f64] {
        &self.joint_amplitude
    }

    /// Base angular frequency per demo sample, `2 pi / P`.
    #[must_use]
    pub fn omega(&self) -> f64 {
        std::f64::consts::TAU / self.period as f64
    }

    /// `(min |y - x*(theta)|^2, theta)` over a grid of `per_sample` phases per demo sample,
    /// `x*` the series of the state rows `rows`, `y` relative to the centre in scaled units
    /// divided by the amplitude.
    pub(crate) fn nearest_phase(
        &self,
        rows: std::ops::Range<usize>,
        per_sample: usize,
        y: &[f64],
    ) -> (f64, f64) {
        let n = y.len();
        let grid = per_sample * self.period;
        let step = self.period as f64 / grid as f64;
        let mut x = vec![0.0; n];
        let mut best = (f64::INFINITY, 0.0);
        for g in 0..grid {
            let theta = g as f64 * step;
            self.series(theta, rows.clone(), &mut x);
            let d2: f64 = (0..n).map(|i| (y[i] - x[i]).powi(2)).sum();
            if d2 < best.0 {
                best = (d2, theta);
            }
        }
        best
    }

    /// `sum_k 2 Re(z_hat_k[rows] exp(i omega k theta))` into `out` (`rows` a range of
    /// observables), `theta` in demo samples.
    pub(crate) fn series(&self, theta: f64, rows: std::ops::Range<usize>, out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        let w = self.omega();
        for (k, mode) in self.harmonics.iter().zip(&self.modes) {
            let a = w * *k as f64 * theta;
            let (s, c) = a.sin_cos();
            for (o, z) in out.iter_mut().zip(&mode[rows.clone()]) {
                *o += 2.0 * (z[0] * c - z[1] * s);
            }
        }
    }
}

/// `y - a x*(theta)`: the offset of `y` (scaled, about the centre) from the cycle's point at
/// phase `theta` (`rows` the state rows of the modes).
pub(crate) fn offset(
    cy: &Cycle,
    rows: std::ops::Range<usize>,
    theta: f64,
    y: &[f64],
    a: f64,
) -> Vec<f64> {
    let mut xc = vec![0.0; y.len()];
    cy.series(theta, rows, &mut xc);
    (0..y.len()).map(|i| y[i] - a * xc[i]).collect()
}

/// Checks a [`Rhythm`]: a finite amplitude `> 0`, a finite phase.
pub(crate) fn check_rhythm(rhythm: &Rhythm) -> Result<()> {
    let a = rhythm.amplitude;
    if !(a.is_finite() && a > 0.0) {
        return Err(Error::InvalidParameter {
            field: "amplitude",
            value: a.to_string(),
            reason: "must be finite and > 0",
        });
    }
    if let Some(ph) = rhythm.phase {
        if !ph.is_finite() {
            return Err(Error::InvalidParameter {
                field: "phase",
                value: ph.to_string(),
                reason: "must be finite",
            });
        }
    }
    Ok(())
}

/// Half the range of each row of `x` (columns `0..p`).
fn half_ranges(x: MatRef<'_, f64>, p: usize) -> Vec<f64> {
    (0..x.nrows())
        .map(|i| {
            let (lo, hi) = (0..p).fold((f64::MAX, f64::MIN), |(a, b), j| {
                (a.min(x[(i, j)]), b.max(x[(i, j)]))
            });
            (hi - lo) / 2.0
        })
        .collect()
}

/// The mean over rows of half the range, `mean_i (max - min) / 2`, of columns
/// `from .. from + len` of `x`: the per-cycle mean amplitude.
///
/// # Panics
/// If the columns are out of range (caller bug).
#[track_caller]
#[must_use]
pub fn mean_amplitude(x: MatRef<'_, f64>, from: usize, len: usize) -> f64 {
    assert!(
        from + len <= x.ncols() && len > 0,
        "mean_amplitude: columns out of range"
    );
    let sub = x.subcols(from, len);
    let h = half_ranges(sub, len);
    h.iter().sum::<f64>() / h.len().max(1) as f64
}

/// Per generated cycle: its mean amplitude ([`mean_amplitude`]) and its RMS error against the
/// demo's cycle aligned by phase (sample `k` of cycle `c`, column `c P + k` of `x`, against
/// demo column `k`; so `x` must start at the demo's phase 0 at the demo's rate and tau 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CycleStats {
    /// `mean_i (max - min) / 2` over the cycle.
    pub amplitude: f64,
    /// `sqrt(mean_{k, i} (x[i, c P + k] - demo[i, k])^2)`.
    pub error: f64,
}

/// [`CycleStats`] of every complete cycle of `x` (period `P = period` samples) against the
/// first `P` samples of `demo`.
///
/// # Panics
/// If the row counts differ or `demo` has fewer than `period` samples (caller bug).
#[track_caller]
#[must_use]
pub fn per_cycle_stats(
    x: MatRef<'_, f64>,
    demo: MatRef<'_, f64>,
    period: usize,
) -> Vec<CycleStats> {
    assert!(
        x.nrows() == demo.nrows() && demo.ncols() >= period && period > 0,
        "per_cycle_stats: shapes"
    );
    let n = x.nrows();
    (0..x.ncols() / period)
        .map(|c| {
            let mut se = 0.0;
            for k in 0..period {
                for i in 0..n {
                    se += (x[(i, c * period + k)] - demo[(i, k)]).powi(2);
                }
            }
            CycleStats {
                amplitude: mean_amplitude(x, c * period, period),
                error: (se / (n * period) as f64).sqrt(),
            }
        })
        .collect()
}

impl Primitive {
    /// The rhythmic fit (see the crate docs): called by [`Primitive::fit_frozen`] for
    /// [`Kind::Rhythmic`].
    pub(crate) fn fit_cycle(
        encoder: FrozenEncoder,
        demo: MatRef<'_, f64>,
        dt: f64,
        params: &ValidPrimitiveParams,
    ) -> Result<Primitive> {
        let p = params.get();
        let cp = &p.cycle;
        let d = check_demo(&encoder, demo, dt)?;
        let (n, t) = (demo.nrows(), demo.ncols());
        let period = match cp.period {
            CyclePeriod::Demo => t,
            CyclePeriod::Samples(q) => q,
            CyclePeriod::Detect => dmp::rhythmic::detect_period(demo, cp.detect_threshold)
                .map_err(|e| Error::Period(e.to_string()))?,
        };
        if period < MIN_PERIOD_SAMPLES || period > t {
            return Err(Error::Period(format!(
                "a period of {period} samples does not fit a demo of {t} samples (at least \
                 {MIN_PERIOD_SAMPLES})"
            )));
        }
        let c = p.scale_factor;
        let xs = Mat::from_fn(n, period, |i, j| demo[(i, j)] / c);
        let centre_scaled: Vec<f64> = (0..n)
            .map(|i| (0..period).map(|j| xs[(i, j)]).sum::<f64>() / period as f64)
            .collect();
        let centre: Vec<f64> = centre_scaled.iter().map(|v| v * c).collect();
        // Circular windows w_j = [x_{j-d} .. x_j] (indices mod P), oldest first.
        let nd = n * (d + 1);
        let mut rows = Vec::with_capacity(period * nd);
        for j in 0..period {
            for q in 0..=d {
                let s = (j + period * (d / period + 1) - (d - q)) % period;
                rows.extend((0..n).map(|i| xs[(i, s)]));
            }
        }
        let mut tape = Tape::new();
        let codes = encoder.encode_rows(MatRef::from_row_major_slice(&rows, period, nd), &mut tape);
        koopman_linalg::clear_upper_avx_state();
        let m = codes.ncols();
        let r = m + n;
        let code_mean: Vec<f64> = (0..m)
            .map(|i| (0..period).map(|j| codes[(j, i)]).sum::<f64>() / period as f64)
            .collect();
        check_finite("encoder output", &code_mean)?;
        let z = Mat::from_fn(r, period, |i, j| {
            if i < m {
                codes[(j, i)] - code_mean[i]
            } else {
                xs[(i - m, j)] - centre_scaled[i - m]
            }
        });
        let extent = (0..period)
            .map(|j| norm(&(0..n).map(|i| z[(m + i, j)] * c).collect::<Vec<_>>()))
            .fold(0.0, f64::max);
        if extent == 0.0 {
            return Err(Error::DegenerateDemo {
                distance: 0.0,
                min_span: p.min_span,
            });
        }
        // DFT of the lifted cycle: z_hat_k = (1/P) sum_j z_j exp(-i omega k j).
        let omega = std::f64::consts::TAU / period as f64;
        let nyquist = period / 2;
        let even = period % 2 == 0;
        let dft = |k: usize| -> Vec<[f64; 2]> {
            // The Nyquist term of an even period is real and counted once: stored halved, so
            // `2 Re(z_hat e^{i pi theta})` gives `z_hat cos(pi theta)`.
            let w = if even && k == nyquist { 0.5 } else { 1.0 };
            (0..r)
                .map(|i| {
                    let (mut re, mut im) = (0.0, 0.0);
                    for j in 0..period {
                        let a = omega * ((k * j) % period) as f64;
                        re += z[(i, j)] * a.cos();
                        im -= z[(i, j)] * a.sin();
                    }
                    [w * re / period as f64, w * im / period as f64]
                })
                .collect()
        };
        let variance: f64 = (0..period)
            .map(|j| (0..n).map(|i| z[(m + i, j)].powi(2)).sum::<f64>())
            .sum::<f64>()
            / period as f64;
        let cap = cp.max_harmonics.unwrap_or(usize::MAX).min(nyquist);
        let mut harmonics = Vec::new();
        let mut modes = Vec::new();
        let mut kept = 0.0;
        for k in 1..=cap {
            if kept >= cp.harmonic_energy * variance {
                break;
            }
            let mode = dft(k);
            let share = if even && k == nyquist { 4.0 } else { 2.0 };
            kept += share
                * mode[m..]
                    .iter()
                    .map(|v| v[0] * v[0] + v[1] * v[1])
                    .sum::<f64>();
            harmonics.push(k);
            modes.push(mode);
        }
        if harmonics.is_empty() {
            return Err(Error::Period(format!(
                "a period of {period} samples keeps no harmonic"
            )));
        }
        let energy_kept = kept / variance;
        // The least-squares K of the circular pairs, as a check of the closed form.
        let y1 = z.clone();
        let y2 = Mat::from_fn(r, period, |i, j| z[(i, (j + 1) % period)]);
        let ls = koopman_linalg::fit_dmd(y1.as_ref(), y2.as_ref(), Truncation::RelTol(p.rel_tol))?;
        let ls_eigs = koopman_linalg::eigenvalues(ls.k.as_ref())?;
        let ls_rho = ls_eigs.iter().map(|l| l.norm()).fold(0.0, f64::max);
        let ls_harmonic_gap = harmonics
            .iter()
            .map(|&k| {
                let (s, co) = (omega * k as f64).sin_cos();
                ls_eigs
                    .iter()
                    .map(|l| (l.re - co).hypot(l.im - s))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max);
        let steps = cp.settle_cycles * period as f64;
        let rho = p.settle_residual.powf(1.0 / steps);
        // K = V B V^+ + rho (I - V V^+): the periodic modes rotate, the rest decays.
        // (The Nyquist mode's imaginary column is zero; the truncated pseudo-inverse drops it.)
        let h = harmonics.len();
        let v = Mat::from_fn(r, 2 * h, |i, col| modes[col / 2][i][col % 2]);
        let vp = koopman_linalg::pinv(v.as_ref(), Truncation::RelTol(p.rel_tol))?.pinv;
        let b = Mat::from_fn(2 * h, 2 * h, |i, j| {
            if i / 2 != j / 2 {
                return 0.0;
            }
            let (s, co) = (omega * harmonics[i / 2] as f64).sin_cos();
            match (i % 2, j % 2) {
                (0, 0) | (1, 1) => co,
                (0, 1) => s,
                _ => -s,
            }
        });
        let proj = &v * &vp;
        let vbvp = &(&v * &b) * &vp;
        let k = Mat::from_fn(r, r, |i, j| {
            let id = if i == j { 1.0 } else { 0.0 };
            vbvp[(i, j)] + rho * (id - proj[(i, j)])
        });
        koopman_linalg::clear_upper_avx_state();
        let mut eigenvalues: Vec<[f64; 2]> = Vec::with_capacity(r);
        for &kk in &harmonics {
            if even && kk == nyquist {
                eigenvalues.push([-1.0, 0.0]);
            } else {
                let (s, co) = (omega * kk as f64).sin_cos();
                eigenvalues.push([co, s]);
                eigenvalues.push([co, -s]);
            }
        }
        let periodic = eigenvalues.len();
        eigenvalues.extend(std::iter::repeat_n([rho, 0.0], r.saturating_sub(periodic)));
        let cycle = Cycle {
            period,
            harmonics,
            modes,
            rho,
            energy_kept,
            ls_harmonic_gap,
            joint_amplitude: half_ranges(demo, period),
        };
        let mut z0 = vec![0.0; r];
        cycle.series(0.0, 0..r, &mut z0);
        let start: Vec<f64> = (0..n).map(|i| demo[(i, 0)]).collect();
        let start_distance = norm(&(0..n).map(|i| start[i] - centre[i]).collect::<Vec<_>>());
        let report = FitReport {
            rank: ls.rank,
            route: FitRoute::Stack,
            spectral_radius_unconstrained: ls_rho,
            rho_max: 1.0,
            n_clipped: 0,
            stable_method: "rhythmic".into(),
            copies: 0,
            copy_weight: 1.0,
            windows: period,
        };
        Ok(Primitive {
            params: p.clone(),
            encoder,
            state_dim: n,
            delays: d,
            dt,
            samples: t,
            start,
            goal: centre,
            goal_scaled: centre_scaled,
            goal_code: code_mean,
            k: (0..r * r).map(|q| k[(q / r, q % r)]).collect(),
            z0,
            extent,
            start_distance,
            report,
            modal: Modal::designed(eigenvalues, 1.0),
            readout: None,
            cycle: Some(cycle),
        })
    }

    /// The kind it was fitted as.
    #[must_use]
    pub fn kind(&self) -> Kind {
        if self.cycle.is_some() {
            Kind::Rhythmic
        } else {
            Kind::Discrete
        }
    }

    /// The fitted cycle (`None` for the discrete kind).
    #[must_use]
    pub fn cycle(&self) -> Option<&Cycle> {
        self.cycle.as_ref()
    }

    fn need_cycle(&self, what: &'static str) -> Result<&Cycle> {
        self.cycle.as_ref().ok_or(Error::WrongKind {
            what,
            kind: Kind::Discrete,
        })
    }

    /// Output samples of `cycles` periods at time scale `tau` and output period `dt` (`None`:
    /// the demo's), the last sample closing the last cycle: `round(cycles P / h) + 1`,
    /// `h = dt / (tau dt_demo)`.
    ///
    /// # Errors
    /// [`Error::WrongKind`] for a discrete primitive; [`Error::InvalidParameter`] for `cycles`
    /// not finite and `>= 0` or a bad `tau`/`dt`.
    pub fn cycle_samples(&self, cycles: f64, tau: f64, dt: Option<f64>) -> Result<usize> {
        let cy = self.need_cycle("cycle_samples")?;
        if !(cycles.is_finite() && cycles >= 0.0) {
            return Err(Error::InvalidParameter {
                field: "cycles",
                value: cycles.to_string(),
                reason: "must be finite and >= 0",
            });
        }
        let h = self.step_ratio(tau, dt)?;
        Ok((cycles * cy.period as f64 / h).round() as usize + 1)
    }

    /// The point of the (amplitude-scaled) cycle at phase `theta` demo samples, user units,
    /// about `centre` (`None`: the demo's).
    ///
    /// # Errors
    /// [`Error::WrongKind`] for a discrete primitive; bad lengths or non-finite values.
    pub fn cycle_point(
        &self,
        theta: f64,
        amplitude: f64,
        centre: Option<&[f64]>,
    ) -> Result<Vec<f64>> {
        let cy = self.need_cycle("cycle_point")?;
        let (n, m) = (self.state_dim, self.encoder.latent_dim());
        let g = self.checked_centre(centre)?;
        let c = self.params.scale_factor;
        let mut x = vec![0.0; n];
        cy.series(theta, m..m + n, &mut x);
        Ok((0..n).map(|i| g[i] + c * amplitude * x[i]).collect())
    }

    /// Distance from `x` to the (amplitude-scaled) cycle about `centre` (`None`: the demo's),
    /// the smallest over the phase grid ([`CycleParams::phase_grid`] points per sample), and
    /// the phase (demo samples) where it is attained.
    ///
    /// # Errors
    /// As [`Primitive::cycle_point`].
    pub fn distance_to_cycle(
        &self,
        x: &[f64],
        amplitude: f64,
        centre: Option<&[f64]>,
    ) -> Result<(f64, f64)> {
        let cy = self.need_cycle("distance_to_cycle")?;
        let n = self.state_dim;
        if x.len() != n {
            return Err(Error::WrongLength {
                what: "state",
                got: x.len(),
                expected: n,
            });
        }
        check_finite("state", x)?;
        let g = self.checked_centre(centre)?;
        let c = self.params.scale_factor;
        let y: Vec<f64> = (0..n).map(|i| (x[i] - g[i]) / (c * amplitude)).collect();
        let (d2, theta) = self.nearest_phase(cy, &y);
        Ok((d2.sqrt() * c * amplitude.abs(), theta))
    }

    /// `(min |y - x*(theta)|^2, theta)` over the phase grid, `y` relative to the centre in
    /// scaled units divided by the amplitude.
    fn nearest_phase(&self, cy: &Cycle, y: &[f64]) -> (f64, f64) {
        let (n, m) = (self.state_dim, self.encoder.latent_dim());
        cy.nearest_phase(m..m + n, self.params.cycle.phase_grid, y)
    }

    pub(crate) fn checked_centre(&self, centre: Option<&[f64]>) -> Result<Vec<f64>> {
        match centre {
            Some(g) => {
                if g.len() != self.state_dim {
                    return Err(Error::WrongLength {
                        what: "centre",
                        got: g.len(),
                        expected: self.state_dim,
                    });
                }
                check_finite("centre", g)?;
                Ok(g.to_vec())
            }
            None => Ok(self.goal.clone()),
        }
    }

    /// Generates a rhythmic motion (see the crate docs, "Rhythmic kind"): `opts.samples`
    /// samples at time scale `opts.tau` (the period becomes `tau P dt`) and output period
    /// `opts.dt`, about the centre `opts.goal` (`None`: the demo's), from `opts.start` (`None`:
    /// on the cycle at `rhythm.phase`, default 0), with the cycle scaled by `rhythm.amplitude`.
    /// A start's phase is `rhythm.phase` if given, else estimated (the nearest point of the
    /// cycle); its deviation from the cycle decays at rate `rho` per demo sample.
    ///
    /// # Errors
    /// [`Error::WrongKind`] for a discrete primitive; as [`Primitive::generate`] for bad
    /// options; [`Error::InvalidParameter`] for an amplitude not finite and `> 0`.
    pub fn generate_rhythmic(&self, opts: &GenerateOptions, rhythm: &Rhythm) -> Result<Mat<f64>> {
        let cy = self.need_cycle("generate_rhythmic")?;
        if opts.samples == 0 {
            return Err(Error::InvalidParameter {
                field: "samples",
                value: "0".into(),
                reason: "must be >= 1",
            });
        }
        check_rhythm(rhythm)?;
        let a = rhythm.amplitude;
        let h = self.step_ratio(opts.tau, opts.dt)?;
        let g = self.checked_centre(opts.goal.as_deref())?;
        let (n, m) = (self.state_dim, self.encoder.latent_dim());
        let c = self.params.scale_factor;
        // The start: its phase theta0 and its offset e0 = y_start - a x*(theta0).
        let (theta0, e0) = match opts.start.as_deref() {
            None => (rhythm.phase.unwrap_or(0.0) / cy.omega(), vec![0.0; n]),
            Some(s) => {
                if s.len() != n {
                    return Err(Error::WrongLength {
                        what: "start",
                        got: s.len(),
                        expected: n,
                    });
                }
                check_finite("start", s)?;
                let y: Vec<f64> = (0..n).map(|i| (s[i] - g[i]) / c).collect();
                let ya: Vec<f64> = y.iter().map(|v| v / a).collect();
                let theta0 = match rhythm.phase {
                    Some(ph) => ph / cy.omega(),
                    None => self.nearest_phase(cy, &ya).1,
                };
                // The start's offset from the cycle's point at theta0 (state rows only: the
                // generator reads nothing else, crate docs, "Rhythmic kind").
                (theta0, offset(cy, m..m + n, theta0, &y, a))
            }
        };
        let mut out = Mat::<f64>::zeros(n, opts.samples);
        let mut xc = vec![0.0; n];
        for k in 0..opts.samples {
            let s = k as f64 * h;
            cy.series(theta0 + s, m..m + n, &mut xc);
            let decay = cy.rho.powf(s);
            for i in 0..n {
                let v = g[i] + c * (a * xc[i] + decay * e0[i]);
                if !v.is_finite() {
                    return Err(Error::Diverged {
                        what: "generated motion",
                        sample: k,
                    });
                }
                out[(i, k)] = v;
            }
        }
        if let Some(s) = opts.start.as_deref() {
            for i in 0..n {
                out[(i, 0)] = s[i];
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PrimitiveParams;

    /// `cycles` periods of `p` samples of a 2-D motion with three harmonics.
    fn demo(p: usize, cycles: usize) -> Mat<f64> {
        Mat::from_fn(2, p * cycles, |i, j| {
            let a = std::f64::consts::TAU * j as f64 / p as f64;
            if i == 0 {
                0.5 + 1.2 * a.cos() + 0.3 * (2.0 * a).sin()
            } else {
                -0.2 + 0.8 * a.sin() + 0.1 * (3.0 * a).cos()
            }
        })
    }

    fn fit(x: &Mat<f64>, d: usize, cycle: CycleParams) -> Primitive {
        let params = PrimitiveParams {
            kind: Kind::Rhythmic,
            cycle,
            ..Default::default()
        }
        .check()
        .unwrap();
        let enc = FrozenEncoder::identity(x.nrows() * (d + 1)).unwrap();
        Primitive::fit_frozen(enc, x.as_ref(), 0.01, &params).unwrap()
    }

    #[test]
    fn the_cycle_repeats_through_the_demo_samples_for_odd_and_even_periods() {
        for p in [25, 24] {
            let x = demo(p, 1);
            let prim = fit(&x, 3, CycleParams::default());
            let cy = prim.cycle().unwrap();
            assert_eq!(cy.period(), p);
            assert!(cy.ls_harmonic_gap() < 1e-9, "{}", cy.ls_harmonic_gap());
            let out = prim.generate(&GenerateOptions::new(3 * p + 1)).unwrap();
            for c in 0..3 {
                for k in 0..p {
                    for i in 0..2 {
                        assert!((out[(i, c * p + k)] - x[(i, k)]).abs() < 1e-9, "P {p}");
                    }
                }
            }
            // Every periodic eigenvalue on the unit circle, the rest at rho.
            let ev = koopman_linalg::eigenvalues(prim.k().as_ref()).unwrap();
            let on = ev.iter().filter(|l| (l.norm() - 1.0).abs() < 1e-9).count();
            assert!(on >= 6, "{on} eigenvalues on the unit circle");
            assert!(ev.iter().all(|l| l.norm() < 1.0 + 1e-9));
            assert_eq!(prim.spectral_radius(), 1.0);
        }
    }

    #[test]
    fn a_start_off_the_cycle_returns_onto_it_and_tau_amplitude_do_what_they_say() {
        let p = 30;
        let x = demo(p, 1);
        let prim = fit(&x, 4, CycleParams::default());
        let start = vec![x[(0, 7)] + 0.2, x[(1, 7)] - 0.1];
        let out = prim
            .generate(&GenerateOptions {
                start: Some(start.clone()),
                ..GenerateOptions::new(p + 1)
            })
            .unwrap();
        assert_eq!((out[(0, 0)], out[(1, 0)]), (start[0], start[1]));
        let (d0, theta) = prim.distance_to_cycle(&start, 1.0, None).unwrap();
        assert!(d0 > 0.05 && (theta - 7.0).abs() < 2.0, "{d0} {theta}");
        let last = [out[(0, p)], out[(1, p)]];
        let (d1, _) = prim.distance_to_cycle(&last, 1.0, None).unwrap();
        assert!(d1 < 1e-9 * d0.max(1.0), "{d1}");
        // tau = 2: the tau = 1 motion at half steps.
        let one = prim.generate(&GenerateOptions::new(p)).unwrap();
        let slow = prim
            .generate(&GenerateOptions {
                tau: 2.0,
                ..GenerateOptions::new(2 * p)
            })
            .unwrap();
        for k in 0..p {
            assert!((slow[(0, 2 * k)] - one[(0, k)]).abs() < 1e-12);
        }
        assert_eq!(prim.cycle_samples(2.0, 0.5, None).unwrap(), p + 1);
        // Amplitude 2 about the centre.
        let c = prim.goal().to_vec();
        let a1 = prim.cycle_point(3.5, 1.0, None).unwrap();
        let a2 = prim.cycle_point(3.5, 2.0, None).unwrap();
        for i in 0..2 {
            assert!((a2[i] - c[i] - 2.0 * (a1[i] - c[i])).abs() < 1e-12);
        }
        // Serialisation round trip keeps the primitive (JSON parsing is exact to ~1 ulp).
        let text = serde_json::to_string(&prim).unwrap();
        let back: Primitive = serde_json::from_str(&text).unwrap();
        let again = back.generate(&GenerateOptions::new(p)).unwrap();
        for k in 0..p {
            for i in 0..2 {
                assert!((again[(i, k)] - one[(i, k)]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn detected_periods_fewer_harmonics_and_kind_errors() {
        let x = demo(20, 3);
        let prim = fit(
            &x,
            2,
            CycleParams {
                period: CyclePeriod::Detect,
                ..Default::default()
            },
        );
        assert_eq!(prim.cycle().unwrap().period(), 20);
        let smooth = fit(
            &demo(20, 1),
            2,
            CycleParams {
                harmonic_energy: 0.95,
                ..Default::default()
            },
        );
        assert_eq!(smooth.cycle().unwrap().harmonics(), &[1]);
        assert!(matches!(
            smooth.stepper(&GenerateOptions::new(0)),
            Ok(crate::Stepper::Rhythmic(_))
        ));
        assert!(matches!(
            smooth.discrete_stepper(&GenerateOptions::new(0)),
            Err(Error::WrongKind { .. })
        ));
        let bad = smooth.generate_rhythmic(
            &GenerateOptions::new(5),
            &Rhythm {
                amplitude: 0.0,
                phase: None,
            },
        );
        assert!(matches!(
            bad,
            Err(Error::InvalidParameter {
                field: "amplitude",
                ..
            })
        ));
        let discrete = Primitive::fit_frozen(
            FrozenEncoder::identity(6).unwrap(),
            demo(20, 1).as_ref(),
            0.01,
            &PrimitiveParams::default().check().unwrap(),
        )
        .unwrap();
        assert_eq!(discrete.kind(), Kind::Discrete);
        assert!(matches!(
            discrete.cycle_samples(1.0, 1.0, None),
            Err(Error::WrongKind { .. })
        ));
    }

    #[test]
    fn the_rhythmic_stepper_follows_the_cycle_and_recovers_from_a_push() {
        let p = 30;
        let x = demo(p, 1);
        let prim = fit(&x, 3, CycleParams::default());
        let amp = prim.cycle().unwrap().joint_amplitude()[0];
        // Following its own commands from the demo's first sample: the generated motion.
        let reference = prim.generate(&GenerateOptions::new(6 * p + 1)).unwrap();
        let mut s = prim.stepper(&GenerateOptions::new(0)).unwrap();
        let mut cur = vec![x[(0, 0)], x[(1, 0)]];
        for j in 1..=6 * p {
            cur = s.step(&cur).unwrap();
            let d = (cur[0] - reference[(0, j)]).hypot(cur[1] - reference[(1, j)]);
            assert!(d < 1e-9, "sample {j}: {d}");
        }
        assert_eq!(s.relifts(), 1);
        // Pushed by 20 % of the amplitude half a period in: re-estimated once, and back on the
        // unpushed motion (same phase) within one period; the push is still felt just after it.
        let mut s = prim.stepper(&GenerateOptions::new(0)).unwrap();
        let mut cur = vec![x[(0, 0)], x[(1, 0)]];
        let push = p / 2;
        let mut gaps = Vec::new();
        for j in 1..=6 * p {
            cur = s.step(&cur).unwrap();
            if j == push {
                cur[1] += 0.2 * amp;
            }
            gaps.push((cur[0] - reference[(0, j)]).hypot(cur[1] - reference[(1, j)]));
        }
        assert_eq!(s.relifts(), 2);
        assert!(gaps[push] > 0.01 * amp, "{}", gaps[push]);
        let after = gaps[push + p..].iter().fold(0.0f64, |a, &b| a.max(b));
        assert!(after < 1e-6 * amp, "a period after the push: {after}");
        let (on, _) = prim.distance_to_cycle(&cur, 1.0, None).unwrap();
        assert!(on < 1e-6 * amp, "{on}");
    }

    #[test]
    fn cycle_params_check_names_the_field() {
        assert!(CycleParams::default().check().is_ok());
        for (p, field) in [
            (
                CycleParams {
                    harmonic_energy: 0.0,
                    ..Default::default()
                },
                "cycle.harmonic_energy",
            ),
            (
                CycleParams {
                    settle_cycles: -1.0,
                    ..Default::default()
                },
                "cycle.settle_cycles",
            ),
            (
                CycleParams {
                    period: CyclePeriod::Samples(2),
                    ..Default::default()
                },
                "cycle.period",
            ),
        ] {
            match p.check() {
                Err(Error::InvalidParameter { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        let text = r#"{"kind": "rhythmic", "cycle": {"period": {"samples": 40}}}"#;
        let p: PrimitiveParams = serde_json::from_str(text).unwrap();
        assert_eq!(p.kind, Kind::Rhythmic);
        assert_eq!(p.cycle.period, CyclePeriod::Samples(40));
    }
}
