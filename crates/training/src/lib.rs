//! aDMD training (Han & Henshaw): the loss with a differentiable eDMD inside, a full-batch Adam
//! trainer with noise augmentation, validated TOML run configurations, exact checkpoint/resume, and
//! the evaluation of any letter with the frozen encoder.
//!
//! # Maths
//! For a delay-embedded trajectory `X^(d) = [x_1 .. x_N]` (`n_d x N`): codes `Y = Phi(X^(d))`,
//! `K = Y2 pinv(Y1)` (shifted codes; `koopman_autodiff::koopman_fit_shifted`, exact backward),
//! `z_m = K^m Phi(x_1)` (`koopman_autodiff::rollout`), and
//! `L = L_lin + alpha L_pred + L_recon + beta ||W||^2` with
//! `L_lin = sum_m mse(z_m, Phi(x_{m+1}))`, `L_pred = sum_m mse(Psi(z_m), x_{m+1})`,
//! `L_recon = sum_i mse(Psi(Phi(x_i)), x_i)`, `m = 1..N-1`, `mse` = mean over the components,
//! summed over the training trajectories; `||W||^2` counts weight matrices, not biases
//! (see [`loss`]). Training adds `N(0, sigma^2)` to every component of every delay state each
//! epoch (the paper's appendix) and takes one Adam step per epoch on the full batch.
//!
//! # Design
//! - [`RunConfig`] (TOML, `deny_unknown_fields`) states every value; [`RunConfig::check`] gives a
//!   [`ValidRunConfig`]; [`Trainer`] only accepts the latter.
//! - Reproducibility: one seed. Weights come from `ChaCha8(seed)` stream 0, the noise of epoch `e`
//!   from stream `1 + e`. Every sum runs in a fixed order whatever the threads, so the same seed
//!   and config give bit-identical weights and losses, and a resumed run equals the uninterrupted one
//!   bit for bit ([`checkpoint`] stores weights, both Adam moments, the step and the epoch; the
//!   noise needs no state).
//! - Adam is implemented here ([`adam`]) because candle's `AdamW` keeps its moments private.
//! - A NaN/Inf loss term or gradient stops training with [`Error::NonFiniteLoss`] /
//!   [`Error::NonFiniteGradient`] (epoch and term), before the step, so the last checkpoint on disk
//!   is the last good state.
//! - Evaluation ([`eval`]): each demo gets its own `K` from one pseudo-inverse of its own codes
//!   ([`DemoFitParams`] -> [`DemoFitParams::check`] -> [`ValidDemoFitParams::fit`], the one
//!   entry point of the paper's per-demo fit), clean or noise-augmented ([`KFit`]; the noisy copies' pairs enter through
//!   their Gram matrices when well conditioned), plain or stable, with an optional eigenmode
//!   filter; the observables are the codes or, with [`Readout::StateInclusive`], the codes plus the
//!   current state ([`observables`]), read out through the decoder, a linear map or the state rows;
//!   [`evaluate_demo`] scores one demo over a [`Horizon`] with no knowledge of LASA (the letter
//!   loops of the tables live in `protocol::admd`).
//! - Engines ([`RunConfig::engine`]): by default the [`NativeEngine`] ([`engine`]) computes the
//!   loss **and** its exact gradient with respect to the flat parameter vector in one pass on faer
//!   (encoder on the stacked states of each of two fixed trajectory groups, per-trajectory fit and
//!   rollout with their adjoints from
//!   `koopman_autodiff::dense`, decoder, MLP backward from `autoencoder::dense`), with workspaces
//!   reused across epochs and Adam on flat slices ([`adam::Adam::step_flat`]). On this path the
//!   [`Trainer`] keeps the weights in that flat vector (read from the candle model at the first
//!   native step) and writes them into the candle model only when the model is read
//!   ([`Trainer::model`], which checkpoints and the end of a run also go through), so between
//!   epochs the flat vector, not the candle model, holds the current weights. `engine = "candle"` selects the reference path ([`batch_loss`] + candle
//!   autograd). Tests check that both give the same loss terms and gradient to ~1e-13 relative on
//!   the benchmark's letters (every factorisation, truncated and full rank) and the same training
//!   run to 1e-9.
//! - Threads: the native engine splits the trajectories into two fixed groups (the first
//!   `ceil(L/2)`, then the rest), each running its whole pipeline on its own buffers, on
//!   [`RunConfig::threads`] (1 or 2) threads (the calling thread and the engine's own pool); the groups' sums are added in group order, so one
//!   and two threads give bit-identical results. rayon's global pool is sized once per program by [`init_global_pool`]
//!   ([`DEFAULT_GLOBAL_THREADS`] = 1 unless `RAYON_NUM_THREADS` is set), called first in every
//!   `main`; it does not limit the engine's pool. The evaluation owns no threads either: a demo's fit forks its two encoder calls (clean
//!   states, noisy copies) with `rayon::join` on the caller's current pool, and the letter loops
//!   of the callers run letters in parallel on it, so the caller decides the threads by the pool
//!   it runs the evaluation in (`rayon::ThreadPool::install`; [`eval::FIT_THREADS`] = 2 is the
//!   fork's width, which `kdmp eval`, Python's `Model.eval` and xtask build their pool with). An
//!   evaluation value owning a pool built from a `threads` parameter, as the engine does
//!   ([`NativeEngine::with_threads`]), was not chosen: the engine is one long-lived value whose two
//!   groups are its own, whereas a fit is a per-demo call inside the caller's loop (a pool per
//!   fit would spawn threads per demo, and one held in [`DemoFitParams`] would nest inside the
//!   caller's pool), and rayon's convention is that libraries fork on the current pool while
//!   programs choose pools. No path runs a candle CPU matmul (every model is f64 through the
//!   autoencoder's fused faer op), so candle's own threads never enter. faer's default parallelism does
//!   follow the current pool, so the evaluation's rollout products name `Par::Seq`, as every
//!   faer kernel of the workspace does (split over two threads they made the evaluation of a
//!   1000-sample demo ~40% slower). The codes, fits and errors are bit-identical on one and two
//!   threads (tested).
//! - Speed: on the native path each MLP runs once forward and once backward per epoch and group
//!   on that group's trajectories stacked; on the candle path once on all trajectories, as one
//!   fused op per MLP (autoencoder crate).
//!
//! # Example
//! ```
//! use training::{RunConfig, Trainer, TrainingData};
//! # let traj = faer::Mat::from_fn(2, 30, |i, j| { let s = j as f64 / 29.0;
//! #     if i == 0 { (1.0 - s) * (3.0 * s).cos() } else { (1.0 - s) * (3.0 * s).sin() } });
//! let mut config = RunConfig::default();
//! config.model.input_dim = 2 * (4 + 1); // n (d + 1) with d = 4 delays
//! config.model.latent_dim = 6;
//! config.epochs = 5;
//! let config = config.check()?;
//! let data = TrainingData::from_trajectories(&[("spiral".into(), traj.as_ref())], 4)?;
//! let mut trainer = Trainer::new(&config, data)?;
//! // The observer sees every epoch and may stop the run (`ControlFlow::Break`).
//! let summary = trainer.run(None, &mut |_| std::ops::ControlFlow::Continue(()))?;
//! assert_eq!(summary.final_epoch, 5);
//! assert!(!summary.stopped());
//! let demo = delay_coordinates::embed(traj.as_ref(), 4)?;
//! let fit = training::DemoFitParams::default().check()?.fit(trainer.model(), demo.as_ref())?;
//! assert_eq!(fit.fit.k.nrows(), 6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod adam;
pub mod checkpoint;
mod config;
pub mod cost;
mod data;
pub mod engine;
mod error;
pub mod eval;
mod global_pool;
pub mod loss;
mod normal;
mod trainer;

pub use config::Engine;
pub use config::{
    AdamConfig, EvalConfig, LossConfig, NoiseConfig, RunConfig, TruncationConfig, ValidRunConfig,
    DEFAULT_EPOCHS,
};
pub use data::{noise_rng, EpochNoise, TrainingData, NOISE_WORDS_PER_TRAJECTORY};
pub use engine::NativeEngine;
pub use error::{Error, Result};
pub use eval::{
    evaluate_demo, fit_label, observables, Demo, DemoFit, DemoFitParams, DemoResult, EvalSettings,
    FilterName, Horizon, KFit, Readout, Reconstruction, StableDemoFit, StateRows,
    ValidDemoFitParams,
};
pub use global_pool::{init_global_pool, GlobalPool, DEFAULT_GLOBAL_THREADS, RAYON_THREADS_VAR};
pub use loss::{batch_loss, LossTerms};
pub use trainer::{EpochReport, RunOutcome, RunSummary, Trainer, CHECKPOINT_FILE, MODEL_FILE};

#[cfg(test)]
mod tests;
