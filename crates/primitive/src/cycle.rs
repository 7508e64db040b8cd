//! The fitted cycle of a rhythmic primitive ([`Cycle`]: its harmonics as Koopman modes and the
//! decay rate off them), the amplitude and phase of a rhythmic generation ([`Rhythm`]), and the
//! per-cycle statistics of a generated motion ([`per_cycle_stats`]).

use faer::MatRef;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Amplitude and phase of a rhythmic generation ([`crate::RhythmicPrimitive::generate_with`]).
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

/// The fitted cycle of a rhythmic [`crate::RhythmicPrimitive`]: the periodic Koopman modes (harmonics of the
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
    /// The cycle of period `period` with the kept `harmonics` and their `modes` (per harmonic,
    /// the `r` complex entries of `z_hat_k`), the decay `rho` off them, the share of the state
    /// variance kept, the least-squares check and the demo's per-row half ranges.
    pub(crate) fn new(
        period: usize,
        (harmonics, modes): (Vec<usize>, Vec<Vec<[f64; 2]>>),
        rho: f64,
        (energy_kept, ls_harmonic_gap): (f64, f64),
        joint_amplitude: Vec<f64>,
    ) -> Self {
        Self {
            period,
            harmonics,
            modes,
            rho,
            energy_kept,
            ls_harmonic_gap,
            joint_amplitude,
        }
    }

    /// Checks a stored cycle against `r` observables and `n` state rows
    /// ([`crate::RhythmicPrimitive::validate`]).
    pub(crate) fn check_shape(&self, r: usize, n: usize) -> Result<()> {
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
            Err(Error::Inconsistent(format!(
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
pub(crate) fn half_ranges(x: MatRef<'_, f64>, p: usize) -> Vec<f64> {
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
