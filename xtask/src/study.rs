//! `cargo xtask study`: the generalisation study of aDMD on the letters the encoder never saw.
//!
//! One option is changed at a time from the run configuration (the defaults, or `--config`), the
//! number of training letters held at the protocol's 7, and every variant is scored on the 19
//! unseen letters (mean and median single and noisy `E_pred`, diverged letters counted apart) and
//! on the training letters (mean single `E_pred`). Two kinds of option:
//! - **evaluation options** (no retraining; the base model is trained once, or loaded with
//!   `--from-checkpoint`): the filter policy (`none`, `drop`, `stabilize`, `stable_fit`), the K fit
//!   (clean or noise-augmented codes), the number and sigma of the noise-augmented copies, and the
//!   pseudo-inverse truncation of the evaluation fit;
//! - **training options** (one retraining each, `--jobs` at a time, each single-threaded): the
//!   training seed (the spread any other difference must exceed), latent size `m`, hidden width,
//!   training noise sigma, training length, and augmentation of the training letters (all their
//!   demonstrations; rotations about the goal).
//!
//! The reference rows are polynomial eDMD of degree 3 and 4 and the per-letter DMP on the same
//! letters. Outputs: `study.md` (the table) and `study.json` (every row) in the output directory,
//! plus each retrained model under `models/`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use koopman_linalg::Truncation;
use protocol::{Group, LetterResult, Quantity, Stat, Summary};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::json;

use crate::config::{AdmdVariant, FilterName, ReproduceConfig};
use crate::reproduce::{
    admd_run, checked, dmp_run, load_letters, pedmd_run, pedmd_run_fit, workspace_root,
};
use training::KFit;

/// Options of `cargo xtask study`.
#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    /// Base configuration (TOML, as `reproduce-table --print-config`); default: the defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory (default: target/study).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Evaluate the base model of this checkpoint instead of training it.
    #[arg(long)]
    pub from_checkpoint: Option<PathBuf>,
    /// Only the evaluation options (no retraining).
    #[arg(long)]
    pub eval_only: bool,
    /// Trainings run at the same time (each is single-threaded).
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Override the training length of every trained model (base and variants), for a quick look.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Continue from the checkpoints already in the output directory (`models/base`,
    /// `models/variant-N`) instead of training from scratch: an interrupted study resumes, and a
    /// finished one is re-evaluated with changed evaluation options without retraining. A
    /// checkpoint of another configuration is an error.
    #[arg(long)]
    pub reuse_models: bool,
}

/// One row of the study table.
#[derive(Debug, Clone, Serialize)]
pub struct StudyRow {
    /// The option changed (`base` for the unchanged configuration, `reference` for baselines).
    pub option: String,
    /// Its value.
    pub value: String,
    /// Whether this row needed its own training run.
    pub retrained: bool,
    /// Mean single `E_pred` over the training letters.
    pub train_single_mean: Option<f64>,
    /// Mean / median single `E_pred` over the unseen letters.
    pub unseen_single_mean: Option<f64>,
    /// Median single `E_pred` over the unseen letters.
    pub unseen_single_median: Option<f64>,
    /// Mean noisy `E_pred` over the unseen letters.
    pub unseen_noisy_mean: Option<f64>,
    /// Median noisy `E_pred` over the unseen letters.
    pub unseen_noisy_median: Option<f64>,
    /// Unseen letters whose single or noisy reconstruction diverged (not averaged in).
    pub unseen_diverged: usize,
    /// Wall time of this row's training and evaluation, seconds.
    pub seconds: f64,
}

fn row(
    option: &str,
    value: String,
    retrained: bool,
    results: &[LetterResult],
    seconds: f64,
) -> StudyRow {
    let s = |g, q| Summary::of(results, g, q, Stat::Sum);
    let train = s(Group::Train, Quantity::SinglePred);
    let single = s(Group::Unseen, Quantity::SinglePred);
    let noisy = s(Group::Unseen, Quantity::NoisyPred);
    StudyRow {
        option: option.to_string(),
        value,
        retrained,
        train_single_mean: train.mean,
        unseen_single_mean: single.mean,
        unseen_single_median: single.median,
        unseen_noisy_mean: noisy.mean,
        unseen_noisy_median: noisy.median,
        unseen_diverged: single.diverged.max(noisy.diverged),
        seconds,
    }
}

/// An evaluation-only variant: a changed copy of the configuration and the aDMD evaluation to run.
struct EvalVariant {
    option: &'static str,
    value: String,
    config: ReproduceConfig,
    variant: AdmdVariant,
}

fn eval_variants(base: &ReproduceConfig) -> Vec<EvalVariant> {
    let mut v = Vec::new();
    let default = base.evaluation.admd_default();
    let filters = [
        FilterName::None,
        FilterName::Drop,
        FilterName::Stabilize,
        FilterName::StableFit,
    ];
    for filter in filters {
        if filter != default.filter {
            v.push(EvalVariant {
                option: "policy",
                value: filter.as_str().to_string(),
                config: base.clone(),
                variant: AdmdVariant { filter, ..default },
            });
        }
    }
    for (kfit, filter) in [
        (KFit::Clean, FilterName::None),
        (KFit::Clean, FilterName::StableFit),
        (KFit::NoisyCodes, FilterName::None),
        (KFit::NoisyCodes, FilterName::StableFit),
    ] {
        if kfit == base.evaluation.admd_kfit && filter == default.filter {
            continue;
        }
        let mut c = base.clone();
        c.evaluation.admd_kfit = kfit;
        v.push(EvalVariant {
            option: "K fit + policy",
            value: format!("{kfit:?} + {}", filter.as_str()),
            config: c,
            variant: AdmdVariant { filter, ..default },
        });
    }
    for readout in [
        training::Readout::StateInclusive,
        training::Readout::Decoder,
        training::Readout::Linear,
        training::Readout::DecoderPlusLinear,
    ] {
        for filter in [FilterName::None, FilterName::StableFit] {
            for noisy_fit_sigma in [0.015, 0.05] {
                let variant = AdmdVariant {
                    readout,
                    filter,
                    noisy_fit_sigma,
                };
                if variant == default {
                    continue;
                }
                v.push(EvalVariant {
                    option: "readout + policy + noisy-fit sigma",
                    value: format!(
                        "{} + {} + {noisy_fit_sigma}",
                        readout.as_str(),
                        filter.as_str()
                    ),
                    config: base.clone(),
                    variant,
                });
            }
        }
    }
    for draws in [3, 30, 100] {
        let mut c = base.clone();
        c.training.eval.noisy_fit_draws = draws;
        v.push(EvalVariant {
            option: "noisy-fit copies",
            value: draws.to_string(),
            config: c,
            variant: default,
        });
    }
    for noisy_fit_sigma in [0.005, 0.01, 0.02, 0.025, 0.1] {
        v.push(EvalVariant {
            option: "noisy-fit sigma",
            value: noisy_fit_sigma.to_string(),
            config: base.clone(),
            variant: AdmdVariant {
                noisy_fit_sigma,
                ..default
            },
        });
    }
    for t in [
        Truncation::RelTol(1e-6),
        Truncation::RelTol(1e-4),
        Truncation::RelTol(1e-3),
        Truncation::RelTol(1e-2),
    ] {
        let mut c = base.clone();
        // Only the evaluation fit changes (the base model is not retrained); the training value is
        // set alike so the configuration stays consistent.
        c.protocol.truncation = training::TruncationConfig::from_linalg(t);
        c.training.truncation = c.protocol.truncation;
        v.push(EvalVariant {
            option: "eval pinv truncation",
            value: format!("{t:?}"),
            config: c,
            variant: default,
        });
    }
    v
}

/// A training variant: a changed copy of the configuration.
struct TrainVariant {
    option: &'static str,
    value: String,
    config: ReproduceConfig,
}

fn train_variants(base: &ReproduceConfig) -> Vec<TrainVariant> {
    let mut v = Vec::new();
    // The seed's own spread first: differences between options smaller than it mean little.
    for seed in [base.training.seed + 1, base.training.seed + 2] {
        let mut c = base.clone();
        c.training.seed = seed;
        v.push(TrainVariant {
            option: "training seed (spread of the base)",
            value: seed.to_string(),
            config: c,
        });
    }
    let m0 = base.training.model.latent_dim;
    for m in [m0 / 2, m0 + m0 / 2] {
        let mut c = base.clone();
        c.training.model.latent_dim = m;
        v.push(TrainVariant {
            option: "latent m",
            value: m.to_string(),
            config: c,
        });
    }
    let h0 = base.training.model.hidden.clone();
    {
        let mut c = base.clone();
        c.training.model.hidden = h0.iter().map(|w| 2 * w).collect();
        v.push(TrainVariant {
            option: "hidden widths",
            value: format!("{:?}", c.training.model.hidden),
            config: c,
        });
    }
    let s0 = base.training.noise.sigma;
    for sigma in [s0 / 2.0, 2.0 * s0] {
        let mut c = base.clone();
        c.training.noise.sigma = sigma;
        v.push(TrainVariant {
            option: "training noise sigma",
            value: sigma.to_string(),
            config: c,
        });
    }
    // (Both together, 196 trajectories, costs 28 base trainings and is left out.)
    for (all_demos, rotations) in [(true, 1), (false, 4)] {
        let mut c = base.clone();
        c.augmentation.all_demos = all_demos;
        c.augmentation.rotations = rotations;
        v.push(TrainVariant {
            option: "augmentation (7 training letters)",
            value: format!("all demos {all_demos}, rotations {rotations}"),
            config: c,
        });
    }
    let e0 = base.training.epochs;
    for epochs in [e0 / 3, 2 * e0] {
        let mut c = base.clone();
        c.training.epochs = epochs;
        v.push(TrainVariant {
            option: "epochs",
            value: epochs.to_string(),
            config: c,
        });
    }
    v
}

/// Trains `config`'s model, checkpointing into `dir`; with `reuse`, continues from the checkpoint
/// already in `dir` (if any) up to the configured epochs.
fn train_model(
    config: &ReproduceConfig,
    lasa: &lasa::Lasa,
    letters: &[protocol::Letter],
    dir: &std::path::Path,
    reuse: bool,
) -> anyhow::Result<training::Trainer> {
    let (protocol, valid) = checked(config)?;
    let set = config.augmentation.training_set(&protocol, lasa, letters)?;
    let data = crate::augment::training_data(&set, protocol.params().delays)?;
    let checkpoint = dir.join(training::CHECKPOINT_FILE);
    let stamp = dir.join(TRAINED_BY_FILE);
    let trained_by = training_fingerprint(config)?;
    let mut trainer = if reuse && checkpoint.exists() {
        // The checkpoint itself checks the model, loss, optimiser, noise, seed and truncation;
        // the stamp covers the rest of what shapes training (letters, delays, augmentation,
        // epochs).
        match std::fs::read_to_string(&stamp) {
            Ok(saved) => anyhow::ensure!(
                saved == trained_by,
                "cannot reuse {}: it was trained with another configuration (see {}); remove \
                 the directory or drop --reuse-models",
                checkpoint.display(),
                stamp.display()
            ),
            Err(_) => eprintln!(
                "warning: {} has no {TRAINED_BY_FILE}: only the settings stored in the checkpoint \
                 were checked",
                dir.display()
            ),
        }
        let trainer = training::Trainer::resume(&valid, data, &checkpoint)
            .with_context(|| format!("cannot reuse {}", checkpoint.display()))?;
        anyhow::ensure!(
            trainer.epoch() <= config.training.epochs,
            "cannot reuse {}: it is at epoch {}, past this run's {} epochs",
            checkpoint.display(),
            trainer.epoch(),
            config.training.epochs
        );
        trainer
    } else {
        training::Trainer::new(&valid, data)?
    };
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::write(&stamp, &trained_by)
        .with_context(|| format!("cannot write {}", stamp.display()))?;
    trainer.run(Some(dir), &mut |_| {})?;
    Ok(trainer)
}

/// File beside each study checkpoint: the configuration that trained it
/// ([`training_fingerprint`]), checked by `--reuse-models`.
const TRAINED_BY_FILE: &str = "trained-by.toml";

/// Everything of a configuration that shapes a trained model, as TOML: the whole configuration
/// with the evaluation-only parts (`[evaluation]`, `training.eval`) at their defaults.
fn training_fingerprint(config: &ReproduceConfig) -> anyhow::Result<String> {
    let mut c = config.clone();
    c.evaluation = Default::default();
    c.training.eval = Default::default();
    c.to_toml()
}

/// The linear reference: DMD on each letter's own delay states (`K = X2 pinv(X1)` in `n (d + 1)`
/// dimensions, no encoder), rolled out from the first delay state (and the protocol's noisy ones),
/// read through the first `n` rows; `E_lin` is not computed (the delay space is the state space).
/// With [`KFit::NoisyCodes`] the pairs of noise-augmented copies (sigma `sigma`; their number and
/// seed from `training.eval`) of the delay states are stacked beside the clean ones (as aDMD's
/// evaluation does with codes: in effect a ridge regression).
fn hankel_dmd(
    protocol: &protocol::Protocol,
    letters: &[protocol::Letter],
    config: &ReproduceConfig,
    kfit: KFit,
    filter: FilterName,
    sigma: f64,
) -> anyhow::Result<Vec<LetterResult>> {
    let delays = protocol.params().delays;
    letters
        .par_iter()
        .map(|letter| {
            let x = letter.traj.as_ref();
            let n = x.nrows();
            let xd = delay_coordinates::embed(x, delays)?;
            let steps = xd.ncols() - 1;
            let stream = metrics::stream_for_name(&letter.name);
            // The same noisy fit as aDMD's and pEDMD's: copies from `metrics::NoisyFit` (one
            // owner, options of `training.eval` at this sigma), stacked fit by koopman-linalg.
            let eval = training::EvalConfig {
                noisy_fit_sigma: sigma,
                ..config.training.eval
            };
            let copies = if kfit == KFit::NoisyCodes {
                training::eval::noisy_fit(&eval)?.copies(xd.as_ref(), stream)?
            } else {
                faer::Mat::zeros(xd.nrows(), 0)
            };
            let weight = if kfit == KFit::NoisyCodes {
                training::eval::noisy_fit(&eval)?.weight_for(xd.ncols())
            } else {
                1.0
            };
            let fit = koopman_linalg::fit_dmd_augmented(
                xd.as_ref(),
                copies.as_ref(),
                weight,
                config.truncation(),
                koopman_linalg::FitRoute::Gram,
                koopman_linalg::GramRoute::default(),
            )?;
            let k = if filter == FilterName::StableFit {
                koopman_linalg::fit_dmd_stable_from(
                    &fit.fit,
                    fit.y1.as_ref(),
                    fit.y2.as_ref(),
                    config.evaluation.stable_rho_max,
                )?
                .k
            } else {
                fit.fit.k
            };
            let noisy = protocol.sampler().sample_column(xd.as_ref(), 0, stream)?;
            let error_of = |z0: Vec<f64>| {
                let r = koopman_linalg::rollout(k.as_ref(), &z0, steps);
                let mut acc = metrics::ErrorAccumulator::new();
                for s in 0..steps {
                    let pred: Vec<f64> = (0..n).map(|i| r[(i, s)]).collect();
                    let truth: Vec<f64> = (0..n).map(|i| x[(i, s + 1)]).collect();
                    acc.push(&pred, &truth);
                }
                acc.finish()
            };
            let col = |m: &faer::Mat<f64>, j: usize| (0..m.nrows()).map(|i| m[(i, j)]).collect();
            let single = error_of(col(&xd, 0));
            let noisy_errors: Vec<metrics::Measured> = (0..noisy.ncols())
                .map(|j| error_of(col(&noisy, j)))
                .collect();
            let noisy = metrics::aggregate_mean(&noisy_errors);
            Ok(LetterResult {
                name: letter.name.clone(),
                train: letter.train,
                single: protocol::Errors {
                    pred: single,
                    lin: single,
                },
                noisy: protocol::Errors {
                    pred: noisy,
                    lin: noisy,
                },
                literature: None,
                rank: 0,
                observables: xd.nrows(),
                n_filtered: 0,
                samples: xd.ncols(),
            })
        })
        .collect()
}

/// The autoencoder's own share of the error: every delay state encoded and decoded (no `K`, no
/// rollout), scored like a single reconstruction (`x_2 .. x_N`); the noisy columns repeat it.
fn autoencoder_only(
    model: &autoencoder::Autoencoder,
    protocol: &protocol::Protocol,
    letters: &[protocol::Letter],
) -> anyhow::Result<Vec<LetterResult>> {
    let delays = protocol.params().delays;
    letters
        .iter()
        .map(|letter| {
            let x = letter.traj.as_ref();
            let xd = delay_coordinates::embed(x, delays)?;
            let decoded = model.decode_mat(model.encode_mat(xd.as_ref())?.as_ref())?;
            let mut acc = metrics::ErrorAccumulator::new();
            for s in 1..xd.ncols() {
                let pred: Vec<f64> = (0..x.nrows()).map(|i| decoded[(i, s)]).collect();
                let truth: Vec<f64> = (0..x.nrows()).map(|i| x[(i, s)]).collect();
                acc.push(&pred, &truth);
            }
            let e = acc.finish();
            Ok(LetterResult {
                name: letter.name.clone(),
                train: letter.train,
                single: protocol::Errors { pred: e, lin: e },
                noisy: protocol::Errors { pred: e, lin: e },
                literature: None,
                rank: 0,
                observables: model.config().latent_dim,
                n_filtered: 0,
                samples: xd.ncols(),
            })
        })
        .collect()
}

fn fmt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.4}"))
}

/// What every step of the study reads: the base configuration, its protocol, the letters, the
/// output directory and the start time.
struct Study {
    base: ReproduceConfig,
    base_valid: training::ValidRunConfig,
    protocol: protocol::Protocol,
    lasa: lasa::Lasa,
    letters: Vec<protocol::Letter>,
    out: PathBuf,
    started: Instant,
}

impl Study {
    /// Prints `what` on stderr, prefixed with the seconds since the study started.
    fn say(&self, what: &str) {
        eprintln!("[{:>6.1} s] {what}", self.started.elapsed().as_secs_f64());
    }

    /// The base configuration's training data: its augmentation of the training letters.
    fn base_training_data(&self) -> anyhow::Result<training::TrainingData> {
        let set = self
            .base
            .augmentation
            .training_set(&self.protocol, &self.lasa, &self.letters)?;
        crate::augment::training_data(&set, self.protocol.params().delays)
    }
}

/// Runs the study (see the module docs): load, reference rows, base model, evaluation options,
/// training options, outputs.
pub fn run(args: StudyArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let base = load_base_config(&args)?;
    let (protocol, base_valid) = checked(&base)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| workspace_root().join("target").join("study"));
    std::fs::create_dir_all(out.join("models"))
        .with_context(|| format!("cannot create {}", out.display()))?;
    let (lasa, letters) = load_letters(&protocol)?;
    let study = Study {
        base,
        base_valid,
        protocol,
        lasa,
        letters,
        out,
        started,
    };
    let mut rows = reference_rows(&study.protocol, &study.letters, &study.base)?;
    study.say("baselines evaluated");

    let t = Instant::now();
    let base_model = load_or_train_base(&study, &args)?;
    rows.extend(base_rows(
        &study,
        &base_model,
        args.from_checkpoint.is_none(),
        t,
    )?);
    study.say("base model evaluated");

    rows.extend(eval_option_rows(&study, &base_model)?);
    study.say("evaluation options done");

    if !args.eval_only {
        rows.extend(train_option_rows(&study, &args)?);
    }
    write_outputs(&study.out, &study.base, &rows)?;
    study.say(&format!(
        "study written to {}",
        study.out.join("study.md").display()
    ));
    Ok(())
}

/// The base configuration: `--config` (or the defaults) with the `--epochs` override.
fn load_base_config(args: &StudyArgs) -> anyhow::Result<ReproduceConfig> {
    let mut base = match &args.config {
        Some(path) => ReproduceConfig::from_file(path)?,
        None => ReproduceConfig::default(),
    };
    if let Some(epochs) = args.epochs {
        base.training.epochs = epochs;
    }
    Ok(base)
}

/// The reference rows: pEDMD (plain and noise-augmented fit) of each degree, the DMP, and
/// Hankel DMD under each K fit and filter.
fn reference_rows(
    protocol: &protocol::Protocol,
    letters: &[protocol::Letter],
    base: &ReproduceConfig,
) -> anyhow::Result<Vec<StudyRow>> {
    let mut rows = Vec::new();
    let policy = base.evaluation.policy(base.evaluation.pedmd_filter);
    for &degree in &base.evaluation.pedmd_degrees {
        let t = Instant::now();
        let run = pedmd_run(protocol, letters, degree, policy, base)?;
        rows.push(row(
            "reference",
            run.method.clone(),
            false,
            &run.results,
            t.elapsed().as_secs_f64(),
        ));
    }
    // The same noise-augmented fit as aDMD's (its default sigma; one owner, `metrics::NoisyFit`).
    let noisy_fit = training::eval::noisy_fit(&training::EvalConfig {
        noisy_fit_sigma: base.evaluation.admd_noisy_fit_sigma,
        ..base.training.eval
    })?;
    for &degree in &base.evaluation.pedmd_degrees {
        let t = Instant::now();
        let run = pedmd_run_fit(
            protocol,
            letters,
            degree,
            policy,
            base,
            protocol::PedmdFit::Noisy(noisy_fit),
        )?;
        rows.push(row(
            "reference",
            format!(
                "pEDMD-{degree}, noisy-copies fit (sigma {})",
                base.evaluation.admd_noisy_fit_sigma
            ),
            false,
            &run.results,
            t.elapsed().as_secs_f64(),
        ));
    }
    let t = Instant::now();
    let dmp = dmp_run(protocol, letters, base)?;
    rows.push(row(
        "reference",
        dmp.method.clone(),
        false,
        &dmp.results,
        t.elapsed().as_secs_f64(),
    ));
    let sigma = base.evaluation.admd_noisy_fit_sigma;
    for (kfit, filter, sigma) in [
        (KFit::Clean, FilterName::None, 0.0),
        (KFit::Clean, FilterName::StableFit, 0.0),
        (KFit::NoisyCodes, FilterName::None, 0.05),
        (KFit::NoisyCodes, FilterName::StableFit, 0.05),
        (KFit::NoisyCodes, FilterName::None, sigma),
        (KFit::NoisyCodes, FilterName::StableFit, sigma),
    ] {
        let t = Instant::now();
        let results = hankel_dmd(protocol, letters, base, kfit, filter, sigma)?;
        let mut label = String::from("Hankel DMD (no encoder)");
        if kfit == KFit::NoisyCodes {
            label.push_str(&format!(", noisy-copies fit (sigma {sigma})"));
        }
        if filter == FilterName::StableFit {
            label.push_str(", stable fit");
        }
        rows.push(row(
            "reference",
            label,
            false,
            &results,
            t.elapsed().as_secs_f64(),
        ));
    }
    Ok(rows)
}

/// The base model: loaded from `--from-checkpoint`, else trained (or continued with
/// `--reuse-models`) into `<out>/models/base`.
fn load_or_train_base(study: &Study, args: &StudyArgs) -> anyhow::Result<training::Trainer> {
    let Study {
        base,
        lasa,
        letters,
        ..
    } = study;
    Ok(match &args.from_checkpoint {
        Some(path) => {
            training::Trainer::resume(&study.base_valid, study.base_training_data()?, path)
                .with_context(|| format!("cannot load {}", path.display()))?
        }
        None => {
            study.say(&format!(
                "training the base model ({} epochs)",
                base.training.epochs
            ));
            train_model(
                base,
                lasa,
                letters,
                &study.out.join("models").join("base"),
                args.reuse_models,
            )?
        }
    })
}

/// The base model's row (`retrained` unless it was loaded; its time counted from `started`,
/// before loading or training it), the autoencoder-alone diagnostic and the untrained-encoder
/// control.
fn base_rows(
    study: &Study,
    base_model: &training::Trainer,
    retrained: bool,
    started: Instant,
) -> anyhow::Result<Vec<StudyRow>> {
    let Study {
        base,
        protocol,
        letters,
        ..
    } = study;
    let mut rows = Vec::new();
    let default = base.evaluation.admd_default();
    let base_run = admd_run(base_model.model(), protocol, letters, base, &default)?;
    rows.push(row(
        "base",
        format!(
            "m {}, hidden {:?}, sigma {}, {} epochs, {:?} + {} + {} + noisy-fit sigma {}",
            base.training.model.latent_dim,
            base.training.model.hidden,
            base.training.noise.sigma,
            base_model.epoch(),
            base.evaluation.admd_kfit,
            default.readout.as_str(),
            default.filter.as_str(),
            default.noisy_fit_sigma
        ),
        retrained,
        &base_run.results,
        started.elapsed().as_secs_f64(),
    ));
    let t = Instant::now();
    let ae = autoencoder_only(base_model.model(), protocol, letters)?;
    rows.push(row(
        "diagnostic",
        "base autoencoder alone: h(Psi(Phi(x^(d)_t))) against x_t (no K)".to_string(),
        false,
        &ae,
        t.elapsed().as_secs_f64(),
    ));
    // Control: what the learnt observables add over random ones.
    let t = Instant::now();
    let untrained = training::Trainer::new(&study.base_valid, study.base_training_data()?)?;
    let run = admd_run(untrained.model(), protocol, letters, base, &default)?;
    rows.push(row(
        "diagnostic",
        "untrained encoder (the seed's initial weights), default evaluation".to_string(),
        false,
        &run.results,
        t.elapsed().as_secs_f64(),
    ));
    Ok(rows)
}

/// One row per evaluation option ([`eval_variants`]), on the base model.
fn eval_option_rows(
    study: &Study,
    base_model: &training::Trainer,
) -> anyhow::Result<Vec<StudyRow>> {
    let mut rows = Vec::new();
    for variant in eval_variants(&study.base) {
        let t = Instant::now();
        let (p, _) = checked(&variant.config)?;
        let run = admd_run(
            base_model.model(),
            &p,
            &study.letters,
            &variant.config,
            &variant.variant,
        )?;
        rows.push(row(
            variant.option,
            variant.value,
            false,
            &run.results,
            t.elapsed().as_secs_f64(),
        ));
    }
    Ok(rows)
}

/// One row per training option ([`train_variants`]), each trained into
/// `<out>/models/variant-N`, `--jobs` at a time; rows in variant order.
fn train_option_rows(study: &Study, args: &StudyArgs) -> anyhow::Result<Vec<StudyRow>> {
    let variants = train_variants(&study.base);
    study.say(&format!(
        "training {} variants, {} at a time",
        variants.len(),
        args.jobs
    ));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.max(1))
        .build()
        .context("thread pool")?;
    let trained: Vec<anyhow::Result<StudyRow>> = pool.install(|| {
        variants
            .par_iter()
            .enumerate()
            .map(|(i, variant)| {
                let t = Instant::now();
                let dir = study.out.join("models").join(format!("variant-{i}"));
                let trainer = train_model(
                    &variant.config,
                    &study.lasa,
                    &study.letters,
                    &dir,
                    args.reuse_models,
                )
                .with_context(|| format!("{} = {}", variant.option, variant.value))?;
                let (p, _) = checked(&variant.config)?;
                let run = admd_run(
                    trainer.model(),
                    &p,
                    &study.letters,
                    &variant.config,
                    &variant.config.evaluation.admd_default(),
                )?;
                let r = row(
                    variant.option,
                    variant.value.clone(),
                    true,
                    &run.results,
                    t.elapsed().as_secs_f64(),
                );
                study.say(&format!(
                    "{} = {}: unseen single {} noisy {}",
                    r.option,
                    r.value,
                    fmt(r.unseen_single_mean),
                    fmt(r.unseen_noisy_mean)
                ));
                Ok(r)
            })
            .collect()
    });
    trained.into_iter().collect()
}

/// Writes `study.md` (the table, also printed) and `study.json` (the base configuration and
/// every row) into `out`.
fn write_outputs(out: &Path, base: &ReproduceConfig, rows: &[StudyRow]) -> anyhow::Result<()> {
    let mut md = String::from(
        "# aDMD generalisation study (`cargo xtask study`)\n\n\
         One option changed at a time from the base configuration; 7 training letters, scored on \
         the 19 unseen letters (single and noisy `E_pred`, sum over steps, scaled units; mean and \
         median over finite letters, diverged letters counted apart) and on the 7 training letters \
         (mean single `E_pred`).\n\n\
         | option | value | retrained | train single mean | unseen single mean | unseen single median | unseen noisy mean | unseen noisy median | unseen diverged | seconds |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.0} |\n",
            r.option,
            r.value,
            if r.retrained { "yes" } else { "no" },
            fmt(r.train_single_mean),
            fmt(r.unseen_single_mean),
            fmt(r.unseen_single_median),
            fmt(r.unseen_noisy_mean),
            fmt(r.unseen_noisy_median),
            r.unseen_diverged,
            r.seconds
        ));
    }
    std::fs::write(out.join("study.md"), &md)?;
    std::fs::write(
        out.join("study.json"),
        serde_json::to_string_pretty(&json!({
            "config": serde_json::to_value(base)?,
            "rows": rows,
        }))?,
    )?;
    println!("{md}");
    Ok(())
}
