//! The run configuration of `reproduce-table` (TOML): every protocol, evaluation and training value.
//!
//! The library crates keep their parameter types free of serialisation; this module is the
//! serialisable counterpart at the edge (see `docs/architecture.md`). Unknown keys are rejected.

use std::path::Path;

use anyhow::Context;
use koopman_linalg::{FilterPolicy, Truncation};
use serde::{Deserialize, Serialize};
use training::{KFit, RunConfig, TruncationConfig};

/// `[protocol]`: the evaluation protocol (`docs/protocol.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolConfig {
    /// Shapes evaluated, in order.
    pub shapes: Vec<String>,
    /// 1-based demonstration used per shape.
    pub demo: usize,
    /// Keep every `subsample`-th sample.
    pub subsample: usize,
    /// Delay coordinates (aDMD).
    pub delays: usize,
    /// Pseudo-inverse truncation of every fitted K.
    pub truncation: TruncationConfig,
    /// Noisy initial conditions per letter.
    pub noisy_ics: usize,
    /// Standard deviation of the initial-condition noise (scaled units).
    pub noise_sigma: f64,
    /// Truncation of the initial-condition noise, in standard deviations.
    pub noise_truncation_sigmas: f64,
    /// Every `train_every`-th shape is a training letter.
    pub train_every: usize,
    /// Seed of the noisy initial conditions.
    pub seed: u64,
    /// Largest `cond_r` of a pEDMD fit for the centred route of the noisy errors
    /// (`protocol::ProtocolParams::centred_max_cond`; absent: its default).
    #[serde(default = "default_centred_max_cond")]
    pub centred_max_cond: f64,
    /// Largest per-step total squared error the centred route certifies
    /// (`protocol::ProtocolParams::certified_max_step_sum`; absent: its default).
    #[serde(default = "default_certified_max_step_sum")]
    pub certified_max_step_sum: f64,
}

fn default_centred_max_cond() -> f64 {
    protocol::CENTRED_MAX_COND
}

fn default_certified_max_step_sum() -> f64 {
    protocol::CERTIFIED_MAX_STEP_SUM
}

impl Default for ProtocolConfig {
    fn default() -> Self {
        Self::from_params(&protocol::ProtocolParams::default())
    }
}

impl ProtocolConfig {
    fn from_params(p: &protocol::ProtocolParams) -> Self {
        Self {
            shapes: p.shapes.clone(),
            demo: p.demo_index + 1,
            subsample: p.subsample,
            delays: p.delays,
            truncation: TruncationConfig::from_linalg(p.truncation),
            noisy_ics: p.noisy_ics,
            noise_sigma: p.noise_sigma,
            noise_truncation_sigmas: p.noise_truncation_sigmas,
            train_every: p.train_every,
            seed: p.seed,
            centred_max_cond: p.centred_max_cond,
            certified_max_step_sum: p.certified_max_step_sum,
        }
    }

    /// The protocol crate's parameters (unchecked).
    pub fn params(&self) -> anyhow::Result<protocol::ProtocolParams> {
        anyhow::ensure!(
            self.demo >= 1,
            "invalid protocol.demo = 0: demonstrations are numbered from 1"
        );
        Ok(protocol::ProtocolParams {
            shapes: self.shapes.clone(),
            demo_index: self.demo - 1,
            subsample: self.subsample,
            delays: self.delays,
            truncation: self.truncation.linalg(),
            noisy_ics: self.noisy_ics,
            noise_sigma: self.noise_sigma,
            noise_truncation_sigmas: self.noise_truncation_sigmas,
            train_every: self.train_every,
            seed: self.seed,
            centred_max_cond: self.centred_max_cond,
            certified_max_step_sum: self.certified_max_step_sum,
        })
    }
}

/// Eigenmode filtering policy names in the config (the stable fit is a fit option,
/// `admd_stable_fit` and [`AdmdVariant::stable_fit`]).
pub use training::FilterName;

/// `[evaluation]`: how every method is evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationConfig {
    /// Polynomial eDMD degrees of the baseline.
    pub pedmd_degrees: Vec<usize>,
    /// Eigenmode filter of the pEDMD rollouts.
    pub pedmd_filter: FilterName,
    /// Whether the default aDMD evaluation fits each `K` by the stable fit (spectral radius at
    /// most `stable_rho_max`) instead of the plain least squares. Default false.
    #[serde(default)]
    pub admd_stable_fit: bool,
    /// Eigenmode filter of the aDMD rollouts.
    pub admd_filter: FilterName,
    /// Tolerance of the filter: modes with |lambda| > 1 + tol are filtered.
    pub filter_tol: f64,
    /// How each letter's aDMD K is fitted: from its clean codes or noise-augmented codes.
    pub admd_kfit: KFit,
    /// How aDMD codes are mapped back to measurements: `state_inclusive` (K acts on the codes
    /// and the current state, read from the state rows), `decoder` (the paper's `h(Psi(z))`),
    /// `linear` (a per-letter least-squares readout of its own codes) or `decoder_plus_linear`.
    pub admd_readout: training::Readout,
    /// Noise sigma of the noise-augmented copies in each letter's aDMD K fit (scaled units; the
    /// copies' number and seed are `training.eval`'s).
    pub admd_noisy_fit_sigma: f64,
    /// Radius bound of the stable fit (in `(0, 1]`).
    pub stable_rho_max: f64,
    /// Further aDMD rows of Table 1: the same model evaluated with other settings (each becomes a
    /// method `aDMD[readout, fit, sigma]`, with its own plots).
    pub admd_compare: Vec<AdmdVariant>,
    /// Noisy reconstructions drawn in the Table 2 plots per letter (all are evaluated).
    pub plotted_noisy: usize,
    /// Whether to evaluate the DMP baseline (a column of Table 1, E_pred only).
    pub dmp: bool,
    /// Gaussian basis functions of each DMP's forcing term.
    pub dmp_basis: usize,
    /// DMP forcing-term scaling: `goal_span` (Ijspeert et al.: by g - y0) or `unit`.
    pub dmp_scaling: DmpScaling,
}

/// One further aDMD evaluation of the trained model (a row of Table 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdmdVariant {
    /// Readout (as `admd_readout`).
    pub readout: training::Readout,
    /// The stable fit (as `admd_stable_fit`; default false).
    #[serde(default)]
    pub stable_fit: bool,
    /// Filter policy (as `admd_filter`).
    pub filter: FilterName,
    /// Noisy-fit sigma (as `admd_noisy_fit_sigma`).
    pub noisy_fit_sigma: f64,
}

impl AdmdVariant {
    /// Its aDMD label, `aDMD[readout, fit, sigma s]` in the tables.
    pub fn label(&self) -> protocol::AdmdLabel {
        protocol::AdmdLabel::Variant {
            readout: self.readout,
            stable_fit: self.stable_fit,
            filter: self.filter,
            noisy_fit_sigma: self.noisy_fit_sigma,
        }
    }

    /// Its Table-1 method.
    pub fn method(&self) -> protocol::Method {
        protocol::Method::Admd(self.label())
    }
}

/// DMP forcing-term scaling in the config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DmpScaling {
    /// Scale by g - y0 per dimension (Ijspeert et al. 2013).
    GoalSpan,
    /// No scaling.
    Unit,
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        Self {
            pedmd_degrees: vec![3, 4],
            pedmd_filter: FilterName::None,
            admd_stable_fit: false,
            admd_filter: FilterName::None,
            filter_tol: 1e-6,
            admd_kfit: KFit::NoisyCodes,
            admd_readout: training::Readout::StateInclusive,
            admd_noisy_fit_sigma: training::eval::STATE_INCLUSIVE_NOISY_SIGMA,
            stable_rho_max: 1.0,
            admd_compare: vec![
                // The state-inclusive observables with a spectral radius of at most 1.
                AdmdVariant {
                    readout: training::Readout::StateInclusive,
                    stable_fit: true,
                    filter: FilterName::None,
                    noisy_fit_sigma: training::eval::STATE_INCLUSIVE_NOISY_SIGMA,
                },
                // The paper's readout through the decoder, at its best settings (the previous
                // default) ...
                AdmdVariant {
                    readout: training::Readout::Decoder,
                    stable_fit: true,
                    filter: FilterName::None,
                    noisy_fit_sigma: 0.05,
                },
                // ... and with the paper's filter.
                AdmdVariant {
                    readout: training::Readout::Decoder,
                    stable_fit: false,
                    filter: FilterName::Drop,
                    noisy_fit_sigma: 0.05,
                },
            ],
            plotted_noisy: 20,
            dmp: true,
            dmp_basis: dmp::DmpParams::new().n_basis,
            dmp_scaling: DmpScaling::Unit,
        }
    }
}

impl EvaluationConfig {
    /// The DMP baseline's parameters (unchecked).
    pub fn dmp_params(&self) -> dmp::DmpParams {
        dmp::DmpParams::new()
            .n_basis(self.dmp_basis)
            .scaling(match self.dmp_scaling {
                DmpScaling::GoalSpan => dmp::ForcingScaling::GoalSpan,
                DmpScaling::Unit => dmp::ForcingScaling::Unit,
            })
    }

    /// A filter name as a koopman-linalg policy.
    pub fn policy(&self, name: FilterName) -> FilterPolicy {
        name.policy(self.filter_tol)
    }
}

impl EvaluationConfig {
    /// The default aDMD evaluation (`admd_readout`, `admd_stable_fit`, `admd_filter`,
    /// `admd_noisy_fit_sigma`).
    pub fn admd_default(&self) -> AdmdVariant {
        AdmdVariant {
            readout: self.admd_readout,
            stable_fit: self.admd_stable_fit,
            filter: self.admd_filter,
            noisy_fit_sigma: self.admd_noisy_fit_sigma,
        }
    }

    /// The aDMD evaluation settings of one variant (`noisy` gives the copies' number and seed).
    pub fn admd_settings(
        &self,
        variant: &AdmdVariant,
        truncation: Truncation,
        noisy: training::EvalConfig,
    ) -> training::EvalSettings {
        training::EvalSettings {
            kfit: self.admd_kfit,
            policy: self.policy(variant.filter),
            truncation,
            noisy: training::EvalConfig {
                noisy_fit_sigma: variant.noisy_fit_sigma,
                ..noisy
            },
            stable_rho_max: variant.stable_fit.then_some(self.stable_rho_max),
            readout: variant.readout,
        }
    }

    /// Checks the values serde cannot: degrees, tolerances, the radius, policies per method.
    pub fn check(&self) -> anyhow::Result<()> {
        for &degree in &self.pedmd_degrees {
            anyhow::ensure!(
                (1..=8).contains(&degree),
                "invalid evaluation.pedmd_degrees entry {degree}: use degrees 1 to 8"
            );
        }
        anyhow::ensure!(
            self.filter_tol >= 0.0 && self.filter_tol.is_finite(),
            "invalid evaluation.filter_tol = {}: must be finite and >= 0",
            self.filter_tol
        );
        anyhow::ensure!(
            self.stable_rho_max > 0.0 && self.stable_rho_max <= 1.0,
            "invalid evaluation.stable_rho_max = {}: must be in (0, 1]",
            self.stable_rho_max
        );
        for (what, sigma) in std::iter::once(("admd_noisy_fit_sigma", self.admd_noisy_fit_sigma))
            .chain(
                self.admd_compare
                    .iter()
                    .map(|v| ("admd_compare.noisy_fit_sigma", v.noisy_fit_sigma)),
            )
        {
            anyhow::ensure!(
                sigma.is_finite() && sigma >= 0.0,
                "invalid evaluation.{what} = {sigma}: must be finite and >= 0"
            );
        }
        Ok(())
    }
}

/// The whole `reproduce-table` configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct ReproduceConfig {
    /// The evaluation protocol.
    pub protocol: ProtocolConfig,
    /// Evaluation choices.
    pub evaluation: EvaluationConfig,
    /// aDMD training (model, loss, optimiser, epochs, noise, seed, ...).
    pub training: RunConfig,
    /// Extra training trajectories from the training letters (demonstrations, rotations).
    pub augmentation: crate::augment::AugmentationConfig,
}

/// Epochs of the `--quick` profile (same code path, reduced budget, for CI).
pub const QUICK_EPOCHS: usize = 4000;

impl ReproduceConfig {
    /// Reads a TOML file (every key required, unknown keys rejected).
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the config {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("invalid config {}", path.display()))
    }

    /// The configuration as TOML.
    pub fn to_toml(&self) -> anyhow::Result<String> {
        Ok(toml::to_string(self)?)
    }

    /// The protocol's truncation as a koopman-linalg value.
    pub fn truncation(&self) -> Truncation {
        self.protocol.truncation.linalg()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_round_trips_through_toml() {
        let config = ReproduceConfig::default();
        let text = config.to_toml().unwrap();
        let back: ReproduceConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, config);
    }

    #[test]
    fn unknown_key_is_an_error_naming_it() {
        let mut text = ReproduceConfig::default().to_toml().unwrap();
        text = text.replace("[evaluation]\n", "[evaluation]\nfilter_tolerance = 1.0\n");
        let err = toml::from_str::<ReproduceConfig>(&text).unwrap_err();
        assert!(err.to_string().contains("filter_tolerance"), "{err}");
    }

    #[test]
    fn route_thresholds_default_when_absent_and_reach_the_protocol() {
        // A config written before the two protocol thresholds were parameters still loads.
        let text = ReproduceConfig::default().to_toml().unwrap();
        let old: String = text
            .lines()
            .filter(|l| {
                !l.starts_with("centred_max_cond") && !l.starts_with("certified_max_step_sum")
            })
            .map(|l| format!("{l}\n"))
            .collect();
        assert_ne!(old, text);
        let back: ReproduceConfig = toml::from_str(&old).unwrap();
        assert_eq!(back, ReproduceConfig::default());
        let set = text.replace("centred_max_cond = 1000000.0", "centred_max_cond = 10.0");
        let back: ReproduceConfig = toml::from_str(&set).unwrap();
        assert_eq!(back.protocol.params().unwrap().centred_max_cond, 10.0);
    }
}
