//! Hyper-parameters, fitting and reconstruction of polynomial eDMD.

use faer::{Mat, MatRef};
use koopman_linalg::{DmdFit, FilterPolicy, Truncation};

use crate::dictionary::MonomialDictionary;
use crate::error::{Error, Result};

/// Unchecked hyper-parameters of polynomial eDMD (linfa style: build, then [`check`](Self::check)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolyEdmdParams {
    /// Total polynomial degree `p >= 1` of the monomial dictionary (the paper's `n = 3, 4`).
    pub degree: usize,
    /// Truncation of the pseudo-inverse in `K = Y2 pinv(Y1)`.
    pub truncation: Truncation,
}

impl PolyEdmdParams {
    /// Parameters with the given degree and [`Truncation::default_rel`].
    #[must_use]
    pub fn new(degree: usize) -> Self {
        Self {
            degree,
            truncation: Truncation::default_rel(),
        }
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
    /// non-finite or `>= 1` relative tolerance, a negative or non-finite absolute tolerance, or rank 0.
    pub fn check(self) -> Result<PolyEdmd> {
        if self.degree == 0 {
            return Err(Error::DegreeTooSmall(self.degree));
        }
        check_truncation(self.truncation)?;
        Ok(PolyEdmd { params: self })
    }
}

/// Validates a [`Truncation`] (shared with crates that embed one in their own parameters).
///
/// # Errors
/// [`Error::InvalidTruncation`] with the offending value.
pub fn check_truncation(t: Truncation) -> Result<()> {
    let ok = match t {
        Truncation::RelTol(r) => r.is_finite() && (0.0..1.0).contains(&r),
        Truncation::AbsTol(a) => a.is_finite() && a >= 0.0,
        Truncation::Rank(r) => r >= 1,
    };
    if ok {
        Ok(())
    } else {
        Err(Error::InvalidTruncation(format!(
            "{t:?} (need 0 <= rel < 1, abs >= 0 finite, rank >= 1)"
        )))
    }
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
        let fit = koopman_linalg::fit_dmd_shifted(y.as_ref(), self.params.truncation)?;
        Ok(PolyEdmdModel { dictionary, fit })
    }
}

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
    /// (sequential, see `rows_times_kt`: callers parallelise across trajectories).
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
        let mut z = self.dictionary.lift(x0)?.transpose().to_owned();
        let mut next = Mat::<f64>::zeros(z.nrows(), z.ncols());
        let k = self.k();
        for m in 1..=steps {
            rows_times_kt(&mut next, z.as_ref(), k);
            std::mem::swap(&mut z, &mut next);
            visit(m, z.as_ref());
        }
        Ok(())
    }
}

/// `dst = z * k^T` (`B x k` times `k x k`), column by column: `dst[:, i] = sum_j k[i, j] z[:, j]`,
/// axpys over contiguous columns of length `B`. For these small sizes this is faster and steadier
/// than faer's gemm dispatch, and leaves no dirty AVX upper state for the caller's scalar code.
/// Uses AVX2+FMA when the CPU has them (runtime check), else the portable loop.
fn rows_times_kt(dst: &mut Mat<f64>, z: MatRef<'_, f64>, k: MatRef<'_, f64>) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above), the only requirement of
            // a `#[target_feature(enable = "avx2,fma")]` function; the body is safe Rust.
            unsafe { rows_times_kt_avx2(dst, z, k) };
            return;
        }
    }
    rows_times_kt_portable(dst, z, k);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn rows_times_kt_avx2(dst: &mut Mat<f64>, z: MatRef<'_, f64>, k: MatRef<'_, f64>) {
    rows_times_kt_portable(dst, z, k);
}

#[inline(always)]
fn rows_times_kt_portable(dst: &mut Mat<f64>, z: MatRef<'_, f64>, k: MatRef<'_, f64>) {
    let kk = k.nrows();
    for i in 0..kk {
        let out = dst
            .col_mut(i)
            .try_as_col_major_mut()
            .expect("owned Mat columns are contiguous")
            .as_slice_mut();
        out.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..kk {
            let kij = k[(i, j)];
            let zj = z
                .col(j)
                .try_as_col_major()
                .expect("owned Mat columns are contiguous")
                .as_slice();
            for (o, &v) in out.iter_mut().zip(zj) {
                *o += v * kij;
            }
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
        let x = spiral(40);
        let model = PolyEdmdParams::new(3)
            .check()
            .unwrap()
            .fit(x.as_ref())
            .unwrap();
        let x0 = Mat::from_fn(2, 3, |i, j| x[(i, 0)] + 0.01 * (i + 2 * j) as f64);
        let mut got = vec![Mat::<f64>::zeros(10, 39); 3];
        model
            .rollout_batch(x0.as_ref(), 39, |m, z| {
                for (b, g) in got.iter_mut().enumerate() {
                    for j in 0..10 {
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
            assert!((g - &r.lifted).norm_max() <= 1e-12 * scale);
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
    }
}
