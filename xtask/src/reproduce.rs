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

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use anyhow::{bail, Context};
use faer::{Mat, MatRef};
use indicatif::{ProgressBar, ProgressStyle};
use koopman_linalg::FilterPolicy;
use protocol::{Letter, LetterResult, Protocol};
use serde_json::json;

use crate::config::{AdmdVariant, ReproduceConfig, QUICK_EPOCHS};
use crate::plots::{draw_grid, LetterPlot};
use crate::report::{method_rows, table1_markdown, LetterErrors, Table1Row};
use crate::runlog::RunLog;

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

/// The workspace root (the parent of xtask's manifest directory).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives one level below the workspace root")
        .to_path_buf()
}

fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(workspace_root())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".to_string())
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

/// Method name and per-letter reconstructions (scaled units, `n x T` each, column 0 = x_1).
pub(crate) struct MethodRun {
    pub(crate) method: String,
    pub(crate) results: Vec<LetterResult>,
    single: Vec<Mat<f64>>,
    noisy: Vec<Vec<Mat<f64>>>,
    /// Eigenvalues of each letter's K before and after filtering: (re, im) pairs.
    eigenvalues: Vec<(Vec<faer::c64>, Vec<faer::c64>)>,
    policy: FilterPolicy,
    /// Whether E_lin applies (not for the DMP, which has no observable space; its `lin` fields
    /// are never read).
    has_lin: bool,
    /// How each letter's `K` was fitted (Table 1's note; empty for the DMP).
    k_fit: String,
    /// Which samples the errors cover (Table 1's note).
    horizon: String,
}

/// The horizon note of a run scored over every one of the letters' `t` samples.
fn all_samples(t: usize) -> String {
    format!("all T = {t} samples")
}

/// The K-fit note of a noise-augmented fit.
fn noisy_fit_note(noisy: &training::EvalConfig) -> String {
    format!(
        "clean + {} noisy copies (sigma {}, seed {}, stream per letter)",
        noisy.noisy_fit_draws, noisy.noisy_fit_sigma, noisy.noisy_fit_seed
    )
}

/// Runs the main job.
pub fn run(args: ReproduceArgs) -> anyhow::Result<()> {
    if args.print_config {
        print!("{}", ReproduceConfig::default().to_toml()?);
        return Ok(());
    }
    let phases = Phases {
        started: Instant::now(),
    };

    // 1. Configuration: everything is validated before any work.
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
    let (protocol, training_config) = checked(&config)?;

    // 2. Output directory: writable before any work.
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
    std::fs::write(out.join("config.toml"), config.to_toml()?)?;
    phases.say(&format!(
        "configuration checked ({} epochs{}); writing to {}",
        config.training.epochs,
        if args.quick { ", --quick" } else { "" },
        out.display()
    ));

    // 3. Data.
    let (lasa, letters) = load_letters(&protocol)?;
    phases.say(&lasa.fetch_report().to_string());
    phases.say(&format!(
        "dataset verified in {}: {} letters ({} training, {} unseen), T = {}",
        lasa.dir().display(),
        letters.len(),
        letters.iter().filter(|l| l.train).count(),
        letters.iter().filter(|l| !l.train).count(),
        letters.first().map_or(0, |l| l.traj.ncols())
    ));

    // The run log, finished on every exit path (Drop) and on Ctrl-C (checked between epochs).
    let mut log = RunLog::create(&out.join("run.mcap"))?;
    let interrupted = interrupt_flag()?;
    interrupted.store(false, Ordering::SeqCst);
    log.write(
        "/config",
        &json!({
            "git_revision": git_revision(),
            "seed": config.training.seed,
            "config": serde_json::to_value(&config)?,
        }),
    )?;

    // 4. Polynomial eDMD baselines.
    let mut runs = Vec::new();
    for &degree in &config.evaluation.pedmd_degrees {
        let policy = config.evaluation.policy(config.evaluation.pedmd_filter);
        let run = pedmd_run(&protocol, &letters, degree, policy, &config)?;
        phases.say(&format!(
            "pEDMD n={degree} fitted and evaluated on every letter"
        ));
        runs.push(run);
    }
    // The same noise-augmented fit as aDMD's (its default sigma): the same-fit rows.
    let noisy_eval = training::EvalConfig {
        noisy_fit_sigma: config.evaluation.admd_noisy_fit_sigma,
        ..config.training.eval
    };
    let noisy_fit = training::eval::noisy_fit(&noisy_eval)?;
    for &degree in &config.evaluation.pedmd_degrees {
        let policy = config.evaluation.policy(config.evaluation.pedmd_filter);
        let mut run = pedmd_run_fit(
            &protocol,
            &letters,
            degree,
            policy,
            &config,
            protocol::PedmdFit::Noisy(noisy_fit),
        )?;
        run.method = format!("pEDMD-{degree}[noisy fit]");
        run.k_fit = noisy_fit_note(&noisy_eval);
        phases.say(&format!(
            "pEDMD n={degree} with the noise-augmented fit evaluated on every letter"
        ));
        runs.push(run);
    }

    if config.evaluation.dmp {
        runs.push(dmp_run(&protocol, &letters, &config)?);
        phases.say("DMP fitted and evaluated on every letter");
    }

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
    if args.from_checkpoint.is_none() {
        trainer.save_checkpoint(&model_dir.join(training::CHECKPOINT_FILE))?;
        trainer.model().save(model_dir.join(training::MODEL_FILE))?;
    }
    phases.say(&format!("aDMD trained ({} epochs)", trainer.epoch()));

    // 6. aDMD evaluation: every letter gets its own K from its own codes.
    let default = config.evaluation.admd_default();
    let admd = admd_run_over(
        trainer.model(),
        &protocol,
        &letters,
        &config,
        &default,
        training::eval::Horizon::Demo,
    )?;
    phases.say("aDMD evaluated on every letter with the frozen encoder");
    runs.insert(0, admd);
    // The paper's N_d-step horizon of the same evaluation, labelled.
    let mut paper = admd_run_over(
        trainer.model(),
        &protocol,
        &letters,
        &config,
        &default,
        training::eval::Horizon::Windows,
    )?;
    paper.method = "aDMD[paper horizon]".to_string();
    runs.insert(1, paper);
    let mut compared = vec![default];
    for variant in &config.evaluation.admd_compare {
        if compared.contains(variant) {
            continue;
        }
        compared.push(*variant);
        let run = admd_run_over(
            trainer.model(),
            &protocol,
            &letters,
            &config,
            variant,
            training::eval::Horizon::Demo,
        )?;
        phases.say(&format!("aDMD re-evaluated as {}", variant.method()));
        runs.insert(compared.len(), run);
    }

    // 7. Outputs.
    let outputs = write_outputs(&out, &letters, &runs, &config, &mut log)?;
    log.finish()?;
    phases.say("done");
    println!("\n{}", std::fs::read_to_string(out.join("table1.md"))?);
    println!("Outputs in {}:", out.display());
    for path in outputs.iter().chain([&out.join("run.mcap")]) {
        println!("  {}", path.display());
    }
    Ok(())
}

/// Validates a whole configuration (protocol, training, evaluation, and their consistency) before
/// any work.
pub(crate) fn checked(
    config: &ReproduceConfig,
) -> anyhow::Result<(Protocol, training::ValidRunConfig)> {
    let protocol = config
        .protocol
        .params()?
        .check()
        .context("invalid [protocol] configuration")?;
    let n_d = 2 * (protocol.params().delays + 1);
    if config.training.model.input_dim != n_d {
        bail!(
            "invalid configuration: training.model.input_dim = {} but the protocol's {} delays on \
             2-D letters give delay states of n(d+1) = {n_d}",
            config.training.model.input_dim,
            protocol.params().delays
        );
    }
    if config.training.truncation != config.protocol.truncation {
        bail!(
            "invalid configuration: training.truncation ({:?}) differs from protocol.truncation \
             ({:?}); the loss and the evaluation must fit K the same way",
            config.training.truncation,
            config.protocol.truncation
        );
    }
    let training_config = config
        .training
        .check()
        .context("invalid [training] configuration")?;
    config
        .evaluation
        .check()
        .context("invalid [evaluation] configuration")?;
    config
        .augmentation
        .check()
        .context("invalid [augmentation] configuration")?;
    Ok((protocol, training_config))
}

/// Opens (fetching if needed) the LASA data and prepares the protocol's letters.
pub(crate) fn load_letters(protocol: &Protocol) -> anyhow::Result<(lasa::Lasa, Vec<Letter>)> {
    let lasa = lasa::Lasa::open_default().context("the LASA dataset is not available")?;
    let shapes = protocol
        .params()
        .shapes
        .iter()
        .map(|name| lasa.shape(name))
        .collect::<Result<Vec<_>, _>>()
        .context("cannot read the LASA files")?;
    let letters = protocol.prepare(&shapes)?;
    Ok((lasa, letters))
}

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
    let every = config.training.checkpoint_every.max(1);
    while trainer.epoch() < epochs {
        let report = trainer.step()?;
        let t = report.terms;
        log.write(
            "/train/loss",
            &json!({
                "epoch": report.epoch, "total": t.total, "lin": t.lin, "pred": t.pred,
                "recon": t.recon, "weights": t.weight_norm, "seconds": started.elapsed().as_secs_f64()
            }),
        )?;
        bar.set_position(report.epoch as u64);
        if report.epoch % 50 == 0 || report.epoch == epochs {
            bar.set_message(format!(
                "loss {:.4e} (lin {:.3e}, pred {:.3e}, recon {:.3e})",
                t.total, t.lin, t.pred, t.recon
            ));
        }
        if report.epoch % every == 0 {
            trainer.save_checkpoint(&model_dir.join(training::CHECKPOINT_FILE))?;
        }
        if interrupted.load(Ordering::SeqCst) {
            bar.abandon();
            trainer.save_checkpoint(&model_dir.join(training::CHECKPOINT_FILE))?;
            log.finish()?;
            bail!(
                "interrupted at epoch {}: checkpoint {} and the run log are complete; resume with \
                 --from-checkpoint to evaluate it",
                report.epoch,
                model_dir.join(training::CHECKPOINT_FILE).display()
            );
        }
    }
    bar.finish_and_clear();
    Ok(())
}

fn col(m: MatRef<'_, f64>, j: usize) -> Vec<f64> {
    (0..m.nrows()).map(|i| m[(i, j)]).collect()
}

/// Prepends `x1` to a `n x steps` prediction.
fn with_start(x1: &[f64], predicted: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(predicted.nrows(), predicted.ncols() + 1, |i, j| {
        if j == 0 {
            x1[i]
        } else {
            predicted[(i, j - 1)]
        }
    })
}

fn eigen_pair(
    k: MatRef<'_, f64>,
    policy: FilterPolicy,
) -> anyhow::Result<(Vec<faer::c64>, Vec<faer::c64>)> {
    let before = koopman_linalg::eigen(k)?.eigenvalues;
    let after = match policy {
        FilterPolicy::None => before.clone(),
        p => {
            let (kf, _) = koopman_linalg::filtered_operator(k, p)?;
            koopman_linalg::eigen(kf.as_ref())?.eigenvalues
        }
    };
    Ok((before, after))
}

pub(crate) fn pedmd_run(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
    config: &ReproduceConfig,
) -> anyhow::Result<MethodRun> {
    pedmd_run_fit(
        protocol,
        letters,
        degree,
        policy,
        config,
        protocol::PedmdFit::Clean,
    )
}

/// [`pedmd_run`] with the given K fit.
pub(crate) fn pedmd_run_fit(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    policy: FilterPolicy,
    config: &ReproduceConfig,
    fit: protocol::PedmdFit,
) -> anyhow::Result<MethodRun> {
    let evaluated =
        protocol::evaluate_pedmd_with_reconstructions_fit(protocol, letters, degree, policy, fit)?;
    let mut run = MethodRun {
        method: format!("pEDMD-{degree}"),
        results: Vec::new(),
        single: Vec::new(),
        noisy: Vec::new(),
        eigenvalues: Vec::new(),
        policy,
        has_lin: true,
        k_fit: "clean trajectory only".to_string(),
        horizon: all_samples(letters.first().map_or(0, |l| l.traj.ncols())),
    };
    for (result, rec) in evaluated {
        run.results.push(result);
        run.single.push(rec.single);
        run.noisy.push(
            rec.noisy
                .into_iter()
                .take(config.evaluation.plotted_noisy)
                .collect(),
        );
        run.eigenvalues
            .push((rec.eigenvalues_before, rec.eigenvalues_after));
    }
    Ok(run)
}

pub(crate) fn admd_run(
    model: &autoencoder::Autoencoder,
    protocol: &Protocol,
    letters: &[Letter],
    config: &ReproduceConfig,
    variant: &AdmdVariant,
) -> anyhow::Result<MethodRun> {
    admd_run_over(
        model,
        protocol,
        letters,
        config,
        variant,
        training::eval::Horizon::Windows,
    )
}

/// [`admd_run`] over the given horizon (Table 1: `Horizon::Demo`, every sample).
pub(crate) fn admd_run_over(
    model: &autoencoder::Autoencoder,
    protocol: &Protocol,
    letters: &[Letter],
    config: &ReproduceConfig,
    variant: &AdmdVariant,
    horizon: training::eval::Horizon,
) -> anyhow::Result<MethodRun> {
    let settings =
        config
            .evaluation
            .admd_settings(variant, config.truncation(), config.training.eval);
    let policy = settings.policy;
    let evaluated = crate::admd::evaluate_letters(model, protocol, letters, &settings, horizon)?;
    let t = letters.first().map_or(0, |l| l.traj.ncols());
    let d = protocol.params().delays;
    let horizon_note = match horizon {
        training::eval::Horizon::Demo => format!(
            "{} (state = newest sample of each window; the first window's {} samples are inputs)",
            all_samples(t),
            d + 1
        ),
        training::eval::Horizon::Windows => format!(
            "the first T - d = {} samples (the paper's N_d-step sums; state = oldest sample)",
            t.saturating_sub(d)
        ),
    };
    let k_fit = match settings.kfit {
        training::KFit::Clean => "clean codes only".to_string(),
        training::KFit::NoisyCodes => noisy_fit_note(&settings.noisy),
    } + if settings.stable_rho_max.is_some() {
        ", stable fit"
    } else {
        ""
    };
    let method = if *variant == config.evaluation.admd_default() {
        "aDMD".to_string()
    } else {
        variant.method()
    };
    let mut run = MethodRun {
        method,
        results: Vec::new(),
        single: Vec::new(),
        noisy: Vec::new(),
        eigenvalues: Vec::new(),
        policy,
        has_lin: true,
        k_fit,
        horizon: horizon_note,
    };
    for (result, reconstruction) in evaluated {
        run.results.push(result);
        run.single.push(reconstruction.single);
        run.noisy.push(
            reconstruction
                .noisy
                .into_iter()
                .take(config.evaluation.plotted_noisy)
                .collect(),
        );
        run.eigenvalues.push(match &reconstruction.unconstrained_k {
            // Stable fit: before = the plain pinv fit, after = the stable operator.
            Some(plain) => (
                koopman_linalg::eigen(plain.as_ref())?.eigenvalues,
                koopman_linalg::eigen(reconstruction.k.as_ref())?.eigenvalues,
            ),
            None => eigen_pair(reconstruction.k.as_ref(), policy)?,
        });
    }
    Ok(run)
}

/// A method name as a file-name part: lower case, `-` dropped, every other run of
/// non-alphanumeric characters one `_` (`aDMD[decoder, drop, sigma 0.05]` ->
/// `admd_decoder_drop_sigma_0_05`; `pEDMD-3` -> `pedmd3`).
fn plot_slug(method: &str) -> String {
    let mut slug = String::new();
    for c in method.to_lowercase().chars().filter(|&c| c != '-') {
        if c.is_ascii_alphanumeric() {
            slug.push(c);
        } else if !slug.ends_with('_') {
            slug.push('_');
        }
    }
    slug.trim_end_matches('_').to_string()
}

fn measured(m: &metrics::Measured) -> Option<f64> {
    match m {
        metrics::Measured::Finite(e) => Some(e.sum),
        metrics::Measured::Diverged(_) => None,
    }
}

fn letter_errors(results: &[LetterResult], has_lin: bool) -> Vec<LetterErrors> {
    results
        .iter()
        .map(|r| LetterErrors {
            letter: r.name.clone(),
            train: r.train,
            single_pred: measured(&r.single.pred),
            single_lin: measured(&r.single.lin).filter(|_| has_lin),
            noisy_pred: measured(&r.noisy.pred),
            noisy_lin: measured(&r.noisy.lin).filter(|_| has_lin),
        })
        .collect()
}

/// The DMP baseline: one DMP per letter fitted on the letter itself (its own goal = the letter's
/// last point, the origin), reconstructing `x_2 .. x_T` from `x_1` and from the protocol's noisy
/// initial conditions (the same draws as pEDMD). E_lin does not apply.
pub(crate) fn dmp_run(
    protocol: &Protocol,
    letters: &[Letter],
    config: &ReproduceConfig,
) -> anyhow::Result<MethodRun> {
    let params = config.evaluation.dmp_params().check()?;
    let mut run = MethodRun {
        method: "DMP".to_string(),
        results: Vec::new(),
        single: Vec::new(),
        noisy: Vec::new(),
        eigenvalues: Vec::new(),
        policy: FilterPolicy::None,
        has_lin: false,
        k_fit: String::new(),
        horizon: all_samples(letters.first().map_or(0, |l| l.traj.ncols())),
    };
    for letter in letters {
        let x = letter.traj.as_ref();
        let steps = x.ncols() - 1;
        let truth = x.subcols(1, steps);
        let dmp = dmp::Dmp::fit(x, letter.dt, &params)
            .with_context(|| format!("DMP fit of {}", letter.name))?;
        let x1 = col(x, 0);
        let single_pred = dmp.reconstruct(&x1, steps);
        let single_err = metrics::e_pred(single_pred.as_ref(), truth);
        let ics = protocol
            .sampler()
            .sample(&x1, metrics::stream_for_name(&letter.name))?;
        let mut noisy_errs = Vec::new();
        let mut draws = Vec::new();
        for j in 0..ics.ncols() {
            let ic = col(ics.as_ref(), j);
            let pred = dmp.reconstruct(&ic, steps);
            noisy_errs.push(metrics::e_pred(pred.as_ref(), truth));
            if j < config.evaluation.plotted_noisy {
                draws.push(with_start(&ic, pred.as_ref()));
            }
        }
        let single = with_start(&x1, single_pred.as_ref());
        let literature = if single_err.is_diverged() {
            None
        } else {
            let a = letter.scaling.invert(single.as_ref());
            let b = letter.traj_dataset_units();
            metrics::LiteratureMetrics::compute(a.as_ref(), b.as_ref(), letter.dt).ok()
        };
        let noisy_err = metrics::aggregate_mean(&noisy_errs);
        run.results.push(LetterResult {
            name: letter.name.clone(),
            train: letter.train,
            single: protocol::Errors {
                pred: single_err,
                lin: single_err,
            },
            noisy: protocol::Errors {
                pred: noisy_err,
                lin: noisy_err,
            },
            literature,
            rank: 0,
            observables: 0,
            n_filtered: 0,
            samples: x.ncols(),
        });
        run.single.push(single);
        run.noisy.push(draws);
        run.eigenvalues.push((Vec::new(), Vec::new()));
    }
    Ok(run)
}

fn points(m: MatRef<'_, f64>) -> Vec<(f64, f64)> {
    (0..m.ncols()).map(|j| (m[(0, j)], m[(1, j)])).collect()
}

/// Writes every output of the run (Table 1, the literature metrics, Table 2 and the per-letter
/// results) and logs them; returns the files written.
fn write_outputs(
    out: &Path,
    letters: &[Letter],
    runs: &[MethodRun],
    config: &ReproduceConfig,
    log: &mut RunLog,
) -> anyhow::Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let rows = table1_rows(runs);
    write_table1(out, runs, &rows, log, &mut written)?;
    let metrics_rows = write_metrics(out, runs, log, &mut written)?;
    let mut per_letter = Vec::new();
    for run in runs {
        per_letter.extend(write_letters(out, letters, run, config, log, &mut written)?);
    }
    let results = out.join("results.json");
    std::fs::write(
        &results,
        serde_json::to_string_pretty(&json!({
            "git_revision": git_revision(),
            "config": serde_json::to_value(config)?,
            "table1": rows,
            "metrics": metrics_rows,
            "letters": per_letter,
        }))?,
    )?;
    written.push(results);
    Ok(written)
}

/// The Table 1 rows of every method (train, unseen, all), labelled with its K fit and horizon.
fn table1_rows(runs: &[MethodRun]) -> Vec<Table1Row> {
    let mut rows: Vec<Table1Row> = Vec::new();
    for run in runs {
        rows.extend(
            method_rows(
                &run.method,
                &letter_errors(&run.results, run.has_lin),
                &["train", "unseen", "all"],
                run.has_lin,
            )
            .into_iter()
            .map(|row| Table1Row {
                k_fit: run.k_fit.clone(),
                horizon: run.horizon.clone(),
                ..row
            }),
        );
    }
    rows
}

/// The letters whose single or noisy reconstruction diverged, as `method letter: single, noisy`.
fn diverged_letters(runs: &[MethodRun]) -> Vec<String> {
    runs.iter()
        .flat_map(|run| {
            letter_errors(&run.results, run.has_lin)
                .into_iter()
                .filter_map(move |l| {
                    let bad: Vec<&str> = [("single", l.single_pred), ("noisy", l.noisy_pred)]
                        .iter()
                        .filter(|(_, v)| v.is_none())
                        .map(|(k, _)| *k)
                        .collect();
                    (!bad.is_empty())
                        .then(|| format!("{} {}: {}", run.method, l.letter, bad.join(", ")))
                })
        })
        .collect()
}

/// Writes `table1.md` (with the diverged letters) and `table1.json`, and logs the rows.
fn write_table1(
    out: &Path,
    runs: &[MethodRun],
    rows: &[Table1Row],
    log: &mut RunLog,
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    let mut md = String::from("# Table 1: errors per trajectory (kdmp protocol)\n\n");
    let filters: Vec<(String, String)> = runs
        .iter()
        .map(|r| (r.method.clone(), format!("{:?}", r.policy)))
        .collect();
    md.push_str(&table1_markdown(rows, &filters));
    let diverged = diverged_letters(runs);
    if !diverged.is_empty() {
        md.push_str("\nDiverged (non-finite) letters:\n\n");
        for d in &diverged {
            md.push_str(&format!("- {d}\n"));
        }
    }
    let table1_md = out.join("table1.md");
    std::fs::write(&table1_md, &md)?;
    written.push(table1_md);
    let table1_json = out.join("table1.json");
    std::fs::write(&table1_json, serde_json::to_string_pretty(rows)?)?;
    written.push(table1_json);
    log.write("/tables/table1", &json!({ "rows": rows }))?;
    Ok(())
}

/// Writes `metrics.md` (the literature metrics of every method and letter group) and logs them;
/// returns the rows for `results.json`.
fn write_metrics(
    out: &Path,
    runs: &[MethodRun],
    log: &mut RunLog,
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<Vec<serde_json::Value>> {
    let mut metrics_rows = Vec::new();
    let mut mmd = String::from(
        "# LASA literature metrics (single reconstruction, dataset units)\n\n\
         Mean (median) over letters with a finite reconstruction.\n\n\
         | method | letters | DTW | swept error area | velocity RMSE | final-point error | n |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for run in runs {
        for group in ["train", "unseen", "all"] {
            let (line, row) = metrics_row(run, group);
            mmd.push_str(&line);
            metrics_rows.push(row);
        }
    }
    mmd.push_str("\nSamples compared with the demonstration (`metrics::LiteratureMetrics`; the final point is the last of them):\n\n");
    for run in runs {
        mmd.push_str(&format!("- {}: {}\n", run.method, run.horizon));
    }
    let metrics_md = out.join("metrics.md");
    std::fs::write(&metrics_md, mmd)?;
    written.push(metrics_md);
    log.write("/tables/metrics", &json!({ "rows": metrics_rows }))?;
    Ok(metrics_rows)
}

/// One method's literature metrics over one letter group (`train`, `unseen` or `all`): the
/// `metrics.md` line and the `results.json` row.
fn metrics_row(run: &MethodRun, group: &str) -> (String, serde_json::Value) {
    let lits: Vec<&metrics::LiteratureMetrics> = run
        .results
        .iter()
        .filter(|r| match group {
            "train" => r.train,
            "unseen" => !r.train,
            _ => true,
        })
        .filter_map(|r| r.literature.as_ref())
        .collect();
    let stat = |f: &dyn Fn(&metrics::LiteratureMetrics) -> f64| {
        let values: Vec<Option<f64>> = lits.iter().map(|l| Some(f(l))).collect();
        crate::report::summarise(&values)
    };
    let dtw = stat(&|l| l.dtw);
    let swept = stat(&|l| l.swept_error_area);
    let vel = stat(&|l| l.velocity_rmse);
    let fin = stat(&|l| l.final_point_error);
    let cell = |s: (Option<f64>, Option<f64>, usize, usize)| match (s.0, s.1) {
        (Some(a), Some(b)) => format!("{a:.4} ({b:.4})"),
        _ => "-".to_string(),
    };
    let line = format!(
        "| {} | {group} | {} | {} | {} | {} | {} |\n",
        run.method,
        cell(dtw),
        cell(swept),
        cell(vel),
        cell(fin),
        lits.len()
    );
    let row = json!({
        "method": run.method, "letters": group, "n": lits.len(),
        "dtw": {"mean": dtw.0, "median": dtw.1},
        "swept_error_area": {"mean": swept.0, "median": swept.1},
        "velocity_rmse": {"mean": vel.0, "median": vel.1},
        "final_point_error": {"mean": fin.0, "median": fin.1},
    });
    (line, row)
}

/// One method's letters: logs their trajectories and eigenvalues, draws its Table 2 grids and
/// returns their `results.json` entries.
fn write_letters(
    out: &Path,
    letters: &[Letter],
    run: &MethodRun,
    config: &ReproduceConfig,
    log: &mut RunLog,
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<Vec<serde_json::Value>> {
    let mut per_letter = Vec::new();
    let mut single_cells = Vec::new();
    let mut noisy_cells = Vec::new();
    for (i, letter) in letters.iter().enumerate() {
        let original = letter.traj_dataset_units();
        let single = letter.scaling.invert(run.single[i].as_ref());
        let noisy: Vec<Mat<f64>> = run.noisy[i]
            .iter()
            .map(|m| letter.scaling.invert(m.as_ref()))
            .collect();
        log_trajectories(log, run, letter, original.as_ref(), single.as_ref(), &noisy)?;
        let (before, after) = &run.eigenvalues[i];
        log_eigenvalues(log, run, letter, before, after)?;
        let r = &run.results[i];
        per_letter.push(json!({
            "method": run.method,
            "letter": letter.name,
            "train": letter.train,
            "scale": letter.scaling.factor,
            "rank": r.rank,
            "observables": r.observables,
            "n_filtered": r.n_filtered,
            "samples": r.samples,
            "errors": serde_json::to_value(&letter_errors(std::slice::from_ref(r), run.has_lin)[0])?,
            "literature": r.literature.as_ref().map(|l| json!({
                "dtw": l.dtw, "swept_error_area": l.swept_error_area,
                "velocity_rmse": l.velocity_rmse, "final_point_error": l.final_point_error,
            })),
            "eigenvalues_before": before.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>(),
            "eigenvalues_after": after.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>(),
            "original": points(original.as_ref()),
            "single": points(single.as_ref()),
            "noisy": noisy.iter().map(|m| points(m.as_ref())).collect::<Vec<_>>(),
        }));
        single_cells.push(LetterPlot {
            name: letter.name.clone(),
            train: letter.train,
            original: points(original.as_ref()),
            reconstructions: vec![points(single.as_ref())],
        });
        noisy_cells.push(LetterPlot {
            name: letter.name.clone(),
            train: letter.train,
            original: points(original.as_ref()),
            reconstructions: noisy.iter().map(|m| points(m.as_ref())).collect(),
        });
    }
    draw_table2(out, run, config, &single_cells, &noisy_cells, written)?;
    Ok(per_letter)
}

/// Logs one letter's demonstration and its single and noisy reconstructions (dataset units).
fn log_trajectories(
    log: &mut RunLog,
    run: &MethodRun,
    letter: &Letter,
    original: MatRef<'_, f64>,
    single: MatRef<'_, f64>,
    noisy: &[Mat<f64>],
) -> anyhow::Result<()> {
    log.trajectory(
        &run.method,
        &letter.name,
        letter.train,
        "original",
        0,
        original,
    )?;
    log.trajectory(&run.method, &letter.name, letter.train, "single", 0, single)?;
    for (j, m) in noisy.iter().enumerate() {
        log.trajectory(
            &run.method,
            &letter.name,
            letter.train,
            "noisy",
            j,
            m.as_ref(),
        )?;
    }
    Ok(())
}

/// Logs one letter's Koopman eigenvalues before and after the filter (none when empty).
fn log_eigenvalues(
    log: &mut RunLog,
    run: &MethodRun,
    letter: &Letter,
    before: &[faer::c64],
    after: &[faer::c64],
) -> anyhow::Result<()> {
    for (stage, values) in [("before", before), ("after", after)] {
        if values.is_empty() {
            continue;
        }
        let abs: Vec<f64> = values.iter().map(|z| z.norm()).collect();
        log.write(
            "/koopman/eigenvalues",
            &json!({
                "method": run.method, "letter": letter.name, "stage": stage,
                "policy": format!("{:?}", run.policy),
                "re": values.iter().map(|z| z.re).collect::<Vec<_>>(),
                "im": values.iter().map(|z| z.im).collect::<Vec<_>>(),
                "spectral_radius": abs.iter().copied().fold(0.0, f64::max),
                "abs": abs,
            }),
        )?;
    }
    Ok(())
}

/// Draws one method's Table 2 grids (single and noisy reconstructions), PNG and SVG each.
fn draw_table2(
    out: &Path,
    run: &MethodRun,
    config: &ReproduceConfig,
    single_cells: &[LetterPlot],
    noisy_cells: &[LetterPlot],
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    let slug = plot_slug(&run.method);
    let (png, svg) = draw_grid(
        &out.join(format!("table2_{slug}_single")),
        &format!(
            "{}: single reconstructions (blue: demo; green: training letter; orange: unseen)",
            run.method
        ),
        single_cells,
    )?;
    written.extend([png, svg]);
    let (png, svg) = draw_grid(
        &out.join(format!("table2_{slug}_noisy")),
        &format!(
            "{}: {} noisy reconstructions per letter (sigma {})",
            run.method, config.evaluation.plotted_noisy, config.protocol.noise_sigma
        ),
        noisy_cells,
    )?;
    written.extend([png, svg]);
    Ok(())
}

/// The labelled variant scored over the paper's `N_d`-step horizon (fewer samples than `T`).
pub const PAPER_HORIZON_METHOD: &str = "aDMD[paper horizon]";

/// Checks that every Table 1 method (but the labelled [`PAPER_HORIZON_METHOD`]) is scored over
/// the same samples: each letter's `samples` (the demo samples its reconstruction covers, which
/// the literature metrics compare and whose last one `E` scores) equals the letter's length, and
/// the stored single reconstruction has that many points. Returns that count (`T`).
///
/// # Errors
/// A letter entry without these fields, or scored over a different number of samples.
pub fn scored_samples(results: &serde_json::Value) -> anyhow::Result<usize> {
    let letters = results["letters"]
        .as_array()
        .context("results.json has no letters")?;
    let mut count = None;
    for l in letters {
        let method = l["method"].as_str().unwrap_or("?");
        let name = l["letter"].as_str().unwrap_or("?");
        let original = l["original"].as_array().map_or(0, Vec::len);
        let single = l["single"].as_array().map_or(0, Vec::len);
        let samples = l["samples"]
            .as_u64()
            .with_context(|| format!("{method} {name}: no `samples` field"))?
            as usize;
        anyhow::ensure!(
            single == samples,
            "{method} {name}: the single reconstruction has {single} points but {samples} are scored"
        );
        if method == PAPER_HORIZON_METHOD {
            continue;
        }
        anyhow::ensure!(
            samples == original,
            "{method} {name}: scored over {samples} samples, the demonstration has {original}"
        );
        anyhow::ensure!(
            count.is_none_or(|c| c == samples),
            "{method} {name}: scored over {samples} samples, other letters over {count:?}"
        );
        count = Some(samples);
    }
    count.context("results.json has no letter entries")
}

/// `cargo xtask check-results DIR`: CI's comparison. Fails unless every output exists,
/// `table1.md` opens with the paper's layout ([`crate::report::check_table1_layout`]), every
/// Table 1 method but the labelled paper-horizon row is scored over all of each letter's samples
/// ([`scored_samples`]), and aDMD's mean single E_pred on the training letters is below pEDMD
/// n=3's on the same letters.
pub fn check_results(dir: &Path) -> anyhow::Result<()> {
    let required = [
        "table1.md",
        "table1.json",
        "metrics.md",
        "results.json",
        "run.mcap",
        "config.toml",
        "table2_admd_single.png",
        "table2_admd_single.svg",
        "table2_admd_noisy.png",
        "table2_admd_noisy.svg",
        "table2_pedmd3_single.png",
        "table2_pedmd3_noisy.png",
        "table2_pedmd4_single.png",
        "table2_pedmd4_noisy.png",
    ];
    let missing: Vec<&str> = required
        .iter()
        .copied()
        .filter(|f| !dir.join(f).is_file())
        .collect();
    if !missing.is_empty() {
        bail!(
            "missing outputs in {}: {}",
            dir.display(),
            missing.join(", ")
        );
    }
    let text = std::fs::read_to_string(dir.join("results.json"))?;
    let results: serde_json::Value = serde_json::from_str(&text)?;
    let rows: Vec<Table1Row> = serde_json::from_value(results["table1"].clone())
        .context("results.json has no valid table1")?;
    let find = |method: &str| {
        rows.iter()
            .find(|r| {
                r.method == method
                    && r.letters == "train"
                    && r.reconstruction == "single"
                    && r.metric == "E_pred"
            })
            .and_then(|r| r.mean)
            .with_context(|| {
                format!("no finite single E_pred mean for {method} on training letters")
            })
    };
    let admd = find("aDMD")?;
    let pedmd3 = find("pEDMD-3")?;
    crate::report::check_table1_layout(&std::fs::read_to_string(dir.join("table1.md"))?)?;
    println!("table1.md opens with the paper's layout");
    let samples = scored_samples(&results)?;
    println!("every Table 1 method is scored over the same {samples} samples per letter");
    let counts = crate::runlog::message_counts(&dir.join("run.mcap"))?;
    for topic in [
        "/config",
        "/train/loss",
        "/letters/trajectory",
        "/koopman/eigenvalues",
        "/tables/table1",
    ] {
        anyhow::ensure!(
            counts.get(topic).copied().unwrap_or(0) > 0,
            "run.mcap has no message on {topic}"
        );
    }
    println!("aDMD mean single E_pred on the training letters: {admd:.5}; pEDMD n=3: {pedmd3:.5}");
    if admd >= pedmd3 {
        bail!("aDMD ({admd:.5}) is not below pEDMD n=3 ({pedmd3:.5}) on the training letters");
    }
    println!("check passed: aDMD beats pEDMD n=3 on the training letters; every output is present");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(method: &str, samples: usize, original: usize) -> serde_json::Value {
        json!({
            "method": method, "letter": "Angle", "samples": samples,
            "original": vec![[0.0, 0.0]; original], "single": vec![[0.0, 0.0]; samples],
        })
    }

    #[test]
    fn every_table1_method_must_cover_every_sample() {
        let ok = json!({ "letters": [
            entry("aDMD", 100, 100), entry("pEDMD-3", 100, 100),
            entry("pEDMD-3[noisy fit]", 100, 100), entry("DMP", 100, 100),
            entry(PAPER_HORIZON_METHOD, 80, 100),
        ]});
        assert_eq!(scored_samples(&ok).unwrap(), 100);
        // aDMD over the paper's 80 samples under the headline name is refused.
        let short = json!({ "letters": [entry("pEDMD-3", 100, 100), entry("aDMD", 80, 100)] });
        assert!(scored_samples(&short).is_err());
        let missing = json!({ "letters": [{ "method": "aDMD", "letter": "Angle" }] });
        assert!(scored_samples(&missing).is_err());
    }
}
