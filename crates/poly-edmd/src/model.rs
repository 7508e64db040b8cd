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
    /// (register-blocked, fused multiply-adds, sequential, see `rows_times_kt`: callers parallelise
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
        let (kk, batch) = (lifted.nrows(), lifted.ncols());
        // Column-major `ld x k` buffers, the batch padded with zero rows to a multiple of the
        // kernel's row block (zero rows stay zero and are never shown to `visit`).
        let ld = batch.div_ceil(ROW_BLOCK) * ROW_BLOCK;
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
        for m in 1..=steps {
            rows_times_kt(&mut next, &z, &kt, ld, kk);
            std::mem::swap(&mut z, &mut next);
            visit(
                m,
                MatRef::from_column_major_slice_with_stride(&z, batch, kk, ld),
            );
        }
        Ok(())
    }
}

/// Rows per register block of [`rows_times_kt`].
const ROW_BLOCK: usize = 16;
/// Output columns per register block of [`rows_times_kt`].
const COL_BLOCK: usize = 4;

/// `dst = z * K^T` for column-major `ld x k` buffers (`ld` a multiple of [`ROW_BLOCK`]) and
/// `kt[j * k + i] = K[i, j]`: `dst[b, i] = sum_j z[b, j] K[i, j]`, summed over `j` in ascending
/// order from `0.0` with one fused multiply-add (`f64::mul_add`, correctly rounded) per term.
///
/// Register-blocked: a `ROW_BLOCK x COL_BLOCK` tile of `dst` stays in registers while `j` runs,
/// so each step loads every element of `z` `k / COL_BLOCK` times instead of `k` times and never
/// reloads `dst`. The same source is compiled for AVX-512F, for AVX2+FMA (runtime checks) and
/// portably; since every path performs the same correctly rounded operations in the same order,
/// all give bit-identical results (the portable path is slower only where the CPU lacks FMA).
/// Sequential: callers parallelise across trajectories.
fn rows_times_kt(dst: &mut [f64], z: &[f64], kt: &[f64], ld: usize, kk: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked just above), the only requirement of a
            // `#[target_feature(enable = "avx512f")]` function; the body is safe Rust.
            unsafe { rows_times_kt_avx512(dst, z, kt, ld, kk) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above), the only requirement of
            // a `#[target_feature(enable = "avx2,fma")]` function; the body is safe Rust.
            unsafe { rows_times_kt_avx2(dst, z, kt, ld, kk) };
            return;
        }
    }
    rows_times_kt_portable(dst, z, kt, ld, kk);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn rows_times_kt_avx512(dst: &mut [f64], z: &[f64], kt: &[f64], ld: usize, kk: usize) {
    rows_times_kt_portable(dst, z, kt, ld, kk);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn rows_times_kt_avx2(dst: &mut [f64], z: &[f64], kt: &[f64], ld: usize, kk: usize) {
    rows_times_kt_portable(dst, z, kt, ld, kk);
}

#[inline(always)]
fn rows_times_kt_portable(dst: &mut [f64], z: &[f64], kt: &[f64], ld: usize, kk: usize) {
    debug_assert_eq!(ld % ROW_BLOCK, 0);
    let mut ib = 0;
    while ib + COL_BLOCK <= kk {
        tile::<COL_BLOCK>(dst, z, kt, ld, kk, ib);
        ib += COL_BLOCK;
    }
    match kk - ib {
        0 => {}
        1 => tile::<1>(dst, z, kt, ld, kk, ib),
        2 => tile::<2>(dst, z, kt, ld, kk, ib),
        3 => tile::<3>(dst, z, kt, ld, kk, ib),
        r => unreachable!("remainder {r} >= COL_BLOCK"),
    }
}

/// Output columns `ib..ib + IC` of `dst = z * K^T`, one `ROW_BLOCK x IC` register tile at a time.
#[inline(always)]
fn tile<const IC: usize>(dst: &mut [f64], z: &[f64], kt: &[f64], ld: usize, kk: usize, ib: usize) {
    for rb in (0..ld).step_by(ROW_BLOCK) {
        let mut acc = [[0.0f64; ROW_BLOCK]; IC];
        for j in 0..kk {
            let zj: &[f64; ROW_BLOCK] = z[j * ld + rb..j * ld + rb + ROW_BLOCK]
                .try_into()
                .expect("ROW_BLOCK elements");
            let kr: &[f64; IC] = kt[j * kk + ib..j * kk + ib + IC]
                .try_into()
                .expect("IC elements");
            for (a, &kij) in acc.iter_mut().zip(kr) {
                for (v, &zv) in a.iter_mut().zip(zj) {
                    *v = zv.mul_add(kij, *v);
                }
            }
        }
        for (t, a) in acc.iter().enumerate() {
            dst[(ib + t) * ld + rb..(ib + t) * ld + rb + ROW_BLOCK].copy_from_slice(a);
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
