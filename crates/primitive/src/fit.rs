//! The fit: padded demo -> delay windows -> goal-relative observables (clean and noisy) ->
//! `K` by least squares with a spectral-radius cap.

use autoencoder::dense::Tape;
use autoencoder::Autoencoder;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use koopman_linalg::{DmdFit, GramRoute, StableMethod, Truncation};
use serde::{Deserialize, Serialize};

use crate::encoder::FrozenEncoder;
use crate::error::check_finite;
use crate::params::{NoiseTargets, StateReadout, ValidPrimitiveParams};
use crate::primitive::{Modal, Primitive};
use crate::similarity::norm;
use crate::{Error, Result};

/// Fewest demo samples [`Primitive::fit`] accepts (two snapshot pairs).
pub const MIN_SAMPLES: usize = 3;

/// Smallest reciprocal condition number `sigma_min / sigma_max` of the stacked `Y1` for which
/// `K` is solved through the Gram matrices: koopman-linalg's (the one owner of the Gram route,
/// `koopman_linalg::fit_dmd_gram`), re-exported here for the crate's docs: the default of
/// `PrimitiveParams::gram_min_rcond`.
pub use koopman_linalg::GRAM_MIN_RCOND;

/// How `K` was solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitRoute {
    /// Cholesky of the Gram matrix (certified by `PrimitiveParams::gram_min_rcond`, default
    /// [`GRAM_MIN_RCOND`]).
    Gram,
    /// Truncated SVD of the stacked snapshot pairs.
    Stack,
}

/// What the fit did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Rank kept by the pseudo-inverse.
    pub rank: usize,
    /// Route used.
    pub route: FitRoute,
    /// Spectral radius of the unconstrained least-squares `K`.
    pub spectral_radius_unconstrained: f64,
    /// The cap `rho_max` ([`crate::PrimitiveParams::rho_max`]).
    pub rho_max: f64,
    /// Eigenvalues clipped by the stable fit (a pair counts 2).
    pub n_clipped: usize,
    /// `unchanged`, `clipped` or `eigenvalue_ls` (koopman-linalg's stable-fit path).
    pub stable_method: String,
    /// Noisy copies drawn and their weight.
    pub copies: usize,
    /// Weight of each noisy copy's pairs.
    pub copy_weight: f64,
    /// Windows per block (`T + goal_padding`).
    pub windows: usize,
}

/// The checks every fit makes on the demo and `dt`; returns the delays `d`.
pub(crate) fn check_demo(encoder: &FrozenEncoder, demo: MatRef<'_, f64>, dt: f64) -> Result<usize> {
    let (n, t) = (demo.nrows(), demo.ncols());
    let input_dim = encoder.input_dim();
    if n == 0 || !input_dim.is_multiple_of(n) {
        return Err(Error::DimMismatch {
            state_dim: n,
            input_dim,
        });
    }
    let d = input_dim / n - 1;
    if t < MIN_SAMPLES {
        return Err(Error::TooShort {
            samples: t,
            min: MIN_SAMPLES,
        });
    }
    if !dt.is_finite() {
        return Err(Error::NonFinite {
            what: "dt",
            index: 0,
        });
    }
    if dt <= 0.0 {
        return Err(Error::InvalidParameter {
            field: "dt",
            value: dt.to_string(),
            reason: "must be > 0",
        });
    }
    for j in 0..t {
        for i in 0..n {
            if !demo[(i, j)].is_finite() {
                return Err(Error::NonFinite {
                    what: "demo",
                    index: j * n + i,
                });
            }
        }
    }
    Ok(d)
}

/// Windows of the padded demo as rows, `N x n (d + 1)` row-major: window `j` holds padded
/// samples `j..=j + d`, oldest first; the padded demo is `d` copies of `x_0`, the demo, then
/// `pad` copies of its last sample.
pub(crate) fn padded_windows(xs: MatRef<'_, f64>, d: usize, pad: usize) -> (Vec<f64>, usize) {
    let (n, t) = (xs.nrows(), xs.ncols());
    let len = d + t + pad;
    let sample = |p: usize| -> usize { p.saturating_sub(d).min(t - 1) };
    let windows = t + pad;
    let mut rows = Vec::with_capacity(windows * n * (d + 1));
    for j in 0..windows {
        debug_assert!(j + d < len);
        for p in j..=j + d {
            let c = sample(p);
            rows.extend((0..n).map(|i| xs[(i, c)]));
        }
    }
    (rows, windows)
}

impl Primitive {
    /// Fits the primitive of one demonstration (`n x T`, columns = samples at period `dt`, in
    /// user units) with the frozen encoder of `model` (see the crate docs for the maths).
    ///
    /// # Errors
    /// [`Error::DimMismatch`] if `n` does not divide the encoder's input dimension;
    /// [`Error::TooShort`] below [`MIN_SAMPLES`]; [`Error::NonFinite`] for NaN/inf samples or
    /// `dt`; [`Error::InvalidParameter`] for `dt <= 0`; [`Error::DegenerateDemo`] for a constant
    /// demo; [`Error::NotContracting`] if the fitted `K` is not contracting; linear-algebra
    /// errors.
    pub fn fit(
        model: &Autoencoder,
        demo: MatRef<'_, f64>,
        dt: f64,
        params: &ValidPrimitiveParams,
    ) -> Result<Primitive> {
        let encoder = FrozenEncoder::from_model(model)?;
        Self::fit_frozen(encoder, demo, dt, params)
    }

    /// [`Primitive::fit`] with an already frozen encoder (no candle).
    ///
    /// # Errors
    /// As [`Primitive::fit`].
    pub fn fit_frozen(
        encoder: FrozenEncoder,
        demo: MatRef<'_, f64>,
        dt: f64,
        params: &ValidPrimitiveParams,
    ) -> Result<Primitive> {
        let p = params.get();
        if p.kind == crate::Kind::Rhythmic {
            return Self::fit_cycle(encoder, demo, dt, params);
        }
        let d = check_demo(&encoder, demo, dt)?;
        let (n, t) = (demo.nrows(), demo.ncols());
        let input_dim = encoder.input_dim();
        let c = p.scale_factor;
        let xs = Mat::from_fn(n, t, |i, j| demo[(i, j)] / c);
        let start: Vec<f64> = (0..n).map(|i| demo[(i, 0)]).collect();
        let goal: Vec<f64> = (0..n).map(|i| demo[(i, t - 1)]).collect();
        let gs: Vec<f64> = (0..n).map(|i| xs[(i, t - 1)]).collect();
        let extent = (0..t)
            .map(|j| norm(&(0..n).map(|i| demo[(i, j)] - goal[i]).collect::<Vec<_>>()))
            .fold(0.0, f64::max);
        if extent == 0.0 {
            return Err(Error::DegenerateDemo {
                distance: 0.0,
                min_span: p.min_span,
            });
        }
        let pad = p.goal_padding.unwrap_or(d);
        let (clean, windows) = padded_windows(xs.as_ref(), d, pad);
        let (copies, weight) = p.copies(windows);
        // The noisy copies of the windows, drawn by `metrics::NoisyFit` (copy by copy, window by
        // window, component by component: the windows are its states).
        let mut rows = clean.clone();
        if copies > 0 {
            rows.extend(
                p.noisy_fit()?
                    .perturb_column_major(&clean, copies, p.noise_stream),
            );
        }
        // The window resting at the goal, last.
        for _ in 0..=d {
            rows.extend_from_slice(&gs);
        }
        let total = rows.len() / input_dim;
        let mut tape = Tape::new();
        let codes = encoder.encode_rows(
            MatRef::from_row_major_slice(&rows, total, input_dim),
            &mut tape,
        );
        koopman_linalg::clear_upper_avx_state();
        let m = codes.ncols();
        let r = m + n;
        let goal_code: Vec<f64> = (0..m).map(|i| codes[(total - 1, i)]).collect();
        check_finite("encoder output", &goal_code)?;
        // Observables of row `q` (a window): [Phi(w) - Phi(w_g); newest(w) - g].
        let z_of = |q: usize, i: usize| -> f64 {
            if i < m {
                codes[(q, i)] - goal_code[i]
            } else {
                rows[q * input_dim + n * d + (i - m)] - gs[i - m]
            }
        };
        let blocks = copies + 1;
        let pairs = windows - 1;
        let mut y1 = Mat::<f64>::zeros(r, blocks * pairs);
        let mut y2 = Mat::<f64>::zeros(r, blocks * pairs);
        for b in 0..blocks {
            let s = if b == 0 { 1.0 } else { weight.sqrt() };
            for j in 0..pairs {
                let q = b * windows + j;
                for i in 0..r {
                    y1[(i, b * pairs + j)] = s * z_of(q, i);
                    let target = match p.noise_targets {
                        NoiseTargets::Both => q + 1,
                        NoiseTargets::Input => j + 1,
                    };
                    y2[(i, b * pairs + j)] = s * z_of(target, i);
                }
            }
        }
        check_finite(
            "observables",
            &(0..r).map(|i| y1[(i, 0)]).collect::<Vec<_>>(),
        )?;
        let z0: Vec<f64> = (0..r).map(|i| z_of(0, i)).collect();
        let truncation = Truncation::RelTol(p.rel_tol);
        let gram = GramRoute {
            min_rcond: p.gram_min_rcond,
        };
        let (fit, ey1, ey2, route) = if copies > 0 && p.noise_targets == NoiseTargets::Both {
            // Noisy copies of whole trajectories: the shared noise-augmented fit.
            let clean = Mat::from_fn(r, windows, |i, j| z_of(j, i));
            let noisy = Mat::from_fn(r, copies * windows, |i, j| z_of(windows + j, i));
            let a = koopman_linalg::fit_dmd_augmented(
                clean.as_ref(),
                noisy.as_ref(),
                weight,
                truncation,
                koopman_linalg::FitRoute::Gram,
                gram,
            )?;
            let route = match a.route {
                koopman_linalg::FitRoute::Gram => FitRoute::Gram,
                koopman_linalg::FitRoute::Stack => FitRoute::Stack,
            };
            (a.fit, a.y1, a.y2, route)
        } else {
            match gram_fit(y1.as_ref(), y2.as_ref(), truncation, gram) {
                Some((fit, l, w)) => (fit, l, w, FitRoute::Gram),
                None => {
                    let fit = koopman_linalg::fit_dmd(y1.as_ref(), y2.as_ref(), truncation)?;
                    (fit, y1, y2, FitRoute::Stack)
                }
            }
        };
        let rho_max = p.rho_max(t);
        let rho_plain = koopman_linalg::spectral_radius(fit.k.as_ref())?;
        let (k, n_clipped, method) = if rho_plain <= rho_max {
            (fit.k.clone(), 0, StableMethod::Unchanged)
        } else {
            let s = koopman_linalg::fit_dmd_stable_from(&fit, ey1.as_ref(), ey2.as_ref(), rho_max)?;
            (s.k, s.n_clipped, s.method)
        };
        let report = FitReport {
            rank: fit.rank,
            route,
            spectral_radius_unconstrained: rho_plain,
            rho_max,
            n_clipped,
            stable_method: match method {
                StableMethod::Unchanged => "unchanged",
                StableMethod::Clipped => "clipped",
                StableMethod::EigenvalueLs => "eigenvalue_ls",
            }
            .into(),
            copies,
            copy_weight: weight,
            windows,
        };
        let readout = match p.readout {
            StateReadout::StateRows => None,
            StateReadout::Rollout => Some(fit_readout(k.as_ref(), &z0, xs.as_ref(), &gs, m, p)?),
        };
        let c_mat = readout_matrix(readout.as_deref(), m, n);
        let modal = Modal::new(k.as_ref(), &z0, c_mat.as_ref(), p.max_mode_condition)?;
        let rho = modal.spectral_radius;
        if rho.is_nan() || rho >= 1.0 {
            return Err(Error::NotContracting { rho, bound: 1.0 });
        }
        let start_distance = norm(&(0..n).map(|i| start[i] - goal[i]).collect::<Vec<_>>());
        Ok(Primitive {
            params: p.clone(),
            encoder,
            state_dim: n,
            delays: d,
            dt,
            samples: t,
            start,
            goal,
            goal_scaled: gs,
            goal_code,
            k: (0..r * r).map(|q| k[(q / r, q % r)]).collect(),
            z0,
            extent,
            start_distance,
            report,
            modal,
            readout,
            cycle: None,
        })
    }
}

/// The readout `C` (`n x (m + n)`, row-major): `readout` or the state rows `[0 I_n]`.
pub(crate) fn readout_matrix(readout: Option<&[f64]>, m: usize, n: usize) -> Mat<f64> {
    let r = m + n;
    match readout {
        Some(c) => Mat::from_fn(n, r, |i, q| c[i * r + q]),
        None => Mat::from_fn(n, r, |i, q| if q == m + i { 1.0 } else { 0.0 }),
    }
}

/// The rollout readout (crate docs, "Readout"): with `z_k = K^k z_0` for
/// `k = 0 .. T + tail - 1` and targets `y_k = x_k / c - g / c` (`0` after the demo),
/// `C = (Y Z^T + lambda C0) (Z Z^T + lambda I)^{-1}`, `lambda = ridge tr(Z Z^T) / r`.
fn fit_readout(
    k: MatRef<'_, f64>,
    z0: &[f64],
    xs: MatRef<'_, f64>,
    gs: &[f64],
    m: usize,
    p: &crate::PrimitiveParams,
) -> Result<Vec<f64>> {
    let (tail_durations, ridge, arrival_window) =
        (p.readout_tail_durations, p.readout_ridge, p.arrival_window);
    let (n, t) = (xs.nrows(), xs.ncols());
    let r = m + n;
    let tail = (tail_durations * (t - 1) as f64).ceil() as usize;
    let len = t + tail;
    // The rollout z_k = K^k z_0 (plain loops: 22 x 22 products are too small for matmul), and
    // the normal equations A = Z B^2 Z^T, W = Z B Y^T accumulated sample by sample.
    let kr: Vec<f64> = (0..r * r).map(|q| k[(q / r, q % r)]).collect();
    let mut cur = z0.to_vec();
    let mut next = vec![0.0; r];
    let mut zk = vec![0.0; r];
    let mut a = Mat::<f64>::zeros(r, r);
    let mut b = Mat::<f64>::zeros(r, n);
    for j in 0..len {
        let keep = if j < t {
            1.0 - crate::primitive::blend(arrival_window, t, j as f64)
        } else {
            1.0
        };
        for i in 0..r {
            zk[i] = keep * cur[i];
        }
        for u in 0..r {
            for q in 0..r {
                a[(u, q)] += zk[u] * zk[q];
            }
        }
        if j < t {
            for i in 0..n {
                let y = xs[(i, j)] - gs[i];
                for u in 0..r {
                    b[(u, i)] += zk[u] * y;
                }
            }
        }
        for (i, v) in next.iter_mut().enumerate() {
            *v = kr[i * r..(i + 1) * r]
                .iter()
                .zip(&cur)
                .map(|(x, y)| x * y)
                .sum();
        }
        std::mem::swap(&mut cur, &mut next);
    }
    let lambda = ridge * (0..r).map(|i| a[(i, i)]).sum::<f64>() / r as f64;
    for i in 0..r {
        a[(i, i)] += lambda;
    }
    for i in 0..n {
        b[(m + i, i)] += lambda;
    }
    let llt = a.llt(faer::Side::Lower).map_err(|_| Error::NonFinite {
        what: "rollout readout",
        index: 0,
    });
    koopman_linalg::clear_upper_avx_state();
    let ct = faer::linalg::solvers::Solve::solve(&llt?, b.as_ref());
    koopman_linalg::clear_upper_avx_state();
    let c: Vec<f64> = (0..n * r).map(|q| ct[(q % r, q / r)]).collect();
    check_finite("rollout readout", &c)?;
    Ok(c)
}

/// The Gram route of the stacked pairs: `(fit, L, C L^{-T})` from their Gram matrices through
/// `koopman_linalg::fit_dmd_gram`, or `None` when not certified by `gram`
/// (`PrimitiveParams::gram_min_rcond`, default [`GRAM_MIN_RCOND`]).
fn gram_fit(
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    truncation: Truncation,
    gram: GramRoute,
) -> Option<(DmdFit, Mat<f64>, Mat<f64>)> {
    let r = y1.nrows();
    let mut g = Mat::<f64>::zeros(r, r);
    let mut c = Mat::<f64>::zeros(r, r);
    matmul(
        g.as_mut(),
        Accum::Replace,
        y1,
        y1.transpose(),
        1.0,
        Par::Seq,
    );
    matmul(
        c.as_mut(),
        Accum::Replace,
        y2,
        y1.transpose(),
        1.0,
        Par::Seq,
    );
    koopman_linalg::fit_dmd_gram(g.as_ref(), c.as_ref(), truncation, gram)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_start_at_rest_and_end_at_the_goal() {
        // n = 1, d = 2, demo [1, 2, 3], pad 2: padded [1 1 1 2 3 3 3]; windows [1 1 1], [1 1 2],
        // [1 2 3], [2 3 3], [3 3 3].
        let x = Mat::from_fn(1, 3, |_, j| (j + 1) as f64);
        let (rows, w) = padded_windows(x.as_ref(), 2, 2);
        assert_eq!(w, 5);
        assert_eq!(
            rows,
            vec![1., 1., 1., 1., 1., 2., 1., 2., 3., 2., 3., 3., 3., 3., 3.]
        );
    }
}
