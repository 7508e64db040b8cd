//! Per-letter evaluation results (shared by every method) and the pEDMD evaluation.

use faer::{Mat, MatRef};
use koopman_linalg::FilterPolicy;
use metrics::{BatchErrorAccumulator, LiteratureMetrics, Measured};
use poly_edmd::{PolyEdmdModel, PolyEdmdParams};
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
}

/// Evaluates polynomial eDMD of the given degree on every letter (each fitted on itself), in
/// parallel across letters: fit `K` on the letter, reconstruct `T-1` steps from `x_1` and from
/// the protocol's noisy initial conditions (stream `metrics::stream_for_name(name)`), and measure
/// `E_pred`, `E_lin` (monomial space) and the literature metrics.
///
/// The single and all noisy reconstructions run as one batched rollout (one
/// `(1 + noisy_ics) x k` by `k x k` product per step); a filter policy other than [`FilterPolicy::None`]
/// replaces `K` by the filtered operator first (`koopman_linalg::filtered_operator`).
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
    per_letter(protocol, letters, degree, |letter, model| {
        evaluate_pedmd_letter(protocol, letter, model, policy, None)
    })
}

/// Fits polynomial eDMD of `degree` to every letter (in parallel) and applies `f` to each fitted
/// model; errors name the letter.
fn per_letter<T: Send>(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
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
            let model = method.fit(letter.traj.as_ref()).map_err(pe)?;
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
/// identical to those of [`evaluate_pedmd`] (same code path); the extra cost is storing the
/// `count` noisy reconstructions and one `k x k` eigen-decomposition per letter.
///
/// # Errors
/// As [`evaluate_pedmd`]; eigen-decomposition errors (as [`Error::PolyEdmd`]).
pub fn evaluate_pedmd_with_reconstructions(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
) -> Result<Vec<(LetterResult, PedmdReconstructions)>> {
    per_letter(protocol, letters, degree, |letter, model| {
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
    mut recon: Option<&mut PedmdReconstructions>,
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
    let errors = explicit_errors(
        &filtered,
        &x1,
        noisy_ics.as_ref(),
        truth_g.as_ref(),
        recon.as_deref_mut().map(|r| &mut r.noisy),
    )?;
    let single_errors = Errors {
        pred: errors.pred[0],
        lin: errors.lin[0],
    };
    let noisy = Errors {
        pred: metrics::aggregate_mean(&errors.pred[1..]),
        lin: metrics::aggregate_mean(&errors.lin[1..]),
    };
    let literature = literature_metrics(letter, errors.single.as_ref(), &single_errors);
    if let Some(r) = recon {
        // Eigenvalues of K before and after the policy (one eigen-decomposition of k x k).
        let z0 = model.dictionary.lift_point(&x1)?;
        let f = koopman_linalg::filtered_rollout(model.k(), &z0, 1, policy)?;
        r.eigenvalues_before = f.eigenvalues_before;
        r.eigenvalues_after = f.eigenvalues_after;
        r.single = errors.single;
    }
    Ok(LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: single_errors,
        noisy,
        literature,
        rank: model.fit.rank,
        observables: k,
        n_filtered,
    })
}

/// Errors of the single (index 0) and the noisy (indices `1..=count`) reconstructions of one
/// letter, and the single reconstruction in measurement space (`n x T`, first column `x_1`).
struct LetterErrors {
    lin: Vec<Measured>,
    pred: Vec<Measured>,
    single: Mat<f64>,
}

/// The reference evaluation: all `1 + count` reconstructions rolled out explicitly as one batch
/// (one `(1 + count) x k` by `k x k` product per step), their squared errors computed in the
/// product kernel and classified per step (exact divergence typing).
fn explicit_errors(
    model: &PolyEdmdModel,
    x1: &[f64],
    noisy_ics: MatRef<'_, f64>,
    truth_g: MatRef<'_, f64>,
    mut noisy_out: Option<&mut Vec<Mat<f64>>>,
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
    if let Some(out) = noisy_out.as_deref_mut() {
        *out = (0..count)
            .map(|b| {
                let mut r = Mat::<f64>::zeros(n, truth_g.ncols() + 1);
                for i in 0..n {
                    r[(i, 0)] = noisy_ics[(i, b)];
                }
                r
            })
            .collect();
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
        if let Some(out) = noisy_out.as_deref_mut() {
            for (b, r) in out.iter_mut().enumerate() {
                for i in 0..n {
                    r[(i, m)] = z[(b + 1, lr.start + i)];
                }
            }
        }
    })?;
    Ok(LetterErrors {
        lin: lin.finish(),
        pred: pred.finish(),
        single,
    })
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
