//! The errors of one fitted letter: explicit rollouts, or the centred route when the linear
//! part is certified.

use faer::{Mat, MatRef};
use metrics::{BatchErrorAccumulator, Measured};
use poly_edmd::PolyEdmdModel;

use crate::params::ProtocolParams;
use metrics::ReconstructionErrors;

/// Errors of one letter: the single reconstruction's, the aggregate (mean) of the noisy ones',
/// and the single reconstruction in measurement space (`n x T`, first column `x_1`).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct LetterErrors {
    pub(super) single: ReconstructionErrors,
    pub(super) noisy: ReconstructionErrors,
    pub(super) single_traj: Mat<f64>,
}

/// The errors of one letter: [`centred_errors`] when the fit is well conditioned
/// (`cond_r <= params.centred_max_cond`) and the centred route certifies that no noisy
/// reconstruction can have diverged (`params.certified_max_step_sum`), otherwise
/// [`explicit_errors`] (exact per-reconstruction divergence typing). The single errors and
/// reconstruction are bit-identical on both routes.
pub(super) fn letter_errors(
    params: &ProtocolParams,
    model: &PolyEdmdModel,
    x1: &[f64],
    noisy_ics: MatRef<'_, f64>,
    truth_g: MatRef<'_, f64>,
) -> poly_edmd::Result<LetterErrors> {
    let s = &model.fit.singular_values;
    if s[0] <= params.centred_max_cond * s[model.fit.rank - 1] {
        if let Some(e) =
            centred_errors(model, x1, noisy_ics, truth_g, params.certified_max_step_sum)?
        {
            return Ok(e);
        }
    }
    explicit_errors(model, x1, noisy_ics, truth_g)
}

/// The reference evaluation: all `1 + count` reconstructions rolled out explicitly as one batch
/// (one `(1 + count) x k` by `k x k` product per step), their squared errors computed in the
/// product kernel and classified per step (exact divergence typing), the noisy ones aggregated by
/// `metrics::aggregate_mean`.
pub(super) fn explicit_errors(
    model: &PolyEdmdModel,
    x1: &[f64],
    noisy_ics: MatRef<'_, f64>,
    truth_g: MatRef<'_, f64>,
) -> poly_edmd::Result<LetterErrors> {
    let n = x1.len();
    let count = noisy_ics.ncols();
    // Column 0: the true x_1; columns 1..=count: the noisy initial conditions.
    let x0 = Mat::from_fn(n, count + 1, |i, j| {
        if j == 0 {
            x1[i]
        } else {
            noisy_ics[(i, j - 1)]
        }
    });
    let mut lin = BatchErrorAccumulator::new(count + 1);
    let mut pred = BatchErrorAccumulator::new(count + 1);
    let mut single = Mat::<f64>::zeros(n, truth_g.ncols() + 1);
    for (i, &v) in x1.iter().enumerate() {
        single[(i, 0)] = v;
    }
    let lr = model.dictionary.linear_rows();
    // z is (1 + count) x k: one reconstruction per row; the squared errors come out of the
    // product kernel (bit-identical to `BatchErrorAccumulator::push`).
    model.rollout_batch_errors(x0.as_ref(), truth_g, |m, z, sq_lin, sq_pred| {
        lin.push_squared(z, sq_lin);
        pred.push_squared(z.subcols(lr.start, n), sq_pred);
        for i in 0..n {
            single[(i, m)] = z[(0, lr.start + i)];
        }
    })?;
    let (lin, pred) = (lin.finish(), pred.finish());
    Ok(LetterErrors {
        single: ReconstructionErrors {
            pred: pred[0],
            lin: lin[0],
        },
        noisy: ReconstructionErrors {
            pred: metrics::aggregate_mean(&pred[1..]),
            lin: metrics::aggregate_mean(&lin[1..]),
        },
        single_traj: single,
    })
}

/// The noisy reconstructions in measurement space, one `n x T` matrix per initial condition
/// (first column that initial condition), rolled out explicitly as one batch.
pub(super) fn explicit_rollouts(
    model: &PolyEdmdModel,
    noisy_ics: MatRef<'_, f64>,
    steps: usize,
) -> poly_edmd::Result<Vec<Mat<f64>>> {
    let n = noisy_ics.nrows();
    let lr = model.dictionary.linear_rows();
    let mut out: Vec<Mat<f64>> = (0..noisy_ics.ncols())
        .map(|b| {
            let mut r = Mat::<f64>::zeros(n, steps + 1);
            r.col_mut(0).copy_from(noisy_ics.col(b));
            r
        })
        .collect();
    model.rollout_batch(noisy_ics, steps, |m, z| {
        for (b, r) in out.iter_mut().enumerate() {
            for i in 0..n {
                r[(i, m)] = z[(b, lr.start + i)];
            }
        }
    })?;
    Ok(out)
}

/// The noisy aggregate from the *sum* over the initial conditions of the squared errors of each
/// step, without rolling out every initial condition.
///
/// With `z_j = g(x_j)` (`j = 1..c`) the lifted noisy initial conditions, their mean `zb`, the
/// deviations `d_j = z_j - zb` (so `sum_j d_j = 0`), a factor `R` (`p x k`, rows `rho_i`) with
/// `R^T R = D D^T` (Householder QR of `D^T`, `D = [d_1 .. d_c]`; the constant monomial, whose
/// deviations are exactly zero, is left out, so `p = min(c, k - 1)`), `y_m = g(x_{m+1})` and
/// `e_m = K^m zb - y_m`, every step `m` satisfies, in exact arithmetic,
///
/// `sum_j ||K^m z_j - y_m||^2 = c ||e_m||^2 + sum_i ||K^m rho_i||^2`
///
/// (expand `K^m z_j - y_m = e_m + K^m d_j`: the cross term is `2 e_m . K^m sum_j d_j = 0`, and
/// `sum_j ||K^m d_j||^2 = tr(K^m D D^T K^mT) = ||K^m R^T||_F^2`), and the same over the linear
/// monomials only (`E_pred`). So one batched rollout of `2 + p` lifted vectors (`g(x_1)` for the
/// single reconstruction, `zb`, the `rho_i`) replaces the `c` noisy ones: `(1 + k) x k` instead of
/// `(1 + c) x k` by `k x k` per step (16 instead of 101 rows for degree 4). The single row's
/// squared errors come from the same kernel as in [`explicit_errors`], so the single errors and
/// reconstruction are bit-identical to it.
///
/// Accuracy: both terms are sums of squares, so there is no cancellation (unlike the uncentred
/// form `tr(K^m Z Z^T K^mT) - 2 y_m . K^m (Z 1) + c ||y_m||^2`, whose terms are `O(c ||y_m||^2)`
/// however small the errors) and no clamping. The QR is backward stable
/// (`R^T R = D D^T + O(eps ||D||^2)`, column by column), so the spread term carries the explicit
/// rollouts' own rounding, `O(eps ||K^m||^2 ||D||_F^2)`. The mean term differs in one way: `zb`
/// is rounded once (`O(eps ||zb||)`, refined so that the computed `d_j` sum to zero up to their own
/// rounding) and that rounding, amplified by `K^m`, enters all `c` errors coherently, where the
/// explicit rollouts' rounding errors are independent; the relative error of the total is thus
/// `~ eps ||K^m|| ||zb|| / ||e_m||`, about `sqrt(c)` times the explicit route's when the errors
/// are tiny. Measured against a double-double reference rollout on the well-conditioned LASA
/// fits: `<= 1.8e-11` relative at the protocol's noise (explicit route `<= 9e-12`), `<= 2.2e-9`
/// with noise 1e-7 (explicit `<= 3e-10`).
///
/// Divergence: returns `None` (the caller falls back to [`explicit_errors`]) unless every step's
/// total (all monomials) is at most `max_step_sum` (`<= `[`CERTIFIED_MAX_STEP_SUM`](crate::CERTIFIED_MAX_STEP_SUM), so finite,
/// not NaN). Then every
/// noisy rollout's squared error at every step is at most that total (a sum of non-negative
/// terms), so each of its entries is below `~1e125 + |y|` and neither those entries, their errors
/// nor the per-rollout sums over the steps can overflow or turn non-finite: the explicit
/// evaluation would have found every noisy reconstruction finite too. The noisy aggregate is then
/// `Finite` with `sum = (1 / c) sum_m total_m / width` (`width` = `k` for `E_lin`, `n` for
/// `E_pred`) and `mean = sum / steps`, equal to the explicit mean of the per-reconstruction
/// errors up to rounding. The single reconstruction is classified as in [`explicit_errors`].
pub(super) fn centred_errors(
    model: &PolyEdmdModel,
    x1: &[f64],
    noisy_ics: MatRef<'_, f64>,
    truth_g: MatRef<'_, f64>,
    max_step_sum: f64,
) -> poly_edmd::Result<Option<LetterErrors>> {
    let dict = &model.dictionary;
    let (n, k, count, steps) = (x1.len(), dict.len(), noisy_ics.ncols(), truth_g.ncols());
    if noisy_ics.nrows() != n {
        return Err(poly_edmd::Error::DimensionMismatch {
            expected: n,
            got: noisy_ics.nrows(),
        });
    }
    let Some((z0, p)) = centred_start(model, x1, noisy_ics)? else {
        return Ok(None);
    };
    let lr = dict.linear_rows();
    let mut single_lin = BatchErrorAccumulator::new(1);
    let mut single_pred = BatchErrorAccumulator::new(1);
    let mut single = Mat::<f64>::zeros(n, steps + 1);
    for (i, &v) in x1.iter().enumerate() {
        single[(i, 0)] = v;
    }
    let c = count as f64;
    let (mut spread_all, mut spread_lin) = (vec![0.0; p], vec![0.0; p]);
    let (mut sum_lin, mut sum_pred) = (0.0, 0.0);
    let mut certified = true;
    model.rollout_lifted_batch_errors(z0.as_ref(), truth_g, |m, z, sq_all, sq_linear| {
        let z_single = z.subrows(0, 1);
        single_lin.push_squared(z_single, &sq_all[..1]);
        single_pred.push_squared(z_single.subcols(lr.start, n), &sq_linear[..1]);
        for i in 0..n {
            single[(i, m)] = z[(0, lr.start + i)];
        }
        if !certified {
            return;
        }
        let (spread_all, spread_lin) = spread(z, k, &lr, &mut spread_all, &mut spread_lin);
        let total_all = c * sq_all[1] + spread_all;
        let total_linear = c * sq_linear[1] + spread_lin;
        // Sums of squares, so `total_linear <= total_all`; NaN is not certified either.
        if total_all.is_nan() || total_all > max_step_sum {
            certified = false;
            return;
        }
        sum_lin += total_all / k as f64;
        sum_pred += total_linear / n as f64;
    })?;
    if !certified {
        return Ok(None);
    }
    let noisy = |sum: f64| {
        let sum = sum / c;
        Measured::Finite(metrics::TrajectoryError {
            sum,
            mean: sum / steps as f64,
            steps,
        })
    };
    Ok(Some(LetterErrors {
        single: ReconstructionErrors {
            pred: single_pred.finish()[0],
            lin: single_lin.finish()[0],
        },
        noisy: ReconstructionErrors {
            pred: noisy(sum_pred),
            lin: noisy(sum_lin),
        },
        single_traj: single,
    }))
}

/// The start of the centred rollout: `[g(x_1), mean, R^T]` (`k x (2 + p)`), `R` the
/// Householder factor of the noisy initial conditions' lifted deviations from their mean (only
/// the monomials whose deviations are not all exactly zero), and `p` its rows; `None` if the
/// factorisation fails.
fn centred_start(
    model: &PolyEdmdModel,
    x1: &[f64],
    noisy_ics: MatRef<'_, f64>,
) -> poly_edmd::Result<Option<(Mat<f64>, usize)>> {
    let dict = &model.dictionary;
    let (n, k, count) = (x1.len(), dict.len(), noisy_ics.ncols());
    // Z^T (column-major count x k: one monomial per column), then D^T in place.
    let mut dt = vec![0.0; count * k];
    let (mut xj, mut gj) = (vec![0.0; n], vec![0.0; k]);
    for j in 0..count {
        for (i, v) in xj.iter_mut().enumerate() {
            *v = noisy_ics[(i, j)];
        }
        dict.lift_point_into(&xj, &mut gj);
        for (i, &g) in gj.iter().enumerate() {
            dt[i * count + j] = g;
        }
    }
    // The mean, refined once so that the deviations sum to zero up to their own rounding.
    let mut mean = vec![0.0; k];
    for (col, mu) in dt.chunks_exact_mut(count).zip(&mut mean) {
        let c = count as f64;
        let m0 = col.iter().sum::<f64>() / c;
        *mu = m0 + col.iter().map(|v| v - m0).sum::<f64>() / c;
        for v in col.iter_mut() {
            *v -= *mu;
        }
    }
    // Only the monomials whose deviations are not all exactly zero (not the constant one) enter
    // the QR, so the factor has `p = min(c, varying)` rows (`k - 1` for the protocol).
    let varying: Vec<usize> = (0..k)
        .filter(|&i| dt[i * count..(i + 1) * count].iter().any(|&v| v != 0.0))
        .collect();
    let mut dv: Vec<f64> = varying
        .iter()
        .flat_map(|&i| dt[i * count..(i + 1) * count].iter().copied())
        .collect();
    let Some(r) = koopman_linalg::householder_r(&mut dv, count, varying.len()) else {
        return Ok(None);
    };
    let p = r.len().checked_div(varying.len()).unwrap_or(0);
    let g1 = dict.lift_point(x1)?;
    let mut z0 = Mat::<f64>::zeros(k, 2 + p);
    for i in 0..k {
        z0[(i, 0)] = g1[i];
        z0[(i, 1)] = mean[i];
    }
    for b in 0..p {
        for (l, &i) in varying.iter().enumerate() {
            z0[(i, 2 + b)] = r[b * varying.len() + l];
        }
    }
    Ok(Some((z0, p)))
}

/// The spread of one rollout step `z` (rows: single, mean, then the `p` rows of `K^m R^T`;
/// columns: the `k` monomials): the sum of squares of rows `2..` over all monomials and over the linear ones `lr`, from
/// per-row partial sums over the columns (independent lanes, so the loop vectorises) summed
/// over the rows; `all` and `lin` are the `p` lanes' scratch.
fn spread(
    z: MatRef<'_, f64>,
    k: usize,
    lr: &std::ops::Range<usize>,
    all: &mut [f64],
    lin: &mut [f64],
) -> (f64, f64) {
    all.fill(0.0);
    lin.fill(0.0);
    for j in 0..k {
        let col = z
            .col(j)
            .try_as_col_major()
            .expect("rollout rows are contiguous per column")
            .as_slice();
        let acc = if lr.contains(&j) {
            &mut *lin
        } else {
            &mut *all
        };
        for (a, &v) in acc.iter_mut().zip(&col[2..]) {
            *a += v * v;
        }
    }
    let spread_lin: f64 = lin.iter().sum();
    let spread_all: f64 = all.iter().sum::<f64>() + spread_lin;
    (spread_all, spread_lin)
}
