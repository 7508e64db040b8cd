//! The fitted [`Primitive`]: generation ([`Primitive::generate`]) and closed-loop stepping
//! ([`Primitive::stepper`], [`Stepper::step`]).

use autoencoder::dense::{DenseMlp, Tape};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use crate::encoder::FrozenEncoder;
use crate::error::check_finite;
use crate::fit::FitReport;
use crate::params::PrimitiveParams;
use crate::similarity::{norm, Similarity};
use crate::{Error, Result};

/// A movement primitive fitted from one demonstration (see the crate docs).
///
/// Self-contained and serialisable: it holds a frozen copy of the encoder, so it can be stored
/// (the `kdmp` K file, Python) and run without the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Primitive {
    pub(crate) params: PrimitiveParams,
    pub(crate) encoder: FrozenEncoder,
    pub(crate) state_dim: usize,
    pub(crate) delays: usize,
    pub(crate) dt: f64,
    pub(crate) samples: usize,
    /// Demo start `x_0` (user units).
    pub(crate) start: Vec<f64>,
    /// Demo goal `g` (user units).
    pub(crate) goal: Vec<f64>,
    /// `g / scale_factor`.
    pub(crate) goal_scaled: Vec<f64>,
    /// `Phi(w_g)`.
    pub(crate) goal_code: Vec<f64>,
    /// `K`, row-major `(m + n) x (m + n)`.
    pub(crate) k: Vec<f64>,
    /// The lifted start window `z_0` (observables of `[x_0 .. x_0]`).
    pub(crate) z0: Vec<f64>,
    /// `max_t |x_t - g|` (user units).
    pub(crate) extent: f64,
    /// `|x_0 - g|` (user units).
    pub(crate) start_distance: f64,
    pub(crate) report: FitReport,
    pub(crate) modal: Modal,
    /// The readout `C` (`n x (m + n)`, row-major; `None`: the state rows `[0 I_n]`).
    #[serde(default)]
    pub(crate) readout: Option<Vec<f64>>,
    /// The rhythmic kind's cycle (`None`: discrete).
    #[serde(default)]
    pub(crate) cycle: Option<crate::rhythmic::Cycle>,
}

/// The eigendecomposition of `K` as generation uses it: per mode (a real eigenvalue, or the
/// positive-imaginary member of a conjugate pair, weight 2), `lambda_j` and the state rows of
/// `a_j v_j` for the lifted start `z_0` (`V a = z_0`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Modal {
    /// Every eigenvalue `[re, im]`, descending modulus (koopman-linalg's order).
    pub eigenvalues: Vec<[f64; 2]>,
    /// Spectral radius of `K`.
    pub spectral_radius: f64,
    /// Condition number of the real eigenvector basis (`inf` if the decomposition failed; 1 for
    /// the rhythmic kind, which needs no decomposition).
    pub condition: f64,
    /// Whether fractional powers go through the modes (`condition <= max_mode_condition`).
    pub usable: bool,
    /// Per kept mode: `lambda`, weight (1 or 2), then `n` complex coefficients.
    modes: Vec<([f64; 2], f64, Vec<[f64; 2]>)>,
}

fn cmul(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0]]
}

/// `lambda^h`, principal branch (`lambda = 0`: 0).
fn cpow(l: [f64; 2], h: f64) -> [f64; 2] {
    let r = l[0].hypot(l[1]);
    if r == 0.0 {
        return [0.0, 0.0];
    }
    let th = l[1].atan2(l[0]) * h;
    let rh = r.powf(h);
    [rh * th.cos(), rh * th.sin()]
}

impl Modal {
    /// Modal data with the given eigenvalues and no usable modes (the rhythmic kind, whose
    /// generation does not go through `K`'s powers; condition recorded as 1, finite so that the
    /// primitive serialises to JSON).
    pub(crate) fn designed(eigenvalues: Vec<[f64; 2]>, spectral_radius: f64) -> Self {
        Modal {
            eigenvalues,
            spectral_radius,
            condition: 1.0,
            usable: false,
            modes: Vec::new(),
        }
    }

    pub(crate) fn new(
        k: MatRef<'_, f64>,
        z0: &[f64],
        readout: MatRef<'_, f64>,
        max_condition: f64,
    ) -> Result<Self> {
        let n = readout.nrows();
        let unusable = |eigenvalues: Vec<[f64; 2]>, rho: f64| Modal {
            eigenvalues,
            spectral_radius: rho,
            condition: f64::INFINITY,
            usable: false,
            modes: Vec::new(),
        };
        let Ok(eig) = koopman_linalg::eigen(k) else {
            let rho = koopman_linalg::spectral_radius(k)?;
            let ev = koopman_linalg::eigenvalues(k)?;
            return Ok(unusable(ev.iter().map(|l| [l.re, l.im]).collect(), rho));
        };
        let rho = eig.spectral_radius();
        let eigenvalues: Vec<[f64; 2]> = eig.eigenvalues.iter().map(|l| [l.re, l.im]).collect();
        let r = eig.dim();
        let w = Mat::from_fn(r, r, |i, j| {
            let l = eig.eigenvalues[j];
            if l.im < 0.0 {
                eig.modes[(i, j - 1)].im
            } else {
                eig.modes[(i, j)].re
            }
        });
        let s = koopman_linalg::thin_svd(w.as_ref())?.s;
        let condition = match (s.first(), s.last()) {
            (Some(&a), Some(&b)) if b > 0.0 => a / b,
            _ => f64::INFINITY,
        };
        if condition.is_nan() || condition > max_condition {
            let mut u = unusable(eigenvalues, rho);
            u.condition = condition;
            return Ok(u);
        }
        let Ok(a) = eig.amplitudes(z0) else {
            let mut u = unusable(eigenvalues, rho);
            u.condition = condition;
            return Ok(u);
        };
        let mut modes = Vec::new();
        for (j, (l, aj)) in eig.eigenvalues.iter().zip(&a).enumerate() {
            let l = *l;
            if l.im < 0.0 {
                continue;
            }
            let weight = if l.im > 0.0 { 2.0 } else { 1.0 };
            let coef = (0..n)
                .map(|i| {
                    let mut v = [0.0, 0.0];
                    for q in 0..r {
                        let cq = readout[(i, q)];
                        if cq != 0.0 {
                            let e = eig.modes[(q, j)];
                            v[0] += cq * e.re;
                            v[1] += cq * e.im;
                        }
                    }
                    cmul([aj.re, aj.im], v)
                })
                .collect();
            modes.push(([l.re, l.im], weight, coef));
        }
        Ok(Modal {
            eigenvalues,
            spectral_radius: rho,
            condition,
            usable: true,
            modes,
        })
    }
}

/// What to generate: a new start and goal (default: the demo's), the time scale `tau`
/// (0.5 = twice as fast) and the output period `dt` (default: the demo's), and how many samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerateOptions {
    /// New start (user units); `None`: the demo's.
    pub start: Option<Vec<f64>>,
    /// New goal (user units); `None`: the demo's.
    pub goal: Option<Vec<f64>>,
    /// Time scale: the motion takes `tau` times the demo's duration. Default 1.
    pub tau: f64,
    /// Output sample period; `None`: the demo's `dt`.
    pub dt: Option<f64>,
    /// Output samples, column 0 = the start (ignored by [`Primitive::stepper`]).
    pub samples: usize,
}

impl GenerateOptions {
    /// The demo's own start and goal, `tau = 1`, the demo's rate, `samples` samples.
    #[must_use]
    pub fn new(samples: usize) -> Self {
        Self {
            start: None,
            goal: None,
            tau: 1.0,
            dt: None,
            samples,
        }
    }
}

impl Primitive {
    /// State dimension `n`.
    #[must_use]
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Delays `d` (windows of `d + 1` samples).
    #[must_use]
    pub fn delays(&self) -> usize {
        self.delays
    }

    /// The demo's sample period.
    #[must_use]
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The demo's samples `T`.
    #[must_use]
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The demo's start (user units).
    #[must_use]
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// The demo's goal (user units).
    #[must_use]
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    /// `max_t |x_t - g|`, the demo's extent about its goal (user units).
    #[must_use]
    pub fn extent(&self) -> f64 {
        self.extent
    }

    /// The frozen encoder it lifts windows with.
    #[must_use]
    pub fn frozen_encoder(&self) -> &FrozenEncoder {
        &self.encoder
    }

    /// The parameters it was fitted with.
    #[must_use]
    pub fn params(&self) -> &PrimitiveParams {
        &self.params
    }

    /// What the fit did.
    #[must_use]
    pub fn report(&self) -> &FitReport {
        &self.report
    }

    /// Number of observables `m + n` (codes, then the goal-relative state).
    #[must_use]
    pub fn observables(&self) -> usize {
        self.encoder.latent_dim() + self.state_dim
    }

    /// `K` (`(m + n)` square) acting on `z = [Phi(w) - Phi(w_g); x - g]`.
    #[must_use]
    pub fn k(&self) -> Mat<f64> {
        let r = self.observables();
        Mat::from_fn(r, r, |i, j| self.k[i * r + j])
    }

    /// Eigenvalues of `K` as `[re, im]`, descending modulus.
    #[must_use]
    pub fn eigenvalues(&self) -> &[[f64; 2]] {
        &self.modal.eigenvalues
    }

    /// Spectral radius of `K` (`< 1`, the convergence guarantee).
    #[must_use]
    pub fn spectral_radius(&self) -> f64 {
        self.modal.spectral_radius
    }

    /// The modal data (condition number, whether fractional powers are modal).
    #[must_use]
    pub fn modal(&self) -> &Modal {
        &self.modal
    }

    /// The lifted start `z_0` (observables of the resting start window).
    #[must_use]
    pub fn lifted_start(&self) -> &[f64] {
        &self.z0
    }

    /// The goal-relative observables of a window (`n (d + 1)` values, oldest sample first, user
    /// units, in the demo's frame): `[Phi(w / c) - Phi(w_g / c); x_newest / c - g / c]`.
    ///
    /// # Errors
    /// [`Error::WrongLength`], [`Error::NonFinite`].
    pub fn lift(&self, window: &[f64]) -> Result<Vec<f64>> {
        let nd = self.encoder.input_dim();
        if window.len() != nd {
            return Err(Error::WrongLength {
                what: "window",
                got: window.len(),
                expected: nd,
            });
        }
        check_finite("window", window)?;
        let c = self.params.scale_factor;
        let w: Vec<f64> = window.iter().map(|x| x / c).collect();
        let mut z = vec![0.0; self.observables()];
        let mut tape = Tape::new();
        lift_into(self, &self.encoder.mlp(), &w, &mut tape, &mut z);
        Ok(z)
    }

    /// The similarity transform for `start`/`goal` (the demo's when `None`).
    pub(crate) fn similarity(
        &self,
        start: Option<&[f64]>,
        goal: Option<&[f64]>,
    ) -> Result<Similarity> {
        let n = self.state_dim;
        for (what, v) in [("start", start), ("goal", goal)] {
            if let Some(v) = v {
                if v.len() != n {
                    return Err(Error::WrongLength {
                        what,
                        got: v.len(),
                        expected: n,
                    });
                }
                check_finite(what, v)?;
            }
        }
        let s = start.unwrap_or(&self.start);
        let g = goal.unwrap_or(&self.goal);
        if s == self.start.as_slice() && g == self.goal.as_slice() {
            return Ok(Similarity::identity(&self.goal));
        }
        let tol = self.params.min_span * self.extent;
        if self.start_distance <= tol {
            return Err(Error::DegenerateDemo {
                distance: self.start_distance,
                min_span: self.params.min_span,
            });
        }
        let dist = norm(&(0..n).map(|i| s[i] - g[i]).collect::<Vec<_>>());
        if dist <= tol {
            return Err(Error::DegenerateStartGoal { distance: dist });
        }
        Ok(Similarity::new(&self.start, &self.goal, s, g))
    }

    /// Demo samples per output sample, `h = dt_out / (tau dt)`.
    pub(crate) fn step_ratio(&self, tau: f64, dt: Option<f64>) -> Result<f64> {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(Error::InvalidParameter {
                field: "tau",
                value: tau.to_string(),
                reason: "must be finite and > 0",
            });
        }
        let dt_out = dt.unwrap_or(self.dt);
        if !(dt_out.is_finite() && dt_out > 0.0) {
            return Err(Error::InvalidParameter {
                field: "dt",
                value: dt_out.to_string(),
                reason: "must be finite and > 0",
            });
        }
        let h = dt_out / (tau * self.dt);
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::InvalidParameter {
                field: "dt / (tau * demo dt)",
                value: h.to_string(),
                reason: "must be finite and > 0",
            });
        }
        Ok(h)
    }

    /// Checks that the parts of a stored primitive fit together (call it after deserialising
    /// a K file or any other stored primitive; [`Primitive::fit`]'s output always passes): the
    /// parameters pass [`PrimitiveParams::check`], `start`, `goal` and `goal_scaled` hold `n`
    /// values, `z0` `m + n` and `K` `(m + n)^2` (`m` = `goal_code`'s length), a fitted readout
    /// `n (m + n)`, every mode `n` coefficients, the encoder chains from `n (d + 1)` inputs to `m`
    /// codes with exactly its weights, every value is finite, and the spectral radius is below 1
    /// (discrete kind).
    ///
    /// # Errors
    /// [`Error::Inconsistent`] naming the first part that does not fit; [`Error::NonFinite`];
    /// [`Error::InvalidParameter`] for bad stored parameters.
    pub fn validate(&self) -> Result<()> {
        self.params.check()?;
        let (n, m) = (self.state_dim, self.goal_code.len());
        let r = m + n;
        let bad = |what: &str, got: usize, want: usize| -> Result<()> {
            if got == want {
                Ok(())
            } else {
                Err(Error::Inconsistent(format!(
                    "`{what}` holds {got} values, {want} expected (state_dim n = {n}, m = {m})"
                )))
            }
        };
        if n == 0 || self.samples < crate::fit::MIN_SAMPLES {
            return Err(Error::Inconsistent(format!(
                "state_dim = {n} and samples = {} (at least 1 and {})",
                self.samples,
                crate::fit::MIN_SAMPLES
            )));
        }
        bad("start", self.start.len(), n)?;
        bad("goal", self.goal.len(), n)?;
        bad("goal_scaled", self.goal_scaled.len(), n)?;
        bad("z0", self.z0.len(), r)?;
        bad("k", self.k.len(), r * r)?;
        if let Some(c) = &self.readout {
            bad("readout", c.len(), n * r)?;
            check_finite("readout", c)?;
        }
        for (what, v) in [
            ("start", &self.start),
            ("goal", &self.goal),
            ("goal_scaled", &self.goal_scaled),
            ("goal_code", &self.goal_code),
            ("z0", &self.z0),
            ("k", &self.k),
        ] {
            check_finite(what, v)?;
        }
        for (_, _, coef) in &self.modal.modes {
            bad("a mode's coefficients", coef.len(), n)?;
        }
        self.encoder.check_shape(n * (self.delays + 1), m)?;
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(Error::Inconsistent(format!("dt = {} must be > 0", self.dt)));
        }
        if let Some(cycle) = &self.cycle {
            cycle.check_shape(r, n)?;
        }
        let rho = self.modal.spectral_radius;
        if self.cycle.is_none() && (rho.is_nan() || rho >= 1.0) {
            return Err(Error::NotContracting { rho, bound: 1.0 });
        }
        Ok(())
    }

    /// The arrival blend `beta(s)` at demo time `s` (demo samples): 0 before the blend window
    /// `[(1 - a) (T - 1), T - 1]` (`a = arrival_window`), 1 after it, and the quintic
    /// smoothstep `6 u^5 - 15 u^4 + 10 u^3` of the window's fraction `u` inside it (zero first
    /// and second derivatives at both ends). `a = 0`: no blend.
    #[must_use]
    pub fn arrival_blend(&self, s: f64) -> f64 {
        if self.cycle.is_some() {
            return 0.0;
        }
        blend(self.params.arrival_window, self.samples, s)
    }

    /// For a rhythmic primitive: [`Primitive::generate_rhythmic`] with [`crate::Rhythm::default`]
    /// (`goal` is then the cycle's centre). For a discrete one:
    ///
    /// Generates `opts.samples` samples (column 0 = the start; sample `k` at time
    /// `k dt_out`, i.e. demo time `s_k = k h`, `h = dt_out / (tau dt)` demo samples), in user
    /// units: the demo-frame rollout `x(s) = g + c C z(s)`, `z(s) = K^s z_0`, mapped by the
    /// similarity transform of the new start and goal (see the crate docs).
    ///
    /// # Errors
    /// [`Error::WrongLength`] / [`Error::NonFinite`] for a bad start or goal;
    /// [`Error::InvalidParameter`] for `samples == 0`, `tau` or `dt` not finite and positive;
    /// [`Error::DegenerateDemo`] / [`Error::DegenerateStartGoal`] (see [`Error`]);
    /// [`Error::Diverged`] if a value is not finite.
    pub fn generate(&self, opts: &GenerateOptions) -> Result<Mat<f64>> {
        if self.cycle.is_some() {
            return self.generate_rhythmic(opts, &crate::Rhythm::default());
        }
        if opts.samples == 0 {
            return Err(Error::InvalidParameter {
                field: "samples",
                value: "0".into(),
                reason: "must be >= 1",
            });
        }
        let h = self.step_ratio(opts.tau, opts.dt)?;
        let sim = self.similarity(opts.start.as_deref(), opts.goal.as_deref())?;
        let n = self.state_dim;
        let c = self.params.scale_factor;
        let mut demo_frame = Mat::<f64>::zeros(n, opts.samples);
        for i in 0..n {
            demo_frame[(i, 0)] = self.start[i];
        }
        if self.modal.usable {
            let mut pw: Vec<[f64; 2]> = vec![[1.0, 0.0]; self.modal.modes.len()];
            let mu: Vec<[f64; 2]> = self
                .modal
                .modes
                .iter()
                .map(|(l, _, _)| cpow(*l, h))
                .collect();
            for k in 1..opts.samples {
                for (p, m) in pw.iter_mut().zip(&mu) {
                    *p = cmul(*p, *m);
                }
                for i in 0..n {
                    let mut v = 0.0;
                    for ((_, wt, coef), p) in self.modal.modes.iter().zip(&pw) {
                        let q = cmul(coef[i], *p);
                        v += wt * q[0];
                    }
                    demo_frame[(i, k)] = self.goal[i] + c * v;
                }
            }
        } else {
            // Integer-step rollout, linearly interpolated in demo time (see the crate docs).
            let last = ((opts.samples - 1) as f64 * h).ceil() as usize + 1;
            let k = self.k();
            let r = self.observables();
            let m = r - n;
            let mut states = Mat::<f64>::zeros(n, last + 1);
            let mut z = Mat::from_fn(r, 1, |i, _| self.z0[i]);
            let cm = crate::fit::readout_matrix(self.readout.as_deref(), m, n);
            for s in 0..=last {
                let x = &cm * &z;
                for i in 0..n {
                    states[(i, s)] = x[(i, 0)];
                }
                z = &k * &z;
            }
            koopman_linalg::clear_upper_avx_state();
            for kk in 1..opts.samples {
                let s = kk as f64 * h;
                let lo = (s.floor() as usize).min(last);
                let hi = (lo + 1).min(last);
                let f = s - lo as f64;
                for i in 0..n {
                    let v = (1.0 - f) * states[(i, lo)] + f * states[(i, hi)];
                    demo_frame[(i, kk)] = self.goal[i] + c * v;
                }
            }
        }
        let mut out = Mat::<f64>::zeros(n, opts.samples);
        let mut x = vec![0.0; n];
        let mut y = vec![0.0; n];
        for k in 0..opts.samples {
            let keep = 1.0 - self.arrival_blend(k as f64 * h);
            for i in 0..n {
                x[i] = self.goal[i] + keep * (demo_frame[(i, k)] - self.goal[i]);
            }
            sim.apply(&x, &mut y);
            for i in 0..n {
                if !y[i].is_finite() {
                    return Err(Error::Diverged {
                        what: "generated motion",
                        sample: k,
                    });
                }
                out[(i, k)] = y[i];
            }
        }
        let s0 = opts.start.as_deref().unwrap_or(&self.start);
        for i in 0..n {
            out[(i, 0)] = s0[i];
        }
        Ok(out)
    }

    /// The one-step operator `A_h` of output period `h` demo samples: `K^h` by repeated
    /// products for integer `h`; otherwise `Re(V diag(lambda^h) V^{-1})` when the modes are
    /// usable, else the blend `(1 - f) K^p + f K^(p+1)`, `p = floor(h)`, `f = h - p`.
    pub(crate) fn step_operator(&self, h: f64) -> Result<Mat<f64>> {
        let k = self.k();
        let r = k.nrows();
        let power = |p: usize| -> Mat<f64> {
            let mut a = Mat::<f64>::identity(r, r);
            for _ in 0..p {
                a = &k * &a;
            }
            a
        };
        let rounded = h.round();
        let out = if (h - rounded).abs() <= 1e-12 * h && rounded >= 1.0 {
            power(rounded as usize)
        } else if self.modal.usable {
            let eig = koopman_linalg::eigen(k.as_ref())?;
            let mu: Vec<[f64; 2]> = eig
                .eigenvalues
                .iter()
                .map(|l| cpow([l.re, l.im], h))
                .collect();
            let mut a = Mat::<f64>::zeros(r, r);
            for col in 0..r {
                let e: Vec<f64> = (0..r).map(|i| if i == col { 1.0 } else { 0.0 }).collect();
                let amp = eig.amplitudes(&e)?;
                for j in 0..r {
                    let l = eig.eigenvalues[j];
                    if l.im < 0.0 {
                        continue;
                    }
                    let wt = if l.im > 0.0 { 2.0 } else { 1.0 };
                    let q = cmul([amp[j].re, amp[j].im], mu[j]);
                    for i in 0..r {
                        let v = eig.modes[(i, j)];
                        a[(i, col)] += wt * cmul(q, [v.re, v.im])[0];
                    }
                }
            }
            a
        } else {
            let p = h.floor() as usize;
            let f = h - p as f64;
            let a = power(p);
            let b = &k * &a;
            Mat::from_fn(r, r, |i, j| (1.0 - f) * a[(i, j)] + f * b[(i, j)])
        };
        koopman_linalg::clear_upper_avx_state();
        Ok(out)
    }
}

/// The arrival blend of window `a` for a demo of `samples` samples at demo time `s`
/// ([`Primitive::arrival_blend`]).
pub(crate) fn blend(a: f64, samples: usize, s: f64) -> f64 {
    if a == 0.0 {
        return 0.0;
    }
    let end = (samples - 1) as f64;
    let u = (s - (1.0 - a) * end) / (a * end);
    if u <= 0.0 {
        0.0
    } else if u >= 1.0 {
        1.0
    } else {
        (u * u * u * (u * (6.0 * u - 15.0) + 10.0)).clamp(0.0, 1.0)
    }
}

/// Relative truncation of the pseudo-inverse of `C C^T` in the stepper's correction
/// `P = C^T (C C^T)^+` (`C` has full row rank near the state rows `[0 I]`; the cut only guards
/// a degenerate fitted readout).
pub const READOUT_PINV_REL_TOL: f64 = 1e-12;

/// Observables of a scaled window `w` into `z` (length `m + n`).
pub(crate) fn lift_into(p: &Primitive, mlp: &DenseMlp, w: &[f64], tape: &mut Tape, z: &mut [f64]) {
    let (m, n, d) = (p.encoder.latent_dim(), p.state_dim, p.delays);
    p.encoder.encode_one(mlp, w, tape, &mut z[..m]);
    for (zi, gi) in z[..m].iter_mut().zip(&p.goal_code) {
        *zi -= gi;
    }
    for i in 0..n {
        z[m + i] = w[n * d + i] - p.goal_scaled[i];
    }
}
#[cfg(test)]
pub(crate) fn cpow_for_tests(l: [f64; 2], h: f64) -> [f64; 2] {
    cpow(l, h)
}
