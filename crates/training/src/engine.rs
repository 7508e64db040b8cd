//! The native engine: the batch loss of [`crate::loss`] **and** its exact gradient with respect to
//! the flat parameter vector, in one pass on faer, without building a candle graph.
//!
//! `theta` is every parameter of the model in [`autoencoder::Autoencoder::params`] order (per
//! layer the weight row-major, then the bias; encoder, then decoder), i.e. the encoder's and the
//! decoder's [`DenseMlp`] parameter slices one after the other.
//!
//! Forward (samples as rows, column-major `N x width` workspaces), per group of trajectories:
//! 1. `Y = Phi(X)` for the group's stacked states at once ([`DenseMlp::forward`]).
//! 2. Per trajectory: `K = Y2 pinv_r(Y1)` ([`koopman_autodiff::dense::fit_forward_shifted`], the
//!    same numerics as the candle op) and `z_j = K^j y_1` ([`koopman_autodiff::dense::rollout_forward`]).
//! 3. `Psi` on the group's `[Y; Z]` stacked ([`DenseMlp::forward`]), then the residuals of the
//!    four terms (raw sums, combined across groups by the engine).
//!
//! Backward, in reverse: `dL/d(decoder output)` is formed in the forward; the decoder's backward
//! gives `dL/d[Y; Z]`; per trajectory `dL/dZ` gets the `L_lin` term, the rollout adjoint gives
//! `dL/dK` and `dL/dy_1`, the fit adjoint adds `dL/dY1`, `dL/dY2` into `dL/dY`
//! ([`koopman_autodiff::dense::fit_backward_shifted`]); the encoder's backward gives the group's
//! parameter gradient; the groups' gradients are added and `2 beta W` is added to the weight
//! entries.
//!
//! Threads: the trajectories are split into two fixed groups (the first `ceil(L/2)`, then the
//! rest), and each group runs the whole pipeline above, forward and backward, on its own buffers.
//! The engine owns a rayon pool of `min(2, cores)` threads by default
//! ([`NativeEngine::with_threads`]) and runs the two groups with `rayon::join` (one fork per
//! forward and one per backward; [`NativeEngine::join_with`] lets the trainer draw the next
//! epoch's noise on the same pool). The groups' loss sums and parameter gradients are added in
//! group order and the split never depends on the thread count, so results are bit-identical on
//! 1 or 2 threads and from run to run. On a machine whose other core is busy the second worker
//! rarely gets scheduled in time and the engine effectively runs serially (measured). Workspaces
//! are allocated once per engine and reused every epoch. The candle path ([`crate::batch_loss`] +
//! autograd) is the reference; tests check both agree to rounding.

use std::ops::Range;
use std::sync::Arc;

use autoencoder::dense::{DenseMlp, Tape};
use autoencoder::{Autoencoder, ParamKind};
use faer::{Mat, MatMut, MatRef};
use koopman_autodiff::dense::{self as kd, FitState};
use koopman_autodiff::{KoopmanFitConfig, KoopmanFitParams};

use crate::config::{LossConfig, TruncationConfig};
use crate::loss::LossTerms;
use crate::Result;

/// Per-trajectory scratch (each trajectory's forward and backward touch only their own).
#[derive(Debug)]
struct Traj {
    /// First row of the trajectory in the stacked states.
    off: usize,
    /// Number of states `N_i`.
    len: usize,
    /// First row of its rollout in the decoder's `Z` block.
    zoff: usize,
    /// The forward's fit.
    fit: Option<FitState>,
    /// `y_1` (length m).
    y0: Vec<f64>,
    /// The rollout `Z^T` ((N-1) x m).
    zt: Mat<f64>,
    /// `Z - Y_next` ((N-1) x m).
    r: Mat<f64>,
    /// `dL/dZ^T` ((N-1) x m).
    gz: Mat<f64>,
    /// `dL/dK` (m x m).
    dk: Mat<f64>,
    /// `dL/dy_1` (m).
    dz0: Vec<f64>,
}

/// A contiguous group of trajectories with everything its part of the loss and gradient needs:
/// the encoder on its states, the per-trajectory fits and rollouts, the decoder on its `[Y; Z]`,
/// and the backward of all of these. Groups share nothing but `theta`; each writes its own
/// parameter-gradient buffer.
#[derive(Debug)]
struct Group {
    /// First stacked state of the group.
    row0: usize,
    /// States in the group.
    ntot: usize,
    trajs: Vec<Traj>,
    enc_tape: Tape,
    dec_tape: Tape,
    /// The group's states (N_g x n_d).
    x: Mat<f64>,
    /// Decoder input `[Y; Z]` ((N_g + N_z,g) x m); its first N_g rows are the codes `Y`.
    dec_in: Mat<f64>,
    /// `dL/d(decoder output)`.
    g_out: Mat<f64>,
    /// `dL/d(decoder input)`.
    d_in: Mat<f64>,
    /// `dL/dY` (N_g x m).
    dy: Mat<f64>,
    /// The group's `dL/dtheta` (without the weight decay).
    grad: Vec<f64>,
}

/// Raw sums of one group: `(sum |Z - Y_next|^2, sum |Psi(Z) - X_next|^2, sum |Psi(Y) - X|^2)`.
type Sums = (f64, f64, f64);

/// `rayon::join` on the current pool when `par`, else `a` then `b` on this thread.
fn join<RA: Send, RB: Send>(
    par: bool,
    a: impl FnOnce() -> RA + Send,
    b: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    if par {
        rayon::join(a, b)
    } else {
        let ra = a();
        (ra, b())
    }
}

impl Group {
    fn new(lengths: &[usize], row0: usize, m: usize, nd: usize, n_params: usize) -> Self {
        let ntot: usize = lengths.iter().sum();
        let nz = ntot - lengths.len();
        let mut trajs = Vec::with_capacity(lengths.len());
        let (mut o, mut zo) = (0, 0);
        for &n in lengths {
            trajs.push(Traj {
                off: o,
                len: n,
                zoff: zo,
                fit: None,
                y0: vec![0.0; m],
                zt: Mat::zeros(n - 1, m),
                r: Mat::zeros(n - 1, m),
                gz: Mat::zeros(n - 1, m),
                dk: Mat::zeros(m, m),
                dz0: vec![0.0; m],
            });
            o += n;
            zo += n - 1;
        }
        Self {
            row0,
            ntot,
            trajs,
            enc_tape: Tape::new(),
            dec_tape: Tape::new(),
            x: Mat::zeros(ntot, nd),
            dec_in: Mat::zeros(ntot + nz, m),
            g_out: Mat::zeros(ntot + nz, nd),
            d_in: Mat::zeros(ntot + nz, m),
            dy: Mat::zeros(ntot, m),
            grad: vec![0.0; n_params],
        }
    }

    /// The group's forward on its rows of `x`; fills `g_out` with `dL/d(decoder output)`.
    fn forward(
        &mut self,
        mlps: (&DenseMlp, &DenseMlp),
        theta: (&[f64], &[f64]),
        x: MatRef<'_, f64>,
        fit: &KoopmanFitConfig,
        alpha: f64,
    ) -> Result<Sums> {
        let (enc, dec) = mlps;
        let (te, td) = theta;
        let ntot = self.ntot;
        let nd = x.ncols();
        copy(self.x.as_mut(), x.subrows(self.row0, ntot));
        enc.forward(te, self.x.as_ref(), &mut self.enc_tape);
        copy(
            self.dec_in.as_mut().subrows_mut(0, ntot),
            self.enc_tape.output(),
        );
        let y = self.dec_in.as_ref().subrows(0, ntot);
        let mut lin = 0.0;
        for t in &mut self.trajs {
            lin += traj_forward(t, y, fit)?;
        }
        for t in &self.trajs {
            copy(
                self.dec_in.as_mut().subrows_mut(ntot + t.zoff, t.len - 1),
                t.zt.as_ref(),
            );
        }
        dec.forward(td, self.dec_in.as_ref(), &mut self.dec_tape);
        let out = self.dec_tape.output();
        let x = self.x.as_ref();
        // Residuals of the decoder output, stored as dL/d(output).
        let (mut recon, mut pred) = (0.0, 0.0);
        let scale = 2.0 / nd as f64;
        let ascale = alpha * scale;
        for c in 0..nd {
            let oc = col(out, c);
            let xc = col(x, c);
            let gc = col_mut(self.g_out.as_mut(), c);
            recon += residual(&oc[..ntot], xc, &mut gc[..ntot], scale);
            for t in &self.trajs {
                let s = t.len - 1;
                let r0 = ntot + t.zoff;
                let xs = &xc[t.off + 1..][..s];
                pred += residual(&oc[r0..r0 + s], xs, &mut gc[r0..r0 + s], ascale);
            }
        }
        Ok((lin, pred, recon))
    }

    /// The group's backward: `self.grad = dL_g/dtheta` (weight decay excluded).
    fn backward(&mut self, mlps: (&DenseMlp, &DenseMlp), theta: (&[f64], &[f64]), lin_scale: f64) {
        let (enc, dec) = mlps;
        let (te, td) = theta;
        let ntot = self.ntot;
        let (ge, gd) = self.grad.split_at_mut(te.len());
        dec.backward(
            td,
            self.dec_in.as_ref(),
            &mut self.dec_tape,
            self.g_out.as_ref(),
            gd,
            Some(self.d_in.as_mut()),
        );
        copy(self.dy.as_mut(), self.d_in.as_ref().subrows(0, ntot));
        let y = self.dec_in.as_ref().subrows(0, ntot);
        for t in &mut self.trajs {
            let dz = self.d_in.as_ref().subrows(ntot + t.zoff, t.len - 1);
            let dy = self.dy.as_mut().subrows_mut(t.off, t.len);
            traj_backward(t, y, dz, dy, lin_scale);
        }
        enc.backward(
            te,
            self.x.as_ref(),
            &mut self.enc_tape,
            self.dy.as_ref(),
            ge,
            None,
        );
    }
}

/// `dst = src`. Column-major to column-major copies whole columns (`copy_from_slice`); a
/// row-major source (the trainer's `x`) is transposed in blocks of 8 rows; anything else goes
/// through faer (then `vzeroupper`: faer's copy kernels use AVX-512).
fn copy(mut dst: MatMut<'_, f64>, src: MatRef<'_, f64>) {
    assert_eq!(dst.shape(), src.shape(), "copy: shapes");
    let (nr, nc) = src.shape();
    if nr == 0 || nc == 0 {
        return;
    }
    if dst.row_stride() == 1 && src.row_stride() == 1 {
        for c in 0..nc {
            col_mut(dst.as_mut(), c).copy_from_slice(col(src, c));
        }
        return;
    }
    if dst.row_stride() == 1 && src.col_stride() == 1 {
        const B: usize = 8;
        let mut r0 = 0;
        while r0 < nr {
            let rb = B.min(nr - r0);
            let rows: [&[f64]; B] = std::array::from_fn(|k| {
                let r = src.row((r0 + k).min(nr - 1));
                r.try_as_row_major().expect("row-major source").as_slice()
            });
            for c in 0..nc {
                let dc = &mut col_mut(dst.as_mut(), c)[r0..r0 + rb];
                for (v, row) in dc.iter_mut().zip(&rows) {
                    *v = row[c];
                }
            }
            r0 += rb;
        }
        return;
    }
    dst.copy_from(src);
    cpu_dispatch::clear_upper_avx_state();
}

/// The loss and its gradient on faer, with reusable workspaces (see the module docs).
#[derive(Debug)]
pub struct NativeEngine {
    enc: DenseMlp,
    dec: DenseMlp,
    n_enc: usize,
    nd: usize,
    m: usize,
    ntot: usize,
    fit: KoopmanFitConfig,
    weights: LossConfig,
    /// Ranges of `theta` holding weight matrices (counted in `||W||^2`).
    weight_ranges: Vec<Range<usize>>,
    /// `(name, range)` of every parameter, in order.
    param_ranges: Vec<(String, Range<usize>)>,
    /// The trajectories in (at most) two fixed groups (the first `ceil(L/2)`, then the rest).
    groups: Vec<Group>,
    /// The pool of [`NativeEngine::with_threads`] (`None`: everything on the calling thread).
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl NativeEngine {
    /// An engine for `model`'s architecture, trajectories of `lengths` states (each >= 2), the
    /// loss weights and the truncation. It runs on `min(2, available cores)` threads (see
    /// [`NativeEngine::with_threads`]).
    ///
    /// # Errors
    /// [`crate::Error::Autodiff`] if the truncation is invalid.
    ///
    /// # Panics
    /// If a length is below 2 (caller bug).
    #[track_caller]
    pub fn new(
        model: &Autoencoder,
        lengths: &[usize],
        weights: LossConfig,
        truncation: TruncationConfig,
    ) -> Result<Self> {
        assert!(
            !lengths.is_empty() && lengths.iter().all(|&n| n >= 2),
            "NativeEngine: every trajectory needs >= 2 states, got {lengths:?}"
        );
        let cfg = model.config();
        let enc = DenseMlp::new(cfg.encoder_layers(), cfg.activation);
        let dec = DenseMlp::new(cfg.decoder_layers(), cfg.activation);
        let (nd, m) = (cfg.input_dim, cfg.latent_dim);
        let mut param_ranges = Vec::new();
        let mut weight_ranges = Vec::new();
        let mut off = 0;
        for p in model.params() {
            let r = off..off + p.var.elem_count();
            off = r.end;
            if p.kind == ParamKind::Weight {
                weight_ranges.push(r.clone());
            }
            param_ranges.push((p.name.clone(), r));
        }
        let n_params = enc.n_params() + dec.n_params();
        assert_eq!(off, n_params, "NativeEngine: parameter layout");
        let ntot: usize = lengths.iter().sum();
        let split = lengths.len().div_ceil(2);
        let mut groups = vec![Group::new(&lengths[..split], 0, m, nd, n_params)];
        if split < lengths.len() {
            let row0 = lengths[..split].iter().sum();
            groups.push(Group::new(&lengths[split..], row0, m, nd, n_params));
        }
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(2));
        Self {
            n_enc: enc.n_params(),
            enc,
            dec,
            nd,
            m,
            ntot,
            fit: KoopmanFitParams::new(truncation.autodiff()).check()?,
            weights,
            weight_ranges,
            param_ranges,
            groups,
            pool: None,
        }
        .with_threads(threads)
    }

    /// Runs the engine on `threads` threads (a dedicated rayon pool; 1: everything on the calling
    /// thread). The trajectories are split into two fixed groups whatever the count (the first
    /// `ceil(L/2)`, then the rest); each group runs its whole pipeline (encoder, fits, rollouts,
    /// decoder, and their backward passes) on its own buffers, and the two groups' loss sums and
    /// parameter gradients are added in group order, so the results are bit-identical for every
    /// thread count.
    ///
    /// # Errors
    /// [`crate::Error::Data`] if the thread pool cannot be created.
    pub fn with_threads(mut self, threads: usize) -> Result<Self> {
        self.pool = if threads <= 1 {
            None
        } else {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(|i| format!("kdmp-engine-{i}"))
                .build()
                .map_err(|e| crate::Error::Data {
                    what: format!("cannot start {threads} engine threads: {e}"),
                })?;
            Some(Arc::new(pool))
        };
        Ok(self)
    }

    /// Threads the engine runs on.
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or(1, |p| p.current_num_threads())
    }

    /// Length of `theta`.
    pub fn n_params(&self) -> usize {
        self.n_enc + self.dec.n_params()
    }

    /// `(name, range in theta)` of every parameter, in the model's order.
    pub fn param_ranges(&self) -> &[(String, Range<usize>)] {
        &self.param_ranges
    }

    /// `(kept rank, method)` of each trajectory's fit in the last forward.
    pub fn fits(&self) -> Vec<Option<(usize, koopman_autodiff::FitMethod)>> {
        self.groups
            .iter()
            .flat_map(|g| &g.trajs)
            .map(|t| t.fit.as_ref().map(|f| (f.rank(), f.method())))
            .collect()
    }

    /// Number of stacked states (rows of `x`).
    pub fn total_states(&self) -> usize {
        self.ntot
    }

    /// Runs `a(self)` and, concurrently on the engine's pool, `b` (e.g. drawing the next epoch's
    /// noise while this epoch's loss and gradient are computed); on one thread `a` then `b`.
    /// Returns both results.
    pub fn join_with<A: Send, B: Send>(
        &mut self,
        a: impl FnOnce(&mut Self) -> A + Send,
        b: impl FnOnce() -> B + Send,
    ) -> (A, B) {
        match self.pool.clone() {
            Some(pool) => pool.install(|| rayon::join(|| a(self), b)),
            None => {
                let ra = a(self);
                (ra, b())
            }
        }
    }

    /// Runs `f` on the engine's pool (or here), telling it whether to fork.
    fn run<R: Send>(&mut self, f: impl FnOnce(&mut Self, bool) -> R + Send) -> R {
        match self.pool.clone() {
            Some(pool) => pool.install(|| f(self, true)),
            None => f(self, false),
        }
    }

    /// The loss terms at `theta` for the stacked states `x` (`sum N_i x n_d`, any strides), keeping
    /// everything [`NativeEngine::backward`] needs.
    ///
    /// # Errors
    /// The fit's errors ([`crate::Error::Autodiff`], e.g. non-finite codes; the first failing
    /// trajectory in order).
    ///
    /// # Panics
    /// If `theta` or `x` has the wrong size (caller bug).
    #[track_caller]
    pub fn forward(&mut self, theta: &[f64], x: MatRef<'_, f64>) -> Result<LossTerms<f64>> {
        assert_eq!(theta.len(), self.n_params(), "NativeEngine: theta length");
        assert_eq!(
            x.shape(),
            (self.ntot, self.nd),
            "NativeEngine: x must be {} x {}",
            self.ntot,
            self.nd
        );
        let th = theta.split_at(self.n_enc);
        let sums: Vec<Result<Sums>> = self.run(|e, par| {
            let mlps = (&e.enc, &e.dec);
            let (fit, alpha) = (&e.fit, e.weights.alpha);
            match e.groups.as_mut_slice() {
                [g0, g1] => {
                    let (a, b) = join(
                        par,
                        || g0.forward(mlps, th, x, fit, alpha),
                        || g1.forward(mlps, th, x, fit, alpha),
                    );
                    vec![a, b]
                }
                gs => gs
                    .iter_mut()
                    .map(|g| g.forward(mlps, th, x, fit, alpha))
                    .collect(),
            }
        });
        let (mut lin, mut pred, mut recon) = (0.0, 0.0, 0.0);
        for s in sums {
            let (l, p, r) = s?;
            lin += l;
            pred += p;
            recon += r;
        }
        let (m, nd) = (self.m as f64, self.nd as f64);
        let (lin, pred, recon) = (lin / m, pred / nd, recon / nd);
        let (alpha, beta) = (self.weights.alpha, self.weights.beta);
        let weight_norm: f64 = self
            .weight_ranges
            .iter()
            .map(|r| theta[r.clone()].iter().map(|w| w * w).sum::<f64>())
            .sum();
        Ok(LossTerms {
            lin,
            pred,
            recon,
            weight_norm,
            total: lin + alpha * pred + recon + beta * weight_norm,
        })
    }

    /// `grad = dL/dtheta` (overwritten) for the last [`NativeEngine::forward`] (same `theta`; the
    /// forward kept its own copy of `x`).
    ///
    /// # Panics
    /// If no forward has run or the sizes differ (caller bug).
    #[track_caller]
    pub fn backward(&mut self, theta: &[f64], grad: &mut [f64]) {
        assert_eq!(grad.len(), self.n_params(), "NativeEngine: grad length");
        assert!(
            self.groups
                .iter()
                .all(|g| g.trajs.iter().all(|t| t.fit.is_some())),
            "NativeEngine::backward before forward"
        );
        let th = theta.split_at(self.n_enc);
        let lin_scale = 2.0 / self.m as f64;
        self.run(|e, par| {
            let mlps = (&e.enc, &e.dec);
            match e.groups.as_mut_slice() {
                [g0, g1] => {
                    join(
                        par,
                        || g0.backward(mlps, th, lin_scale),
                        || g1.backward(mlps, th, lin_scale),
                    );
                }
                gs => gs.iter_mut().for_each(|g| g.backward(mlps, th, lin_scale)),
            }
        });
        grad.copy_from_slice(&self.groups[0].grad);
        for g in &self.groups[1..] {
            for (a, b) in grad.iter_mut().zip(&g.grad) {
                *a += b;
            }
        }
        let beta2 = 2.0 * self.weights.beta;
        for r in &self.weight_ranges {
            for (g, w) in grad[r.clone()].iter_mut().zip(&theta[r.clone()]) {
                *g += beta2 * w;
            }
        }
    }

    /// [`NativeEngine::forward`] then [`NativeEngine::backward`].
    ///
    /// # Errors
    /// As [`NativeEngine::forward`].
    pub fn loss_and_grad(
        &mut self,
        theta: &[f64],
        x: MatRef<'_, f64>,
        grad: &mut [f64],
    ) -> Result<LossTerms<f64>> {
        let terms = self.forward(theta, x)?;
        self.backward(theta, grad);
        Ok(terms)
    }
}

/// One trajectory's forward: its fit, its rollout `t.zt`, `t.r = Z - Y_next`; returns its
/// `sum |Z - Y_next|^2`. `y` is all codes (N x m, column-major).
fn traj_forward(t: &mut Traj, y: MatRef<'_, f64>, fit: &KoopmanFitConfig) -> Result<f64> {
    let (n, s) = (t.len, t.len - 1);
    let yl = y.subrows(t.off, n).transpose();
    let f = kd::fit_forward_shifted(yl, fit)?;
    for (i, v) in t.y0.iter_mut().enumerate() {
        *v = y[(t.off, i)];
    }
    kd::rollout_forward(f.k(), &t.y0, t.zt.as_mut().transpose_mut());
    t.fit = Some(f);
    let mut lin = 0.0;
    for i in 0..y.ncols() {
        let zc = col(t.zt.as_ref(), i);
        let yc = &col(y, i)[t.off + 1..][..s];
        let rc = col_mut(t.r.as_mut(), i);
        lin += residual(zc, yc, rc, 1.0);
    }
    Ok(lin)
}

/// One trajectory's backward: `dz` = `dL/dZ` from the decoder ((N-1) x m), `dy` = its rows of
/// `dL/dY` (N x m, accumulated: the `L_lin` term, the rollout adjoint's `dL/dy_1`, the fit's).
fn traj_backward(
    t: &mut Traj,
    y: MatRef<'_, f64>,
    dz: MatRef<'_, f64>,
    mut dy: MatMut<'_, f64>,
    lin_scale: f64,
) {
    let s = t.len - 1;
    for i in 0..y.ncols() {
        let dc = col(dz, i);
        let rc = col(t.r.as_ref(), i);
        let gc = col_mut(t.gz.as_mut(), i);
        let dyc = &mut col_mut(dy.as_mut(), i)[1..][..s];
        for (((g, dy), &d), &r) in gc.iter_mut().zip(dyc).zip(dc).zip(rc) {
            let l = lin_scale * r;
            *g = d + l;
            *dy -= l;
        }
    }
    let fit = t
        .fit
        .as_ref()
        .expect("NativeEngine::backward before forward");
    t.dk.fill(0.0);
    t.dz0.fill(0.0);
    kd::rollout_backward(
        fit.k(),
        &t.y0,
        t.zt.as_ref().transpose(),
        t.gz.as_ref().transpose(),
        t.dk.as_mut(),
        &mut t.dz0,
    );
    for (i, v) in t.dz0.iter().enumerate() {
        dy[(0, i)] += v;
    }
    let yl = y.subrows(t.off, t.len).transpose();
    kd::fit_backward_shifted(fit, yl, t.dk.as_ref(), dy.transpose_mut());
}

cpu_dispatch::multiversion! {
    /// `g = scale (a - b)` and the return value `sum (a - b)^2` ([`residual_kernel`]: 8
    /// independent partial sums, combined in a fixed order, so that the reduction is not one
    /// serial chain of additions), on the vector unit [`cpu_dispatch::Isa::active`] picks (the
    /// sums are explicit, so every variant gives the same bits).
    fn residual(a: &[f64], b: &[f64], g: &mut [f64], scale: f64) -> f64 => residual_kernel
}

#[inline(always)]
fn residual_kernel(a: &[f64], b: &[f64], g: &mut [f64], scale: f64) -> f64 {
    const L: usize = 8;
    let n = a.len();
    assert!(b.len() == n && g.len() == n, "residual: lengths");
    let mut acc = [0.0; L];
    let split = n - n % L;
    for ((ga, aa), ba) in g[..split]
        .chunks_exact_mut(L)
        .zip(a[..split].chunks_exact(L))
        .zip(b[..split].chunks_exact(L))
    {
        for k in 0..L {
            let d = aa[k] - ba[k];
            acc[k] += d * d;
            ga[k] = scale * d;
        }
    }
    let mut tail = 0.0;
    for k in split..n {
        let d = a[k] - b[k];
        tail += d * d;
        g[k] = scale * d;
    }
    acc.iter().sum::<f64>() + tail
}

/// Column `c` of a column-major matrix as a slice.
fn col(m: MatRef<'_, f64>, c: usize) -> &[f64] {
    m.col(c)
        .try_as_col_major()
        .expect("column-major workspace")
        .as_slice()
}

fn col_mut(m: MatMut<'_, f64>, c: usize) -> &mut [f64] {
    m.col_mut(c)
        .try_as_col_major_mut()
        .expect("column-major workspace")
        .as_slice_mut()
}

/// The model's parameters as one flat vector (the engine's `theta`), appended to `out` after
/// clearing it.
///
/// # Errors
/// Candle errors reading the variables.
pub fn read_theta(model: &Autoencoder, out: &mut Vec<f64>) -> Result<()> {
    out.clear();
    for p in model.params() {
        let (storage, layout) = p.var.as_tensor().storage_and_layout();
        match (&*storage, layout.contiguous_offsets()) {
            (candle_core::Storage::Cpu(candle_core::CpuStorage::F64(v)), Some((a, b))) => {
                out.extend_from_slice(&v[a..b]);
            }
            _ => {
                drop(storage);
                out.extend(p.var.as_tensor().flatten_all()?.to_vec1::<f64>()?);
            }
        }
    }
    Ok(())
}

/// Writes the flat `theta` back into the model's variables.
///
/// # Errors
/// Candle errors setting the variables.
///
/// # Panics
/// If `theta` does not have the model's parameter count (caller bug).
#[track_caller]
pub fn write_theta(model: &Autoencoder, theta: &[f64]) -> Result<()> {
    let total: usize = model.params().iter().map(|p| p.var.elem_count()).sum();
    assert_eq!(theta.len(), total, "write_theta: theta length");
    let mut off = 0;
    for p in model.params() {
        let n = p.var.elem_count();
        let t =
            candle_core::Tensor::from_slice(&theta[off..off + n], p.var.shape(), p.var.device())?;
        p.var.set(&t)?;
        off += n;
    }
    Ok(())
}

/// Which implementation computes the loss gradient during training (`RunConfig::engine`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// [`NativeEngine`]: loss and exact gradient in one pass on faer (the default).
    #[default]
    Native,
    /// The candle graph ([`crate::batch_loss`] and autograd), the reference.
    Candle,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::TrainingData;
    use autoencoder::AutoencoderConfig;
    use koopman_autodiff::FitMethod;

    #[test]
    fn residual_gives_the_same_bits_on_every_vector_path() {
        // Every path this CPU has, forced in turn, against the kernel compiled for the baseline.
        for n in [0, 1, 7, 8, 803] {
            let a: Vec<f64> = (0..n).map(|i| (i as f64 * 0.731).sin()).collect();
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.277).cos() / 3.0).collect();
            let mut g0 = vec![0.0; n];
            let s0 = residual_kernel(&a, &b, &mut g0, 0.3);
            for isa in cpu_dispatch::Isa::supported() {
                let mut g = vec![0.0; n];
                let s = cpu_dispatch::with_isa(isa, || residual(&a, &b, &mut g, 0.3));
                assert_eq!(s.to_bits(), s0.to_bits(), "{isa:?}: n {n}");
                assert!(
                    g.iter().zip(&g0).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{isa:?}"
                );
            }
        }
    }

    /// The protocol's 7 training letters at T = 100 (80 delay states of dimension 42 each), as
    /// in the benchmark.
    fn letters() -> TrainingData {
        let lasa = lasa::Lasa::open_default().expect("LASA dataset (run `cargo xtask fetch-data`)");
        let shapes = lasa.single_stroke().expect("LASA files");
        let protocol = protocol::ProtocolParams {
            subsample: 10,
            ..Default::default()
        }
        .check()
        .expect("protocol");
        let letters = protocol.prepare(&shapes).expect("letters");
        TrainingData::from_trajectories(
            &letters
                .iter()
                .filter(|l| l.train)
                .map(|l| (l.name.clone(), l.traj.as_ref()))
                .collect::<Vec<_>>(),
            protocol.params().delays,
        )
        .expect("data")
    }

    /// The candle reference: terms and the flat gradient of `total`.
    fn candle_reference(
        model: &Autoencoder,
        x: &candle_core::Tensor,
        lengths: &[usize],
        w: LossConfig,
        t: TruncationConfig,
    ) -> (LossTerms<f64>, Vec<f64>) {
        let l = crate::batch_loss(model, x, lengths, w, t).expect("candle loss");
        let grads = l.total.backward().expect("backward");
        let mut g = Vec::new();
        for p in model.params() {
            let gp: Vec<f64> = grads
                .get(p.var.as_tensor())
                .expect("gradient")
                .flatten_all()
                .expect("flatten")
                .to_vec1()
                .expect("vec");
            g.extend(gp);
        }
        (l.values().expect("values"), g)
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-300)
    }

    #[test]
    fn native_loss_and_gradient_equal_the_candle_graph() -> Result<()> {
        let data = letters();
        assert_eq!(data.lengths(), &[80; 7]);
        let cfg = AutoencoderConfig::default().check()?;
        let model = Autoencoder::new(&cfg, 3)?;
        // Non-zero biases so that every parameter matters.
        for p in model.params().iter().filter(|p| p.kind == ParamKind::Bias) {
            let n = p.var.elem_count();
            let v: Vec<f64> = (0..n).map(|i| 0.05 * (i as f64 * 1.3).sin()).collect();
            p.var
                .set(&candle_core::Tensor::from_vec(v, n, model.device())?)?;
        }
        let w = LossConfig {
            alpha: 100.0,
            beta: 1e-3,
        };
        let mut methods = Vec::new();
        for (t, sigma) in [
            (TruncationConfig::RelTol(1e-10), 0.05),
            (TruncationConfig::RelTol(1e-10), 0.0),
            (TruncationConfig::Rank(12), 0.05),
            (TruncationConfig::RelTol(1e-3), 0.0),
            (TruncationConfig::AbsTol(1e-2), 0.05),
        ] {
            let xt = data.noisy(sigma, 5, 1, model.device())?;
            let (want, gwant) = candle_reference(&model, &xt, data.lengths(), w, t);
            let mut eng = NativeEngine::new(&model, data.lengths(), w, t)?;
            let mut theta = Vec::new();
            read_theta(&model, &mut theta)?;
            let mut xv = Vec::new();
            data.noisy_into(sigma, 5, 1, &mut xv);
            let x = MatRef::from_row_major_slice(&xv, data.total_states(), data.state_dim());
            let mut g = vec![0.0; eng.n_params()];
            let got = eng.loss_and_grad(&theta, x, &mut g)?;
            let fits = eng.fits();
            methods.extend(fits.iter().flatten().copied());
            for (name, a, b) in [
                ("lin", got.lin, want.lin),
                ("pred", got.pred, want.pred),
                ("recon", got.recon, want.recon),
                ("weight_norm", got.weight_norm, want.weight_norm),
                ("total", got.total, want.total),
            ] {
                assert!(rel(a, b) < 1e-10, "{t:?}: {name} {a} vs {b}");
            }
            let gmax = gwant.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let diff = g
                .iter()
                .zip(&gwant)
                .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
            assert!(
                diff < 1e-10 * gmax,
                "{t:?}: gradient differs by {diff} (max {gmax}), fits {fits:?}"
            );
            // Per parameter too (small parameters must not hide behind the global max).
            for (name, r) in eng.param_ranges() {
                let n: f64 = gwant[r.clone()].iter().map(|v| v * v).sum::<f64>().sqrt();
                let d: f64 = g[r.clone()]
                    .iter()
                    .zip(&gwant[r.clone()])
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt();
                assert!(d <= 1e-10 * n, "{t:?}: {name}: |diff| {d} vs |grad| {n}");
            }
        }
        // The cases exercise every factorisation and truncation (measured: Cholesky and full-rank
        // QR at RelTol(1e-10), GramEigen at Rank(12) / RelTol(1e-3), Cholesky and truncated SVD
        // (rank 19) at AbsTol(1e-2)).
        assert!(methods.iter().any(|&(r, _)| r < 20), "{methods:?}");
        for f in [
            FitMethod::Cholesky,
            FitMethod::Qr,
            FitMethod::GramEigen,
            FitMethod::Svd,
        ] {
            assert!(
                methods.iter().any(|&(_, g)| g == f),
                "{f:?} not used: {methods:?}"
            );
        }
        assert!(
            methods.iter().any(|&(r, f)| r < 20 && f == FitMethod::Svd),
            "no truncated SVD fit: {methods:?}"
        );
        Ok(())
    }

    #[test]
    fn one_and_two_threads_give_the_same_bits() -> Result<()> {
        let data = letters();
        let cfg = AutoencoderConfig::default().check()?;
        let model = Autoencoder::new(&cfg, 4)?;
        let mut theta = Vec::new();
        read_theta(&model, &mut theta)?;
        let mut xv = Vec::new();
        data.noisy_into(0.05, 2, 3, &mut xv);
        let x = MatRef::from_row_major_slice(&xv, data.total_states(), data.state_dim());
        let (w, t) = (LossConfig::default(), TruncationConfig::default());
        let mut runs = Vec::new();
        for threads in [1, 2, 2] {
            let mut eng = NativeEngine::new(&model, data.lengths(), w, t)?.with_threads(threads)?;
            assert_eq!(eng.threads(), threads);
            let mut g = vec![0.0; eng.n_params()];
            let terms = eng.loss_and_grad(&theta, x, &mut g)?;
            runs.push((terms, g, eng.fits()));
        }
        for r in &runs[1..] {
            assert_eq!(r.0, runs[0].0);
            assert!(r
                .1
                .iter()
                .zip(&runs[0].1)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
        // The default configuration takes the QR tier on most letters (cond(Y1) ~ 5e3 > 1e3).
        assert!(
            runs[0].2.iter().flatten().any(|&(_, f)| f == FitMethod::Qr),
            "{:?}",
            runs[0].2
        );
        Ok(())
    }
}

#[cfg(test)]
#[path = "engine_fd_tests.rs"]
mod fd_tests;
