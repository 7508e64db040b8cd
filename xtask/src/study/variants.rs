//! The variants `cargo xtask study` compares with the base configuration: evaluation-only
//! options (the base model re-evaluated) and training options (a model trained per variant).

use koopman_linalg::Truncation;
use training::eval::STATE_INCLUSIVE_NOISY_SIGMA;
use training::KFit;

use crate::config::{AdmdVariant, FilterName, ReproduceConfig};

/// An evaluation-only variant: a changed copy of the configuration and the aDMD evaluation to run.
pub(super) struct EvalVariant {
    pub(super) option: &'static str,
    pub(super) value: String,
    pub(super) config: ReproduceConfig,
    pub(super) variant: AdmdVariant,
}

pub(super) fn eval_variants(base: &ReproduceConfig) -> Vec<EvalVariant> {
    let mut v = Vec::new();
    policy_variants(base, &mut v);
    kfit_variants(base, &mut v);
    readout_variants(base, &mut v);
    noisy_fit_variants(base, &mut v);
    truncation_variants(base, &mut v);
    v
}

/// Every other filter policy and the stable fit, the rest of the default aDMD variant unchanged.
fn policy_variants(base: &ReproduceConfig, v: &mut Vec<EvalVariant>) {
    let default = base.evaluation.admd_default();
    let fits = [
        (false, FilterName::None),
        (false, FilterName::Drop),
        (false, FilterName::Stabilize),
        (true, FilterName::None),
    ];
    for (stable_fit, filter) in fits {
        if (stable_fit, filter) != (default.stable_fit, default.filter) {
            v.push(EvalVariant {
                option: "policy",
                value: training::fit_label(stable_fit, filter),
                config: base.clone(),
                variant: AdmdVariant {
                    stable_fit,
                    filter,
                    ..default
                },
            });
        }
    }
}

/// The clean and noisy K fits, plain and stable.
fn kfit_variants(base: &ReproduceConfig, v: &mut Vec<EvalVariant>) {
    let default = base.evaluation.admd_default();
    for (kfit, stable_fit) in [
        (KFit::Clean, false),
        (KFit::Clean, true),
        (KFit::NoisyCodes, false),
        (KFit::NoisyCodes, true),
    ] {
        let variant = AdmdVariant {
            stable_fit,
            filter: FilterName::None,
            ..default
        };
        if kfit == base.evaluation.admd_kfit && variant == default {
            continue;
        }
        let mut c = base.clone();
        c.evaluation.admd_kfit = kfit;
        v.push(EvalVariant {
            option: "K fit + policy",
            value: format!(
                "{kfit:?} + {}",
                training::fit_label(stable_fit, FilterName::None)
            ),
            config: c,
            variant,
        });
    }
}

/// Every readout, plain and stable, at the state-inclusive and the training noisy-fit sigma.
fn readout_variants(base: &ReproduceConfig, v: &mut Vec<EvalVariant>) {
    let default = base.evaluation.admd_default();
    for readout in [
        training::Readout::StateInclusive,
        training::Readout::Decoder,
        training::Readout::Linear,
        training::Readout::DecoderPlusLinear,
    ] {
        for stable_fit in [false, true] {
            // The state-inclusive readout's sigma and the training's (the decoder's best).
            let training_sigma = training::NoiseConfig::default().sigma;
            for noisy_fit_sigma in [STATE_INCLUSIVE_NOISY_SIGMA, training_sigma] {
                let variant = AdmdVariant {
                    readout,
                    stable_fit,
                    filter: FilterName::None,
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
                        training::fit_label(stable_fit, FilterName::None)
                    ),
                    config: base.clone(),
                    variant,
                });
            }
        }
    }
}

/// The noisy fit's copies and sigma.
fn noisy_fit_variants(base: &ReproduceConfig, v: &mut Vec<EvalVariant>) {
    let default = base.evaluation.admd_default();
    for draws in [3, 30, 100] {
        let mut c = base.clone();
        c.training.eval.noisy_fit_copies = draws;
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
}

/// Coarser pseudo-inverse truncations of the evaluation fit.
fn truncation_variants(base: &ReproduceConfig, v: &mut Vec<EvalVariant>) {
    let default = base.evaluation.admd_default();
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
}

/// A training variant: a changed copy of the configuration.
pub(super) struct TrainVariant {
    pub(super) option: &'static str,
    pub(super) value: String,
    pub(super) config: ReproduceConfig,
}

pub(super) fn train_variants(base: &ReproduceConfig) -> Vec<TrainVariant> {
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
