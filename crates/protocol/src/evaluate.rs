//! Per-letter evaluation results (shared by every method) and the pEDMD evaluation.

use faer::{Mat, MatRef};
use koopman_linalg::FilterPolicy;
use metrics::{BatchErrorAccumulator, LiteratureMetrics, Measured, NoisyFit};
use poly_edmd::{PolyEdmd, PolyEdmdModel, PolyEdmdParams};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::params::{Letter, Protocol};

/// The paper's two errors of one (single or aggregated noisy) reconstruction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Errors {
    /// `E_pred`, measurement space (scaled units).
    pub pred: Measured,
    /// `E_lin`, the method's own observable/latent space: not comparable across methods.
    pub lin: Measured,
}

/// One letter's evaluation, filled by any method (pEDMD here, aDMD elsewhere).
#[derive(Debug, Clone, PartialEq)]
pub struct LetterResult {
    /// Shape name.
    pub name: String,
    /// Training letter of the protocol's split.
    pub train: bool,
    /// Errors of the reconstruction from the true initial condition.
    pub single: Errors,
    /// Mean errors over the noisy initial conditions (diverged if any of them diverged; the
    /// count is in the `Divergence`).
    pub noisy: Errors,
    /// Literature metrics of the single reconstruction (first point = the true `x_1`, then the
    /// `T-1` predicted points) against the demonstration, in dataset units; `None` if the single
    /// reconstruction diverged.
    pub literature: Option<LiteratureMetrics>,
    /// Rank kept by the pseudo-inverse of the fit.
    pub rank: usize,
    /// Dimension of the observable/latent space (`k` monomials for pEDMD).
    pub observables: usize,
    /// Eigenvalues removed or stabilised by the filter in the single reconstruction.
    pub n_filtered: usize,
    /// Demonstration samples the reconstruction covers, from the first: the literature metrics
    /// compare this many, and the last sample `E` compares is the last of them. `T` for every
    /// method of Table 1 (aDMD over the paper's `N_d`-step horizon: `T - d`).
    pub samples: usize,
}

/// Evaluates polynomial eDMD of the given degree on every letter (each fitted on itself), in
/// parallel across letters: fit `K` on the letter, reconstruct `T-1` steps from `x_1` and from
/// the protocol's noisy initial conditions (stream `metrics::stream_for_name(name)`), and measure
/// `E_pred`, `E_lin` (monomial space) and the literature metrics.
///
/// The noisy aggregate is computed without rolling out each noisy initial condition: the sum
/// over them of each step's squared error equals `c` times the squared error of their mean plus
/// the centred spread `||K^m R^T||_F^2` (`R^T R` = their centred second moments), rolled out as
/// `k - 1` lifted vectors next to the mean and the single reconstruction (one `(1 + k) x k` by
/// `k x k` product per step instead of `(1 + noisy_ics) x k`). Exact up to rounding (sums of
/// squares, no cancellation). Divergence stays typed exactly: a letter whose step totals are not
/// certified far below `f64` overflow (`1e250`), or whose fit is ill-conditioned
/// (`cond_r > `[`CENTRED_MAX_COND`], where the values depend on rounding whatever the route),
/// rolls out every noisy initial condition and classifies each (`metrics::aggregate_mean`), as
/// before. The single reconstruction's errors are bit-identical on both routes. A filter policy
/// other than [`FilterPolicy::None`] replaces `K` by the filtered operator first
/// (`koopman_linalg::filtered_operator`).
///
/// # Errors
/// [`Error::PolyEdmd`] for an invalid degree or a failed fit (naming the letter),
/// [`Error::Metrics`] if sampling fails.
pub fn evaluate_pedmd(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
) -> Result<Vec<LetterResult>> {
    evaluate_pedmd_fit(protocol, letters, degree, policy, PedmdFit::Clean)
}

/// How each letter's pEDMD `K` is fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PedmdFit {
    /// From the letter's clean trajectory only (the paper's baseline; `PolyEdmd::fit`).
    Clean,
    /// From the clean trajectory plus the noise-augmented copies of `metrics::NoisyFit` (every
    /// component of every sample perturbed; stream `metrics::stream_for_name(name)`, the same
    /// options, draws and stacked fit as aDMD's noisy-codes fit; `PolyEdmd::fit_augmented`).
    Noisy(NoisyFit),
}

/// [`evaluate_pedmd`] with the given [`PedmdFit`].
///
/// # Errors
/// As [`evaluate_pedmd`].
pub fn evaluate_pedmd_fit(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
    fit: PedmdFit,
) -> Result<Vec<LetterResult>> {
    per_letter(protocol, letters, degree, fit, |letter, model| {
        evaluate_pedmd_letter(protocol, letter, model, policy, None)
    })
}

/// Fits polynomial eDMD of `degree` to one letter's trajectory by `fit`.
///
/// # Errors
/// As `PolyEdmd::fit` / `PolyEdmd::fit_augmented`.
pub fn fit_pedmd_letter(
    method: &PolyEdmd,
    letter: &Letter,
    fit: PedmdFit,
) -> poly_edmd::Result<PolyEdmdModel> {
    let x = letter.traj.as_ref();
    match fit {
        PedmdFit::Clean => method.fit(x),
        PedmdFit::Noisy(noisy) => {
            let copies = noisy
                .copies(x, metrics::stream_for_name(&letter.name))
                .map_err(|_| poly_edmd::Error::NonFinite { what: "trajectory" })?;
            method.fit_augmented(x, copies.as_ref(), noisy.weight_for(x.ncols()))
        }
    }
}

/// Fits polynomial eDMD of `degree` to every letter (in parallel, by `fit`) and applies `f` to
/// each fitted model; errors name the letter.
fn per_letter<T: Send>(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    fit: PedmdFit,
    f: impl Fn(&Letter, &PolyEdmdModel) -> poly_edmd::Result<T> + Sync,
) -> Result<Vec<T>> {
    let method = PolyEdmdParams::new(degree)
        .truncation(protocol.params().truncation)
        .check()
        .map_err(|source| Error::PolyEdmd {
            name: String::new(),
            source,
        })?;
    letters
        .par_iter()
        .map(|letter| {
            let pe = |source| Error::PolyEdmd {
                name: letter.name.clone(),
                source,
            };
            let model = fit_pedmd_letter(&method, letter, fit).map_err(pe)?;
            f(letter, &model).map_err(pe)
        })
        .collect()
}

/// What [`evaluate_pedmd_with_reconstructions`] returns for one letter besides its
/// [`LetterResult`] (for plots): the reconstructions in measurement space (scaled units, `n x T`,
/// first column the starting point) and the eigenvalues of `K`.
#[derive(Debug, Clone)]
pub struct PedmdReconstructions {
    /// The single reconstruction (first column the true `x_1`), as used for the literature
    /// metrics.
    pub single: Mat<f64>,
    /// The noisy reconstructions, one per noisy initial condition (first column that initial
    /// condition), in the sampler's order.
    pub noisy: Vec<Mat<f64>>,
    /// Eigenvalues of the fitted `K` (order of `koopman_linalg::Eigen`).
    pub eigenvalues_before: Vec<koopman_linalg::c64>,
    /// Eigenvalues after the filter policy (`koopman_linalg::FilteredRollout::eigenvalues_after`:
    /// the unchanged list for `FilterPolicy::None`).
    pub eigenvalues_after: Vec<koopman_linalg::c64>,
}

/// [`evaluate_pedmd`] that also returns each letter's reconstructions and eigenvalues
/// ([`PedmdReconstructions`]), so callers need not re-fit for plots. The [`LetterResult`]s are
/// identical to those of [`evaluate_pedmd`] (same code path); the extra cost is one explicit
/// batched rollout of the `count` noisy initial conditions (stored) and one `k x k`
/// eigen-decomposition per letter.
///
/// # Errors
/// As [`evaluate_pedmd`]; eigen-decomposition errors (as [`Error::PolyEdmd`]).
pub fn evaluate_pedmd_with_reconstructions(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
) -> Result<Vec<(LetterResult, PedmdReconstructions)>> {
    evaluate_pedmd_with_reconstructions_fit(protocol, letters, degree, policy, PedmdFit::Clean)
}

/// [`evaluate_pedmd_with_reconstructions`] with the given [`PedmdFit`].
///
/// # Errors
/// As [`evaluate_pedmd_with_reconstructions`].
pub fn evaluate_pedmd_with_reconstructions_fit(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
    fit: PedmdFit,
) -> Result<Vec<(LetterResult, PedmdReconstructions)>> {
    per_letter(protocol, letters, degree, fit, |letter, model| {
        let mut recon = PedmdReconstructions {
            single: Mat::zeros(0, 0),
            noisy: Vec::new(),
            eigenvalues_before: Vec::new(),
            eigenvalues_after: Vec::new(),
        };
        let result = evaluate_pedmd_letter(protocol, letter, model, policy, Some(&mut recon))?;
        Ok((result, recon))
    })
}

fn evaluate_pedmd_letter(
    protocol: &Protocol,
    letter: &Letter,
    model: &PolyEdmdModel,
    policy: FilterPolicy,
    recon: Option<&mut PedmdReconstructions>,
) -> poly_edmd::Result<LetterResult> {
    let x = letter.traj.as_ref();
    let (n, t) = (x.nrows(), x.ncols());
    let steps = t - 1;
    let dict = &model.dictionary;
    let k = dict.len();
    let truth_g = dict.lift(x.subcols(1, steps))?;
    let noisy_ics = protocol
        .sampler()
        .sample_column(x, 0, metrics::stream_for_name(&letter.name))
        .expect("letter trajectories are finite and non-empty");
    // Filtering = rolling out the filtered operator K_f, so every policy runs the same way.
    let (filtered, n_filtered) = model.with_filter(policy)?;
    let x1: Vec<f64> = (0..n).map(|i| x[(i, 0)]).collect();
    // The same computation with or without `recon`, so both public functions return identical
    // results; the stored noisy reconstructions come from a separate explicit rollout.
    let errors = letter_errors(&filtered, &x1, noisy_ics.as_ref(), truth_g.as_ref())?;
    let literature = literature_metrics(letter, errors.single_traj.as_ref(), &errors.single);
    if let Some(r) = recon {
        r.noisy = explicit_rollouts(&filtered, noisy_ics.as_ref(), steps)?;
        // Eigenvalues of K before and after the policy (one eigen-decomposition of k x k).
        let z0 = model.dictionary.lift_point(&x1)?;
        let f = koopman_linalg::filtered_rollout(model.k(), &z0, 1, policy)?;
        r.eigenvalues_before = f.eigenvalues_before;
        r.eigenvalues_after = f.eigenvalues_after;
        r.single = errors.single_traj;
    }
    Ok(LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: errors.single,
        noisy: errors.noisy,
        literature,
        rank: model.fit.rank,
        observables: k,
        n_filtered,
        samples: t,
    })
}

/// Errors of one letter: the single reconstruction's, the aggregate (mean) of the noisy ones',
/// and the single reconstruction in measurement space (`n x T`, first column `x_1`).
#[derive(Debug, Clone, PartialEq)]
struct LetterErrors {
    single: Errors,
    noisy: Errors,
    single_traj: Mat<f64>,
}

/// Largest conditioning `cond_r = s_1 / s_r` of the fit (kept singular values of `Y1`) for which
/// [`evaluate_pedmd`] evaluates the noisy errors by the centred route (see its doc); above it the
/// explicit route (every noisy initial condition rolled out) is kept. For such
/// ill-conditioned fits the noisy errors depend on rounding far above `1e-9` whatever the route:
/// for the straight `Line` (`cond_r` 1e8 at degree 3, 5e8 at degree 4) the two routes differ by
/// 1.0e-6 and 1.3e-5 relative; against a double-double reference rollout the explicit route is
/// off by 1.3e-6 and 1.5e-5 (the centred one by 3.3e-7 and 3.3e-6), while with noise 1e-7 the
/// centred one is the worse (2.2e-4 against 3.6e-6 at degree 4). Keeping the reference route
/// there (as `poly_edmd::QR_FIT_MAX_COND` does for the fit) keeps the published values
/// independent of the optimisation. Every other LASA fit has `cond_r <= 4.9e5`, where the two
/// routes agree to `<= 1.7e-11` relative (`<= 2.5e-9` with noise 1e-7).
pub const CENTRED_MAX_COND: f64 = 1e6;

/// The errors of one letter: [`centred_errors`] when the fit is well conditioned
/// ([`CENTRED_MAX_COND`]) and the centred route certifies that no noisy reconstruction can have
/// diverged, otherwise [`explicit_errors`] (exact per-reconstruction divergence typing). The
/// single errors and reconstruction are bit-identical on both routes.
fn letter_errors(
    model: &PolyEdmdModel,
    x1: &[f64],
    noisy_ics: MatRef<'_, f64>,
    truth_g: MatRef<'_, f64>,
) -> poly_edmd::Result<LetterErrors> {
    let s = &model.fit.singular_values;
    if s[0] <= CENTRED_MAX_COND * s[model.fit.rank - 1] {
        if let Some(e) = centred_errors(model, x1, noisy_ics, truth_g)? {
            return Ok(e);
        }
    }
    explicit_errors(model, x1, noisy_ics, truth_g)
}

/// The reference evaluation: all `1 + count` reconstructions rolled out explicitly as one batch
/// (one `(1 + count) x k` by `k x k` product per step), their squared errors computed in the
/// product kernel and classified per step (exact divergence typing), the noisy ones aggregated by
/// `metrics::aggregate_mean`.
fn explicit_errors(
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
        single: Errors {
            pred: pred[0],
            lin: lin[0],
        },
        noisy: Errors {
            pred: metrics::aggregate_mean(&pred[1..]),
            lin: metrics::aggregate_mean(&lin[1..]),
        },
        single_traj: single,
    })
}

/// The noisy reconstructions in measurement space, one `n x T` matrix per initial condition
/// (first column that initial condition), rolled out explicitly as one batch.
fn explicit_rollouts(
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

/// Largest per-step total squared error (summed over the noisy reconstructions, all `k`
/// monomials) up to which [`centred_errors`] certifies that no reconstruction diverged; `f64`
/// overflows at ~1.8e308, so the margin of ~1e58 covers any rounding difference between the
/// centred and the explicit evaluation.
const CERTIFIED_MAX_STEP_SUM: f64 = 1e250;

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
/// total (all monomials) is at most `CERTIFIED_MAX_STEP_SUM` (so finite, not NaN). Then every
/// noisy rollout's squared error at every step is at most that total (a sum of non-negative
/// terms), so each of its entries is below `~1e125 + |y|` and neither those entries, their errors
/// nor the per-rollout sums over the steps can overflow or turn non-finite: the explicit
/// evaluation would have found every noisy reconstruction finite too. The noisy aggregate is then
/// `Finite` with `sum = (1 / c) sum_m total_m / width` (`width` = `k` for `E_lin`, `n` for
/// `E_pred`) and `mean = sum / steps`, equal to the explicit mean of the per-reconstruction
/// errors up to rounding. The single reconstruction is classified as in [`explicit_errors`].
fn centred_errors(
    model: &PolyEdmdModel,
    x1: &[f64],
    noisy_ics: MatRef<'_, f64>,
    truth_g: MatRef<'_, f64>,
) -> poly_edmd::Result<Option<LetterErrors>> {
    let dict = &model.dictionary;
    let (n, k, count, steps) = (x1.len(), dict.len(), noisy_ics.ncols(), truth_g.ncols());
    if noisy_ics.nrows() != n {
        return Err(poly_edmd::Error::DimensionMismatch {
            expected: n,
            got: noisy_ics.nrows(),
        });
    }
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
    let Some(r) = householder_r(&mut dv, count, varying.len()) else {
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
        // Per-row partial sums of squares over the columns (independent lanes, so the loop
        // vectorises), then summed over the rows.
        spread_all.fill(0.0);
        spread_lin.fill(0.0);
        for j in 0..k {
            let col = z
                .col(j)
                .try_as_col_major()
                .expect("rollout rows are contiguous per column")
                .as_slice();
            let acc = if lr.contains(&j) {
                &mut spread_lin
            } else {
                &mut spread_all
            };
            for (a, &v) in acc.iter_mut().zip(&col[2..]) {
                *a += v * v;
            }
        }
        let spread_lin: f64 = spread_lin.iter().sum();
        let spread_all: f64 = spread_all.iter().sum::<f64>() + spread_lin;
        let total_all = c * sq_all[1] + spread_all;
        let total_linear = c * sq_linear[1] + spread_lin;
        // Sums of squares, so `total_linear <= total_all`; NaN is not certified either.
        if total_all.is_nan() || total_all > CERTIFIED_MAX_STEP_SUM {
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
        single: Errors {
            pred: single_pred.finish()[0],
            lin: single_lin.finish()[0],
        },
        noisy: Errors {
            pred: noisy(sum_pred),
            lin: noisy(sum_lin),
        },
        single_traj: single,
    }))
}

/// The triangular factor of a Householder QR of the column-major `rows x cols` matrix `a`
/// (overwritten): `R` (`p x cols`, `p = min(rows, cols)`, row-major) with `R^T R = A^T A` up to
/// rounding (backward stable). A zero column is skipped (identity reflection), so rank-deficient
/// inputs (the constant monomial's deviations are exactly zero) are fine. `None` if a column norm
/// or a reflector is not finite.
fn householder_r(a: &mut [f64], rows: usize, cols: usize) -> Option<Vec<f64>> {
    debug_assert_eq!(a.len(), rows * cols);
    let p = rows.min(cols);
    let mut r = vec![0.0; p * cols];
    for c in 0..p {
        let (head, tail) = a.split_at_mut((c + 1) * rows);
        let v = &mut head[c * rows + c..];
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !norm.is_finite() {
            return None;
        }
        let row = &mut r[c * cols..(c + 1) * cols];
        if norm == 0.0 {
            for (l, col) in tail.chunks_exact(rows).enumerate() {
                row[c + 1 + l] = col[c];
            }
            continue;
        }
        // v = x - alpha e_1 with alpha = -sign(x_1) ||x|| (no cancellation); H = I - beta v v^T,
        // beta = 2 / (v^T v) = -1 / (alpha v_1).
        let alpha = if v[0] > 0.0 { -norm } else { norm };
        v[0] -= alpha;
        let beta = -1.0 / (alpha * v[0]);
        if !beta.is_finite() {
            return None;
        }
        row[c] = alpha;
        for (l, col) in tail.chunks_exact_mut(rows).enumerate() {
            let col = &mut col[c..];
            let w = beta * v.iter().zip(col.iter()).map(|(a, b)| a * b).sum::<f64>();
            for (x, &vi) in col.iter_mut().zip(v.iter()) {
                *x -= w * vi;
            }
            row[c + 1 + l] = col[0];
        }
    }
    Some(r)
}

/// Literature metrics of a measurement-space reconstruction (`n x T`, scaled units, first column
/// the starting point) against the letter, both mapped to dataset units. `None` if the
/// reconstruction's errors diverged or a metric rejects the input (non-finite values).
#[must_use]
pub fn literature_metrics(
    letter: &Letter,
    reconstruction: MatRef<'_, f64>,
    errors: &Errors,
) -> Option<LiteratureMetrics> {
    if errors.pred.is_diverged() {
        return None;
    }
    let a = letter.scaling.invert(reconstruction);
    let b = letter.traj_dataset_units();
    LiteratureMetrics::compute(a.as_ref(), b.as_ref(), letter.dt).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ProtocolParams;

    fn letters() -> (Protocol, Vec<Letter>) {
        // Two synthetic shapes (the crate example's): a line in x, a sine in y.
        let shapes: Vec<lasa::Shape> = ["Angle", "Sine"]
            .iter()
            .map(|&name| lasa::Shape {
                name: name.into(),
                demos: vec![lasa::Demo {
                    pos: Mat::from_fn(2, 1000, |i, j| {
                        let s = 1.0 - j as f64 / 999.0;
                        if i == 0 {
                            10.0 * s
                        } else {
                            5.0 * (3.0 * s).sin()
                        }
                    }),
                    vel: Mat::zeros(2, 1000),
                    acc: Mat::zeros(2, 1000),
                    t: (0..1000).map(|j| j as f64 * 0.01).collect(),
                    dt: 0.01,
                }],
            })
            .collect();
        let protocol = ProtocolParams {
            shapes: vec!["Angle".into(), "Sine".into()],
            ..Default::default()
        }
        .check()
        .unwrap();
        let letters = protocol.prepare(&shapes).unwrap();
        (protocol, letters)
    }

    #[test]
    fn noisy_pedmd_fit_is_the_explicit_stacked_least_squares() {
        // Reference: the stack written out by hand, every sample of the letter perturbed by
        // sigma z, z from ChaCha8(seed) on the letter's stream, copy by copy, sample by sample,
        // component by component (the draws of aDMD's noisy-codes fit), lifted, shifted within
        // each copy, and K = Y2 pinv(Y1) by the truncated SVD.
        use rand::SeedableRng;
        use rand_distr::Distribution;
        let (protocol, letters) = letters();
        let noisy = metrics::NoisyFitParams {
            copies: 10,
            sigma: 0.015,
            seed: 7,
            column_budget: None,
        }
        .check()
        .unwrap();
        // The synthetic letter, and a real one (LASA's GShape under the default protocol).
        let real = ProtocolParams::default()
            .check()
            .unwrap()
            .prepare(&lasa_shapes())
            .unwrap();
        let gshape = real.iter().find(|l| l.name == "GShape").unwrap();
        for (degree, letter) in [(3, &letters[0]), (4, &letters[0]), (3, gshape), (4, gshape)] {
            let method = PolyEdmdParams::new(degree)
                .truncation(protocol.params().truncation)
                .check()
                .unwrap();
            let x = letter.traj.as_ref();
            let (n, t) = (x.nrows(), x.ncols());
            let model = fit_pedmd_letter(&method, letter, PedmdFit::Noisy(noisy)).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
            rng.set_stream(metrics::stream_for_name(&letter.name));
            let mut blocks = vec![x.to_owned()];
            for _ in 0..10 {
                let mut c = Mat::<f64>::zeros(n, t);
                for j in 0..t {
                    for i in 0..n {
                        let z: f64 = rand_distr::StandardNormal.sample(&mut rng);
                        c[(i, j)] = x[(i, j)] + 0.015 * z;
                    }
                }
                blocks.push(c);
            }
            let dict = &model.dictionary;
            let k = dict.len();
            let mut y1 = Mat::<f64>::zeros(k, 11 * (t - 1));
            let mut y2 = Mat::<f64>::zeros(k, 11 * (t - 1));
            for (b, blk) in blocks.iter().enumerate() {
                let g = dict.lift(blk.as_ref()).unwrap();
                y1.subcols_mut(b * (t - 1), t - 1)
                    .copy_from(g.subcols(0, t - 1));
                y2.subcols_mut(b * (t - 1), t - 1)
                    .copy_from(g.subcols(1, t - 1));
            }
            let reference =
                koopman_linalg::fit_dmd(y1.as_ref(), y2.as_ref(), protocol.params().truncation)
                    .unwrap();
            let s = &reference.singular_values;
            let rcond = s[s.len() - 1] / s[0];
            // The Gram route's first-order error bound, eps / rcond^2 (or exact: the stack route).
            let tol = (100.0 * f64::EPSILON / (rcond * rcond)).max(1e-12);
            let d = (&model.fit.k - &reference.k).norm_max() / reference.k.norm_max();
            assert!(d <= tol, "degree {degree}: K differs by {d:e} > {tol:e}");
            // Below the certification threshold the fit is the stack itself, bit for bit
            // (measured: the synthetic letter's degree 4, rcond 4.7e-5; elsewhere <= 1.6e-11).
            if rcond < koopman_linalg::GRAM_MIN_RCOND {
                assert_eq!(d, 0.0);
            }
            assert_eq!(model.fit.rank, reference.rank);
            // The clean fit differs: the copies do enter.
            let clean = method.fit(x).unwrap();
            assert!((&clean.fit.k - &reference.k).norm_max() > 1e3 * tol);
        }
        // The evaluation over every letter uses exactly this fit, over all T samples.
        let results = evaluate_pedmd_fit(
            &protocol,
            &letters,
            3,
            FilterPolicy::None,
            PedmdFit::Noisy(noisy),
        )
        .unwrap();
        assert!(results.iter().all(|r| r.samples == letters[0].traj.ncols()));
    }

    #[test]
    fn reconstructions_match_the_table_path_and_single_rollouts() {
        let (protocol, letters) = letters();
        for degree in [3, 4] {
            let plain = evaluate_pedmd(&protocol, &letters, degree, FilterPolicy::None).unwrap();
            let with = evaluate_pedmd_with_reconstructions(
                &protocol,
                &letters,
                degree,
                FilterPolicy::None,
            )
            .unwrap();
            assert_eq!(plain.len(), with.len());
            for ((p, (r, rec)), letter) in plain.iter().zip(&with).zip(&letters) {
                assert_eq!(p, r, "same results as evaluate_pedmd");
                let x = letter.traj.as_ref();
                let t = x.ncols();
                let model = PolyEdmdParams::new(degree).check().unwrap().fit(x).unwrap();
                let k = model.dictionary.len();
                assert_eq!(rec.eigenvalues_before.len(), k);
                assert_eq!(rec.eigenvalues_after, rec.eigenvalues_before);
                assert_eq!(rec.noisy.len(), protocol.sampler().params().count);
                // Every stored reconstruction equals, bit for bit, the batched rollout of its
                // start alone (rows of the kernel are independent; the kernel itself is checked
                // against `reconstruct` in poly-edmd).
                let ics = std::iter::once(&rec.single).chain(&rec.noisy);
                for m in ics {
                    assert_eq!((m.nrows(), m.ncols()), (2, t));
                    let x0 = m.subcols(0, 1);
                    let mut alone = Mat::<f64>::zeros(2, t);
                    alone.col_mut(0).copy_from(x0.col(0));
                    model
                        .rollout_batch(x0, t - 1, |s, z| {
                            alone[(0, s)] = z[(0, 1)];
                            alone[(1, s)] = z[(0, 2)];
                        })
                        .unwrap();
                    assert_eq!(m, &alone, "{}", letter.name);
                }
                assert_eq!(rec.single[(0, 0)], x[(0, 0)]);
                // The single error recomputed from the stored reconstruction.
                let e = metrics::e_pred(rec.single.subcols(1, t - 1), x.subcols(1, t - 1));
                let (a, b) = (e.sum().unwrap(), r.single.pred.sum().unwrap());
                assert!((a - b).abs() <= 1e-12 * b.abs().max(1e-300), "{a} vs {b}");
            }
        }
    }

    /// The letter's inputs to [`letter_errors`]: filtered-free model, `x_1`, noisy ICs, truth.
    fn inputs(
        protocol: &Protocol,
        letter: &Letter,
        degree: usize,
    ) -> (PolyEdmdModel, Vec<f64>, Mat<f64>, Mat<f64>) {
        let x = letter.traj.as_ref();
        let model = PolyEdmdParams::new(degree)
            .truncation(protocol.params().truncation)
            .check()
            .unwrap()
            .fit(x)
            .unwrap();
        let truth = model.dictionary.lift(x.subcols(1, x.ncols() - 1)).unwrap();
        let ics = protocol
            .sampler()
            .sample_column(x, 0, metrics::stream_for_name(&letter.name))
            .unwrap();
        let x1 = (0..x.nrows()).map(|i| x[(i, 0)]).collect();
        (model, x1, ics, truth)
    }

    /// Relative difference of two finite noisy aggregates (sum and mean).
    fn rel_diff(a: Measured, b: Measured) -> f64 {
        let (a, b) = (a.finite().unwrap(), b.finite().unwrap());
        assert_eq!(a.steps, b.steps);
        let r = |x: f64, y: f64| (x - y).abs() / y.abs().max(f64::MIN_POSITIVE);
        r(a.sum, b.sum).max(r(a.mean, b.mean))
    }

    /// The fit's `cond_r`, as tested by [`letter_errors`].
    fn cond(model: &PolyEdmdModel) -> f64 {
        let s = &model.fit.singular_values;
        s[0] / s[model.fit.rank - 1]
    }

    /// Checks the centred route against the explicit one for every well-conditioned letter
    /// (`cond_r <= CENTRED_MAX_COND`, the ones `letter_errors` sends to it) and degree 3 and 4,
    /// and that `letter_errors` takes it; returns the largest relative difference of the noisy
    /// aggregates and the number of letters compared.
    fn compare_routes(protocol: &Protocol, letters: &[Letter]) -> (f64, usize) {
        let (mut worst, mut compared) = (0.0f64, 0);
        for degree in [3, 4] {
            for letter in letters {
                let (model, x1, ics, truth) = inputs(protocol, letter, degree);
                if cond(&model) > CENTRED_MAX_COND {
                    continue;
                }
                compared += 1;
                let explicit = explicit_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
                let centred = centred_errors(&model, &x1, ics.as_ref(), truth.as_ref())
                    .unwrap()
                    .expect("certified");
                assert_eq!(centred.single, explicit.single, "{}", letter.name);
                assert_eq!(centred.single_traj, explicit.single_traj, "{}", letter.name);
                let chosen = letter_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
                assert_eq!(chosen, centred, "{}", letter.name);
                for (c, e) in [
                    (centred.noisy.pred, explicit.noisy.pred),
                    (centred.noisy.lin, explicit.noisy.lin),
                ] {
                    worst = worst.max(rel_diff(c, e));
                }
            }
        }
        (worst, compared)
    }

    fn lasa_shapes() -> Vec<lasa::Shape> {
        let lasa = lasa::Lasa::open_default().expect("LASA dataset (run `cargo xtask fetch-data`)");
        lasa.single_stroke().expect("LASA files")
    }

    #[test]
    fn centred_route_matches_the_explicit_one_on_lasa() {
        // The 26 LASA letters under the default protocol (the table's inputs), all but the two
        // `Line` fits well conditioned. Tolerance 1e-9 relative (the table's reproducibility
        // target); measured worst 1.7e-11.
        let protocol = ProtocolParams::default().check().unwrap();
        let letters = protocol.prepare(&lasa_shapes()).unwrap();
        let (worst, compared) = compare_routes(&protocol, &letters);
        assert_eq!(compared, 50);
        assert!(worst <= 1e-9, "{worst:e}");
    }

    #[test]
    fn centred_route_matches_the_explicit_one_with_tiny_errors() {
        // Noise sigma 1e-7 instead of 0.05: the noisy errors are then ~1e-14 of the squared
        // norms that the uncentred form `tr(S_m) - 2 y.K^m s + c ||y||^2` would cancel; the
        // centred form has none. What remains is the rounding of the mean, amplified by K^m and
        // coherent over the 100 ICs (`centred_errors`: ~ eps ||K^m|| ||zb|| / ||e_m||): measured
        // worst 2.5e-9 (Angle, degree 4, cond_r 3.8e5; 2.2e-9 against a double-double
        // reference, where the explicit route is off by 3e-10), tolerance 1e-8.
        let protocol = ProtocolParams {
            noise_sigma: 1e-7,
            ..Default::default()
        }
        .check()
        .unwrap();
        let letters = protocol.prepare(&lasa_shapes()).unwrap();
        let (worst, compared) = compare_routes(&protocol, &letters);
        assert_eq!(compared, 50);
        assert!(worst <= 1e-8, "{worst:e}");
    }

    #[test]
    fn ill_conditioned_and_uncertified_letters_take_the_explicit_route() {
        let protocol = ProtocolParams::default().check().unwrap();
        let letters = protocol.prepare(&lasa_shapes()).unwrap();
        // The straight Line: cond_r > CENTRED_MAX_COND, explicit route.
        let line = letters.iter().find(|l| l.name == "Line").unwrap();
        let (model, x1, ics, truth) = inputs(&protocol, line, 4);
        assert!(cond(&model) > CENTRED_MAX_COND);
        let explicit = explicit_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
        let got = letter_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
        assert_eq!(got, explicit);
        // A well-conditioned letter with K scaled up: by 30 the rollouts stay finite but the
        // step totals pass the certificate's bound (1e250) before step 99; by 1e4 they
        // overflow. Neither may certify, and `letter_errors` must return the explicit result,
        // with its exact divergence typing.
        let gshape = letters.iter().find(|l| l.name == "GShape").unwrap();
        for (scale, diverges) in [(30.0, false), (1e4, true)] {
            let (mut model, x1, ics, truth) = inputs(&protocol, gshape, 3);
            assert!(cond(&model) <= CENTRED_MAX_COND);
            model.fit.k = Mat::from_fn(model.fit.k.nrows(), model.fit.k.ncols(), |i, j| {
                scale * model.fit.k[(i, j)]
            });
            let centred = centred_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
            assert!(centred.is_none(), "scale {scale}: must not certify");
            let explicit = explicit_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
            let got = letter_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
            // Debug text: the diverged single reconstruction holds NaN (never `==`).
            assert_eq!(format!("{got:?}"), format!("{explicit:?}"));
            for noisy in [got.noisy.lin, got.noisy.pred] {
                assert_eq!(noisy.is_diverged(), diverges, "scale {scale}: {noisy:?}");
                if let Measured::Diverged(d) = noisy {
                    assert_eq!((d.diverged, d.total), (100, 100));
                    assert!(d.first_step > 1, "{d:?}");
                }
            }
        }
    }

    #[test]
    fn householder_factor_reproduces_the_gram_matrix() {
        // R^T R = A^T A for a random tall matrix with a zero column (as the constant monomial's
        // deviations), and for a wide one (p = rows < cols).
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for (rows, cols) in [(100, 15), (7, 4), (3, 5)] {
            let a: Vec<f64> = (0..rows * cols)
                .map(|i| if i < rows { 0.0 } else { rnd() })
                .collect();
            let r = householder_r(&mut a.clone(), rows, cols).unwrap();
            let p = rows.min(cols);
            assert_eq!(r.len(), p * cols);
            for i in 0..cols {
                for l in 0..cols {
                    let ata: f64 = (0..rows).map(|j| a[i * rows + j] * a[l * rows + j]).sum();
                    let rtr: f64 = (0..p).map(|j| r[j * cols + i] * r[j * cols + l]).sum();
                    assert!((ata - rtr).abs() <= 1e-13 * rows as f64, "{rows}x{cols}");
                }
                // Upper triangular.
                for j in i + 1..p {
                    assert_eq!(r[j * cols + i], 0.0);
                }
            }
        }
        assert!(householder_r(&mut [f64::INFINITY, 1.0], 2, 1).is_none());
    }

    #[test]
    fn filtered_eigenvalues_are_reported() {
        let (protocol, letters) = letters();
        let policy = FilterPolicy::Stabilize { tol: 1e-6 };
        let with = evaluate_pedmd_with_reconstructions(&protocol, &letters, 3, policy).unwrap();
        for (r, rec) in &with {
            assert_eq!(rec.eigenvalues_after.len(), rec.eigenvalues_before.len());
            let unstable = rec
                .eigenvalues_before
                .iter()
                .filter(|l| l.norm() > 1.0 + 1e-6)
                .count();
            assert_eq!(r.n_filtered, unstable);
            assert!(rec.eigenvalues_after.iter().all(|l| l.norm() <= 1.0 + 1e-6));
        }
    }
}
