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
//! By default the engine runs on `min(2, cores)` threads ([`NativeEngine::with_threads`]): the
//! calling thread runs the first group while a task on the engine's own rayon pool (one worker)
//! runs the second. In training ([`NativeEngine::loss_and_grad`]) that is one fork per epoch:
//! each group draws its own trajectories' noise ([`EpochNoise`]), runs its forward and then its
//! backward, and the calling thread then adds the results; [`NativeEngine::forward`] and
//! [`NativeEngine::backward`] alone fork once each. Finer splits (the MLP passes by rows, so that
//! 7 equal letters are not split 4 / 3) were measured slower on the 2-core VM: their extra
//! synchronisation and the rows crossing between the cores' caches cost more than the balance
//! gained (docs/performance.md). The groups' loss sums and parameter gradients are added in
//! group order and the split never depends on the thread count, so results are bit-identical on
//! 1 or 2 threads and from run to run. On a machine whose other core is busy the second worker
//! rarely gets scheduled in time and the engine effectively runs serially (measured). Workspaces
//! are allocated once per engine and reused every epoch. The candle path ([`crate::batch_loss`] +
//! autograd) is the reference; tests check both agree to rounding.

mod backward;
mod buffers;
mod forward;
mod pool;
mod theta;

use std::ops::Range;
use std::sync::Arc;

use autoencoder::dense::DenseMlp;
use autoencoder::{Autoencoder, ParamKind};
use faer::MatRef;
use koopman_autodiff::{KoopmanFitConfig, KoopmanFitParams};

use crate::config::{LossConfig, TruncationConfig};
use crate::data::EpochNoise;
use crate::loss::LossTerms;
use crate::Result;
use buffers::Group;

pub use theta::{read_theta, write_theta};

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
        let mut groups = vec![Group::new(&lengths[..split], (0, 0), m, nd, n_params)];
        if split < lengths.len() {
            let row0 = lengths[..split].iter().sum();
            groups.push(Group::new(
                &lengths[split..],
                (row0, split),
                m,
                nd,
                n_params,
            ));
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

    /// Asserts that `theta` and the stacked states `x` have the engine's sizes.
    #[track_caller]
    fn check_inputs(&self, theta: &[f64], x: MatRef<'_, f64>) {
        assert_eq!(theta.len(), self.n_params(), "NativeEngine: theta length");
        assert_eq!(
            x.shape(),
            (self.ntot, self.nd),
            "NativeEngine: x must be {} x {}",
            self.ntot,
            self.nd
        );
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

    /// The loss at `theta` for the stacked states `x` plus, if given, the epoch's `noise`, and
    /// its gradient into `grad` (overwritten), in one pass: each group runs its forward and then
    /// at once its backward on its own thread (one fork per call), drawing its own trajectories'
    /// noise ([`EpochNoise::add`]) into its copy of the states. The same values as
    /// [`NativeEngine::forward`] on the noisy states ([`crate::TrainingData::noisy_into`]) then
    /// [`NativeEngine::backward`]. When a loss term is not finite the gradient is not finite
    /// either; the caller checks the terms before using it.
    ///
    /// # Errors
    /// As [`NativeEngine::forward`] (`grad` is then unspecified).
    ///
    /// # Panics
    /// If `theta`, `x` or `grad` has the wrong size (caller bug).
    #[track_caller]
    pub fn loss_and_grad(
        &mut self,
        theta: &[f64],
        x: MatRef<'_, f64>,
        noise: Option<&EpochNoise>,
        grad: &mut [f64],
    ) -> Result<LossTerms<f64>> {
        self.check_inputs(theta, x);
        assert_eq!(grad.len(), self.n_params(), "NativeEngine: grad length");
        let noise = noise.filter(|n| n.sigma != 0.0);
        let th = theta.split_at(self.n_enc);
        let lin_scale = 2.0 / self.m as f64;
        let sums: Vec<Result<buffers::Sums>> = self.run(|e, par| {
            let mlps = (&e.enc, &e.dec);
            let (fit, alpha) = (&e.fit, e.weights.alpha);
            let pass = |g: &mut Group| {
                let sums = g.forward(mlps, th, (x, noise), fit, alpha)?;
                g.backward(mlps, th, lin_scale);
                Ok(sums)
            };
            pool::each_group(&mut e.groups, par, pass)
        });
        let terms = self.terms(theta, sums)?;
        self.sum_gradients(theta, grad);
        Ok(terms)
    }

    /// Runs the engine on `threads` threads (the calling thread and a dedicated rayon pool of
    /// `threads - 1`; 1: everything on the calling thread). The trajectories are split into two
    /// fixed groups whatever the count (the first `ceil(L/2)`, then the rest); each group runs
    /// its whole pipeline (encoder, fits, rollouts, decoder, and their backward passes) on its own
    /// buffers, and the two groups' loss sums and parameter gradients are added in group order,
    /// so the results are bit-identical for every thread count.
    ///
    /// # Errors
    /// [`crate::Error::Data`] if the thread pool cannot be created.
    pub fn with_threads(mut self, threads: usize) -> Result<Self> {
        self.pool = pool::for_threads(threads)?;
        Ok(self)
    }

    /// Threads the engine runs on (the calling thread and its pool's).
    pub fn threads(&self) -> usize {
        1 + self.pool.as_ref().map_or(0, |p| p.current_num_threads())
    }

    /// Runs `f` on the calling thread with the engine's pool to fork on (`pool::join`).
    fn run<R>(&mut self, f: impl FnOnce(&mut Self, Option<&rayon::ThreadPool>) -> R) -> R {
        let pool = self.pool.clone();
        f(self, pool.as_deref())
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
#[path = "engine_fd_tests.rs"]
mod fd_tests;
