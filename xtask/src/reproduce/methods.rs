//! Each method's run over the letters: pEDMD, aDMD and the DMP baseline, with their reconstructions
//! and eigenvalues.

use anyhow::Context;
use faer::{Mat, MatRef};
use koopman_linalg::FilterPolicy;
use protocol::{Letter, LetterResult, Protocol};

use super::{all_samples, noisy_fit_note, MethodRun};
use crate::config::{AdmdVariant, ReproduceConfig};

pub(super) fn col(m: MatRef<'_, f64>, j: usize) -> Vec<f64> {
    (0..m.nrows()).map(|i| m[(i, j)]).collect()
}

/// Prepends `x1` to a `n x steps` prediction.
pub(super) fn with_start(x1: &[f64], predicted: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(predicted.nrows(), predicted.ncols() + 1, |i, j| {
        if j == 0 {
            x1[i]
        } else {
            predicted[(i, j - 1)]
        }
    })
}

pub(super) fn eigen_pair(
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
