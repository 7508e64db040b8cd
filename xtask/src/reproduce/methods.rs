//! Each method's run over the letters (`protocol::evaluate`: pEDMD, aDMD and the DMP baseline)
//! as a [`MethodRun`]: its rows' name, results, plotted reconstructions, eigenvalues and notes.

use faer::Mat;
use koopman_linalg::FilterPolicy;
use protocol::{AdmdLabel, Evaluated, Evaluation, Letter, LetterResult, Method, Protocol};

use crate::config::{AdmdVariant, ReproduceConfig};

/// One method's evaluation, per letter: results and reconstructions (scaled units, `n x T` each,
/// column 0 = x_1).
pub(crate) struct MethodRun {
    pub(crate) method: Method,
    pub(crate) results: Vec<LetterResult>,
    pub(crate) single: Vec<Mat<f64>>,
    pub(crate) noisy: Vec<Vec<Mat<f64>>>,
    /// Eigenvalues of each letter's K before and after filtering: (re, im) pairs.
    pub(crate) eigenvalues: Vec<(Vec<faer::c64>, Vec<faer::c64>)>,
    pub(crate) policy: FilterPolicy,
    /// How each letter's `K` was fitted (Table 1's note; empty for the DMP).
    pub(crate) k_fit: String,
    /// Which samples the errors cover (Table 1's note).
    pub(crate) horizon: String,
}

impl MethodRun {
    /// The run of `method` from its per-letter evaluations, keeping `plotted` noisy
    /// reconstructions per letter.
    fn of(
        method: Method,
        evaluated: Vec<Evaluated>,
        policy: FilterPolicy,
        plotted: usize,
        (k_fit, horizon): (String, String),
    ) -> Self {
        let mut run = MethodRun {
            method,
            results: Vec::new(),
            single: Vec::new(),
            noisy: Vec::new(),
            eigenvalues: Vec::new(),
            policy,
            k_fit,
            horizon,
        };
        for e in evaluated {
            let rec = e.reconstructions;
            run.results.push(e.result);
            run.single.push(rec.single);
            run.noisy
                .push(rec.noisy.into_iter().take(plotted).collect());
            run.eigenvalues
                .push((rec.eigenvalues_before, rec.eigenvalues_after));
        }
        run
    }

    /// Whether E_lin applies (not for the DMP, which has no observable space; its `lin` fields
    /// are never read).
    pub(crate) fn has_lin(&self) -> bool {
        self.method.has_lin()
    }
}

/// The horizon note of a run scored over every one of the letters' `t` samples.
fn all_samples(letters: &[Letter]) -> String {
    format!(
        "all T = {} samples",
        letters.first().map_or(0, |l| l.traj.ncols())
    )
}

/// The K-fit note of a noise-augmented fit.
pub(crate) fn noisy_fit_note(noisy: &training::EvalConfig) -> String {
    format!(
        "clean + {} noisy copies (sigma {}, seed {}, stream per letter)",
        noisy.noisy_fit_copies, noisy.noisy_fit_sigma, noisy.noisy_fit_seed
    )
}

/// The noise-augmented fit the pEDMD same-fit rows share with aDMD (its default sigma), with
/// its K-fit note.
pub(crate) fn pedmd_noisy_fit(
    config: &ReproduceConfig,
) -> anyhow::Result<(metrics::NoisyFit, String)> {
    let noisy_eval = training::EvalConfig {
        noisy_fit_sigma: config.evaluation.admd_noisy_fit_sigma,
        ..config.training.eval
    };
    Ok((
        training::eval::noisy_fit(&noisy_eval)?,
        noisy_fit_note(&noisy_eval),
    ))
}

/// Polynomial eDMD of `degree` on every letter: the clean fit (`noisy: None`) or the
/// noise-augmented one (`Some((fit, note))`, [`pedmd_noisy_fit`]).
pub(crate) fn pedmd_run(
    protocol: &Protocol,
    letters: &[Letter],
    degree: usize,
    noisy: Option<&(metrics::NoisyFit, String)>,
    config: &ReproduceConfig,
) -> anyhow::Result<MethodRun> {
    let policy = config.evaluation.policy(config.evaluation.pedmd_filter);
    let (fit, k_fit) = match noisy {
        Some((fit, note)) => (protocol::PedmdFit::Noisy(*fit), note.clone()),
        None => (
            protocol::PedmdFit::Clean,
            "clean trajectory only".to_string(),
        ),
    };
    let evaluation = Evaluation::Pedmd {
        degree,
        policy,
        fit,
    };
    let method = Method::Pedmd {
        degree,
        noisy_fit: noisy.is_some(),
    };
    Ok(MethodRun::of(
        method,
        protocol::evaluate(protocol, letters, &evaluation)?,
        policy,
        config.evaluation.plotted_noisy,
        (k_fit, all_samples(letters)),
    ))
}

/// aDMD's evaluation `variant` over `horizon` (Table 1: `Horizon::Demo`, every sample; the
/// paper's `Horizon::Windows`, labelled `aDMD[paper horizon]`).
pub(crate) fn admd_run(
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
    let evaluation = Evaluation::Admd {
        model,
        settings,
        horizon,
    };
    let evaluated = protocol::evaluate(protocol, letters, &evaluation)?;
    Ok(MethodRun::of(
        admd_method(config, variant, horizon),
        evaluated,
        settings.policy,
        config.evaluation.plotted_noisy,
        (
            admd_k_fit(&settings),
            admd_horizon(protocol, letters, horizon),
        ),
    ))
}

/// The row name of aDMD's `variant` over `horizon`.
fn admd_method(
    config: &ReproduceConfig,
    variant: &AdmdVariant,
    horizon: training::eval::Horizon,
) -> Method {
    let is_default = *variant == config.evaluation.admd_default();
    Method::Admd(match horizon {
        training::eval::Horizon::Windows if is_default => AdmdLabel::PaperHorizon,
        _ if is_default => AdmdLabel::Default,
        _ => variant.label(),
    })
}

/// The K-fit note of aDMD's settings.
fn admd_k_fit(settings: &training::EvalSettings) -> String {
    let fit = match settings.kfit {
        training::KFit::Clean => "clean codes only".to_string(),
        training::KFit::NoisyCodes => noisy_fit_note(&settings.noisy),
    };
    fit + if settings.stable_rho_max.is_some() {
        ", stable fit"
    } else {
        ""
    }
}

/// The horizon note of aDMD over `horizon`.
fn admd_horizon(
    protocol: &Protocol,
    letters: &[Letter],
    horizon: training::eval::Horizon,
) -> String {
    let t = letters.first().map_or(0, |l| l.traj.ncols());
    let d = protocol.params().delays;
    match horizon {
        training::eval::Horizon::Demo => format!(
            "{} (state = newest sample of each window; the first window's {} samples are inputs)",
            all_samples(letters),
            d + 1
        ),
        training::eval::Horizon::Windows => format!(
            "the first T - d = {} samples (the paper's N_d-step sums; state = oldest sample)",
            t.saturating_sub(d)
        ),
    }
}

/// The DMP baseline (`protocol::evaluate_dmp`): one DMP per letter fitted on the letter itself.
/// E_lin does not apply.
pub(crate) fn dmp_run(
    protocol: &Protocol,
    letters: &[Letter],
    config: &ReproduceConfig,
) -> anyhow::Result<MethodRun> {
    let params = config.evaluation.dmp_params().check()?;
    Ok(MethodRun::of(
        Method::Dmp,
        protocol::evaluate(protocol, letters, &Evaluation::Dmp(&params))?,
        FilterPolicy::None,
        config.evaluation.plotted_noisy,
        (String::new(), all_samples(letters)),
    ))
}
