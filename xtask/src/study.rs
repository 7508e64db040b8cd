//! `cargo xtask study`: the generalisation study of aDMD on the letters the encoder never saw.
//!
//! One option is changed at a time from the run configuration (the defaults, or `--config`), the
//! number of training letters held at the protocol's 7, and every variant is scored on the 19
//! unseen letters (mean and median single and noisy `E_pred`, diverged letters counted apart) and
//! on the training letters (mean single `E_pred`). Two kinds of option:
//! - **evaluation options** (no retraining; the base model is trained once, or loaded with
//!   `--from-checkpoint`): the filter policy (`none`, `drop`, `stabilize`) or the stable fit, the K fit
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
use protocol::{Group, LetterResult, Quantity, Stat, Summary};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::json;

use self::variants::{eval_variants, train_variants};
use crate::config::ReproduceConfig;
use crate::reproduce::{
    admd_run, checked, dmp_run, load_letters, pedmd_noisy_fit, pedmd_run, workspace_root,
};
use training::KFit;

mod variants;

/// The samples every aDMD row of the study is scored over: the paper's `N_d`-step sums.
const STUDY_HORIZON: training::Horizon = training::Horizon::Windows;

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
    crate::atomic::write(&stamp, &trained_by)
        .with_context(|| format!("cannot write {}", stamp.display()))?;
    trainer.run(Some(dir), &mut |_| std::ops::ControlFlow::Continue(()))?;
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

/// The Hankel DMD baseline's fit ([`protocol::HankelDmd`]): with [`KFit::NoisyCodes`] the
/// noise-augmented copies of sigma `sigma` (their number and seed from `training.eval`), with
/// `stable_fit` the stable fit at the evaluation's `stable_rho_max`.
fn hankel_method(
    config: &ReproduceConfig,
    kfit: KFit,
    stable_fit: bool,
    sigma: f64,
) -> anyhow::Result<protocol::HankelDmd> {
    let eval = training::EvalConfig {
        noisy_fit_sigma: sigma,
        ..config.training.eval
    };
    Ok(protocol::HankelDmd {
        noisy: match kfit {
            KFit::NoisyCodes => Some(training::eval::noisy_fit(&eval)?),
            KFit::Clean => None,
        },
        stable_rho_max: stable_fit.then_some(config.evaluation.stable_rho_max),
    })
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
                single: metrics::ReconstructionErrors::both(e),
                noisy: metrics::ReconstructionErrors::both(e),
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
    for &degree in &base.evaluation.pedmd_degrees {
        let t = Instant::now();
        let run = pedmd_run(protocol, letters, degree, None, base)?;
        rows.push(row(
            "reference",
            run.method.to_string(),
            false,
            &run.results,
            t.elapsed().as_secs_f64(),
        ));
    }
    // The same noise-augmented fit as aDMD's (its default sigma; one owner, `metrics::NoisyFit`).
    let noisy_fit = pedmd_noisy_fit(base)?;
    for &degree in &base.evaluation.pedmd_degrees {
        let t = Instant::now();
        let run = pedmd_run(protocol, letters, degree, Some(&noisy_fit), base)?;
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
        dmp.method.to_string(),
        false,
        &dmp.results,
        t.elapsed().as_secs_f64(),
    ));
    rows.extend(hankel_rows(protocol, letters, base)?);
    Ok(rows)
}

/// The Hankel DMD baseline's rows: clean and noisy fits (at the training's and the aDMD
/// default's sigma), plain and stable.
fn hankel_rows(
    protocol: &protocol::Protocol,
    letters: &[protocol::Letter],
    base: &ReproduceConfig,
) -> anyhow::Result<Vec<StudyRow>> {
    let mut rows = Vec::new();
    let sigma = base.evaluation.admd_noisy_fit_sigma;
    for (kfit, stable_fit, sigma) in [
        (KFit::Clean, false, 0.0),
        (KFit::Clean, true, 0.0),
        (KFit::NoisyCodes, false, 0.05),
        (KFit::NoisyCodes, true, 0.05),
        (KFit::NoisyCodes, false, sigma),
        (KFit::NoisyCodes, true, sigma),
    ] {
        let t = Instant::now();
        let evaluation =
            protocol::Evaluation::HankelDmd(hankel_method(base, kfit, stable_fit, sigma)?);
        let results: Vec<LetterResult> = protocol::evaluate(protocol, letters, &evaluation)?
            .into_iter()
            .map(|e| e.result)
            .collect();
        let mut label = format!("{} (no encoder)", protocol::Method::HankelDmd);
        if kfit == KFit::NoisyCodes {
            label.push_str(&format!(", noisy-copies fit (sigma {sigma})"));
        }
        if stable_fit {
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
    let base_run = admd_run(
        base_model.model(),
        protocol,
        letters,
        base,
        &default,
        STUDY_HORIZON,
    )?;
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
            training::fit_label(default.stable_fit, default.filter),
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
    let run = admd_run(
        untrained.model(),
        protocol,
        letters,
        base,
        &default,
        STUDY_HORIZON,
    )?;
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
            STUDY_HORIZON,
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
                    STUDY_HORIZON,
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
    crate::atomic::write(out.join("study.md"), &md)?;
    crate::atomic::write(
        out.join("study.json"),
        serde_json::to_string_pretty(&json!({
            "config": serde_json::to_value(base)?,
            "rows": rows,
        }))?,
    )?;
    println!("{md}");
    Ok(())
}
