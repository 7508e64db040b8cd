//! Dense numerics of the fused Koopman rollout `z_j = K z_{j-1}`, j = 1..steps, and its adjoint.

use faer::{Accum, Mat, MatRef};

use crate::fit::mm;

/// `y += a * x` (contiguous, auto-vectorised).
#[inline]
fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// Column-major copy of `k` (`cols[j*m..(j+1)*m]` = column j) and of `k^T`.
fn col_major(k: MatRef<'_, f64>) -> Vec<f64> {
    let m = k.nrows();
    let mut out = vec![0.0; m * k.ncols()];
    for j in 0..k.ncols() {
        for i in 0..m {
            out[j * m + i] = k[(i, j)];
        }
    }
    out
}

/// Columns `K^1 z0, ..., K^steps z0` (m x steps).
pub(crate) fn forward(k: MatRef<'_, f64>, z0: &[f64], steps: usize) -> Mat<f64> {
    let m = k.nrows();
    let kc = col_major(k);
    let mut z = vec![0.0; m * steps];
    let mut prev = z0.to_vec();
    for s in 0..steps {
        let next = &mut z[s * m..(s + 1) * m];
        for (j, &pj) in prev.iter().enumerate() {
            axpy(next, pj, &kc[j * m..(j + 1) * m]);
        }
        prev.copy_from_slice(next);
    }
    Mat::from_fn(m, steps, |i, j| z[j * m + i])
}

/// Adjoint recurrence. `z` = forward output (m x steps), `g` = dL/dZ (m x steps).
/// `a_steps = G_steps`, `a_j = G_j + K^T a_{j+1}`; `dK = sum_j a_j z_{j-1}^T`, `dz0 = K^T a_1`.
pub(crate) fn backward(
    k: MatRef<'_, f64>,
    z0: &[f64],
    z: MatRef<'_, f64>,
    g: MatRef<'_, f64>,
) -> (Mat<f64>, Vec<f64>) {
    let m = k.nrows();
    let steps = z.ncols();
    let ktc = col_major(k.transpose());
    // a (m x steps), column-major, and zprev = [z0, z_1 .. z_{steps-1}].
    let mut a = vec![0.0; m * steps];
    let mut next = vec![0.0; m];
    for s in (0..steps).rev() {
        let col = &mut a[s * m..(s + 1) * m];
        for (i, ci) in col.iter_mut().enumerate() {
            *ci = g[(i, s)];
        }
        if s + 1 < steps {
            for (l, &nl) in next.iter().enumerate() {
                axpy(col, nl, &ktc[l * m..(l + 1) * m]);
            }
        }
        next.copy_from_slice(col);
    }
    let mut dz0 = vec![0.0; m];
    for (l, &al) in next.iter().enumerate() {
        axpy(&mut dz0, al, &ktc[l * m..(l + 1) * m]);
    }
    let a = MatRef::from_column_major_slice(&a, m, steps);
    let zprev = Mat::from_fn(m, steps, |i, j| if j == 0 { z0[i] } else { z[(i, j - 1)] });
    let mut dk = Mat::<f64>::zeros(m, m);
    mm(dk.as_mut(), Accum::Replace, a, zprev.transpose(), 1.0);
    (dk, dz0)
}
