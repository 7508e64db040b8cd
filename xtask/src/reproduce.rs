//! `cargo xtask reproduce-table`: the main job.
//!
//! Fetches and verifies the LASA data, fits polynomial eDMD (n = 3, 4) on every letter, trains
//! aDMD on the protocol's training letters, evaluates every letter with the frozen encoder, and
//! writes into the run directory:
//! - `table1.md`, `table1.json`: Table 1 beside the paper's values (rows as in `results.json`;
//!   the Markdown opens with the paper's layout: [`crate::report::table1_markdown`]);
//! - `metrics.md`: the LASA literature metrics (DTW, swept error area, velocity RMSE, final point);
//! - `table2_<method>_{single,noisy}.{png,svg}`: Table 2, every letter in a grid;
//! - `results.json`: every number printed, per letter, enough to redraw any figure;
//! - `run.mcap`: config, per-epoch losses, trajectories, eigenvalues and tables (Foxglove);
//! - `config.toml`: the configuration that ran; `model/`: the trained model and checkpoint.
//!
//! Every input is checked before any training starts: the configuration (unknown or invalid keys),
//! the output directory (writable), and the dataset (fetched and verified).

mod check;
mod load;
mod methods;
mod table1;
mod table2;
mod writers;

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use training::eval::Horizon;

use crate::config::{ReproduceConfig, QUICK_EPOCHS};
use crate::runlog::RunLog;

use crate::workspace::git_revision;
pub use crate::workspace::workspace_root;
pub use check::{check_results, scored_samples, PAPER_HORIZON_METHOD};
pub(crate) use load::{checked, load_letters};
pub(crate) use methods::{admd_run, dmp_run, pedmd_noisy_fit, pedmd_run, MethodRun};
use writers::write_outputs;

/// Options of `cargo xtask reproduce-table`.
#[derive(clap::Args, Debug)]
pub struct ReproduceArgs {
    /// Reduced training budget (same code path) for CI: a few minutes at most.
    #[arg(long)]
    pub quick: bool,
    /// Seed of the run (training initialisation and noise, and the noisy initial conditions).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run configuration (TOML): every protocol, evaluation and training value; see
    /// `--print-config` for the defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory (default: target/reproduce-table, or target/reproduce-table-quick).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Skip training: evaluate the model of this checkpoint (a `checkpoint.safetensors`).
    #[arg(long)]
    pub from_checkpoint: Option<PathBuf>,
    /// No progress bar (one line per phase only).
    #[arg(long)]
    pub quiet: bool,
    /// Print the default configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
}

/// The process-wide Ctrl-C flag (the handler is installed once per process).
fn interrupt_flag() -> anyhow::Result<Arc<AtomicBool>> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    if let Some(flag) = FLAG.get() {
        return Ok(flag.clone());
    }
    let flag = Arc::new(AtomicBool::new(false));
    let handler_flag = flag.clone();
    ctrlc::set_handler(move || handler_flag.store(true, Ordering::SeqCst))
        .context("cannot install the Ctrl-C handler")?;
    Ok(FLAG.get_or_init(|| flag).clone())
}

struct Phases {
    started: Instant,
}

impl Phases {
    fn say(&self, what: &str) {
        println!("[{:7.1} s] {what}", self.started.elapsed().as_secs_f64());
    }
}

/// Runs the main job: configuration, output directory, data and run log checked first, then
/// the baselines, the training (or the checkpoint), the aDMD rows and the outputs.
pub fn run(args: ReproduceArgs) -> anyhow::Result<()> {
    if args.print_config {
        print!("{}", ReproduceConfig::default().to_toml()?);
        return Ok(());
    }
    let phases = Phases {
        started: Instant::now(),
    };
    let config = configuration(&args)?;
    let (protocol, training_config) = checked(&config)?;
    let out = output_directory(&args, &config, &phases)?;
    let (lasa, letters) = load_data(&protocol, &phases)?;
    let (mut log, interrupted) = open_log(&out, &config)?;
    let mut runs = baseline_runs(&protocol, &letters, &config, &phases)?;

    // 5. aDMD training.
    let set = config
        .augmentation
        .training_set(&protocol, &lasa, &letters)?;
    let data = crate::augment::training_data(&set, protocol.params().delays)?;
    let model_dir = out.join("model");
    std::fs::create_dir_all(&model_dir)?;
    let trainer = match &args.from_checkpoint {
        Some(path) => {
            let trainer = training::Trainer::resume(&training_config, data, path)
                .with_context(|| format!("cannot resume from {}", path.display()))?;
            phases.say(&format!(
                "aDMD loaded from {} (epoch {}); training skipped",
                path.display(),
                trainer.epoch()
            ));
            trainer
        }
        None => {
            phases.say(&format!(
                "training aDMD on {} letters for {} epochs",
                data.names().len(),
                config.training.epochs
            ));
            let mut trainer = training::Trainer::new(&training_config, data)?;
            train(
                &mut trainer,
                &config,
                &model_dir,
                &mut log,
                &interrupted,
                args.quiet,
            )?;
            trainer
        }
    };
    phases.say(&format!("aDMD trained ({} epochs)", trainer.epoch()));

    let admd = admd_runs(trainer.model(), &protocol, &letters, &config, &phases)?;
    runs.splice(0..0, admd);
    finish(&out, &letters, &runs, &config, &mut log, &phases)
}

/// Step 1: the configuration (`--config` or the defaults, `--quick`, `--seed`), validated by the
/// caller before any work.
fn configuration(args: &ReproduceArgs) -> anyhow::Result<ReproduceConfig> {
    let mut config = match &args.config {
        Some(path) => ReproduceConfig::from_file(path)?,
        None => ReproduceConfig::default(),
    };
    if args.quick {
        config.training.epochs = config.training.epochs.min(QUICK_EPOCHS);
    }
    if let Some(seed) = args.seed {
        config.training.seed = seed;
        config.protocol.seed = seed;
    }
    Ok(config)
}

/// Step 2: the output directory, created and probed writable before any work, with the
/// configuration that runs written into it.
fn output_directory(
    args: &ReproduceArgs,
    config: &ReproduceConfig,
    phases: &Phases,
) -> anyhow::Result<PathBuf> {
    let out = args.out.clone().unwrap_or_else(|| {
        workspace_root().join("target").join(if args.quick {
            "reproduce-table-quick"
        } else {
            "reproduce-table"
        })
    });
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let probe = out.join(".write-test");
    std::fs::write(&probe, b"ok")
        .with_context(|| format!("the output directory {} is not writable", out.display()))?;
    std::fs::remove_file(&probe).ok();
    crate::atomic::write(out.join("config.toml"), config.to_toml()?)?;
    phases.say(&format!(
        "configuration checked ({} epochs{}); writing to {}",
        config.training.epochs,
        if args.quick { ", --quick" } else { "" },
        out.display()
    ));
    Ok(out)
}

/// Step 3: the dataset (fetched if needed, verified) and the protocol's letters.
fn load_data(
    protocol: &protocol::Protocol,
    phases: &Phases,
) -> anyhow::Result<(lasa::Lasa, Vec<protocol::Letter>)> {
    let (lasa, letters) = load_letters(protocol)?;
    phases.say(&lasa.fetch_report().to_string());
    phases.say(&format!(
        "dataset verified in {}: {} letters ({} training, {} unseen), T = {}",
        lasa.dir().display(),
        letters.len(),
        letters.iter().filter(|l| l.train).count(),
        letters.iter().filter(|l| !l.train).count(),
        letters.first().map_or(0, |l| l.traj.ncols())
    ));
    Ok((lasa, letters))
}

/// The run log, finished on every exit path (Drop) and on Ctrl-C (checked between epochs), with
/// the configuration as its first record; and the Ctrl-C flag, cleared.
fn open_log(out: &Path, config: &ReproduceConfig) -> anyhow::Result<(RunLog, Arc<AtomicBool>)> {
    let mut log = RunLog::create(&out.join("run.mcap"))?;
    let interrupted = interrupt_flag()?;
    interrupted.store(false, Ordering::SeqCst);
    log.write(
        "/config",
        &json!({
            "git_revision": git_revision(),
            "seed": config.training.seed,
            "config": serde_json::to_value(config)?,
        }),
    )?;
    Ok((log, interrupted))
}

/// Step 4: the baselines: polynomial eDMD of every degree (clean, then the same noise-augmented fit
/// as aDMD's: the same-fit rows) and the DMP.
fn baseline_runs(
    protocol: &protocol::Protocol,
    letters: &[protocol::Letter],
    config: &ReproduceConfig,
    phases: &Phases,
) -> anyhow::Result<Vec<MethodRun>> {
    let mut runs = Vec::new();
    for &degree in &config.evaluation.pedmd_degrees {
        runs.push(pedmd_run(protocol, letters, degree, None, config)?);
        phases.say(&format!(
            "pEDMD n={degree} fitted and evaluated on every letter"
        ));
    }
    let noisy_fit = pedmd_noisy_fit(config)?;
    for &degree in &config.evaluation.pedmd_degrees {
        runs.push(pedmd_run(
            protocol,
            letters,
            degree,
            Some(&noisy_fit),
            config,
        )?);
        phases.say(&format!(
            "pEDMD n={degree} with the noise-augmented fit evaluated on every letter"
        ));
    }
    if config.evaluation.dmp {
        runs.push(dmp_run(protocol, letters, config)?);
        phases.say("DMP fitted and evaluated on every letter");
    }
    Ok(runs)
}

/// Step 6: aDMD's rows, every letter with its own K from its own codes: the default evaluation over
/// every sample, the same over the paper's `N_d`-step horizon, then each further variant once.
fn admd_runs(
    model: &autoencoder::Autoencoder,
    protocol: &protocol::Protocol,
    letters: &[protocol::Letter],
    config: &ReproduceConfig,
    phases: &Phases,
) -> anyhow::Result<Vec<MethodRun>> {
    let default = config.evaluation.admd_default();
    let mut runs = vec![admd_run(
        model,
        protocol,
        letters,
        config,
        &default,
        Horizon::Demo,
    )?];
    phases.say("aDMD evaluated on every letter with the frozen encoder");
    runs.push(admd_run(
        model,
        protocol,
        letters,
        config,
        &default,
        Horizon::Windows,
    )?);
    let mut compared = vec![default];
    for variant in &config.evaluation.admd_compare {
        if compared.contains(variant) {
            continue;
        }
        compared.push(*variant);
        runs.push(admd_run(
            model,
            protocol,
            letters,
            config,
            variant,
            Horizon::Demo,
        )?);
        phases.say(&format!("aDMD re-evaluated as {}", variant.method()));
    }
    Ok(runs)
}

/// Step 7: every output written, the run log finished, Table 1 and the files printed.
fn finish(
    out: &Path,
    letters: &[protocol::Letter],
    runs: &[MethodRun],
    config: &ReproduceConfig,
    log: &mut RunLog,
    phases: &Phases,
) -> anyhow::Result<()> {
    let outputs = write_outputs(out, letters, runs, config, log)?;
    log.finish()?;
    phases.say("done");
    println!("\n{}", std::fs::read_to_string(out.join("table1.md"))?);
    println!("Outputs in {}:", out.display());
    for path in outputs.iter().chain([&out.join("run.mcap")]) {
        println!("  {}", path.display());
    }
    Ok(())
}

/// Trains up to the epoch budget through `Trainer::run` into `model_dir` (its checkpoints, its
/// final checkpoint and model) with this task's display as the observer: every epoch's losses in
/// the run log, a progress bar; Ctrl-C (`interrupted`) stops the run after its epoch, the trainer
/// writes that epoch's checkpoint, and the task ends with the message to evaluate it.
fn train(
    trainer: &mut training::Trainer,
    config: &ReproduceConfig,
    model_dir: &Path,
    log: &mut RunLog,
    interrupted: &AtomicBool,
    quiet: bool,
) -> anyhow::Result<()> {
    let epochs = config.training.epochs;
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(epochs as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} epochs ({per_sec}) {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let started = Instant::now();
    let mut log_error = None;
    let summary = trainer.run(Some(model_dir), &mut |report| {
        let t = report.terms;
        let logged = log.write(
            "/train/loss",
            &json!({
                "epoch": report.epoch, "total": t.total, "lin": t.lin, "pred": t.pred,
                "recon": t.recon, "weights": t.weight_norm, "seconds": started.elapsed().as_secs_f64()
            }),
        );
        if let Err(e) = logged {
            log_error = Some(e);
            return ControlFlow::Break(());
        }
        bar.set_position(report.epoch as u64);
        if report.epoch % 50 == 0 || report.epoch == epochs {
            bar.set_message(format!(
                "loss {:.4e} (lin {:.3e}, pred {:.3e}, recon {:.3e})",
                t.total, t.lin, t.pred, t.recon
            ));
        }
        if interrupted.load(Ordering::SeqCst) {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    if let Some(e) = log_error {
        return Err(e);
    }
    if summary.stopped() {
        bar.abandon();
        log.finish()?;
        bail!(
            "interrupted at epoch {}: checkpoint {} and the run log are complete; resume with \
             --from-checkpoint to evaluate it",
            summary.final_epoch,
            model_dir.join(training::CHECKPOINT_FILE).display()
        );
    }
    bar.finish_and_clear();
    Ok(())
}
