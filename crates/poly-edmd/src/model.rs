//! Hyper-parameters, fitting and reconstruction of polynomial eDMD.

use faer::{Mat, MatRef};
use koopman_linalg::{DmdFit, FilterPolicy, Truncation};

use crate::dictionary::MonomialDictionary;
use crate::error::{Error, Result};
use crate::kernels::{row_padding, rows_times_kt, SqErrors};

/// Unchecked hyper-parameters of polynomial eDMD (linfa style: build, then [`check`](Self::check)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolyEdmdParams {
    /// Total polynomial degree `p >= 1` of the monomial dictionary (the paper's `n = 3, 4`).
    pub degree: usize,
    /// Truncation of the pseudo-inverse in `K = Y2 pinv(Y1)`.
    pub truncation: Truncation,
    /// Largest `cond_r = s_1 / s_r` (kept singular values of `Y1`) for which [`PolyEdmd::fit`]
    /// keeps the QR-based fit; above it the reference thin SVD of `Y1` is used. Default
    /// [`QR_FIT_MAX_COND`] (why: see there). At least 1, not NaN (`f64::INFINITY`: the QR route
    /// whenever the kept rank's smallest singular value is nonzero).
    pub qr_fit_max_cond: f64,
}

impl PolyEdmdParams {
    /// Parameters with the given degree, [`Truncation::default_rel`] and
    /// `qr_fit_max_cond = `[`QR_FIT_MAX_COND`].
    #[must_use]
    pub fn new(degree: usize) -> Self {
        Self {
            degree,
            truncation: Truncation::default_rel(),
            qr_fit_max_cond: QR_FIT_MAX_COND,
        }
    }

    /// Sets the largest condition number of the QR-based fit ([`Self::qr_fit_max_cond`]).
    #[must_use]
    pub fn qr_fit_max_cond(mut self, max_cond: f64) -> Self {
        self.qr_fit_max_cond = max_cond;
        self
    }

    /// Sets the pseudo-inverse truncation.
    #[must_use]
    pub fn truncation(mut self, truncation: Truncation) -> Self {
        self.truncation = truncation;
        self
    }

    /// Validates the parameters.
    ///
    /// # Errors
    /// [`Error::DegreeTooSmall`] for degree 0, [`Error::InvalidTruncation`] for a negative,
    /// non-finite or `>= 1` relative tolerance, a negative or non-finite absolute tolerance, or rank 0;
    /// [`Error::InvalidQrFitMaxCond`] for a `qr_fit_max_cond` below 1 or NaN.
    pub fn check(self) -> Result<PolyEdmd> {
        if self.degree == 0 {
            return Err(Error::DegreeTooSmall(self.degree));
        }
        check_truncation(self.truncation)?;
        if self.qr_fit_max_cond.is_nan() || self.qr_fit_max_cond < 1.0 {
            return Err(Error::InvalidQrFitMaxCond(self.qr_fit_max_cond));
        }
        Ok(PolyEdmd { params: self })
    }
}

/// Validates a [`Truncation`] (shared with crates that embed one in their own parameters):
/// [`Truncation::check`], the one check of koopman-linalg, with its error mapped.
///
/// # Errors
/// [`Error::InvalidTruncation`] with the offending value.
pub fn check_truncation(t: Truncation) -> Result<()> {
    t.check().map(|_| ()).map_err(|_| {
        Error::InvalidTruncation(format!(
            "{t:?} (need 0 <= rel < 1, abs >= 0 finite, rank >= 1)"
        ))
    })
}

/// Checked polynomial eDMD parameters; [`fit`](Self::fit) a trajectory to get a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolyEdmd {
    params: PolyEdmdParams,
}

impl PolyEdmd {
    /// The validated parameters.
    #[must_use]
    pub fn params(&self) -> PolyEdmdParams {
        self.params
    }

    /// Fits `K = Y2 pinv(Y1)` on the lifted snapshots of one trajectory `x` (`n x T`, `T >= 2`):
    /// `Y1 = g(x_1 .. x_{T-1})`, `Y2 = g(x_2 .. x_T)`.
    ///
    /// # Errors
    /// [`Error::TooFewSamples`], [`Error::NonFinite`], dictionary errors, and linear-algebra errors.
    pub fn fit(&self, x: MatRef<'_, f64>) -> Result<PolyEdmdModel> {
        if x.ncols() < 2 {
            return Err(Error::TooFewSamples(x.ncols()));
        }
        if !is_finite(x) {
            return Err(Error::NonFinite { what: "trajectory" });
        }
        let dictionary = MonomialDictionary::new(x.nrows(), self.params.degree)?;
        let y = dictionary.lift(x)?;
        // Fast route: Householder QR of the lifted snapshots, then a k x k SVD (the same K as the
        // reference SVD of Y1 up to rounding, about 2x cheaper for k x (T-1) snapshots). Their
        // difference is ~ eps * cond_r (times the rollout's amplification), so for an
        // ill-conditioned fit the reference route is taken (`qr_fit_max_cond`, default
        // `QR_FIT_MAX_COND`).
        let qr = koopman_linalg::fit_dmd_qr_shifted(y.as_ref(), self.params.truncation)?;
        let s = &qr.singular_values;
        let fit = if s[0] <= self.params.qr_fit_max_cond * s[qr.rank - 1] {
            qr
        } else {
            koopman_linalg::fit_dmd_shifted(y.as_ref(), self.params.truncation)?
        };
        Ok(PolyEdmdModel { dictionary, fit })
    }
}

impl PolyEdmd {
    /// The noise-augmented fit: `K` is the least-squares fit over the lifted snapshot pairs of
    /// `x` (`n x T`) and of its perturbed copies `copies` (`n x (c T)`, copy `i` in columns
    /// `i T .. (i + 1) T`, each copy's pairs weighted by `weight`), stacked as extra columns:
    /// `koopman_linalg::fit_dmd_augmented` (Gram matrices accumulated copy by copy when
    /// certified by the default `koopman_linalg::GramRoute`, else the truncated SVD of the stack). The copies are drawn by the caller
    /// (`metrics::NoisyFit`, the same owner as aDMD's noisy-codes fit). With no copies this is
    /// the stack route of the plain fit (the reference SVD, not [`PolyEdmd::fit`]'s QR route).
    ///
    /// # Errors
    /// As [`PolyEdmd::fit`]; [`Error::NonFinite`] for non-finite copies; shape errors from
    /// koopman-linalg (copies with other rows, or a column count not a multiple of `T`).
    pub fn fit_augmented(
        &self,
        x: MatRef<'_, f64>,
        copies: MatRef<'_, f64>,
        weight: f64,
    ) -> Result<PolyEdmdModel> {
        if x.ncols() < 2 {
            return Err(Error::TooFewSamples(x.ncols()));
        }
        if !is_finite(x) {
            return Err(Error::NonFinite { what: "trajectory" });
        }
        if !is_finite(copies) {
            return Err(Error::NonFinite {
                what: "noisy copies",
            });
        }
        let dictionary = MonomialDictionary::new(x.nrows(), self.params.degree)?;
        let y = dictionary.lift(x)?;
        let yc = if copies.ncols() == 0 {
            Mat::zeros(y.nrows(), 0)
        } else {
            dictionary.lift(copies)?
        };
        let fit = koopman_linalg::fit_dmd_augmented(
            y.as_ref(),
            yc.as_ref(),
            weight,
            self.params.truncation,
            koopman_linalg::FitRoute::Gram,
            koopman_linalg::GramRoute::default(),
        )?
        .fit;
        Ok(PolyEdmdModel { dictionary, fit })
    }
}

/// The default of [`PolyEdmdParams::qr_fit_max_cond`]: the largest `cond_r = s_1 / s_r` (kept
/// singular values of `Y1`) for which [`PolyEdmd::fit`] keeps the QR-based fit (`koopman_linalg::fit_dmd_qr`); above it the reference thin SVD of `Y1`
/// (`koopman_linalg::fit_dmd`) is used. Both are backward stable and differ by
/// `~ eps * cond_r` relative in `K`, which a 99-step rollout amplifies: on the LASA letters
/// (T = 100) the per-letter errors of the two routes differed by <= 3e-9 relative up to
/// `cond_r ~ 5e5`, but by 1.7e-3 for the degree-4 fit of the straight `Line` (`cond_r ~ 5e8`,
/// nearly collinear monomials), where the value depends on the algorithm at that level. With
/// this threshold such fits keep the reference algorithm, so published tables do not depend on
/// the optimisation.
pub const QR_FIT_MAX_COND: f64 = 1e6;

fn is_finite(x: MatRef<'_, f64>) -> bool {
    (0..x.ncols()).all(|j| (0..x.nrows()).all(|i| x[(i, j)].is_finite()))
}

/// A fitted polynomial eDMD model: dictionary `g` and Koopman matrix `K` (`k x k`).
#[derive(Debug, Clone)]
pub struct PolyEdmdModel {
    /// The monomial dictionary `g`.
    pub dictionary: MonomialDictionary,
    /// The DMD fit in lifted space (`K`, kept rank, singular values of `Y1`).
    pub fit: DmdFit,
}

/// A reconstruction `K^m g(x_1)`, `m = 1..=steps`, in lifted and measurement space.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// `k x steps`: column `m-1` is `K^m g(x_1)` (possibly mode-filtered).
    pub lifted: Mat<f64>,
    /// `n x steps`: `h` of each lifted column (rows `1..=n`).
    pub measurement: Mat<f64>,
    /// Number of eigenvalues removed or stabilised by the filter policy (0 for `FilterPolicy::None`).
    pub n_filtered: usize,
}

impl PolyEdmdModel {
    /// The Koopman matrix `K`.
    #[must_use]
    pub fn k(&self) -> MatRef<'_, f64> {
        self.fit.k.as_ref()
    }

    /// Reconstructs from the initial state `x1`: `K^m g(x1)` for `m = 1..=steps`, mapped back through
    /// the linear monomials. `FilterPolicy::None` uses repeated products; the other policies use
    /// `koopman_linalg::filtered_rollout` (eigen-decomposition of `K`).
    ///
    /// Non-finite values in the rollout are *not* an error here: callers classify them (see the
    /// `metrics` crate).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`], [`Error::NonFinite`] for a non-finite `x1`, and filter errors.
    pub fn reconstruct(
        &self,
        x1: &[f64],
        steps: usize,
        policy: FilterPolicy,
    ) -> Result<Reconstruction> {
        if x1.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "initial condition",
            });
        }
        let z0 = self.dictionary.lift_point(x1)?;
        let (lifted, n_filtered) = match policy {
            FilterPolicy::None => (koopman_linalg::rollout(self.k(), &z0, steps), 0),
            p => {
                let r = koopman_linalg::filtered_rollout(self.k(), &z0, steps, p)?;
                (r.trajectory, r.n_filtered)
            }
        };
        let measurement = self.dictionary.project(lifted.as_ref());
        Ok(Reconstruction {
            lifted,
            measurement,
            n_filtered,
        })
    }

    /// The model with `K` replaced by the filtered operator `K_f = Re(V diag(mu) V^{-1})`
    /// (`koopman_linalg::filtered_operator`), so that unfiltered rollouts of the returned model
    /// equal filtered rollouts of this one; also returns the number of filtered eigenvalues.
    /// `FilterPolicy::None` returns a copy and 0.
    ///
    /// # Errors
    /// Eigen-decomposition and filter errors.
    pub fn with_filter(&self, policy: FilterPolicy) -> Result<(PolyEdmdModel, usize)> {
        if policy == FilterPolicy::None {
            return Ok((self.clone(), 0));
        }
        let (k, n_filtered) = koopman_linalg::filtered_operator(self.k(), policy)?;
        let mut out = self.clone();
        out.fit.k = k;
        Ok((out, n_filtered))
    }

    /// Batched unfiltered rollout of many initial states at once, stored with one initial
    /// condition per *row*: `Z_0 = g(X0)^T` (`B x k` for the `n x B` matrix `X0`),
    /// `Z_m = Z_{m-1} K^T`, calling `visit(m, Z_m)` for `m = 1..=steps` without storing the whole
    /// rollout. Row `b` of `Z_m` is `(K^m g(x0_b))^T`. One `B x k` by `k x k` product per step
    /// (register-blocked, fused multiply-adds, sequential, see `kernels::rows_times_kt`: callers parallelise
    /// across trajectories). The rows of `Z_m` passed to `visit` are contiguous per column.
    ///
    /// Equivalent to [`reconstruct`](Self::reconstruct) with `FilterPolicy::None` for each column.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if `x0.nrows() != n`.
    pub fn rollout_batch(
        &self,
        x0: MatRef<'_, f64>,
        steps: usize,
        mut visit: impl FnMut(usize, MatRef<'_, f64>),
    ) -> Result<()> {
        let lifted = self.dictionary.lift(x0)?;
        self.rollout_core(lifted.as_ref(), steps, None, |m, z, _, _| visit(m, z));
        Ok(())
    }

    /// [`rollout_batch`](Self::rollout_batch) with the squared errors of every step against a
    /// lifted truth computed inside the product kernel, while each output tile is still in
    /// registers: `truth` is `k x steps` (column `m-1` = the true lifted state at step `m`, e.g.
    /// `g(x_{m+1})`), and `visit(m, Z_m, sq_lifted, sq_linear)` receives, for every row `b`,
    /// `sq_lifted[b] = sum_j (Z_m[b, j] - truth[j, m-1])^2` over all `k` monomials and
    /// `sq_linear[b]` the same sum over the linear rows `1..=n` only (the paper's `E_pred`), both
    /// summed in ascending `j` from `0.0` with one rounded multiply and one rounded add per term,
    /// i.e. exactly the operations of `metrics::BatchErrorAccumulator::push` (so
    /// `push_squared(Z_m, sq_lifted)` is bit-identical to `push(Z_m, truth_m)`).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if `x0.nrows() != n` or `truth.nrows() != k`.
    pub fn rollout_batch_errors(
        &self,
        x0: MatRef<'_, f64>,
        truth: MatRef<'_, f64>,
        visit: impl FnMut(usize, MatRef<'_, f64>, &[f64], &[f64]),
    ) -> Result<()> {
        if truth.nrows() != self.dictionary.len() {
            return Err(Error::DimensionMismatch {
                expected: self.dictionary.len(),
                got: truth.nrows(),
            });
        }
        let lifted = self.dictionary.lift(x0)?;
        self.rollout_core(lifted.as_ref(), truth.ncols(), Some(truth), visit);
        Ok(())
    }

    /// [`rollout_batch_errors`](Self::rollout_batch_errors) from initial states that are already
    /// in the lifted space: column `b` of `z0` (`k x B`) is the lifted state `z_b`, any vector of
    /// monomial space (not necessarily `g` of a point, e.g. a mean or a difference of lifted
    /// states), and row `b` of `Z_m` is `(K^m z_b)^T`. Same kernel, same operations per row: a
    /// column `g(x0_b)` gives bit-identical rows and squared errors to `rollout_batch_errors`
    /// from `x0_b`, whatever the other columns.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if `z0.nrows() != k` or `truth.nrows() != k`.
    pub fn rollout_lifted_batch_errors(
        &self,
        z0: MatRef<'_, f64>,
        truth: MatRef<'_, f64>,
        visit: impl FnMut(usize, MatRef<'_, f64>, &[f64], &[f64]),
    ) -> Result<()> {
        let k = self.dictionary.len();
        for got in [z0.nrows(), truth.nrows()] {
            if got != k {
                return Err(Error::DimensionMismatch { expected: k, got });
            }
        }
        self.rollout_core(z0, truth.ncols(), Some(truth), visit);
        Ok(())
    }

    /// The rollout of the lifted initial states `lifted` (`k x B`, one per column).
    fn rollout_core(
        &self,
        lifted: MatRef<'_, f64>,
        steps: usize,
        truth: Option<MatRef<'_, f64>>,
        mut visit: impl FnMut(usize, MatRef<'_, f64>, &[f64], &[f64]),
    ) {
        let (kk, batch) = (lifted.nrows(), lifted.ncols());
        // Column-major `ld x k` buffers, the batch padded with zero rows to a multiple of the
        // kernel's row block (zero rows stay zero and are never shown to `visit`).
        let pad = row_padding();
        let ld = batch.div_ceil(pad) * pad;
        let mut z = vec![0.0; ld * kk];
        for j in 0..kk {
            for b in 0..batch {
                z[j * ld + b] = lifted[(j, b)];
            }
        }
        let mut next = vec![0.0; ld * kk];
        // kt[j * k + i] = K[i, j]: the kernel reads K^T row by row.
        let k = self.k();
        let kt: Vec<f64> = (0..kk)
            .flat_map(|j| (0..kk).map(move |i| k[(i, j)]))
            .collect();
        let (mut sq_all, mut sq_lin) = match truth {
            Some(_) => (vec![0.0; ld], vec![0.0; ld]),
            None => (Vec::new(), Vec::new()),
        };
        let mut g = vec![0.0; kk];
        let lr = self.dictionary.linear_rows();
        for m in 1..=steps {
            match truth {
                Some(t) => {
                    for (j, gj) in g.iter_mut().enumerate() {
                        *gj = t[(j, m - 1)];
                    }
                    sq_all.fill(0.0);
                    sq_lin.fill(0.0);
                    let mut sq = SqErrors {
                        truth: &g,
                        all: &mut sq_all,
                        linear: &mut sq_lin,
                        linear_rows: (lr.start, lr.end),
                    };
                    rows_times_kt(&mut next, &z, &kt, ld, kk, Some(&mut sq));
                }
                None => rows_times_kt(&mut next, &z, &kt, ld, kk, None),
            }
            std::mem::swap(&mut z, &mut next);
            let (sa, sl) = if truth.is_some() {
                (&sq_all[..batch], &sq_lin[..batch])
            } else {
                (&[][..], &[][..])
            };
            visit(
                m,
                MatRef::from_column_major_slice_with_stride(&z, batch, kk, ld),
                sa,
                sl,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spiral(t: usize) -> Mat<f64> {
        // A decaying rotation: exactly linear, so DMD recovers it.
        Mat::from_fn(2, t, |i, j| {
            let r = 0.98f64.powi(j as i32);
            let a = 0.2 * j as f64;
            if i == 0 {
                r * a.cos()
            } else {
                r * a.sin()
            }
        })
    }

    #[test]
    fn degree_one_equals_dmd_on_one_and_x() {
        let x = spiral(60);
        let model = PolyEdmdParams::new(1)
            .check()
            .unwrap()
            .fit(x.as_ref())
            .unwrap();
        // Plain DMD on the augmented state [1; x].
        let aug = Mat::from_fn(
            3,
            x.ncols(),
            |i, j| if i == 0 { 1.0 } else { x[(i - 1, j)] },
        );
        let dmd = koopman_linalg::fit_dmd_shifted(aug.as_ref(), Truncation::default_rel()).unwrap();
        let diff = (&model.fit.k - &dmd.k).norm_max();
        assert!(diff <= 1e-12, "K differs by {diff}");
        let x1: Vec<f64> = (0..2).map(|i| x[(i, 0)]).collect();
        let r = model.reconstruct(&x1, 59, FilterPolicy::None).unwrap();
        let want = koopman_linalg::rollout(dmd.k.as_ref(), &[1.0, x1[0], x1[1]], 59);
        assert!((&r.lifted - &want).norm_max() <= 1e-10);
        // The spiral is linear, so the reconstruction matches the data.
        let err = (&r.measurement - x.subcols(1, 59).to_owned()).norm_max();
        assert!(err <= 1e-8, "reconstruction error {err}");
    }

    #[test]
    fn batch_rollout_matches_single() {
        // Degree 3 (k = 10) and 4 (k = 15): both column-block remainders; 3 and 37 initial
        // conditions: a partial and several full row blocks.
        let x = spiral(40);
        for (degree, count) in [(3, 3), (4, 37)] {
            let model = PolyEdmdParams::new(degree)
                .check()
                .unwrap()
                .fit(x.as_ref())
                .unwrap();
            let k = model.dictionary.len();
            let x0 = Mat::from_fn(2, count, |i, j| x[(i, 0)] + 0.01 * (i + 2 * j) as f64);
            let mut got = vec![Mat::<f64>::zeros(k, 39); count];
            model
                .rollout_batch(x0.as_ref(), 39, |m, z| {
                    assert_eq!((z.nrows(), z.ncols()), (count, k));
                    for (b, g) in got.iter_mut().enumerate() {
                        for j in 0..k {
                            g[(j, m - 1)] = z[(b, j)];
                        }
                    }
                })
                .unwrap();
            for (b, g) in got.iter().enumerate() {
                let r = model
                    .reconstruct(&[x0[(0, b)], x0[(1, b)]], 39, FilterPolicy::None)
                    .unwrap();
                let scale = r.lifted.norm_max().max(1.0);
                let diff = (g - &r.lifted).norm_max();
                assert!(diff <= 1e-12 * scale, "degree {degree}, ic {b}: {diff}");
            }
        }
    }

    /// The errors of a batch computed by `metrics::BatchErrorAccumulator::push` from the rows.
    fn reference_sq(z: MatRef<'_, f64>, truth: &[f64], cols: std::ops::Range<usize>) -> Vec<f64> {
        (0..z.nrows())
            .map(|b| {
                let mut a = 0.0;
                for j in cols.clone() {
                    let d = z[(b, j)] - truth[j];
                    a += d * d;
                }
                a
            })
            .collect()
    }

    #[test]
    fn fused_squared_errors_are_bit_identical() {
        // Degree 3 (k = 10) and 4 (k = 15); batches 1, 5, 16, 37, 101 (one vector, partial and
        // several chunks of the AVX-512 kernel, several row blocks of the portable one).
        let x = spiral(30);
        for degree in [3, 4] {
            let model = PolyEdmdParams::new(degree)
                .check()
                .unwrap()
                .fit(x.as_ref())
                .unwrap();
            let k = model.dictionary.len();
            let truth = model.dictionary.lift(x.subcols(1, 29)).unwrap();
            for count in [1, 5, 16, 37, 101] {
                let x0 = Mat::from_fn(2, count, |i, j| x[(i, 0)] + 0.003 * (i + 3 * j) as f64);
                let mut plain = Vec::new();
                model
                    .rollout_batch(x0.as_ref(), 29, |_, z| plain.push(z.to_owned()))
                    .unwrap();
                let mut steps = 0;
                model
                    .rollout_batch_errors(x0.as_ref(), truth.as_ref(), |m, z, sa, sl| {
                        steps += 1;
                        assert_eq!(z, plain[m - 1].as_ref(), "same rollout");
                        let g: Vec<f64> = (0..k).map(|j| truth[(j, m - 1)]).collect();
                        assert_eq!(sa, reference_sq(z, &g, 0..k).as_slice());
                        assert_eq!(sl, reference_sq(z, &g, 1..3).as_slice());
                    })
                    .unwrap();
                assert_eq!(steps, 29);
            }
            assert!(model
                .rollout_batch_errors(
                    x.as_ref(),
                    Mat::<f64>::zeros(k + 1, 3).as_ref(),
                    |_, _, _, _| {}
                )
                .is_err());
        }
    }

    #[test]
    fn lifted_rollout_matches_the_point_rollout() {
        // Columns g(x0_b) followed by arbitrary lifted vectors (a mean and a difference of lifted
        // states): the first rows are bit-identical to the rollout from the points, the others
        // follow K^m z by linearity (to rounding).
        let x = spiral(30);
        for degree in [3, 4] {
            let model = PolyEdmdParams::new(degree)
                .check()
                .unwrap()
                .fit(x.as_ref())
                .unwrap();
            let k = model.dictionary.len();
            let truth = model.dictionary.lift(x.subcols(1, 29)).unwrap();
            let x0 = Mat::from_fn(2, 5, |i, j| x[(i, 0)] + 0.01 * (i + 2 * j) as f64);
            let g = model.dictionary.lift(x0.as_ref()).unwrap();
            let z0 = Mat::from_fn(k, 7, |i, b| match b {
                0..5 => g[(i, b)],
                5 => (0..5).map(|c| g[(i, c)]).sum::<f64>() / 5.0,
                _ => g[(i, 1)] - g[(i, 0)],
            });
            let mut want = Vec::new();
            model
                .rollout_batch_errors(x0.as_ref(), truth.as_ref(), |_, z, sa, sl| {
                    want.push((z.to_owned(), sa.to_vec(), sl.to_vec()));
                })
                .unwrap();
            let mut steps = 0;
            model
                .rollout_lifted_batch_errors(z0.as_ref(), truth.as_ref(), |m, z, sa, sl| {
                    steps += 1;
                    let (wz, wa, wl) = &want[m - 1];
                    assert_eq!(z.subrows(0, 5), wz.as_ref());
                    assert_eq!((&sa[..5], &sl[..5]), (&wa[..], &wl[..]));
                    let scale = z.norm_max().max(1.0);
                    for j in 0..k {
                        let mean = (0..5).map(|b| z[(b, j)]).sum::<f64>() / 5.0;
                        assert!((z[(5, j)] - mean).abs() <= 1e-12 * scale);
                        let diff = z[(1, j)] - z[(0, j)];
                        assert!((z[(6, j)] - diff).abs() <= 1e-12 * scale);
                    }
                })
                .unwrap();
            assert_eq!(steps, 29);
            let bad = Mat::<f64>::zeros(k + 1, 2);
            assert!(model
                .rollout_lifted_batch_errors(bad.as_ref(), truth.as_ref(), |_, _, _, _| {})
                .is_err());
        }
    }

    #[test]
    fn params_are_checked() {
        assert!(matches!(
            PolyEdmdParams::new(0).check(),
            Err(Error::DegreeTooSmall(0))
        ));
        for t in [
            Truncation::RelTol(-1.0),
            Truncation::RelTol(1.0),
            Truncation::RelTol(f64::NAN),
            Truncation::AbsTol(-1e-3),
            Truncation::Rank(0),
        ] {
            assert!(
                PolyEdmdParams::new(2).truncation(t).check().is_err(),
                "{t:?}"
            );
        }
        let p = PolyEdmdParams::new(2).check().unwrap();
        assert!(matches!(
            p.fit(Mat::<f64>::zeros(2, 1).as_ref()),
            Err(Error::TooFewSamples(1))
        ));
        let mut bad = spiral(5);
        bad[(1, 3)] = f64::NAN;
        assert!(matches!(p.fit(bad.as_ref()), Err(Error::NonFinite { .. })));
        for c in [0.5, f64::NAN, -1.0] {
            assert!(matches!(
                PolyEdmdParams::new(2).qr_fit_max_cond(c).check(),
                Err(Error::InvalidQrFitMaxCond(_))
            ));
        }
        assert_eq!(PolyEdmdParams::new(2).qr_fit_max_cond, QR_FIT_MAX_COND);
    }

    #[test]
    fn qr_fit_max_cond_chooses_the_route() {
        // The default takes the QR route on a well-conditioned fit; `1.0` forces the reference SVD
        // of Y1 (the same K up to rounding); the QR route's K is the one of `fit_dmd_qr`.
        let x = spiral(60);
        let lifted = MonomialDictionary::new(2, 3)
            .unwrap()
            .lift(x.as_ref())
            .unwrap();
        let t = Truncation::default_rel();
        let qr = koopman_linalg::fit_dmd_qr_shifted(lifted.as_ref(), t).unwrap();
        let svd = koopman_linalg::fit_dmd_shifted(lifted.as_ref(), t).unwrap();
        let cond = qr.singular_values[0] / qr.singular_values[qr.rank - 1];
        assert!(cond > 1.0 && cond <= QR_FIT_MAX_COND, "cond {cond}");
        let by_default = PolyEdmdParams::new(3)
            .check()
            .unwrap()
            .fit(x.as_ref())
            .unwrap();
        assert_eq!(by_default.fit.k, qr.k);
        let forced = PolyEdmdParams::new(3)
            .qr_fit_max_cond(1.0)
            .check()
            .unwrap()
            .fit(x.as_ref())
            .unwrap();
        assert_eq!(forced.fit.k, svd.k);
    }
}
