//! Dense numerics of the fused Koopman rollout `z_j = K z_{j-1}`, j = 1..steps, and its adjoint.

use faer::{Accum, Mat, MatMut, MatRef};

use crate::terms::mm;

/// `y += a * x` (contiguous, auto-vectorised).
#[inline(always)]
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
    let mut z = Mat::zeros(k.nrows(), steps);
    forward_into(k, z0, z.as_mut());
    z
}

cpu_dispatch::multiversion! {
    /// [`forward_kernel`] on the vector unit [`cpu_dispatch::Isa::active`] picks (plain loops that
    /// the compiler vectorises; no FMA contraction happens, so every path gives the same bits).
    fn forward_fast(kc: &[f64], m: usize, z0: &[f64], z: &mut [f64]) => forward_kernel
}
cpu_dispatch::multiversion! {
    /// [`backward_kernel`] on the vector unit [`cpu_dispatch::Isa::active`] picks (same bits on
    /// every path).
    fn backward_fast(ktc: &[f64], m: usize, a: &mut [f64], dz0: &mut [f64]) => backward_kernel
}

/// `z[s] = K z[s-1]` (`z[-1] = z0`), all column-major contiguous, `kc` = K column-major. Four
/// partial sums over the columns of K (combined in a fixed order) shorten the dependency chain.
/// For m <= 32 the state is padded to a multiple of 8 rows in fixed-size arrays (registers);
/// the summation order is the same, so both variants give the same bits.
#[inline(always)]
fn forward_kernel(kc: &[f64], m: usize, z0: &[f64], z: &mut [f64]) {
    match m.div_ceil(8) * 8 {
        8 => forward_padded::<1>(kc, m, z0, z),
        16 => forward_padded::<2>(kc, m, z0, z),
        24 => forward_padded::<3>(kc, m, z0, z),
        32 => forward_padded::<4>(kc, m, z0, z),
        _ => forward_general(kc, m, z0, z),
    }
}

#[inline(always)]
fn forward_general(kc: &[f64], m: usize, z0: &[f64], z: &mut [f64]) {
    let steps = z.len() / m;
    let mut acc = vec![0.0; 4 * m];
    for s in 0..steps {
        let (done, rest) = z.split_at_mut(s * m);
        let prev = if s == 0 { z0 } else { &done[(s - 1) * m..] };
        let next = &mut rest[..m];
        matvec4(kc, m, prev, &mut acc, next);
    }
}

/// `out = A v` for `A` (m x m, column-major `a`), accumulated as four interleaved partial sums
/// over the columns (`acc` is 4 m scratch), then `(p0 + p1) + (p2 + p3)`.
#[inline(always)]
fn matvec4(a: &[f64], m: usize, v: &[f64], acc: &mut [f64], out: &mut [f64]) {
    acc.fill(0.0);
    let (p01, p23) = acc.split_at_mut(2 * m);
    let (p0, p1) = p01.split_at_mut(m);
    let (p2, p3) = p23.split_at_mut(m);
    let mut j = 0;
    while j + 4 <= m {
        axpy(p0, v[j], &a[j * m..(j + 1) * m]);
        axpy(p1, v[j + 1], &a[(j + 1) * m..(j + 2) * m]);
        axpy(p2, v[j + 2], &a[(j + 2) * m..(j + 3) * m]);
        axpy(p3, v[j + 3], &a[(j + 3) * m..(j + 4) * m]);
        j += 4;
    }
    while j < m {
        axpy(p0, v[j], &a[j * m..(j + 1) * m]);
        j += 1;
    }
    for i in 0..m {
        out[i] = (p0[i] + p1[i]) + (p2[i] + p3[i]);
    }
}

/// `a` (m x m, column-major) padded to `8 G` rows with zeros, column-major `8 G x m`.
#[inline(always)]
fn pad<const G: usize>(a: &[f64], m: usize) -> Vec<[[f64; 8]; G]> {
    let mut out = vec![[[0.0; 8]; G]; m];
    for (j, o) in out.iter_mut().enumerate() {
        o.as_flattened_mut()[..m].copy_from_slice(&a[j * m..(j + 1) * m]);
    }
    out
}

/// [`matvec4`] on the padded matrix `a` (one `[[f64; 8]; G]` per column) and a padded vector, in
/// the same summation order; fixed-size lanes so that it compiles to whole-register operations.
#[inline(always)]
fn matvec_padded<const G: usize>(a: &[[[f64; 8]; G]], v: &[[f64; 8]; G], out: &mut [[f64; 8]; G]) {
    let m = a.len();
    let v = v.as_flattened();
    let mut p = [[[0.0f64; 8]; G]; 4];
    let mut j = 0;
    while j + 4 <= m {
        for (q, pq) in p.iter_mut().enumerate() {
            let x = v[j + q];
            for (pg, cg) in pq.iter_mut().zip(&a[j + q]) {
                for l in 0..8 {
                    pg[l] += x * cg[l];
                }
            }
        }
        j += 4;
    }
    while j < m {
        let x = v[j];
        for (pg, cg) in p[0].iter_mut().zip(&a[j]) {
            for l in 0..8 {
                pg[l] += x * cg[l];
            }
        }
        j += 1;
    }
    for g in 0..G {
        for l in 0..8 {
            out[g][l] = (p[0][g][l] + p[1][g][l]) + (p[2][g][l] + p[3][g][l]);
        }
    }
}

#[inline(always)]
fn forward_padded<const G: usize>(kc: &[f64], m: usize, z0: &[f64], z: &mut [f64]) {
    let kp = pad::<G>(kc, m);
    let mut cur = [[0.0; 8]; G];
    cur.as_flattened_mut()[..m].copy_from_slice(z0);
    let mut next = [[0.0; 8]; G];
    for zs in z.chunks_exact_mut(m) {
        matvec_padded::<G>(&kp, &cur, &mut next);
        zs.copy_from_slice(&next.as_flattened()[..m]);
        cur = next;
    }
}

/// [`forward`] into `z` (m x steps, any strides; overwritten).
pub(crate) fn forward_into(k: MatRef<'_, f64>, z0: &[f64], mut z: MatMut<'_, f64>) {
    let m = k.nrows();
    let steps = z.ncols();
    let kc = col_major(k);
    let mut buf = vec![0.0; m * steps];
    forward_fast(&kc, m, z0, &mut buf);
    z.copy_from(MatRef::from_column_major_slice(&buf, m, steps));
}

/// `a[s] = g[s] + K^T a[s+1]` backwards from `a[steps-1] = g[steps-1]`, then `dz0 = K^T a[0]`;
/// `ktc` = K^T column-major, `a` holds `g` on entry. Padded for m <= 32 like [`forward_kernel`]
/// (same bits).
#[inline(always)]
fn backward_kernel(ktc: &[f64], m: usize, a: &mut [f64], dz0: &mut [f64]) {
    match m.div_ceil(8) * 8 {
        8 => backward_padded::<1>(ktc, m, a, dz0),
        16 => backward_padded::<2>(ktc, m, a, dz0),
        24 => backward_padded::<3>(ktc, m, a, dz0),
        32 => backward_padded::<4>(ktc, m, a, dz0),
        _ => backward_general(ktc, m, a, dz0),
    }
}

#[inline(always)]
fn backward_general(ktc: &[f64], m: usize, a: &mut [f64], dz0: &mut [f64]) {
    let steps = a.len() / m;
    let mut acc = vec![0.0; 4 * m];
    let mut kv = vec![0.0; m];
    for s in (0..steps.saturating_sub(1)).rev() {
        let (head, tail) = a.split_at_mut((s + 1) * m);
        matvec4(ktc, m, &tail[..m], &mut acc, &mut kv);
        for (c, k) in head[s * m..].iter_mut().zip(&kv) {
            *c += k;
        }
    }
    matvec4(ktc, m, &a[..m], &mut acc, &mut kv);
    for (d, k) in dz0.iter_mut().zip(&kv) {
        *d += k;
    }
}

#[inline(always)]
fn backward_padded<const G: usize>(ktc: &[f64], m: usize, a: &mut [f64], dz0: &mut [f64]) {
    let kp = pad::<G>(ktc, m);
    let steps = a.len() / m;
    let mut cur = [[0.0; 8]; G];
    let mut kv = [[0.0; 8]; G];
    if steps > 0 {
        cur.as_flattened_mut()[..m].copy_from_slice(&a[(steps - 1) * m..]);
    }
    for s in (0..steps.saturating_sub(1)).rev() {
        matvec_padded::<G>(&kp, &cur, &mut kv);
        let c = &mut a[s * m..(s + 1) * m];
        for (c, k) in c.iter_mut().zip(kv.as_flattened()) {
            *c += k;
        }
        cur.as_flattened_mut()[..m].copy_from_slice(c);
    }
    matvec_padded::<G>(&kp, &cur, &mut kv);
    for (d, k) in dz0.iter_mut().zip(kv.as_flattened()) {
        *d += k;
    }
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
    // a (m x steps), column-major, starting as G; and zprev = [z0, z_1 .. z_{steps-1}].
    let mut a = vec![0.0; m * steps];
    MatMut::from_column_major_slice_mut(&mut a, m, steps).copy_from(g);
    let mut dz0 = vec![0.0; m];
    backward_fast(&ktc, m, &mut a, &mut dz0);
    let a = MatRef::from_column_major_slice(&a, m, steps);
    let zprev = Mat::from_fn(m, steps, |i, j| if j == 0 { z0[i] } else { z[(i, j - 1)] });
    let mut dk = Mat::<f64>::zeros(m, m);
    mm(dk.as_mut(), Accum::Replace, a, zprev.transpose(), 1.0);
    (dk, dz0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic `m x m` matrix with spectral radius below 1 and a start vector.
    fn system(m: usize) -> (Vec<f64>, Vec<f64>) {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        // Entries in [-0.5, 0.5) / m: row sums below 1/2, so ||K||_inf < 1.
        let kc: Vec<f64> = (0..m * m).map(|_| next() / m as f64).collect();
        let z0: Vec<f64> = (0..m).map(|_| next()).collect();
        (kc, z0)
    }

    // Sizes on every padded width (G = 1..4, full and partial lanes) and past it (general path).
    const SIZES: [usize; 9] = [1, 5, 8, 13, 16, 20, 32, 33, 40];

    #[test]
    fn padded_and_general_kernels_give_the_same_bits() {
        for m in SIZES {
            let (kc, z0) = system(m);
            let steps = 7;
            let (mut general, mut kernel, mut fast) = (
                vec![0.0; m * steps],
                vec![0.0; m * steps],
                vec![0.0; m * steps],
            );
            forward_general(&kc, m, &z0, &mut general);
            forward_kernel(&kc, m, &z0, &mut kernel);
            assert_eq!(general, kernel, "forward m = {m}");
            // Every vector path this CPU has, forced in turn.
            for isa in cpu_dispatch::Isa::supported() {
                cpu_dispatch::with_isa(isa, || forward_fast(&kc, m, &z0, &mut fast));
                assert_eq!(general, fast, "forward ({isa:?}) m = {m}");
            }

            let g: Vec<f64> = general.iter().map(|v| 0.5 - v).collect();
            let (mut a_general, mut a_kernel) = (g.clone(), g.clone());
            let (mut d_general, mut d_kernel) = (vec![0.0; m], vec![0.0; m]);
            backward_general(&kc, m, &mut a_general, &mut d_general);
            backward_kernel(&kc, m, &mut a_kernel, &mut d_kernel);
            assert_eq!(a_general, a_kernel, "backward adjoints m = {m}");
            assert_eq!(d_general, d_kernel, "backward dz0 m = {m}");
            for isa in cpu_dispatch::Isa::supported() {
                let (mut a_fast, mut d_fast) = (g.clone(), vec![0.0; m]);
                cpu_dispatch::with_isa(isa, || backward_fast(&kc, m, &mut a_fast, &mut d_fast));
                assert_eq!(a_general, a_fast, "backward adjoints ({isa:?}) m = {m}");
                assert_eq!(d_general, d_fast, "backward dz0 ({isa:?}) m = {m}");
            }
        }
    }

    #[test]
    fn forward_matches_repeated_products() {
        // Reference: z_s = K z_{s-1} by a plain triple loop (no partial sums). Both are backward
        // stable, so they agree to a few ulps of ||K|| ||z|| per step.
        for m in SIZES {
            let (kc, z0) = system(m);
            let steps = 12;
            let k = MatRef::from_column_major_slice(&kc, m, m);
            let z = forward(k, &z0, steps);
            let mut prev = z0.clone();
            for s in 0..steps {
                let cur: Vec<f64> = (0..m)
                    .map(|i| (0..m).map(|j| k[(i, j)] * prev[j]).sum())
                    .collect();
                for i in 0..m {
                    let err = (z[(i, s)] - cur[i]).abs();
                    assert!(
                        err <= 64.0 * f64::EPSILON * m as f64,
                        "m = {m}, step {s}, row {i}: {err}"
                    );
                }
                prev = cur;
            }
        }
    }
}
