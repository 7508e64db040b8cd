//! The command line (clap) and the four commands.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use training::{RunConfig, Trainer, TrainingData, CHECKPOINT_FILE, MODEL_FILE};

use crate::input::{read_trajectory, InputOptions, Trajectory};
use crate::model::{
    check_length, DemoRecord, Model, ModelMeta, CONFIG_FILE, META_FILE, MODEL_FORMAT,
};
use crate::motion::{
    evaluate_demo, fit_demo, generate, DemoEval, FilterName, FitOptions, KFile, KFitName,
    ReadoutName,
};
use crate::output::{write_atomic, write_trajectory};
use crate::rhythmic::{
    evaluate_rhythmic, fit_rhythmic, generate_rhythmic, is_rhythmic, KindName, RhythmicFile,
    RhythmicGenerate, EVAL_CYCLES,
};
use crate::{Error, Result};

const EXAMPLES: &str = "\
Example (7-D joint-space demos recorded as CSV with a `t` column):
  kdmp train --demos reach1.csv reach2.csv --delays 20 --out model/
  kdmp fit --model model/ --demo reach3.csv --out reach3.k.json
  kdmp generate --model model/ --koopman reach3.k.json --start 0.1,0,0.3,-1.2,0,0.8,0 --out new.mcap
  kdmp eval --model model/ --demos reach1.csv reach3.csv --json eval.json";

/// `kdmp`: Koopman motion primitives from your own demonstrations.
///
/// Train the observables once, give every new demonstration its own linear model with one
/// pseudo-inverse, and generate motions from it.
#[derive(Debug, Parser)]
#[command(name = "kdmp", version, after_help = EXAMPLES)]
pub struct Cli {
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// The four commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train the autoencoder on your demonstrations (progress bar, checkpoints, --resume;
    /// Ctrl-C leaves a complete checkpoint).
    #[command(
        after_help = "Example:\n  kdmp train --demos a.csv b.csv --delays 20 --out model/\n  \
        kdmp train --demos GShape.mat --demo-index 1 --subsample 10 --config run.toml --out model/"
    )]
    Train(TrainArgs),
    /// Fit one demonstration's own Koopman matrix with the frozen encoder (one pseudo-inverse).
    #[command(
        after_help = "Example:\n  kdmp fit --model model/ --demo c.csv --out c.k.json\n  \
        kdmp fit --model model/ --demo c.csv --out c_dec.k.json --readout decoder --filter stabilize\n\n\
        Readouts (recorded in the K file, used by `kdmp generate`): state-inclusive (default) fits K \
        on [Phi(x^(d)); x], m + n observables, and reads the state from the last n rows, no decoder; \
        its noisy-fit sigma defaults to 0.015. decoder fits K on the m codes and decodes with Psi; \
        its sigma defaults to the model's eval.noisy_fit_sigma (0.05). Each default is the sigma that \
        readout measured best at on LASA's unseen letters; the stable fit (spectral radius <= 1) is \
        the default for both, so generating past the demo's length stays bounded.\n\n\
        --kind rhythmic: the demo is one cycle (or --period samples of it); writes a rhythmic K file \
        for `kdmp generate --cycles N [--tau T --amplitude A --phase P --start ...]`."
    )]
    Fit(FitArgs),
    /// Roll out a fitted Koopman matrix and read the trajectory back (the K file's readout).
    #[command(
        after_help = "Example:\n  kdmp generate --model model/ --koopman c.k.json --out c_gen.csv\n  \
        kdmp generate --model model/ --koopman c.k.json --start 0.5,-0.2 --steps 300 --out new.mcap\n\n\
        With --start, the demo's first delay window (its first d + 1 samples) is translated so that \
        its first sample is the start; the motion then follows the window's own dynamics.\n\n\
        A rhythmic K file (kdmp fit --kind rhythmic): kdmp generate --model model/ --koopman walk.k.json \
        --cycles 10 [--tau 0.5] [--amplitude 1.2] [--phase 1.57] [--start ...] --out walk10.csv; a \
        start off the cycle is drawn onto it."
    )]
    Generate(GenerateArgs),
    /// The protocol's error metrics for each demonstration, as a table and JSON.
    #[command(
        after_help = "Example:\n  kdmp eval --model model/ --demos a.csv c.csv --json eval.json\n  \
        kdmp eval --model model/ --demos a.csv c.csv --readout decoder\n  \
        kdmp eval --model model/ --demos walk.csv --kind rhythmic   (per-cycle error, amplitude drift)"
    )]
    Eval(EvalArgs),
}

/// How to read the input files.
#[derive(Debug, Clone, Args)]
pub struct InputArgs {
    /// Sampling step for CSV files without a `t` column.
    #[arg(long)]
    pub dt: Option<f64>,
    /// Demonstration of a `.mat` file (1-based).
    #[arg(long, default_value_t = 1)]
    pub demo_index: usize,
    /// MCAP input: channel (topic) of JSON messages.
    #[arg(long)]
    pub channel: Option<String>,
    /// MCAP input: message field with the state array (dotted path).
    #[arg(long, default_value = "x")]
    pub field: String,
    /// MCAP input: message field with the time in seconds (number or {sec, nsec}); `log_time`
    /// uses the MCAP log time.
    #[arg(long, default_value = "t")]
    pub time_field: String,
}

impl InputArgs {
    fn options(&self) -> InputOptions {
        InputOptions {
            dt: self.dt,
            demo_index: self.demo_index,
            channel: self.channel.clone(),
            field: self.field.clone(),
            time_field: self.time_field.clone(),
        }
    }
}

/// `kdmp train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Demonstration files (.csv, .mat, .mcap), all with the same state dimension.
    #[arg(long, required = true, num_args = 1..)]
    pub demos: Vec<PathBuf>,
    /// Run configuration (TOML, every key of training::RunConfig; model.input_dim is replaced by
    /// n (d + 1)); default: the built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Model directory to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Delay coordinates d (the encoder reads n (d + 1) values).
    #[arg(long, default_value_t = 20)]
    pub delays: usize,
    /// Keep every K-th sample.
    #[arg(long, default_value_t = 1)]
    pub subsample: usize,
    /// Override the config's epoch budget (with --resume: the total to reach).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Continue the run in MODEL_DIR/checkpoint.safetensors (same demos and config).
    #[arg(long)]
    pub resume: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Input options.
    #[command(flatten)]
    pub input: InputArgs,
}

/// `kdmp fit`.
#[derive(Debug, Args)]
pub struct FitArgs {
    /// Model directory from `kdmp train`.
    #[arg(long)]
    pub model: PathBuf,
    /// The demonstration.
    #[arg(long)]
    pub demo: PathBuf,
    /// K file to write (JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// Keep every K-th sample (default: the model's training subsampling).
    #[arg(long)]
    pub subsample: Option<usize>,
    /// How K is fitted.
    #[command(flatten)]
    pub k: FitFlags,
    /// Input options.
    #[command(flatten)]
    pub input: InputArgs,
}

/// The K-fitting flags shared by `kdmp fit` and `kdmp eval`.
#[derive(Debug, Args)]
pub struct FitFlags {
    /// Observables and readout. state-inclusive: K is fitted on the codes with the current state
    /// appended, z = [Phi(x^(d)); x] (m + n observables), and the state is read from the last n
    /// rows of K^s z (no decoder); it generalises to demos unlike the training ones. decoder: K on
    /// the m codes, the state decoded by Psi (the paper's readout). Recorded in the K file.
    #[arg(long, value_enum, default_value_t = ReadoutName::StateInclusive)]
    pub readout: ReadoutName,
    /// Standard deviation of the noise-augmented copies of --kfit noisy (scaled units, on every
    /// delay-state component). Default: 0.015 for state-inclusive, the model's
    /// eval.noisy_fit_sigma (0.05 = the training sigma unless the config says otherwise) for
    /// decoder: the values each readout measured best at on LASA's unseen letters at T = 100.
    /// On full-rate LASA (T = 1000) state-inclusive did better at 0.005.
    #[arg(long)]
    pub noisy_sigma: Option<f64>,
    /// Codes each demo's K is fitted from.
    #[arg(long, value_enum, default_value_t = KFitName::Noisy)]
    pub kfit: KFitName,
    /// Eigenmode filter applied to K (modes with |lambda| > 1 + tol), or the stable fit.
    #[arg(long, value_enum, default_value_t = FilterName::StableFit)]
    pub filter: FilterName,
    /// Filter tolerance (default: the model's eval.filter_tol).
    #[arg(long)]
    pub filter_tol: Option<f64>,
    /// Noisy-codes column budget: a demo of N delay states draws k = ceil(BUDGET / N) noisy
    /// copies (clamped to 1..=D, D = the model's eval.noisy_fit_draws, default 10), each weighted
    /// D / k so the noisy pairs keep the weight of D copies. Default 800 = the protocol's 10
    /// copies x 80 states: exactly D copies at T = 100, one copy of weight 10 at T = 1000 (d = 20).
    /// 0: always D copies.
    #[arg(long, default_value_t = training::eval::DEFAULT_NOISY_COLUMN_BUDGET)]
    pub noisy_columns: usize,
    /// Which primitive: discrete (the demo's K, the K file) or rhythmic (the demo is one cycle:
    /// periodic Koopman modes on the unit circle at the harmonics of its base frequency, every
    /// other mode decaying onto the cycle; a rhythmic K file for `kdmp generate --cycles`).
    /// The readout, kfit and filter flags apply to the discrete kind only.
    #[arg(long, value_enum, default_value_t = KindName::Discrete)]
    pub kind: KindName,
    /// Rhythmic kind: the period in samples (after --subsample); default: the whole demo is
    /// one cycle.
    #[arg(long)]
    pub period: Option<usize>,
}

impl FitFlags {
    /// As the library's options.
    #[must_use]
    pub fn options(&self) -> FitOptions {
        FitOptions {
            readout: self.readout,
            noisy_sigma: self.noisy_sigma,
            kfit: self.kfit,
            filter: self.filter,
            filter_tol: self.filter_tol,
            noisy_columns: (self.noisy_columns > 0).then_some(self.noisy_columns),
        }
    }
}

/// `kdmp generate`.
#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Model directory from `kdmp train`.
    #[arg(long)]
    pub model: PathBuf,
    /// K file from `kdmp fit`.
    #[arg(long)]
    pub koopman: PathBuf,
    /// Start position X,Y,... (n values): the demo's first delay window is translated so its
    /// first sample is here. Default: the demo's own window.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    pub start: Option<Vec<f64>>,
    /// Samples to generate, the start included (default: the demo's T - d; rhythmic: one
    /// cycle).
    #[arg(long, conflicts_with = "cycles")]
    pub steps: Option<usize>,
    /// Rhythmic K file: cycles to generate (the last sample closes the last cycle).
    #[arg(long)]
    pub cycles: Option<f64>,
    /// Rhythmic K file: time scale, the period becomes tau times the demo's (0.5 = twice as
    /// fast).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    pub tau: f64,
    /// Rhythmic K file: amplitude factor about the cycle's centre.
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    pub amplitude: f64,
    /// Rhythmic K file: phase at the start, radians (default: the --start's, estimated, or 0).
    #[arg(long, allow_hyphen_values = true)]
    pub phase: Option<f64>,
    /// Output file: .csv, .json or .mcap (channel /kdmp/trajectory).
    #[arg(long)]
    pub out: PathBuf,
}

/// `kdmp eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Model directory from `kdmp train`.
    #[arg(long)]
    pub model: PathBuf,
    /// Demonstration files.
    #[arg(long, required = true, num_args = 1..)]
    pub demos: Vec<PathBuf>,
    /// Keep every K-th sample (default: the model's training subsampling).
    #[arg(long)]
    pub subsample: Option<usize>,
    /// How K is fitted.
    #[command(flatten)]
    pub k: FitFlags,
    /// Also write the results as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Input options.
    #[command(flatten)]
    pub input: InputArgs,
}

/// Runs a parsed command; `stop` is polled once per training epoch (Ctrl-C).
///
/// # Errors
/// Every [`Error`]; see [`Error::exit_code`].
pub fn execute(cli: Cli, stop: &AtomicBool) -> Result<()> {
    match cli.command {
        Command::Train(a) => train(&a, stop),
        Command::Fit(a) => fit(&a),
        Command::Generate(a) => generate_cmd(&a),
        Command::Eval(a) => eval(&a),
    }
}

/// Reads and subsamples one demonstration.
fn read_demo(path: &Path, input: &InputArgs, subsample: usize) -> Result<Trajectory> {
    read_trajectory(path, &input.options())?.subsampled(subsample)
}

fn train(a: &TrainArgs, stop: &AtomicBool) -> Result<()> {
    training::prefer_single_threaded_candle();
    // 1. Every demo, checked, before anything is written.
    let demos: Vec<Trajectory> = a
        .demos
        .iter()
        .map(|p| read_demo(p, &a.input, a.subsample))
        .collect::<Result<_>>()?;
    let n = demos[0].dim();
    for (path, demo) in a.demos.iter().zip(&demos) {
        if demo.dim() != n {
            return Err(Error::DimMismatch {
                file: path.clone(),
                found: demo.dim(),
                expected: n,
                expected_from: a.demos[0].display().to_string(),
            });
        }
        check_length(path, demo, a.delays, a.subsample)?;
    }
    // 2. The configuration.
    let mut config = match &a.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|source| Error::Read {
                file: path.clone(),
                source,
            })?;
            RunConfig::from_toml(&text).map_err(|e| Error::input(path, e.to_string()))?
        }
        None => RunConfig::default(),
    };
    if let Some(e) = a.epochs {
        config.epochs = e;
    }
    if let Some(s) = a.seed {
        config.seed = s;
    }
    let nd = n * (a.delays + 1);
    if a.config.is_some() && config.model.input_dim != nd {
        eprintln!(
            "note: model.input_dim = {} in the config is replaced by n (d + 1) = {n} x {} = {nd}",
            config.model.input_dim,
            a.delays + 1
        );
    }
    config.model.input_dim = nd;
    let config = config.check().map_err(|e| match &a.config {
        Some(p) => Error::input(p, e.to_string()),
        None => Error::usage(e.to_string()),
    })?;
    // 3. Scaling and data.
    let scaling = delay_coordinates::scale_by_max_abs(
        &demos.iter().map(|d| d.x.as_ref()).collect::<Vec<_>>(),
    )
    .map_err(|e| Error::usage(format!("scaling the demos: {e}")))?;
    let scaled: Vec<_> = demos.iter().map(|d| scaling.apply(d.x.as_ref())).collect();
    let views: Vec<(String, faer::MatRef<'_, f64>)> = demos
        .iter()
        .zip(&scaled)
        .map(|(d, x)| (d.name.clone(), x.as_ref()))
        .collect();
    let data = TrainingData::from_trajectories(&views, a.delays)?;
    let meta = ModelMeta {
        format: MODEL_FORMAT.into(),
        state_dim: n,
        delays: a.delays,
        scale_factor: scaling.factor,
        scale_factor_bits: scaling.factor.to_bits(),
        subsample: a.subsample,
        dt: demos[0].dt,
        columns: demos[0].columns.clone(),
        demos: a
            .demos
            .iter()
            .zip(&demos)
            .map(|(p, d)| DemoRecord {
                name: d.name.clone(),
                path: p.display().to_string(),
                samples: d.len(),
            })
            .collect(),
    };
    let dir = &a.out;
    let ck_path = dir.join(CHECKPOINT_FILE);
    let mut trainer = if a.resume {
        let old = ModelMeta::read(dir)?;
        let same = old.state_dim == meta.state_dim
            && old.delays == meta.delays
            && old.subsample == meta.subsample
            && old.scale_factor == meta.scale_factor
            && old.demos == meta.demos;
        if !same {
            return Err(Error::ModelDir {
                dir: dir.clone(),
                file: META_FILE.into(),
                what: "--resume needs the same demos, --delays and --subsample as the first run"
                    .into(),
            });
        }
        Trainer::resume(&config, data, &ck_path)?
    } else {
        if dir.join(META_FILE).exists() || ck_path.exists() {
            return Err(Error::usage(format!(
                "{} already holds a model; pass --resume to continue it or choose another --out",
                dir.display()
            )));
        }
        Trainer::new(&config, data)?
    };
    std::fs::create_dir_all(dir).map_err(|source| Error::Write {
        file: dir.clone(),
        source,
    })?;
    write_atomic(&dir.join(CONFIG_FILE), config.to_toml().as_bytes())?;
    write_atomic(
        &dir.join(META_FILE),
        serde_json::to_string_pretty(&meta)
            .expect("metadata serialises")
            .as_bytes(),
    )?;
    let epochs = config.epochs;
    eprintln!(
        "training on {} demos (n = {n}, d = {}, {} delay states, scale 1/{:.6}), model {}-{:?}-{}, \
         epochs {} -> {epochs}",
        demos.len(),
        a.delays,
        trainer.data().total_states(),
        scaling.factor,
        nd,
        config.model.hidden,
        config.model.latent_dim,
        trainer.epoch()
    );
    let bar = if a.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(epochs as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] epoch {pos}/{len} eta {eta} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(trainer.epoch() as u64);
    let started = Instant::now();
    let first = trainer.epoch();
    let every = config.checkpoint_every;
    while trainer.epoch() < epochs {
        let report = trainer.step()?;
        if report.epoch % 10 == 0 || report.epoch == epochs {
            bar.set_position(report.epoch as u64);
            bar.set_message(format!("loss {:.4e}", report.terms.total));
        }
        if every > 0 && report.epoch % every == 0 && report.epoch < epochs {
            trainer.save_checkpoint(&ck_path)?;
        }
        if stop.load(Ordering::SeqCst) {
            bar.abandon();
            trainer.save_checkpoint(&ck_path)?;
            return Err(Error::Interrupted {
                epoch: report.epoch,
                checkpoint: ck_path,
            });
        }
    }
    bar.finish_and_clear();
    trainer.save_checkpoint(&ck_path)?;
    trainer.model().save(dir.join(MODEL_FILE))?;
    let clean = trainer.clean_loss()?;
    println!(
        "trained epochs {first} -> {} in {:.1} s; clean loss {:.4e} (lin {:.3e}, pred {:.3e}, \
         recon {:.3e}); model in {}",
        trainer.epoch(),
        started.elapsed().as_secs_f64(),
        clean.total,
        clean.lin,
        clean.pred,
        clean.recon,
        dir.display()
    );
    Ok(())
}

fn fit(a: &FitArgs) -> Result<()> {
    training::prefer_single_threaded_candle();
    let model = Model::load(&a.model)?;
    let subsample = a.subsample.unwrap_or(model.meta.subsample);
    let demo = read_demo(&a.demo, &a.input, subsample)?;
    if a.k.kind == KindName::Rhythmic {
        return fit_rhythmic_cmd(a, &model, &demo, subsample);
    }
    let options = a.k.options();
    let started = Instant::now();
    let k = fit_demo(&model, &demo, &a.demo, subsample, &options)?;
    let seconds = started.elapsed().as_secs_f64();
    write_atomic(&a.out, k.to_json().as_bytes())?;
    let mut out = std::io::stdout().lock();
    let m = k.observables();
    let copies = match k.noisy_copies {
        0 => String::new(),
        c => format!(
            " ({c} noisy cop{} of weight {}, sigma {})",
            if c == 1 { "y" } else { "ies" },
            model.config.eval.noisy_fit_draws as f64 / c as f64,
            k.noisy_sigma.unwrap_or(f64::NAN)
        ),
    };
    let observables = match k.readout {
        ReadoutName::StateInclusive => format!(
            "state-inclusive observables [Phi(x^(d)); x], m + n = {} + {} = {m}; the state is \
             read from the last {} rows (no decoder)",
            k.latent_dim, k.state_dim, k.state_dim
        ),
        ReadoutName::Decoder => {
            format!("decoder: observables the m = {m} codes Phi(x^(d)), the state decoded by Psi")
        }
    };
    let _ = writeln!(
        out,
        "{}: {} samples (subsample {subsample}, dt {}), K {m} x {m} from {} codes{copies} in {:.3} ms",
        k.demo,
        k.samples,
        k.dt,
        k.kfit,
        1e3 * seconds
    );
    let _ = writeln!(out, "readout: {observables}");
    let _ = writeln!(
        out,
        "kept rank {} of {m} (truncation {:?}); singular values {:.3e} .. {:.3e}",
        k.rank,
        k.truncation,
        k.singular_values.first().copied().unwrap_or(0.0),
        k.singular_values.last().copied().unwrap_or(0.0)
    );
    let _ = writeln!(out, "spectral radius {:.6}", k.spectral_radius);
    let _ = writeln!(out, "eigenvalues (by modulus):");
    for (i, e) in k.eigenvalues.iter().enumerate() {
        let _ = writeln!(
            out,
            "  {:>3}  {:>+.6} {:>+.6}i   |{:.6}|",
            i + 1,
            e.re,
            e.im,
            e.abs
        );
    }
    let f = &k.filter;
    let _ = match f.policy {
        FilterName::None => writeln!(out, "filter: none"),
        FilterName::StableFit => writeln!(
            out,
            "stable fit (radius <= 1): {} of {m} eigenvalues clipped and re-fitted; spectral radius after {:.6}",
            f.n_filtered, f.spectral_radius_after
        ),
        p => writeln!(
            out,
            "filter: {p:?} (|lambda| > 1 + {}): {} of {m} eigenvalues {}; spectral radius after {:.6}",
            f.tol,
            f.n_filtered,
            if p == FilterName::Drop {
                "removed"
            } else {
                "stabilised"
            },
            f.spectral_radius_after
        ),
    };
    let _ = writeln!(out, "wrote {}", a.out.display());
    Ok(())
}

fn fit_rhythmic_cmd(a: &FitArgs, model: &Model, demo: &Trajectory, subsample: usize) -> Result<()> {
    let started = Instant::now();
    let f = fit_rhythmic(model, demo, &a.demo, subsample, a.k.period)?;
    let seconds = started.elapsed().as_secs_f64();
    write_atomic(&a.out, f.to_json().as_bytes())?;
    let p = &f.primitive;
    if let Some(c) = p.cycle() {
        println!(
            "{}: {} samples (subsample {subsample}, dt {}), rhythmic: period {} samples ({:.4} s), \
             {} harmonics ({:.6} of the cycle's variance) on the unit circle, every other mode \
             at |lambda| = {:.6}; {} observables; fitted in {:.3} ms",
            f.demo,
            demo.len(),
            demo.dt,
            c.period(),
            c.period() as f64 * demo.dt,
            c.harmonics().len(),
            c.energy_kept(),
            c.rho(),
            p.observables(),
            1e3 * seconds
        );
    }
    println!("wrote {}", a.out.display());
    Ok(())
}

fn generate_cmd(a: &GenerateArgs) -> Result<()> {
    training::prefer_single_threaded_candle();
    crate::output::Format::of(&a.out)?;
    let text = std::fs::read_to_string(&a.koopman).map_err(|source| Error::Read {
        file: a.koopman.clone(),
        source,
    })?;
    if is_rhythmic(&text) {
        let f = RhythmicFile::from_json(&text, &a.koopman)?;
        f.check_model(&Model::load(&a.model)?, &a.koopman)?;
        let traj = generate_rhythmic(
            &f,
            &a.koopman,
            &RhythmicGenerate {
                start: a.start.clone(),
                steps: a.steps,
                cycles: a.cycles,
                tau: a.tau,
                amplitude: a.amplitude,
                phase: a.phase,
            },
        )?;
        write_trajectory(&a.out, &traj)?;
        println!(
            "generated {} samples of {} (dt {}, tau {}, amplitude {}) from {}; wrote {}",
            traj.len(),
            traj.dim(),
            traj.dt,
            a.tau,
            a.amplitude,
            if a.start.is_some() {
                "the start (drawn onto the cycle)"
            } else {
                "the cycle"
            },
            a.out.display()
        );
        return Ok(());
    }
    if a.cycles.is_some() || a.tau != 1.0 || a.amplitude != 1.0 || a.phase.is_some() {
        return Err(Error::usage(format!(
            "--cycles, --tau, --amplitude and --phase need a rhythmic K file (`kdmp fit --kind \
             rhythmic`); {} is a discrete one",
            a.koopman.display()
        )));
    }
    let model = Model::load(&a.model)?;
    let k = KFile::from_json(&text, &a.koopman)?;
    let samples = a.steps.unwrap_or(k.samples - k.delays);
    let traj = generate(&model, &k, &a.koopman, a.start.as_deref(), samples)?;
    write_trajectory(&a.out, &traj)?;
    println!(
        "generated {} samples of {} (dt {}) from {}; wrote {}",
        traj.len(),
        traj.dim(),
        traj.dt,
        if a.start.is_some() {
            "the translated start window"
        } else {
            "the demo's own start window"
        },
        a.out.display()
    );
    Ok(())
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "diverged".into(), |v| format!("{v:.3e}"))
}

fn eval_rhythmic(
    a: &EvalArgs,
    model: &Model,
    demos: &[Trajectory],
    subsample: usize,
) -> Result<()> {
    let results: Vec<_> = a
        .demos
        .iter()
        .zip(demos)
        .map(|(p, d)| evaluate_rhythmic(model, d, p, subsample, a.k.period))
        .collect::<Result<_>>()?;
    println!(
        "{:<20} {:>6} {:>6} {:>9} {:>10} {:>10} {:>10} {:>10}",
        "demo", "T", "period", "harmonics", "E_pred", "cycle1_err", "err_ratio", "amp_drift"
    );
    for r in &results {
        println!(
            "{:<20} {:>6} {:>6} {:>9} {:>10.3e} {:>10.3e} {:>10.4} {:>10.3e}",
            r.name,
            r.samples,
            r.period,
            r.harmonics,
            r.e_pred,
            r.cycle_errors[0],
            r.error_ratio_max,
            r.drift_max
        );
    }
    println!(
        "rhythmic, {EVAL_CYCLES} cycles from the demo's first sample: E_pred of the first cycle \
         (sum over steps of the MSE, your units); cycle1_err the first cycle's RMS error against \
         the demo's; err_ratio = max over cycles of the cycle's RMS error over the first's; \
         amp_drift = max over cycles of |mean amplitude / the demo's - 1| (per cycle in --json)"
    );
    if let Some(path) = &a.json {
        let v = serde_json::json!({
            "model": model.dir.display().to_string(),
            "subsample": subsample,
            "kind": "rhythmic",
            "cycles": EVAL_CYCLES,
            "demos": results,
        });
        write_atomic(
            path,
            serde_json::to_string_pretty(&v)
                .expect("serialises")
                .as_bytes(),
        )?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn eval(a: &EvalArgs) -> Result<()> {
    training::prefer_single_threaded_candle();
    let model = Model::load(&a.model)?;
    let subsample = a.subsample.unwrap_or(model.meta.subsample);
    let options = a.k.options();
    // Read and check every demo first: an input error writes nothing.
    let demos: Vec<Trajectory> = a
        .demos
        .iter()
        .map(|p| {
            let d = read_demo(p, &a.input, subsample)?;
            model.check_demo(p, &d, subsample)?;
            Ok(d)
        })
        .collect::<Result<_>>()?;
    if a.k.kind == KindName::Rhythmic {
        return eval_rhythmic(a, &model, &demos, subsample);
    }
    let results: Vec<DemoEval> = a
        .demos
        .iter()
        .zip(&demos)
        .map(|(p, d)| evaluate_demo(&model, d, p, subsample, &options))
        .collect::<Result<_>>()?;
    println!(
        "{:<20} {:>6} {:>5} {:>4} {:>8} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "demo", "T", "train", "rank", "rho", "E_pred", "E_pred_ns", "E_lin", "DTW", "final_err"
    );
    for r in &results {
        println!(
            "{:<20} {:>6} {:>5} {:>4} {:>8.4} {:>10} {:>10} {:>10} {:>10} {:>10}",
            r.name,
            r.samples,
            if r.train { "yes" } else { "no" },
            r.rank,
            r.spectral_radius,
            fmt_opt(r.single_pred),
            fmt_opt(r.noisy_pred),
            fmt_opt(r.single_lin),
            r.dtw.map_or_else(|| "-".into(), |v| format!("{v:.3e}")),
            r.final_point_error
                .map_or_else(|| "-".into(), |v| format!("{v:.3e}")),
        );
    }
    println!(
        "E_pred / E_lin: the protocol's sums over steps of the per-step MSE (scaled units, \
         x / {:.6}); E_pred_ns: mean over {} noisy starts; DTW, final_err in your units; \
         readout {}, noisy-fit sigma {}",
        model.meta.scale_factor,
        protocol::ProtocolParams::default().noisy_ics,
        options.readout.as_str(),
        options.noisy_sigma(&model)
    );
    if let Some(path) = &a.json {
        let v = serde_json::json!({
            "model": model.dir.display().to_string(),
            "subsample": subsample,
            "readout": options.readout,
            "noisy_sigma": options.noisy_sigma(&model),
            "kfit": format!("{:?}", options.kfit).to_lowercase(),
            "filter": options.filter,
            "noisy_columns": options.noisy_columns,
            "demos": results,
        });
        write_atomic(
            path,
            serde_json::to_string_pretty(&v)
                .expect("serialises")
                .as_bytes(),
        )?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
