//! The full-rank least-squares tier: Householder QR of `[Y1^T | Y2^T]` (N x 2m), by hand.
//!
//! `Y1^T = Q R` (Q N x m orthonormal, R m x m upper triangular) and, applying the same reflectors
//! to `Y2^T`, `(Q^T Y2^T)_{1:m} = (Y2 Q)^T`, so `K = (Y2 Q) R^{-T}` is the least-squares solution of
//! `K Y1 ~= Y2` by a backward-stable method (error about `eps cond(Y1)`, like the SVD; the Gram
//! matrix `W = Y1 Y1^T` is never formed, so nothing is squared). The backward pass needs
//! `W^{-1} = R^{-1} R^{-T}`, whose relative error is also about `eps cond(Y1)`.
//!
//! The same reflectors applied to `Y2^T` also give the fit residual, with no second
//! factorisation: with `Q = [Q1 Qc]` (N x N, orthonormal) and `Q^T Y2^T = [R12; C]`
//! (`C = Qc^T Y2^T`, (N - m) x m), `pinv(Y1)^T = R11^{-1} Q1^T` and
//! `E^T = (Y2 - K Y1)^T = (I - Q1 Q1^T) Y2^T = Q [0; C]` exactly. The backward pass is written on
//! those orthonormal factors ([`QrFactor::grad_terms`]):
//!
//! ```text
//! dL/dY2^T = Q [D1; 0],          D1 = R11^{-T} G^T
//! dL/dY1^T = Q [-D1 K; C Gw],    Gw = G R11^{-1} R11^{-T} = G W^{-1}
//! ```
//!
//! (from `dL/dY2 = G pinv(Y1)^T` and `dL/dY1 = -K^T G pinv(Y1)^T + W^{-1} G^T E`).
//!
//! Why not the normal-equation form `Q G^T (Y2 - K Y1) - K^T G Q Y1` with `Q = W^{-1}`: its m x m
//! coefficients have norm `||G|| / sigma_min^2` and multiply `Y1` and `Y2` themselves, so their
//! rounding (of relative size `eps`, but spread over every direction of the data) is amplified by
//! `cond(Y1)^2`; on the real LASA training codes (`cond(Y1)` ~ 1e5) the encoder gradient came out
//! 1e-4 to 1e-1 off. Here the large coefficient `Gw` multiplies only the residual
//! coordinates `C` (computed backward-stably by the reflectors, never as a difference of large
//! terms) and everything else multiplies orthonormal factors. `Q` is applied in compact WY form,
//! `H_0 ... H_{m-1} = I - V T V^T` (Schreiber & Van Loan 1989): `Q B = B - V (T V^T B)`, where
//! `V^T B` needs only m x m products once `S = V[m.., :]^T C` is known, so the O(N) work of the
//! backward pass is three m x m x N products (the same count as the normal-equation form).
//!
//! Certified full rank: `sigma_max(R) <= ||R||_F` and `sigma_min(R) >= 1/||R^{-1}||_F`, and the R
//! of the computed factorisation is the exact R of `Y1 + E` with `||E||_F <= c m N eps ||Y1||_F`
//! (Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., Thm. 19.4), so the singular
//! values of `Y1` lie in `[1/||R^{-1}||_F - delta, ||R||_F + delta]` with `delta` that bound.
//!
//! The factorisation itself is koopman-linalg's [`koopman_linalg::householder_qr_in_place`]
//! (plain loops with AVX-512F and AVX2 intrinsic twins, the same bits on every path); this module
//! owns what the fit builds on it (R's inverse, the certified bounds, the compact WY factor) and
//! the backward pass. At m = 20 and N ~ 80 the factorisation takes a few microseconds where
//! faer's SVD took ~130 us.

use cpu_dispatch::clear_upper_avx_state;
use faer::{Mat, MatMut, MatRef};

/// `K`, the orthonormal factorisation for the backward pass, and the certified singular-value
/// bounds of `Y1`.
pub(crate) struct QrFit {
    /// `K = (Y2 Q) R^{-T}` (m x m).
    pub k: Mat<f64>,
    /// What the backward pass needs.
    pub factor: QrFactor,
    /// Lower bound of `sigma_min(Y1)` (may be <= 0: nothing certified).
    pub sigma_min_lb: f64,
    /// Upper bound of `sigma_max(Y1)`.
    pub sigma_max_ub: f64,
}

/// The Householder factorisation of `[Y1^T | Y2^T]` kept for the backward pass.
#[derive(Debug, Clone)]
pub(crate) struct QrFactor {
    /// `[V | [0; C]]` (N x 2m, column-major): the Householder vectors `v_k` as columns (unit
    /// diagonal and zeros above it written out, `H_k = I - tau_k v_k v_k^T`), then the residual
    /// coordinates `C = Qc^T Y2^T` below m rows of zeros. Its transpose is the right-hand factor of
    /// [`crate::terms::Rhs::Ht`].
    w: Vec<f64>,
    /// `[P | TS] = T [V[0..m, :]^T | S]` (m x 2m), with `T` the compact-WY factor
    /// (`H_0 H_1 ... H_{m-1} = I - V T V^T`) and `S = V^T [0; C]`: the parts of `T V^T B` that do
    /// not depend on `G`.
    pts: Mat<f64>,
    /// `R11^{-1}` (m x m, upper triangular).
    ri: Mat<f64>,
}

impl QrFactor {
    /// `W^{-1} = R11^{-1} R11^{-T}` (m x m).
    #[cfg(test)]
    pub(crate) fn w_inv(&self) -> Mat<f64> {
        crate::terms::mul(self.ri.as_ref(), self.ri.as_ref().transpose())
    }

    /// The gradient terms for `G = dL/dK` (see the module docs), as `coef * rhs` products with the
    /// identity rows `I[0..m, :]` and `[V | [0; C]]^T`. With `B1 = [-D1 K; C Gw]`,
    /// `B2 = [D1; 0]` and `(Q B)^T = B^T - (T V^T B)^T V^T`: `T V^T B2 = P D1 = X` and
    /// `T V^T B1 = TS Gw - X K`, so
    /// `dL/dY1 = [-(D1 K)^T | 0] + [(X K)^T - Gw^T TS^T | Gw^T] [V | [0; C]]^T` and
    /// `dL/dY2 = [D1^T | 0] - X^T V^T`: five m x m products (`X K` and `D1 K` as one).
    pub(crate) fn grad_terms(
        &self,
        k: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
    ) -> crate::terms::GradTerms {
        use crate::terms::{mm, mul, Rhs};
        use faer::Accum;
        let m = k.nrows();
        let ri = self.ri.as_ref();
        let (p, ts) = (
            self.pts.as_ref().subcols(0, m),
            self.pts.as_ref().subcols(m, m),
        );
        // D1 = R11^{-T} G^T.
        let d1 = mul(ri.transpose(), g.transpose());
        // coef1 = [(X K)^T - Gw^T TS^T | Gw^T], Gw^T = R11^{-1} D1.
        let mut coef1 = Mat::<f64>::zeros(m, 2 * m);
        mm(
            coef1.as_mut().subcols_mut(m, m),
            Accum::Replace,
            ri,
            d1.as_ref(),
            1.0,
        );
        // [X; D1] (2m x m), then [X K; D1 K].
        let mut xd = Mat::<f64>::zeros(2 * m, m);
        mm(
            xd.as_mut().subrows_mut(0, m),
            Accum::Replace,
            p,
            d1.as_ref(),
            1.0,
        );
        xd.as_mut().subrows_mut(m, m).copy_from(d1.as_ref());
        let xdk = mul(xd.as_ref(), k);
        {
            let (mut left, right) = coef1.as_mut().split_at_col_mut(m);
            mm(
                left.as_mut(),
                Accum::Replace,
                right.as_ref(),
                ts.transpose(),
                -1.0,
            );
            left += xdk.as_ref().subrows(0, m).transpose();
        }
        let top1 = Mat::from_fn(m, m, |i, j| -xdk[(m + j, i)]);
        let top2 = d1.transpose().to_owned();
        let coef2 = Mat::from_fn(m, m, |i, j| -xd[(j, i)]);
        crate::terms::GradTerms {
            dy1: vec![(top1, Rhs::Top(m)), (coef1, Rhs::Ht(2 * m))],
            dy2: vec![(top2, Rhs::Top(m)), (coef2, Rhs::Ht(m))],
        }
    }

    /// `[V | [0; C]]` (N x 2m).
    fn wmat(&self) -> MatRef<'_, f64> {
        let m = self.ri.nrows();
        MatRef::from_column_major_slice(&self.w, self.w.len() / (2 * m), 2 * m)
    }

    /// The first `rows` rows of `[V | [0; C]]^T` (`rows` = m: `V^T`; 2m: all), the right-hand
    /// factor of [`crate::terms::Rhs::Ht`].
    pub(crate) fn wt(&self, rows: usize) -> MatRef<'_, f64> {
        self.wmat().subcols(0, rows).transpose()
    }
}

/// Backward-error constant of the certified bounds: `delta = QR_ERR_C m N eps ||R||_F`.
const QR_ERR_C: f64 = 4.0;

/// Largest `m eps ||R||_F ||R^{-1}||_F` for which the computed `||R^{-1}||_F` is trusted to 0.1%
/// (the computed triangular inverse has relative error about `m eps cond(R)`; Higham, Sec. 14.2).
const QR_MAX_INV_ERR: f64 = 1e-3;

/// Householder QR fit of `y1`, `y2` (both m x N, N >= m, any strides). `None` if R has a zero or
/// non-finite diagonal entry (then nothing is certified).
pub(crate) fn fit(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>) -> Option<QrFit> {
    let (m, n) = y1.shape();
    debug_assert!(n >= m && y2.shape() == (m, n));
    let w = 2 * m;
    let mut a = stacked_transposes(y1, y2);
    // m reflectors reduce Y1^T (giving R11) and, applied to Y2^T, give R12 = (Y2 Q1)^T and the
    // residual coordinates C.
    let mut taus = vec![0.0; m];
    koopman_linalg::householder_qr_in_place(&mut a, n, w, &mut taus);
    // R (upper, m x m) and its inverse, column-major m x m.
    let mut r = vec![0.0; m * m];
    for j in 0..m {
        r[j * m..j * m + j + 1].copy_from_slice(&a[j * n..j * n + j + 1]);
    }
    if !(0..m).all(|i| r[i * m + i] != 0.0 && r[i * m + i].is_finite()) {
        return None;
    }
    let ri = upper_inverse(&r, m);
    let frob = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let (rn, rin) = (frob(&r), frob(&ri));
    if !(rn.is_finite() && rin.is_finite()) {
        return None;
    }
    let eps = f64::EPSILON;
    let delta = QR_ERR_C * (m * n) as f64 * eps * rn;
    let inv_ok = m as f64 * eps * rn * rin <= QR_MAX_INV_ERR;
    let sigma_min_lb = if inv_ok {
        (1.0 - QR_MAX_INV_ERR) / rin - delta
    } else {
        0.0
    };
    let ri = MatRef::from_column_major_slice(&ri, m, m).to_owned();
    let af = MatRef::from_column_major_slice(&a, n, w);
    // (Q^T Y2^T)_{1:m} = (Y2 Q)^T, m x m, rows 0..m of the last m columns.
    let qtb = af.subcols(m, m).subrows(0, m);
    // K = (Y2 Q) R^{-T} = qtb^T ri^T.
    let k = crate::terms::mul(qtb.transpose(), ri.as_ref().transpose());
    // `a` becomes [V | [0; C]] in place: unit diagonal and zeros above it in the first m
    // columns (R is copied out above), zeros over C in the last m.
    for j in 0..m {
        a[j * n + j] = 1.0;
        a[j * n..j * n + j].fill(0.0);
        a[(m + j) * n..(m + j) * n + m].fill(0.0);
    }
    // V^T [V | [0; C]] = [V^T V | S] (m x 2m), with V zero above its diagonal:
    // V[m.., :]^T [V[m.., :] | C] plus the unit lower triangle's V[0..m, :]^T V[0..m, :].
    let wm = MatRef::from_column_major_slice(&a, n, w);
    let (vtop, wbot) = (wm.submatrix(0, 0, m, m), wm.subrows(m, n - m));
    let mut vtw = crate::terms::mul(wbot.subcols(0, m).transpose(), wbot);
    crate::terms::mm(
        vtw.as_mut().subcols_mut(0, m),
        faer::Accum::Add,
        vtop.transpose(),
        vtop,
        1.0,
    );
    let t = compact_wy(vtw.as_ref().subcols(0, m), &taus);
    // [P | TS] = T [V[0..m, :]^T | S].
    let mut rhs = vtw;
    rhs.as_mut().subcols_mut(0, m).copy_from(vtop.transpose());
    let pts = crate::terms::mul(t.as_ref(), rhs.as_ref());
    Some(QrFit {
        k,
        factor: QrFactor { w: a, pts, ri },
        sigma_min_lb,
        sigma_max_ub: rn + delta,
    })
}

/// `[Y1^T | Y2^T]`, column-major N x 2m (for a column-major samples-as-rows code matrix, each
/// column is one contiguous read).
fn stacked_transposes(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>) -> Vec<f64> {
    let (m, n) = y1.shape();
    let mut a = vec![0.0; n * 2 * m];
    for (k, src) in [y1.transpose(), y2.transpose()].into_iter().enumerate() {
        if src.row_stride() == 1 {
            for (j, dst) in a[k * m * n..(k + 1) * m * n]
                .chunks_exact_mut(n)
                .enumerate()
            {
                let c = src.col(j).try_as_col_major().expect("unit row stride");
                dst.copy_from_slice(c.as_slice());
            }
        } else {
            MatMut::from_column_major_slice_mut(&mut a[k * m * n..(k + 1) * m * n], n, m)
                .copy_from(src);
            clear_upper_avx_state();
        }
    }
    a
}

/// The inverse of the upper-triangular `r` (column-major m x m, non-zero diagonal) by back
/// substitution, column-major.
fn upper_inverse(r: &[f64], m: usize) -> Vec<f64> {
    let mut ri = vec![0.0; m * m];
    for j in 0..m {
        ri[j * m + j] = 1.0 / r[j * m + j];
        for i in (0..j).rev() {
            let mut s = 0.0;
            for l in i + 1..=j {
                s += r[l * m + i] * ri[j * m + l];
            }
            ri[j * m + i] = -s / r[i * m + i];
        }
    }
    ri
}

/// The upper-triangular `T` of `H_0 H_1 ... H_{p-1} = I - V T V^T` (Schreiber & Van Loan 1989)
/// from `s = V^T V` (p x p; only its strict upper triangle is read):
/// `T[k, k] = tau_k`, `T[0..k, k] = -tau_k T[0..k, 0..k] (V[:, 0..k]^T v_k)`.
fn compact_wy(s: MatRef<'_, f64>, taus: &[f64]) -> Mat<f64> {
    let p = taus.len();
    let mut t = Mat::<f64>::zeros(p, p);
    for k in 0..p {
        t[(k, k)] = taus[k];
        // y = T[0..k, 0..k] s[0..k, k] (upper triangular times a vector).
        for i in 0..k {
            let mut y = 0.0;
            for l in i..k {
                y += t[(i, l)] * s[(l, k)];
            }
            t[(i, k)] = -taus[k] * y;
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(n: usize, w: usize) -> Vec<f64> {
        (0..n * w)
            .map(|i| ((i * 7919 % 1009) as f64 / 1009.0 - 0.5) + 0.01 * (i as f64).sin())
            .collect()
    }

    #[test]
    fn r_reproduces_the_gram_matrix_and_k_solves_least_squares() {
        // Reference: faer's Householder QR least squares (independent code).
        use faer::linalg::solvers::SolveLstsq;
        let (m, n) = (6, 40);
        let (d1, d2) = (data(n, m), data(n + 3, m));
        let y1 = Mat::from_fn(m, n, |i, j| d1[i * n + j]);
        let y2 = Mat::from_fn(m, n, |i, j| d2[i * n + j + 3]);
        let f = fit(y1.as_ref(), y2.as_ref()).expect("full rank");
        let kref = y1
            .transpose()
            .qr()
            .solve_lstsq(y2.transpose())
            .transpose()
            .to_owned();
        let err = (&f.k - &kref).norm_max() / kref.norm_max();
        assert!(err < 1e-12, "K differs from least squares by {err:e}");
        // q = (Y1 Y1^T)^{-1}
        let w = &y1 * y1.transpose();
        let eye = &w * &f.factor.w_inv();
        let e = (&eye - Mat::<f64>::identity(m, m)).norm_max();
        assert!(e < 1e-12, "W q - I = {e:e}");
        let s = y1.singular_values().expect("svd");
        assert!(f.sigma_min_lb <= s[m - 1] && s[0] <= f.sigma_max_ub && f.sigma_min_lb > 0.0);
    }
}
