//! `cargo xtask train`: train aDMD on the protocol's training letters, checkpoint, and report the
//! paper's errors for the training and unseen letters under every K-fit setting and filter with the
//! decoder readout, and with the state-inclusive observables (no filter; stable fit).
//!
//! Files written to `--out` (default `target/train`): `config.toml` (the exact run configuration),
//! `checkpoint.safetensors` (every `checkpoint_every` epochs and at the end; weights, Adam state,
//! epoch), `model.safetensors` (final weights + config), `eval.json` (every per-letter number).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use koopman_linalg::FilterPolicy;
use protocol::{Group, Letter, LetterResult, Protocol, Quantity, Stat, Summary};
use training::{
    EvalSettings, KFit, LossTerms, Reconstruction, RunConfig, Trainer, TrainingData,
    ValidRunConfig, CHECKPOINT_FILE,
};

/// Arguments of `cargo xtask train`.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Run configuration (TOML, every key required, unknown keys rejected); default: the built-in
    /// defaults (`training::RunConfig::default()`, printed by `--print-config`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory (checkpoints, final model, config.toml, eval.json).
    #[arg(long, default_value = "target/train")]
    pub out: PathBuf,
    /// Override the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the config's epoch budget (with --resume: the total to reach).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Continue the run in `<out>/checkpoint.safetensors`.
    #[arg(long)]
    pub resume: bool,
    /// No progress bar and no per-letter table (summary only).
    #[arg(long)]
    pub quiet: bool,
    /// Skip training and only evaluate `<out>/checkpoint.safetensors`.
    #[arg(long)]
    pub eval_only: bool,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Noisy-fit sigma of the two state-inclusive evaluation columns (`state`, `state+sf`); the
    /// eight decoder columns use the config's `eval.noisy_fit_sigma`. 0.015 is reproduce-table's
    /// default (docs/generalisation.md).
    #[arg(long, default_value_t = 0.015)]
    pub state_fit_sigma: f64,
}

/// Every letter's result under one evaluation setting, labelled (e.g. `clean/none`).
type SettingResults = (String, Vec<(LetterResult, Reconstruction)>);

/// Runs the task: configuration, data, training, evaluation, report.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let config = load_config(&args)?;
    if args.print_config {
        print!("{}", config.to_toml());
        return Ok(());
    }
    let config = config.check().context("invalid run configuration")?;
    let (protocol, letters, data) = load_letters(&config)?;
    let ck_path = args.out.join(CHECKPOINT_FILE);
    let mut trainer = open_trainer(&args, &config, data, &ck_path)?;
    print_run_header(&config, &trainer);
    if !args.eval_only {
        train(&args, &config, &mut trainer, &ck_path)?;
    }
    let clean = trainer.clean_loss()?;
    print_clean_loss(trainer.epoch(), &clean);
    let settings = eval_settings(&config, &protocol, args.state_fit_sigma);
    let all = evaluate(&trainer, &protocol, &letters, &settings)?;
    if !args.quiet {
        print_per_letter(&letters, &all);
    }
    let json_settings = report_summary(&all);
    write_eval_json(&args.out, trainer.epoch(), &clean, json_settings)
}

/// The run configuration: `--config` (or the built-in defaults) with the `--seed` and
/// `--epochs` overrides applied; not yet checked.
fn load_config(args: &TrainArgs) -> anyhow::Result<RunConfig> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            RunConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?
        }
        None => RunConfig::default(),
    };
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    if let Some(epochs) = args.epochs {
        config.epochs = epochs;
    }
    Ok(config)
}

/// Opens LASA, prepares the protocol's letters and the training data of its training letters;
/// fails when the model's input dimension disagrees with the protocol's delay states.
fn load_letters(config: &ValidRunConfig) -> anyhow::Result<(Protocol, Vec<Letter>, TrainingData)> {
    let lasa = lasa::Lasa::open_default().context("could not open the LASA dataset")?;
    let shapes = lasa
        .single_stroke()
        .context("could not read the LASA files")?;
    let protocol = protocol::ProtocolParams::default()
        .check()
        .context("protocol")?;
    let letters = protocol.prepare(&shapes).context("letter preparation")?;
    let delays = protocol.params().delays;
    let nd = 2 * (delays + 1);
    if config.model.input_dim != nd {
        bail!(
            "model.input_dim = {} but the protocol's {} delays give delay states of dimension {nd}",
            config.model.input_dim,
            delays
        );
    }
    let data = protocol::training_data(&letters, delays)?;
    Ok((protocol, letters, data))
}

/// Creates `--out`, makes a fresh trainer or resumes `ck_path` (`--resume`, `--eval-only`),
/// and writes `config.toml`.
fn open_trainer(
    args: &TrainArgs,
    config: &ValidRunConfig,
    data: TrainingData,
    ck_path: &Path,
) -> anyhow::Result<Trainer> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let trainer = if args.resume || args.eval_only {
        Trainer::resume(config, data, ck_path)
            .with_context(|| format!("cannot resume from {}", ck_path.display()))?
    } else {
        Trainer::new(config, data)?
    };
    crate::atomic::write(args.out.join("config.toml"), config.to_toml())
        .with_context(|| format!("cannot write {}/config.toml", args.out.display()))?;
    Ok(trainer)
}

/// Prints the training letters, the model shape and the epoch budget.
fn print_run_header(config: &ValidRunConfig, trainer: &Trainer) {
    println!(
        "aDMD: {} training letters ({}), {} delay states each, model {}-{:?}-{}, {} epochs from epoch {}",
        trainer.data().names().len(),
        trainer.data().names().join(", "),
        trainer.data().lengths()[0],
        config.model.input_dim,
        config.model.hidden,
        config.model.latent_dim,
        config.epochs,
        trainer.epoch()
    );
}

/// Trains up to the configuration's epoch budget behind a progress bar (hidden with `--quiet`),
/// checkpointing into `--out`.
fn train(
    args: &TrainArgs,
    config: &ValidRunConfig,
    trainer: &mut Trainer,
    ck_path: &Path,
) -> anyhow::Result<()> {
    let bar = ProgressBar::new(config.epochs as u64);
    if args.quiet {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] epoch {pos}/{len} {per_sec} eta {eta} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(trainer.epoch() as u64);
    let result = trainer.run(Some(&args.out), &mut |r| {
        if r.epoch % 50 == 0 || r.epoch == config.epochs {
            bar.set_position(r.epoch as u64);
            let t = r.terms;
            bar.set_message(format!(
                "L {:.4e} = lin {:.3e} + a*pred {:.3e} + recon {:.3e} + b*W {:.1e}",
                t.total,
                t.lin,
                config.loss.alpha * t.pred,
                t.recon,
                config.loss.beta * t.weight_norm
            ));
        }
        std::ops::ControlFlow::Continue(())
    });
    bar.finish();
    let summary = result.context("training stopped (the last good checkpoint is kept)")?;
    println!(
        "trained {} epochs in {:.1} s ({:.2} ms/epoch); checkpoint {}",
        summary.epochs_run,
        summary.seconds,
        1e3 * summary.seconds / summary.epochs_run.max(1) as f64,
        ck_path.display()
    );
    Ok(())
}

/// Prints the loss terms on the clean training data at `epoch`.
fn print_clean_loss(epoch: usize, clean: &LossTerms<f64>) {
    println!(
        "clean training loss at epoch {}: total {:.5e} | L_lin {:.5e} | L_pred {:.5e} | L_recon {:.5e} | ||W||^2 {:.4e}",
        epoch,
        clean.total,
        clean.lin,
        clean.pred,
        clean.recon,
        clean.weight_norm
    );
}

/// The evaluation settings, labelled: every K-fit setting x filter policy with the decoder
/// readout, then the two state-inclusive ones (noisy-fit sigma `state_fit_sigma`).
fn eval_settings(
    config: &ValidRunConfig,
    protocol: &Protocol,
    state_fit_sigma: f64,
) -> Vec<(String, EvalSettings)> {
    let tol = config.eval.filter_tol;
    [KFit::Clean, KFit::NoisyCodes]
        .into_iter()
        .flat_map(|kfit| {
            [
                ("none", FilterPolicy::None, None),
                ("drop", FilterPolicy::Drop { tol }, None),
                ("stab", FilterPolicy::Stabilize { tol }, None),
                ("stablefit", FilterPolicy::None, Some(1.0)),
            ]
            .into_iter()
            .map(move |(name, policy, stable)| (kfit, name, policy, stable))
        })
        .map(|(kfit, name, policy, stable_rho_max)| {
            let label = format!(
                "{}/{name}",
                match kfit {
                    KFit::Clean => "clean",
                    KFit::NoisyCodes => "noisyK",
                },
            );
            (
                label,
                EvalSettings {
                    kfit,
                    policy,
                    truncation: protocol.params().truncation,
                    noisy: config.eval,
                    stable_rho_max,
                    readout: training::Readout::Decoder,
                },
            )
        })
        .chain(
            [("noisyK/state", None), ("noisyK/state+sf", Some(1.0))].map(
                |(label, stable_rho_max)| {
                    (
                        label.to_string(),
                        EvalSettings {
                            kfit: KFit::NoisyCodes,
                            policy: FilterPolicy::None,
                            truncation: protocol.params().truncation,
                            noisy: training::EvalConfig {
                                noisy_fit_sigma: state_fit_sigma,
                                ..config.eval
                            },
                            stable_rho_max,
                            readout: training::Readout::StateInclusive,
                        },
                    )
                },
            ),
        )
        .collect()
}

/// Evaluates every letter under every setting with the trained encoder (each setting's letters
/// on `protocol::evaluate_admd`'s pool of 2 threads).
fn evaluate(
    trainer: &Trainer,
    protocol: &Protocol,
    letters: &[Letter],
    settings: &[(String, EvalSettings)],
) -> anyhow::Result<Vec<SettingResults>> {
    let started = Instant::now();
    let mut all: Vec<SettingResults> = Vec::new();
    for (label, s) in settings {
        let r = protocol::evaluate_admd(
            trainer.model(),
            protocol,
            letters,
            s,
            training::Horizon::Windows,
        )?;
        all.push((label.clone(), r));
    }
    println!(
        "evaluated {} letters x {} settings in {:.1} s",
        letters.len(),
        settings.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(all)
}

/// Formats one E_pred value, or `diverged`.
fn fmt_measured(m: metrics::Measured) -> String {
    match m.sum() {
        Some(v) => format!("{v:>9.2e}"),
        None => format!("{:>9}", "diverged"),
    }
}

/// Prints the per-letter table: split, spectral radii, E_pred single / noisy per setting.
fn print_per_letter(letters: &[Letter], all: &[SettingResults]) {
    let fmt = fmt_measured;
    println!(
        "\nPer-letter E_pred, single / noisy (rho = spectral radius of K: clean / noisy codes)"
    );
    print!("{:<11} {:>5} {:>13}", "letter", "split", "rho");
    for (label, _) in all {
        print!(" {:>19}", label);
    }
    println!();
    for (i, l) in letters.iter().enumerate() {
        print!(
            "{:<11} {:>5} {:>6.3}/{:>6.3}",
            l.name,
            if l.train { "train" } else { "test" },
            all[0].1[i].1.spectral_radius,
            all[3].1[i].1.spectral_radius
        );
        for (_, r) in all {
            print!(" {}/{}", fmt(r[i].0.single.pred), fmt(r[i].0.noisy.pred));
        }
        println!();
    }
}

/// Prints the summary table (mean, median, diverged of E_pred per split) and returns the
/// `settings` object of `eval.json` (the summaries and every per-letter number).
fn report_summary(all: &[SettingResults]) -> serde_json::Map<String, serde_json::Value> {
    println!("\nSummary: mean (median) E_pred over finite letters, [diverged]");
    println!(
        "{:<12} {:>28} {:>28} {:>28} {:>28}",
        "setting", "train single", "train noisy", "unseen single", "unseen noisy"
    );
    let cell = |s: Summary| match (s.mean, s.median) {
        (Some(a), Some(b)) => format!("{a:.4e} ({b:.3e}) [{}]", s.diverged),
        _ => format!("- [{}]", s.diverged),
    };
    let mut json_settings = serde_json::Map::new();
    for (label, r) in all {
        let res: Vec<LetterResult> = r.iter().map(|(a, _)| a.clone()).collect();
        let row: Vec<Summary> = [
            (Group::Train, Quantity::SinglePred),
            (Group::Train, Quantity::NoisyPred),
            (Group::Unseen, Quantity::SinglePred),
            (Group::Unseen, Quantity::NoisyPred),
        ]
        .into_iter()
        .map(|(g, q)| Summary::of(&res, g, q, Stat::Sum))
        .collect();
        println!(
            "{:<12} {:>28} {:>28} {:>28} {:>28}",
            label,
            cell(row[0]),
            cell(row[1]),
            cell(row[2]),
            cell(row[3])
        );
        let letters_json: Vec<serde_json::Value> = r
            .iter()
            .map(|(lr, rec)| {
                serde_json::json!({
                    "name": lr.name,
                    "train": lr.train,
                    "single_pred": lr.single.pred.sum(),
                    "single_lin": lr.single.lin.sum(),
                    "noisy_pred": lr.noisy.pred.sum(),
                    "noisy_lin": lr.noisy.lin.sum(),
                    "rank": lr.rank,
                    "n_filtered": lr.n_filtered,
                    "spectral_radius": rec.spectral_radius,
                })
            })
            .collect();
        let summary_json = |s: Summary| serde_json::json!({"mean": s.mean, "median": s.median, "n": s.n, "diverged": s.diverged});
        json_settings.insert(
            label.clone(),
            serde_json::json!({
                "train_single": summary_json(row[0]),
                "train_noisy": summary_json(row[1]),
                "unseen_single": summary_json(row[2]),
                "unseen_noisy": summary_json(row[3]),
                "letters": letters_json,
            }),
        );
    }
    json_settings
}

/// Writes `<out>/eval.json`: the epoch, the clean loss and `json_settings`.
fn write_eval_json(
    out: &Path,
    epoch: usize,
    clean: &LossTerms<f64>,
    json_settings: serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<()> {
    let json = serde_json::json!({
        "epoch": epoch,
        "clean_loss": {
            "total": clean.total, "lin": clean.lin, "pred": clean.pred,
            "recon": clean.recon, "weight_norm": clean.weight_norm
        },
        "settings": json_settings,
    });
    let eval_path = out.join("eval.json");
    crate::atomic::write(&eval_path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("cannot write {}", eval_path.display()))?;
    println!("wrote {}", eval_path.display());
    Ok(())
}
