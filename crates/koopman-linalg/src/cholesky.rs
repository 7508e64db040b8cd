//! [`cholesky_inverse`]: the inverse of a small symmetric positive definite matrix through an
//! unblocked Cholesky factorisation, the kernel of koopman-autodiff's Cholesky tier (whose backward
//! needs `W^{-1}`).
//!
//! The Gram routes of this crate (`fit_dmd_gram`, the normal-equation fit) factor with faer's
//! `llt` instead: its blocked code rounds differently, and their results keep their bits.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// `W^{-1}` of the symmetric positive definite `m x m` matrix `w` (only its lower triangle is
/// read): `W = L L^T` by the unblocked Cholesky–Crout loops (`l_jj = sqrt(w_jj - sum_k l_jk^2)`,
/// `l_ij = (w_ij - sum_k l_ik l_jk) / l_jj`, `k < j` in increasing order), `L^{-1}` by forward
/// substitution column by column, then `W^{-1} = L^{-T} L^{-1}` (one faer product, `Par::Seq`).
/// Plain loops on slices: at `m ~ 20` faer's blocked factorisation has more overhead than work.
///
/// `None` if a pivot `w_jj - sum_k l_jk^2` is not positive and finite (`W` not numerically
/// positive definite, or non-finite input).
///
/// # Panics
/// If `w` is not square (caller bug).
#[track_caller]
pub fn cholesky_inverse(w: MatRef<'_, f64>) -> Option<Mat<f64>> {
    assert!(
        w.nrows() == w.ncols(),
        "cholesky_inverse: W is {:?}, must be square",
        w.shape()
    );
    let n = w.nrows();
    // Column-major scratch, plain slices (faer's checked indexing dominates at this size).
    let mut l = vec![0.0; n * n];
    for j in 0..n {
        for i in j..n {
            l[j * n + i] = w[(i, j)];
        }
    }
    for j in 0..n {
        let mut d = l[j * n + j];
        for k in 0..j {
            d -= l[k * n + j] * l[k * n + j];
        }
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let ljj = d.sqrt();
        l[j * n + j] = ljj;
        for i in j + 1..n {
            let mut s = l[j * n + i];
            for k in 0..j {
                s -= l[k * n + i] * l[k * n + j];
            }
            l[j * n + i] = s / ljj;
        }
    }
    // L^{-1}, lower triangular, column by column.
    let mut li = vec![0.0; n * n];
    for j in 0..n {
        li[j * n + j] = 1.0 / l[j * n + j];
        for i in j + 1..n {
            let mut s = 0.0;
            for k in j..i {
                s -= l[k * n + i] * li[j * n + k];
            }
            li[j * n + i] = s / l[i * n + i];
        }
    }
    let li = MatRef::from_column_major_slice(&li, n, n);
    let mut q = Mat::zeros(n, n);
    matmul(
        q.as_mut(),
        Accum::Replace,
        li.transpose(),
        li,
        1.0,
        Par::Seq,
    );
    // faer's kernels leave the upper AVX state dirty (see `clear_upper_avx_state`).
    crate::clear_upper_avx_state();
    Some(q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_of_a_gram_matrix_and_failures() {
        // W = A A^T (5 x 5, full rank): W W^{-1} = I; upper triangle ignored.
        let a = Mat::from_fn(5, 9, |i, j| {
            ((i * 9 + j) as f64 * 0.7).sin() + f64::from(u8::from(i == j))
        });
        let w = &a * a.transpose();
        let mut lower = w.clone();
        lower[(0, 4)] = f64::NAN;
        let q = cholesky_inverse(lower.as_ref()).expect("positive definite");
        let e = (&w * &q - Mat::<f64>::identity(5, 5)).norm_max();
        assert!(e < 1e-12, "W W^-1 - I = {e:e}");
        // Singular (rank 1), indefinite, non-finite: None.
        let v = Mat::from_fn(3, 1, |i, _| i as f64 + 1.0);
        assert!(cholesky_inverse((&v * v.transpose()).as_ref()).is_none());
        let indef = Mat::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 2.0 });
        assert!(cholesky_inverse(indef.as_ref()).is_none());
        let inf = Mat::from_fn(2, 2, |i, j| if i == j { f64::INFINITY } else { 0.0 });
        assert!(cholesky_inverse(inf.as_ref()).is_none());
        assert_eq!(
            cholesky_inverse(Mat::<f64>::zeros(0, 0).as_ref()).map(|q| q.nrows()),
            Some(0)
        );
    }

    #[test]
    #[should_panic(expected = "cholesky_inverse")]
    fn non_square_is_a_caller_bug() {
        let _ = cholesky_inverse(Mat::<f64>::zeros(2, 3).as_ref());
    }
}
