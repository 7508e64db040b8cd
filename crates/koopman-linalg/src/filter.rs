//! Eigenmode filtering of a Koopman rollout (the paper's "Eigenmode Filtering" section).

use faer::{c64, Mat, MatRef};

use crate::eigen::{eigen, modal_sum, rollout, Block, Eigen};
use crate::error::{check_matrix, check_slice, Error, Result};

/// What to do with unstable modes, `|lambda| > 1 + tol`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum FilterPolicy {
    /// No filtering: the plain [`rollout`].
    #[default]
    None,
    /// The paper: remove the unstable modes from the modal sum (`sum_{f in F} a_f lambda_f^m v_f`).
    Drop {
        /// Tolerance above 1 (finite, `>= 0`).
        tol: f64,
    },
    /// Project unstable eigenvalues onto the unit circle, `lambda -> lambda / |lambda|`, amplitudes
    /// and modes kept.
    Stabilize {
        /// Tolerance above 1 (finite, `>= 0`).
        tol: f64,
    },
}

impl FilterPolicy {
    /// Validates the tolerance.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite `tol`.
    pub fn check(self) -> Result<Self> {
        match self {
            FilterPolicy::Drop { tol } | FilterPolicy::Stabilize { tol }
                if !(tol.is_finite() && tol >= 0.0) =>
            {
                Err(Error::InvalidParameter {
                    what: "filter tol",
                    value: tol,
                    why: "must be finite and >= 0",
                })
            }
            p => Ok(p),
        }
    }
}

/// A rollout with its filtering report.
#[derive(Debug, Clone)]
pub struct FilteredRollout {
    /// Columns `z_1, ..., z_steps` (`n x steps`), real.
    pub trajectory: Mat<f64>,
    /// Eigenvalues of `K` (order of [`Eigen`]).
    pub eigenvalues_before: Vec<c64>,
    /// Eigenvalues used: `Drop` lists only the kept ones; `Stabilize` the modified list (same length);
    /// `None` the unchanged list.
    pub eigenvalues_after: Vec<c64>,
    /// Number of eigenvalues dropped or stabilised (a conjugate pair counts 2).
    pub n_filtered: usize,
}

/// Eigenvalues after the policy and the kept mask (conjugate pairs decided together).
fn apply_policy(eig: &Eigen, policy: FilterPolicy) -> Result<(Vec<c64>, Vec<bool>, usize)> {
    let mut mu = eig.eigenvalues.clone();
    let mut keep = vec![true; eig.dim()];
    let mut n_filtered = 0;
    for b in eig.blocks()? {
        let (j, len) = match b {
            Block::Real(j) => (j, 1),
            Block::Pair(j) => (j, 2),
        };
        let r = eig.eigenvalues[j].norm();
        match policy {
            FilterPolicy::None => {}
            FilterPolicy::Drop { tol } if r > 1.0 + tol => {
                keep[j..j + len].iter_mut().for_each(|k| *k = false);
                n_filtered += len;
            }
            FilterPolicy::Stabilize { tol } if r > 1.0 + tol => {
                for m in &mut mu[j..j + len] {
                    *m /= r;
                }
                n_filtered += len;
            }
            _ => {}
        }
    }
    Ok((mu, keep, n_filtered))
}

/// Rollout `z_m`, `m = 1..=steps`, from `z0` with eigenmode filtering.
///
/// `None` is the direct [`rollout`] (eigenvalues still computed and reported); `Drop` and `Stabilize`
/// use the modal sum `sum_j a_j mu_j^m v_j` with `V a = z0`, in real form (see
/// [`Eigen::amplitudes`]). For a `K` with no eigenvalue above `1 + tol` every policy equals the plain
/// rollout up to `~cond(V) eps` rounding.
///
/// # Errors
/// [`Error::ShapeMismatch`], [`Error::EmptyInput`], [`Error::NonFinite`], [`Error::InvalidParameter`],
/// [`Error::NoConvergence`], [`Error::SingularModes`] (only for `Drop`/`Stabilize`).
pub fn filtered_rollout(
    k: MatRef<'_, f64>,
    z0: &[f64],
    steps: usize,
    policy: FilterPolicy,
) -> Result<FilteredRollout> {
    let policy = policy.check()?;
    check_matrix(k, "K")?;
    check_slice(z0, "z0")?;
    if k.nrows() != k.ncols() || z0.len() != k.nrows() {
        return Err(Error::ShapeMismatch {
            what: format!(
                "K is {} x {} and z0 has length {}; need K square and z0.len() == K.nrows()",
                k.nrows(),
                k.ncols(),
                z0.len()
            ),
        });
    }
    let eig = eigen(k)?;
    let (mu, keep, n_filtered) = apply_policy(&eig, policy)?;
    let trajectory = match policy {
        FilterPolicy::None => rollout(k, z0, steps),
        _ => {
            let a = eig.amplitudes(z0)?;
            modal_sum(&eig, &mu, &a, &keep, steps)?
        }
    };
    let eigenvalues_after = mu
        .iter()
        .zip(&keep)
        .filter(|(_, &k)| k)
        .map(|(m, _)| *m)
        .collect();
    Ok(FilteredRollout {
        trajectory,
        eigenvalues_before: eig.eigenvalues,
        eigenvalues_after,
        n_filtered,
    })
}

/// The filtered operator `K_f = Re(V diag(mu) V^{-1})` (dropped modes get `mu = 0`), so that
/// `K_f^m z0` equals the filtered rollout. Returns `K_f` and the number of eigenvalues filtered.
///
/// # Errors
/// As [`filtered_rollout`]; [`Error::SingularModes`] if `V` is numerically singular.
pub fn filtered_operator(k: MatRef<'_, f64>, policy: FilterPolicy) -> Result<(Mat<f64>, usize)> {
    let policy = policy.check()?;
    let eig = eigen(k)?;
    let (mu, keep, n_filtered) = apply_policy(&eig, policy)?;
    let n = eig.dim();
    // Column c of K_f is K_f e_c = sum_j a_j(e_c) mu_j v_j.
    let mut out = Mat::<f64>::zeros(n, n);
    let all = eig.amplitudes_many(Mat::<f64>::identity(n, n))?;
    for (c, a) in all.iter().enumerate() {
        let col = modal_sum(&eig, &mu, a, &keep, 1)?;
        for i in 0..n {
            out[(i, c)] = col[(i, 0)];
        }
    }
    Ok((out, n_filtered))
}
