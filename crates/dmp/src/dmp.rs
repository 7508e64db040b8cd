//! The fitted discrete DMP: basis, forcing-term regression ([`Dmp::fit`]) and the RK4 rollout
//! ([`Dmp::rollout`], [`Dmp::reconstruct`]).

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::integrate::{rk4_step, Rk4Scratch, Transformation, RK4_NODES};
use crate::params::{DmpParams, FitMethod, ForcingScaling, ValidDmpParams};

/// Fewest demo samples [`Dmp::fit`] accepts: the one-sided second-order second difference at
/// each end of the demo uses four samples.
pub const MIN_SAMPLES: usize = 4;

/// A discrete DMP fitted to one demonstration (see the crate doc for the equations).
#[derive(Debug, Clone)]
pub struct Dmp {
    params: DmpParams,
    dt: f64,
    tau: f64,
    samples: usize,
    start: Vec<f64>,
    goal: Vec<f64>,
    start_velocity: Vec<f64>,
    centres: Vec<f64>,
    widths: Vec<f64>,
    /// n x n_basis; row d holds dimension d's weights (in units of `g - y0` if `scaled[d]`).
    weights: Mat<f64>,
    scaled: Vec<bool>,
}

/// Where the RK4 stages evaluate the forcing term.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ForcingAt {
    /// At each stage's own phase `x` (correct RK4).
    Stage,
    /// Frozen at the phase of the *next* sample for all stages (the one-step-ahead trap; only
    /// used by the tests to show what it costs).
    #[cfg(test)]
    NextSample,
}

/// Centres `c_i = exp(-alpha_x i / (n - 1))`, i.e. at the evenly spaced times
/// `t_i = i tau / (n - 1)` of the canonical system, and widths `h_i = 1 / (c_{i+1} - c_i)^2`
/// (the last one repeats its neighbour's), so each basis function has fallen to `exp(-1)` at
/// the next centre; see the crate doc. For `n = 1`: `c = exp(-alpha_x / 2)` and
/// `h = 1 / (1 - exp(-alpha_x))^2`.
pub(crate) fn basis_layout(n: usize, alpha_x: f64) -> (Vec<f64>, Vec<f64>) {
    if n == 1 {
        let span = 1.0 - (-alpha_x).exp();
        return (vec![(-alpha_x / 2.0).exp()], vec![1.0 / (span * span)]);
    }
    let centres: Vec<f64> = (0..n)
        .map(|i| (-alpha_x * i as f64 / (n - 1) as f64).exp())
        .collect();
    let mut widths: Vec<f64> = centres
        .windows(2)
        .map(|w| 1.0 / ((w[1] - w[0]) * (w[1] - w[0])))
        .collect();
    widths.push(widths[n - 2]);
    (centres, widths)
}

/// Fills `out[i] = x psi_i(x) / sum_j psi_j(x)`. The exponents are shifted by their minimum
/// before `exp`, so the ratio never underflows to 0/0 far from the centres.
pub(crate) fn normalised_basis(x: f64, centres: &[f64], widths: &[f64], out: &mut [f64]) {
    let mut min_e = f64::INFINITY;
    for ((o, &c), &h) in out.iter_mut().zip(centres).zip(widths) {
        let e = h * (x - c) * (x - c);
        *o = e;
        min_e = min_e.min(e);
    }
    let mut sum = 0.0;
    for o in out.iter_mut() {
        *o = (min_e - *o).exp();
        sum += *o;
    }
    let s = x / sum;
    for o in out.iter_mut() {
        *o *= s;
    }
}

/// Demo velocity and acceleration by finite differences: second-order central differences
/// inside, second-order one-sided differences at both ends. `y.len() >= MIN_SAMPLES`.
fn derivatives(y: &[f64], dt: f64) -> (Vec<f64>, Vec<f64>) {
    let t = y.len();
    let mut yd = vec![0.0; t];
    let mut ydd = vec![0.0; t];
    for k in 1..t - 1 {
        yd[k] = (y[k + 1] - y[k - 1]) / (2.0 * dt);
        ydd[k] = (y[k + 1] - 2.0 * y[k] + y[k - 1]) / (dt * dt);
    }
    yd[0] = (-3.0 * y[0] + 4.0 * y[1] - y[2]) / (2.0 * dt);
    yd[t - 1] = (3.0 * y[t - 1] - 4.0 * y[t - 2] + y[t - 3]) / (2.0 * dt);
    ydd[0] = (2.0 * y[0] - 5.0 * y[1] + 4.0 * y[2] - y[3]) / (dt * dt);
    ydd[t - 1] = (2.0 * y[t - 1] - 5.0 * y[t - 2] + 4.0 * y[t - 3] - y[t - 4]) / (dt * dt);
    (yd, ydd)
}

impl Dmp {
    /// Fits a DMP to one demonstration `demo` (n x T: rows = dimensions, columns = samples at
    /// times `k dt`, `k = 0..T`). The start is the first column, the goal the last, the
    /// duration `tau = (T - 1) dt`. Weights come from ridge-regularised least squares on the
    /// normalised basis (crate doc, "Fitting").
    ///
    /// Errors: [`Error::EmptyDemo`], [`Error::DemoTooShort`] (T < [`MIN_SAMPLES`]),
    /// [`Error::InvalidDt`], [`Error::NonFiniteDemo`], [`Error::FitFailed`].
    pub fn fit(demo: MatRef<'_, f64>, dt: f64, params: &ValidDmpParams) -> Result<Self> {
        let p = params.params().clone();
        let (n, t) = (demo.nrows(), demo.ncols());
        check_demo(demo, dt, MIN_SAMPLES)?;
        let tau = (t - 1) as f64 * dt;
        let nb = p.n_basis;
        let (centres, widths) = basis_layout(nb, p.alpha_x);

        // Design matrix Phi (T x nb) at the analytic phase x_k = exp(-alpha_x k / (T - 1)).
        let mut row = vec![0.0; nb];
        let mut phi = Mat::<f64>::zeros(t, nb);
        for k in 0..t {
            let x = (-p.alpha_x * k as f64 / (t - 1) as f64).exp();
            normalised_basis(x, &centres, &widths, &mut row);
            for (i, &v) in row.iter().enumerate() {
                phi[(k, i)] = v;
            }
        }

        let start: Vec<f64> = (0..n).map(|i| demo[(i, 0)]).collect();
        let goal: Vec<f64> = (0..n).map(|i| demo[(i, t - 1)]).collect();
        let mut start_velocity = vec![0.0; n];
        let mut scaled = vec![false; n];
        let mut rhs = Mat::<f64>::zeros(t, n);
        for d in 0..n {
            let y: Vec<f64> = (0..t).map(|k| demo[(d, k)]).collect();
            let (yd, ydd) = derivatives(&y, dt);
            start_velocity[d] = yd[0];
            let span = goal[d] - start[d];
            let excursion = y.iter().fold(0.0f64, |m, &v| m.max((v - start[d]).abs()));
            scaled[d] = p.scaling == ForcingScaling::GoalSpan
                && span.abs() > p.min_goal_span * excursion
                && span != 0.0;
            let s = if scaled[d] { span } else { 1.0 };
            for k in 0..t {
                let f =
                    tau * tau * ydd[k] - p.alpha_z * (p.beta_z * (goal[d] - y[k]) - tau * yd[k]);
                rhs[(k, d)] = f / s;
            }
        }

        let wt = match p.fit_method {
            FitMethod::LeastSquares => ridge_solve(phi.as_ref(), rhs.as_ref(), p.regularisation)?,
            FitMethod::Lwr => lwr(t, &centres, &widths, p.alpha_x, rhs.as_ref()),
        };
        let weights = wt.transpose().to_owned();
        for d in 0..n {
            if (0..nb).any(|i| !weights[(d, i)].is_finite()) {
                return Err(Error::FitFailed {
                    dim: d,
                    reason: "non-finite weights".into(),
                });
            }
        }
        Ok(Self {
            params: p,
            dt,
            tau,
            samples: t,
            start,
            goal,
            start_velocity,
            centres,
            widths,
            weights,
            scaled,
        })
    }

    /// Rolls the DMP out from `y0` towards `goal` for `steps` samples of the demo's period
    /// `dt`: an n x `steps` matrix whose column `j` is the state at time `j dt`, so **column 0
    /// is `y0` itself**. The start velocity is the demo's, scaled like the forcing term
    /// (crate doc, "Generalisation"). The phase keeps decaying after `tau`, so `steps` may
    /// exceed the demo length; the rollout then settles on `goal`.
    ///
    /// Panics if `y0` or `goal` does not have one entry per dimension; non-finite entries
    /// propagate into the output (no check).
    #[track_caller]
    pub fn rollout(&self, y0: &[f64], goal: &[f64], steps: usize) -> Mat<f64> {
        self.check_len("y0", y0);
        self.check_len("goal", goal);
        self.integrate(y0, goal, steps, true, ForcingAt::Stage)
    }

    /// Reconstruction for the evaluation protocol: starts at `y0` with the demo's goal and
    /// returns the n x `steps` states at the demo times `t_1, ..., t_steps` (`t_k = k dt`),
    /// **without** the start. With `steps = T - 1` this is the prediction of samples
    /// `2..=T` (1-based) of a T-sample demo from its first sample.
    ///
    /// Panics if `y0` does not have one entry per dimension.
    #[track_caller]
    pub fn reconstruct(&self, y0: &[f64], steps: usize) -> Mat<f64> {
        self.check_len("y0", y0);
        self.integrate(y0, &self.goal, steps, false, ForcingAt::Stage)
    }

    /// The n x n_basis weight matrix (row d = dimension d). For a dimension with
    /// [`Dmp::scaled_dims`] `true` the forcing term is `x (sum psi w / sum psi) (g - y0)`, so
    /// its weights are in units of the goal span; otherwise the scale is 1.
    pub fn weights(&self) -> MatRef<'_, f64> {
        self.weights.as_ref()
    }
    /// The demo's goal (its last sample).
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }
    /// The demo's start (its first sample).
    pub fn start(&self) -> &[f64] {
        &self.start
    }
    /// The demo's start velocity `yd_0` (second-order one-sided difference), per dimension.
    pub fn start_velocity(&self) -> &[f64] {
        &self.start_velocity
    }
    /// Per dimension: `true` if the forcing term is scaled by `g - y0`, `false` if the demo's
    /// span `|g - y0|` was too small (see [`DmpParams::min_goal_span`]) and the scale is 1.
    pub fn scaled_dims(&self) -> &[bool] {
        &self.scaled
    }
    /// Basis centres `c_i` (in phase `x`).
    pub fn centres(&self) -> &[f64] {
        &self.centres
    }
    /// Basis widths `h_i`.
    pub fn widths(&self) -> &[f64] {
        &self.widths
    }
    /// The sample period of the demo.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// The duration `tau = (T - 1) dt` (the DMP's time constant).
    pub fn tau(&self) -> f64 {
        self.tau
    }
    /// Number of demo samples T.
    pub fn samples(&self) -> usize {
        self.samples
    }
    /// Number of state dimensions n.
    pub fn dims(&self) -> usize {
        self.start.len()
    }
    /// The hyper-parameters the DMP was fitted with.
    pub fn params(&self) -> &DmpParams {
        &self.params
    }

    /// The forcing term of dimension `d` at phase `x` for a rollout from `y0` to `goal`.
    #[track_caller]
    pub fn forcing(&self, x: f64, d: usize, y0: &[f64], goal: &[f64]) -> f64 {
        self.check_len("y0", y0);
        self.check_len("goal", goal);
        assert!(
            d < self.dims(),
            "dimension {d} out of range 0..{}",
            self.dims()
        );
        let mut b = vec![0.0; self.params.n_basis];
        normalised_basis(x, &self.centres, &self.widths, &mut b);
        let s = if self.scaled[d] { goal[d] - y0[d] } else { 1.0 };
        s * b
            .iter()
            .enumerate()
            .map(|(i, v)| v * self.weights[(d, i)])
            .sum::<f64>()
    }

    #[track_caller]
    fn check_len(&self, what: &str, v: &[f64]) {
        assert!(
            v.len() == self.dims(),
            "`{what}` has {} entries, the DMP has {} dimensions",
            v.len(),
            self.dims()
        );
    }

    /// Changes the substeps (tests of the integrator).
    #[cfg(test)]
    pub(crate) fn with_substeps(&self, substeps: usize) -> Self {
        let mut d = self.clone();
        d.params.substeps = substeps;
        d
    }

    /// RK4 on the full state (x, y, z) with `substeps` steps per `dt`.
    fn integrate(
        &self,
        y0: &[f64],
        goal: &[f64],
        steps: usize,
        include_start: bool,
        at: ForcingAt,
    ) -> Mat<f64> {
        let n = self.dims();
        let mut run = self.run_at(y0, goal, self.dt, at);
        let mut out = Mat::<f64>::zeros(n, steps);
        let mut col = 0;
        if include_start && steps > 0 {
            for d in 0..n {
                out[(d, 0)] = run.position()[d];
            }
            col = 1;
        }
        while col < steps {
            run.step();
            for d in 0..n {
                out[(d, col)] = run.position()[d];
            }
            col += 1;
        }
        out
    }

    /// A closed-loop run of the DMP from rest-consistent initial conditions at `y0` towards
    /// `goal`, advancing `dt_out` seconds per [`DmpRun::step`] (any output period: the DMP is a
    /// continuous-time system, integrated by RK4 with `substeps` steps per `dt_out`). Its
    /// position can be overwritten between steps ([`DmpRun::set_position`], a push); the
    /// canonical phase and the velocity carry on. `run(y0, goal, dt)` stepped `steps - 1` times
    /// gives exactly [`Dmp::rollout`].
    ///
    /// # Panics
    /// If `y0` or `goal` does not have one entry per dimension, or `dt_out` is not finite and
    /// positive (caller bugs).
    #[track_caller]
    pub fn run(&self, y0: &[f64], goal: &[f64], dt_out: f64) -> DmpRun<'_> {
        self.check_len("y0", y0);
        self.check_len("goal", goal);
        assert!(
            dt_out.is_finite() && dt_out > 0.0,
            "Dmp::run: dt_out = {dt_out} must be finite and > 0"
        );
        self.run_at(y0, goal, dt_out, ForcingAt::Stage)
    }

    fn run_at(&self, y0: &[f64], goal: &[f64], dt_out: f64, at: ForcingAt) -> DmpRun<'_> {
        let n = self.dims();
        let tau = self.tau;
        // Per-dimension forcing scale and start state z0 = tau * yd_0 (scaled like f).
        let scale: Vec<f64> = (0..n)
            .map(|d| if self.scaled[d] { goal[d] - y0[d] } else { 1.0 })
            .collect();
        let z: Vec<f64> = (0..n)
            .map(|d| {
                let r = if self.scaled[d] {
                    (goal[d] - y0[d]) / (self.goal[d] - self.start[d])
                } else {
                    1.0
                };
                tau * self.start_velocity[d] * r
            })
            .collect();
        DmpRun {
            dmp: self,
            goal: goal.to_vec(),
            scale,
            x: 1.0,
            y: y0.to_vec(),
            z,
            h: dt_out / self.params.substeps as f64,
            basis: vec![0.0; self.params.n_basis],
            scratch: Rk4Scratch::new(n),
            at,
            #[cfg(test)]
            sample: 0,
        }
    }

    /// [`Dmp::reconstruct`] with the one-step-ahead forcing trap (tests only).
    #[cfg(test)]
    pub(crate) fn reconstruct_one_step_ahead(&self, y0: &[f64], steps: usize) -> Mat<f64> {
        self.integrate(y0, &self.goal, steps, false, ForcingAt::NextSample)
    }
}

/// A DMP run in closed loop ([`Dmp::run`]): the state `(x, y, z)` advanced one output period
/// per [`DmpRun::step`].
pub struct DmpRun<'a> {
    dmp: &'a Dmp,
    goal: Vec<f64>,
    scale: Vec<f64>,
    x: f64,
    y: Vec<f64>,
    z: Vec<f64>,
    h: f64,
    basis: Vec<f64>,
    scratch: Rk4Scratch,
    at: ForcingAt,
    #[cfg(test)]
    sample: usize,
}

impl DmpRun<'_> {
    /// The current position `y`.
    #[must_use]
    pub fn position(&self) -> &[f64] {
        &self.y
    }

    /// The canonical phase `x` (1 at the start, decaying to 0).
    #[must_use]
    pub fn phase(&self) -> f64 {
        self.x
    }

    /// Overwrites the position (a push or a measured state); phase and velocity carry on.
    ///
    /// # Panics
    /// If `y` does not have one entry per dimension (caller bug).
    #[track_caller]
    pub fn set_position(&mut self, y: &[f64]) {
        self.dmp.check_len("y", y);
        self.y.copy_from_slice(y);
    }

    /// Advances one output period and returns the new position.
    pub fn step(&mut self) -> &[f64] {
        let d = self.dmp;
        let p = &d.params;
        let n = d.dims();
        let tau = d.tau;
        let sys = Transformation {
            alpha_z: p.alpha_z,
            beta_z: p.beta_z,
            tau,
            goal: &self.goal,
        };
        let (scale, basis) = (&self.scale, &mut self.basis);
        let forcing = |xs: f64, basis: &mut [f64], f: &mut [f64]| {
            normalised_basis(xs, &d.centres, &d.widths, basis);
            for dim in 0..n {
                let mut acc = 0.0;
                for (i, b) in basis.iter().enumerate() {
                    acc += b * d.weights[(dim, i)];
                }
                f[dim] = scale[dim] * acc;
            }
        };
        #[cfg(test)]
        let x_next = {
            self.sample += 1;
            (-p.alpha_x * self.sample as f64 * d.dt / tau).exp()
        };
        let h = self.h;
        let at = self.at;
        for _ in 0..p.substeps {
            // The canonical system rides along: its stage `s` is at `xs`, and the forcing
            // term of that stage at the phase `xs`.
            let x = self.x;
            let mut kx = [0.0; 4];
            rk4_step(
                &sys,
                h,
                &mut self.y,
                &mut self.z,
                &mut self.scratch,
                |stage, f| {
                    let xs = if stage == 0 {
                        x
                    } else {
                        x + RK4_NODES[stage] * h * kx[stage - 1]
                    };
                    let x_forcing = match at {
                        ForcingAt::Stage => xs,
                        #[cfg(test)]
                        ForcingAt::NextSample => x_next,
                    };
                    forcing(x_forcing, basis, f);
                    kx[stage] = -p.alpha_x * xs / tau;
                },
            );
            self.x += h / 6.0 * (kx[0] + 2.0 * kx[1] + 2.0 * kx[2] + kx[3]);
        }
        &self.y
    }
}

/// Locally weighted regression (Ijspeert et al. 2013, eq. 2.14) with `s_k = x_k`, on the
/// unnormalised `psi_i`: returns the nb x n weights.
fn lwr(t: usize, centres: &[f64], widths: &[f64], alpha_x: f64, b: MatRef<'_, f64>) -> Mat<f64> {
    let nb = centres.len();
    let mut w = Mat::<f64>::zeros(nb, b.ncols());
    for i in 0..nb {
        for d in 0..b.ncols() {
            let (mut num, mut den) = (0.0, 0.0);
            for k in 0..t {
                let x = (-alpha_x * k as f64 / (t - 1) as f64).exp();
                let psi = (-widths[i] * (x - centres[i]) * (x - centres[i])).exp();
                num += x * psi * b[(k, d)];
                den += x * x * psi;
            }
            w[(i, d)] = if den > 0.0 { num / den } else { 0.0 };
        }
    }
    w
}

/// The checks of a demonstration, in this order: at least one dimension
/// ([`Error::EmptyDemo`]), at least `min_samples` samples ([`Error::DemoTooShort`]), a finite
/// `dt > 0` ([`Error::InvalidDt`]), finite values ([`Error::NonFiniteDemo`], the first in
/// column-major order).
pub(crate) fn check_demo(demo: MatRef<'_, f64>, dt: f64, min_samples: usize) -> Result<()> {
    let (n, t) = (demo.nrows(), demo.ncols());
    if n == 0 {
        return Err(Error::EmptyDemo);
    }
    if t < min_samples {
        return Err(Error::DemoTooShort {
            samples: t,
            min: min_samples,
        });
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::InvalidDt(dt));
    }
    for j in 0..t {
        for i in 0..n {
            let v = demo[(i, j)];
            if !v.is_finite() {
                return Err(Error::NonFiniteDemo {
                    row: i,
                    col: j,
                    value: v,
                });
            }
        }
    }
    Ok(())
}

/// Ridge least squares `argmin_W ||Phi W - B||^2 + lambda ||W||^2` with
/// `lambda = r sigma_max(Phi)^2`, through the thin SVD `Phi = U S V^T`:
/// `W = V diag(s / (s^2 + lambda)) U^T B`. For `r = 0` this is the minimum-norm solution,
/// singular values `s <= eps max(T, nb) s_max` dropped (faer's pseudo-inverse rule).
pub(crate) fn ridge_solve(phi: MatRef<'_, f64>, b: MatRef<'_, f64>, r: f64) -> Result<Mat<f64>> {
    let svd = phi.thin_svd().map_err(|e| Error::FitFailed {
        dim: 0,
        reason: format!("SVD of the basis matrix failed: {e:?}"),
    })?;
    let s = svd.S().column_vector();
    let k = s.nrows();
    let smax = (0..k).fold(0.0f64, |m, i| m.max(s[i]));
    let lambda = r * smax * smax;
    let cut = f64::EPSILON * phi.nrows().max(phi.ncols()) as f64 * smax;
    let utb = svd.U().transpose() * b;
    let mut scaled = utb;
    for i in 0..k {
        let si = s[i];
        let c = if lambda > 0.0 {
            si / (si * si + lambda)
        } else if si > cut {
            1.0 / si
        } else {
            0.0
        };
        for j in 0..scaled.ncols() {
            scaled[(i, j)] *= c;
        }
    }
    Ok(svd.V() * scaled)
}
