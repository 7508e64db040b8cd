//! The fit and the rollout on faer matrices, without candle: forward passes and the exact
//! backward passes of the crate docs, for callers that assemble their own reverse pass (the
//! training crate's native engine). The candle ops ([`crate::KoopmanFitOp`], [`crate::RolloutOp`])
//! call the same functions, so both paths give the same numbers.
//!
//! Every function here runs on the calling thread (`Par::Seq`) and ends with
//! [`cpu_dispatch::clear_upper_avx_state`]. Gradients are *accumulated* (`+=`) into caller buffers, which
//! may have any strides.

use cpu_dispatch::clear_upper_avx_state;
use faer::{MatMut, MatRef};

use crate::fit::{self, FitCache};
use crate::{FitMethod, KoopmanFitConfig, Result};

/// The forward state of `K = Y2 pinv_r(Y1)`: `K`, the kept rank, the method and the
/// factorisation the backward pass needs (a few m x m matrices; `V` on the SVD path).
#[derive(Debug, Clone)]
pub struct FitState {
    pub(crate) cache: FitCache,
}

impl FitState {
    /// `K` (m x m).
    pub fn k(&self) -> MatRef<'_, f64> {
        self.cache.k.as_ref()
    }

    /// The kept rank r.
    pub fn rank(&self) -> usize {
        self.cache.rank
    }

    /// The factorisation used.
    pub fn method(&self) -> FitMethod {
        self.cache.method
    }
}

/// `K = Y2 pinv_r(Y1)` for `Y1`, `Y2` (both m x N).
///
/// # Errors
/// As [`crate::koopman_fit_with`]: shape mismatch, non-finite input, rank 0, no convergence.
pub fn fit_forward(
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    cfg: &KoopmanFitConfig,
) -> Result<FitState> {
    let res = fit::forward(y1, y2, cfg);
    clear_upper_avx_state();
    Ok(FitState { cache: res? })
}

/// [`fit_forward`] on one trajectory `y` (m x (N+1)): `Y1 = y[:, 0..N]`, `Y2 = y[:, 1..N+1]`.
///
/// # Errors
/// As [`fit_forward`]; [`crate::Error::Shape`] if `y` has fewer than 2 columns.
pub fn fit_forward_shifted(y: MatRef<'_, f64>, cfg: &KoopmanFitConfig) -> Result<FitState> {
    let n = y.ncols();
    if n < 2 {
        return Err(crate::Error::Shape {
            what: format!("koopman_fit_shifted needs at least 2 snapshots, got {n}"),
        });
    }
    fit_forward(y.subcols(0, n - 1), y.subcols(1, n - 1), cfg)
}

/// `dy1 += dL/dY1`, `dy2 += dL/dY2` for `g = dL/dK` (m x m); `y1`, `y2` as given to
/// [`fit_forward`].
///
/// # Panics
/// If the shapes disagree with the forward pass (caller bug).
#[track_caller]
pub fn fit_backward(
    state: &FitState,
    y1: MatRef<'_, f64>,
    y2: MatRef<'_, f64>,
    g: MatRef<'_, f64>,
    dy1: MatMut<'_, f64>,
    dy2: MatMut<'_, f64>,
) {
    check_backward_shapes(state, y1, g);
    assert!(
        dy1.shape() == y1.shape() && dy2.shape() == y1.shape() && y2.shape() == y1.shape(),
        "fit_backward: Y1, Y2, dY1 and dY2 must all be {:?}",
        y1.shape()
    );
    let terms = fit::grad_terms(&state.cache, g);
    fit::accumulate(&terms.dy1, &state.cache, y1, y2, dy1);
    fit::accumulate(&terms.dy2, &state.cache, y1, y2, dy2);
    clear_upper_avx_state();
}

/// [`fit_backward`] for [`fit_forward_shifted`]: `dy += dL/dy` (both m x (N+1)), the `Y1` and
/// `Y2` contributions added to their overlapping columns.
///
/// # Panics
/// If the shapes disagree with the forward pass (caller bug).
#[track_caller]
pub fn fit_backward_shifted(
    state: &FitState,
    y: MatRef<'_, f64>,
    g: MatRef<'_, f64>,
    mut dy: MatMut<'_, f64>,
) {
    let n = y.ncols();
    assert!(
        n >= 2 && dy.shape() == y.shape(),
        "fit_backward_shifted: y and dy must both be m x (N+1), N >= 1; got {:?} and {:?}",
        y.shape(),
        dy.shape()
    );
    let (y1, y2) = (y.subcols(0, n - 1), y.subcols(1, n - 1));
    check_backward_shapes(state, y1, g);
    let terms = fit::grad_terms(&state.cache, g);
    fit::accumulate(
        &terms.dy1,
        &state.cache,
        y1,
        y2,
        dy.as_mut().subcols_mut(0, n - 1),
    );
    fit::accumulate(&terms.dy2, &state.cache, y1, y2, dy.subcols_mut(1, n - 1));
    clear_upper_avx_state();
}

#[track_caller]
fn check_backward_shapes(state: &FitState, y1: MatRef<'_, f64>, g: MatRef<'_, f64>) {
    let m = state.cache.k.nrows();
    assert!(
        y1.nrows() == m && g.shape() == (m, m),
        "fit backward: K is {m}x{m}, got Y1 {:?} and dL/dK {:?}",
        y1.shape(),
        g.shape()
    );
    if let fit::Factor::Spectral(fit::Spectral {
        svd: Some((_, v)), ..
    }) = &state.cache.factor
    {
        assert_eq!(
            v.nrows(),
            y1.ncols(),
            "fit backward: Y1 has {} columns, the forward had {}",
            y1.ncols(),
            v.nrows()
        );
    }
}

/// `z[:, j-1] = K^j z0`, j = 1..steps (`z` m x steps, overwritten; `steps = z.ncols()`).
///
/// # Panics
/// If `K` is not m x m with m = `z0.len()` = `z.nrows()` (caller bug).
#[track_caller]
pub fn rollout_forward(k: MatRef<'_, f64>, z0: &[f64], z: MatMut<'_, f64>) {
    let m = z0.len();
    assert!(
        k.shape() == (m, m) && z.nrows() == m,
        "rollout_forward: K {:?}, z0 of length {m}, Z {:?}",
        k.shape(),
        z.shape()
    );
    crate::rollout::forward_into(k, z0, z);
}

/// The rollout's adjoint: with `z` the forward output and `g = dL/dZ` (both m x steps),
/// `dk += dL/dK` (m x m) and `dz0 += dL/dz0`.
///
/// # Panics
/// If the shapes disagree (caller bug).
#[track_caller]
pub fn rollout_backward(
    k: MatRef<'_, f64>,
    z0: &[f64],
    z: MatRef<'_, f64>,
    g: MatRef<'_, f64>,
    mut dk: MatMut<'_, f64>,
    dz0: &mut [f64],
) {
    let m = z0.len();
    assert!(
        k.shape() == (m, m)
            && z.nrows() == m
            && g.shape() == z.shape()
            && dk.shape() == (m, m)
            && dz0.len() == m,
        "rollout_backward: K {:?}, z0 {m}, Z {:?}, G {:?}, dK {:?}, dz0 {}",
        k.shape(),
        z.shape(),
        g.shape(),
        dk.shape(),
        dz0.len()
    );
    let (dkm, dz) = crate::rollout::backward(k, z0, z, g);
    for j in 0..m {
        for i in 0..m {
            dk[(i, j)] += dkm[(i, j)];
        }
    }
    for (a, b) in dz0.iter_mut().zip(dz) {
        *a += b;
    }
    clear_upper_avx_state();
}
