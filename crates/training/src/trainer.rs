//! The training loop: full-batch Adam, one step per epoch, noise redrawn each epoch, checkpoints.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use autoencoder::Autoencoder;
use candle_core::Tensor;

use crate::adam::Adam;
use crate::config::Engine;
use crate::config::{RunConfig, ValidRunConfig};
use crate::data::{EpochNoise, TrainingData};
use crate::engine::{read_theta, write_theta, NativeEngine};
use crate::loss::{batch_loss, LossTerms};
use crate::{Error, Result};

/// File name of the rolling checkpoint inside the output directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
/// File name of the final model (weights + config) inside the output directory.
pub const MODEL_FILE: &str = "model.safetensors";

/// What one epoch produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochReport {
    /// 1-based epoch just completed.
    pub epoch: usize,
    /// The loss terms of this epoch's (noisy) batch, before the step.
    pub terms: LossTerms<f64>,
}

/// A training run in progress.
pub struct Trainer {
    config: ValidRunConfig,
    model: Autoencoder,
    adam: Adam,
    data: TrainingData,
    epoch: usize,
    last: Option<LossTerms<f64>>,
    /// The native engine and its buffers, built by the first native step.
    native: Option<Box<NativeState>>,
    /// Whether the native state's `theta` is newer than `model`'s variables (the native steps
    /// keep the weights in `theta` and write them into the model only when it is read:
    /// [`Trainer::model`]).
    model_stale: AtomicBool,
}

/// The native engine with its flat buffers (reused every epoch).
struct NativeState {
    engine: NativeEngine,
    ranges: Vec<std::ops::Range<usize>>,
    theta: Vec<f64>,
    grad: Vec<f64>,
}

impl NativeState {
    /// The engine for `model` on `data`'s trajectories, on `config.threads` threads (at most
    /// the cores), with empty weights (read from the model by the first step).
    fn new(model: &Autoencoder, data: &TrainingData, config: &RunConfig) -> Result<Self> {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let wanted = config.threads.min(cores);
        let engine = NativeEngine::new(model, data.lengths(), config.loss, config.truncation)?;
        // `new` already runs on min(2, cores) threads; only another count needs a new pool.
        let engine = if engine.threads() == wanted {
            engine
        } else {
            engine.with_threads(wanted)?
        };
        let n = engine.n_params();
        Ok(Self {
            ranges: engine
                .param_ranges()
                .iter()
                .map(|(_, r)| r.clone())
                .collect(),
            engine,
            theta: Vec::with_capacity(n),
            grad: vec![0.0; n],
        })
    }

    /// The loss terms of epoch `epoch` (its noise drawn from `config`) and their gradient into
    /// `grad`; a non-finite term (or a fit that fails on non-finite codes) is an error naming it.
    fn loss_and_grad(
        &mut self,
        data: &TrainingData,
        config: &RunConfig,
        epoch: usize,
    ) -> Result<LossTerms<f64>> {
        let xm = faer::MatRef::from_row_major_slice(
            data.clean_rows(),
            data.total_states(),
            data.state_dim(),
        );
        let noise = EpochNoise {
            sigma: config.noise.sigma,
            seed: config.seed,
            epoch,
        };
        let terms = self
            .engine
            .loss_and_grad(&self.theta, xm, Some(&noise), &mut self.grad)
            .map_err(|err| match err {
                // A non-finite code matrix makes the fit fail inside the loss; name the term.
                Error::Autodiff(koopman_autodiff::Error::NonFinite { .. }) => {
                    Error::NonFiniteLoss {
                        epoch,
                        term: "L_lin (K fit)",
                        value: f64::NAN,
                    }
                }
                err => err,
            })?;
        match terms.first_non_finite() {
            Some((term, value)) => Err(Error::NonFiniteLoss { epoch, term, value }),
            None => Ok(terms),
        }
    }

    /// An error naming the first parameter tensor with a non-finite gradient entry.
    fn check_gradient(&self, epoch: usize) -> Result<()> {
        for (name, r) in self.engine.param_ranges() {
            if self.grad[r.clone()].iter().any(|g| !g.is_finite()) {
                return Err(Error::NonFiniteGradient {
                    epoch,
                    param: name.clone(),
                });
            }
        }
        Ok(())
    }
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("epoch", &self.epoch)
            .field("config", self.config.get())
            .finish()
    }
}

impl Trainer {
    /// A fresh run: weights from `config.seed`, zero Adam moments, epoch 0.
    ///
    /// # Errors
    /// [`Error::Data`] if the data's state dimension is not the model's `input_dim`.
    pub fn new(config: &ValidRunConfig, data: TrainingData) -> Result<Self> {
        check_data(config, &data)?;
        let model = Autoencoder::new(config.model(), config.seed)?;
        let adam = Adam::new(config.optimizer, model.params());
        Ok(Self {
            config: config.clone(),
            model,
            adam,
            data,
            epoch: 0,
            last: None,
            native: None,
            model_stale: AtomicBool::new(false),
        })
    }

    /// Continues the run saved in `checkpoint` (see [`crate::checkpoint`]). The checkpoint's run
    /// configuration must equal `config` except for `epochs`, `checkpoint_every`, `threads` and
    /// `eval`, which may change.
    ///
    /// # Errors
    /// [`Error::ResumeMismatch`], [`Error::BadCheckpoint`], I/O and format errors.
    pub fn resume(config: &ValidRunConfig, data: TrainingData, checkpoint: &Path) -> Result<Self> {
        check_data(config, &data)?;
        let ck = crate::checkpoint::read(checkpoint)?;
        crate::checkpoint::check_compatible(&ck.config, config.get(), checkpoint)?;
        Ok(Self {
            config: config.clone(),
            model: ck.model,
            adam: ck.adam,
            data,
            epoch: ck.epoch,
            last: ck.last,
            native: None,
            model_stale: AtomicBool::new(false),
        })
    }

    /// Epochs completed.
    pub fn epoch(&self) -> usize {
        self.epoch
    }

    /// The model being trained, with the weights of the last completed epoch.
    pub fn model(&self) -> &Autoencoder {
        if self.model_stale.swap(false, Ordering::AcqRel) {
            let st = self
                .native
                .as_deref()
                .expect("the weights are only stale after a native step");
            // The model's variables are contiguous f64 tensors of the engine's layout (both come
            // from this model), so setting them cannot fail.
            write_theta(&self.model, &st.theta).expect("writing the weights into the model");
        }
        &self.model
    }

    /// The optimiser state.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    /// The run configuration.
    pub fn config(&self) -> &ValidRunConfig {
        &self.config
    }

    /// The training data.
    pub fn data(&self) -> &TrainingData {
        &self.data
    }

    /// The loss terms of the last completed epoch.
    pub fn last_terms(&self) -> Option<LossTerms<f64>> {
        self.last
    }

    /// The loss on the clean (noise-free) training data with the current weights.
    pub fn clean_loss(&self) -> Result<LossTerms<f64>> {
        let x = self.data.clean(self.model().device())?;
        self.loss_on(&x)?.values()
    }

    fn loss_on(&self, x: &Tensor) -> Result<LossTerms<Tensor>> {
        batch_loss(
            self.model(),
            x,
            self.data.lengths(),
            self.config.loss,
            self.config.truncation,
        )
    }

    /// One epoch: draw the noise, compute the loss, check it, back-propagate, check the gradient,
    /// take one Adam step.
    ///
    /// # Errors
    /// [`Error::NonFiniteLoss`] / [`Error::NonFiniteGradient`] naming the epoch and the term or
    /// parameter; the weights and optimiser are then unchanged.
    pub fn step(&mut self) -> Result<EpochReport> {
        match self.config.engine {
            Engine::Native => self.step_native(),
            Engine::Candle => self.step_candle(),
        }
    }

    /// [`Trainer::step`] on the native engine: loss and gradient in one pass on the clean states
    /// plus the epoch's noise (each engine group draws its own trajectories' noise), checks, Adam
    /// on the flat weights. The native state holds the weights from its first step on (read from
    /// the model then); the model's variables are brought up to date when it is read
    /// ([`Trainer::model`]), not every epoch.
    fn step_native(&mut self) -> Result<EpochReport> {
        let epoch = self.epoch + 1;
        if self.native.is_none() {
            self.native = Some(Box::new(NativeState::new(
                &self.model,
                &self.data,
                self.config.get(),
            )?));
        }
        let Self {
            config: cfg,
            model,
            adam,
            data,
            native,
            model_stale,
            ..
        } = self;
        let st = native.as_deref_mut().expect("native state was just built");
        if st.theta.is_empty() {
            // From then on the native state holds the weights (see `model_stale`).
            read_theta(model, &mut st.theta)?;
        }
        let terms = st.loss_and_grad(data, cfg.get(), epoch)?;
        st.check_gradient(epoch)?;
        let lr = cfg.optimizer.lr_at(epoch, cfg.epochs);
        adam.step_flat(&mut st.theta, &st.grad, &st.ranges, lr);
        *model_stale.get_mut() = true;
        self.epoch = epoch;
        self.last = Some(terms);
        Ok(EpochReport { epoch, terms })
    }

    /// [`Trainer::step`] on the candle graph (the reference path).
    fn step_candle(&mut self) -> Result<EpochReport> {
        let epoch = self.epoch + 1;
        let cfg = &self.config;
        let x = self
            .data
            .noisy(cfg.noise.sigma, cfg.seed, epoch, self.model.device())?;
        let loss = self.loss_on(&x).map_err(|e| match e {
            // A non-finite code matrix makes the fit fail inside the loss; name the term.
            Error::Candle(c) if c.to_string().to_lowercase().contains("finite") => {
                Error::NonFiniteLoss {
                    epoch,
                    term: "L_lin (K fit)",
                    value: f64::NAN,
                }
            }
            e => e,
        })?;
        let terms = loss.values()?;
        if let Some((term, value)) = terms.first_non_finite() {
            return Err(Error::NonFiniteLoss { epoch, term, value });
        }
        let grads = loss.total.backward()?;
        let lr = cfg.optimizer.lr_at(epoch, cfg.epochs);
        self.adam
            .step_with_lr(self.model.params(), &grads, epoch, lr)?;
        self.epoch = epoch;
        self.last = Some(terms);
        Ok(EpochReport { epoch, terms })
    }

    /// Trains up to `config.epochs`, calling `observer` after every epoch; with `out_dir`, writes
    /// [`CHECKPOINT_FILE`] every `checkpoint_every` epochs and at the end, and [`MODEL_FILE`] at the
    /// end. When the observer returns [`ControlFlow::Break`] the run stops after that epoch: with
    /// `out_dir` it writes [`CHECKPOINT_FILE`] (not [`MODEL_FILE`]) and returns a summary whose
    /// [`RunSummary::outcome`] is [`RunOutcome::Stopped`], so a caller's stop signal (Ctrl-C) is
    /// one `Break` and [`Trainer::resume`] continues from it bit for bit. On a non-finite loss or
    /// gradient the error is returned and the files on disk stay at the last good checkpoint.
    ///
    /// # Errors
    /// As [`Trainer::step`]; I/O errors writing checkpoints.
    pub fn run(
        &mut self,
        out_dir: Option<&Path>,
        observer: &mut dyn FnMut(&EpochReport) -> ControlFlow<()>,
    ) -> Result<RunSummary> {
        if let Some(dir) = out_dir {
            std::fs::create_dir_all(dir).map_err(|source| Error::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let started = Instant::now();
        let first = self.epoch;
        let every = self.config.checkpoint_every;
        let checkpoint = out_dir.map(|dir| dir.join(CHECKPOINT_FILE));
        let mut outcome = RunOutcome::Finished;
        while self.epoch < self.config.epochs {
            let report = self.step()?;
            let flow = observer(&report);
            let periodic =
                every > 0 && report.epoch % every == 0 && report.epoch < self.config.epochs;
            if let (Some(path), true) = (&checkpoint, periodic || flow.is_break()) {
                self.save_checkpoint(path)?;
            }
            if flow.is_break() {
                outcome = RunOutcome::Stopped;
                break;
            }
        }
        if let (Some(dir), Some(path), RunOutcome::Finished) = (out_dir, &checkpoint, outcome) {
            self.save_checkpoint(path)?;
            self.model().save(dir.join(MODEL_FILE))?;
        }
        Ok(RunSummary {
            epochs_run: self.epoch - first,
            final_epoch: self.epoch,
            seconds: started.elapsed().as_secs_f64(),
            last: self.last,
            checkpoint,
            outcome,
        })
    }

    /// Writes a checkpoint (weights, Adam state, epoch, configuration) atomically.
    ///
    /// # Errors
    /// I/O or serialisation errors.
    pub fn save_checkpoint(&self, path: &Path) -> Result<()> {
        crate::checkpoint::write(
            path,
            &crate::checkpoint::CheckpointRef {
                config: self.config.get(),
                model: self.model(),
                adam: &self.adam,
                epoch: self.epoch,
                last: self.last,
            },
        )
    }
}

fn check_data(config: &ValidRunConfig, data: &TrainingData) -> Result<()> {
    if data.state_dim() != config.model.input_dim {
        return Err(Error::Data {
            what: format!(
                "delay states have dimension {}, model.input_dim is {}",
                data.state_dim(),
                config.model.input_dim
            ),
        });
    }
    Ok(())
}

/// The outcome of [`Trainer::run`].
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Epochs run in this call.
    pub epochs_run: usize,
    /// Epoch count reached.
    pub final_epoch: usize,
    /// Wall time of this call.
    pub seconds: f64,
    /// Loss terms of the last epoch.
    pub last: Option<LossTerms<f64>>,
    /// Path of the last checkpoint written (at the end, or where the run stopped), if any.
    pub checkpoint: Option<PathBuf>,
    /// Whether the run reached `config.epochs` or its observer stopped it.
    pub outcome: RunOutcome,
}

impl RunSummary {
    /// True if the observer stopped the run before `config.epochs` (or at it, before the model
    /// file was written).
    #[must_use]
    pub fn stopped(&self) -> bool {
        self.outcome == RunOutcome::Stopped
    }
}

/// How [`Trainer::run`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunOutcome {
    /// Every epoch up to `config.epochs` ran; with an output directory the final checkpoint and
    /// [`MODEL_FILE`] are written.
    Finished,
    /// The observer returned [`ControlFlow::Break`] after epoch [`RunSummary::final_epoch`];
    /// with an output directory the checkpoint of that epoch is written, [`MODEL_FILE`] is not.
    Stopped,
}
