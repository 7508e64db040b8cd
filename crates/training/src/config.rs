//! The run configuration (TOML): unchecked [`RunConfig`] -> [`RunConfig::check`] -> [`ValidRunConfig`].
//!
//! Every value of a training run is stated here; nothing is hidden in the code. Unknown keys are
//! rejected (`deny_unknown_fields`), so a typo is an error rather than a silently ignored setting.

use autoencoder::{AutoencoderConfig, ValidAutoencoderConfig};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Weights of the loss `L = L_lin + alpha L_pred + L_recon + beta ||W||^2`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// alpha, weight of the prediction loss (paper: 100).
    pub alpha: f64,
    /// beta, weight of the squared weight norm (paper: 1e-12).
    pub beta: f64,
}

impl Default for LossConfig {
    /// The paper's values: alpha = 100, beta = 1e-12.
    fn default() -> Self {
        Self {
            alpha: 100.0,
            beta: 1e-12,
        }
    }
}

/// Adam hyper-parameters (Kingma & Ba; no weight decay).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdamConfig {
    /// Learning rate (default 1e-3, Flux's and PyTorch's default).
    pub lr: f64,
    /// First-moment decay (default 0.9).
    pub beta1: f64,
    /// Second-moment decay (default 0.999).
    pub beta2: f64,
    /// Denominator offset (default 1e-8).
    pub eps: f64,
    /// Learning rate at the last epoch: the rate follows a cosine from `lr` at epoch 1 to
    /// `lr_final` at the run's last epoch. Default `lr_final = lr`: a constant rate, the paper's
    /// Adam. A cosine decay to 1e-4 was measured worse on unseen letters (`docs/protocol.md`).
    pub lr_final: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            lr_final: 1e-3,
        }
    }
}

impl AdamConfig {
    /// The learning rate of 1-based `epoch` out of `epochs` (cosine from `lr` to `lr_final`).
    #[must_use]
    pub fn lr_at(&self, epoch: usize, epochs: usize) -> f64 {
        if epochs <= 1 {
            return self.lr;
        }
        let progress = (epoch.saturating_sub(1) as f64 / (epochs - 1) as f64).min(1.0);
        self.lr_final
            + (self.lr - self.lr_final) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
    }
}

/// Noise augmentation: `N(0, sigma^2)` added to every component of every delay state of every
/// training trajectory, redrawn each epoch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Standard deviation in scaled units (paper: 0.05); 0 disables augmentation.
    pub sigma: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self { sigma: 0.05 }
    }
}

/// Pseudo-inverse truncation, as written in TOML: `truncation = { rel_tol = 1e-10 }`,
/// `{ abs_tol = 1e-8 }` or `{ rank = 15 }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum TruncationConfig {
    /// Keep `sigma_j > rel * sigma_max`.
    RelTol(f64),
    /// Keep `sigma_j > abs`.
    AbsTol(f64),
    /// Keep the first `r`.
    Rank(usize),
}

impl Default for TruncationConfig {
    /// `RelTol(1e-10)`, the protocol's default (`koopman_linalg::Truncation::DEFAULT_REL_TOL`).
    fn default() -> Self {
        TruncationConfig::RelTol(koopman_linalg::Truncation::DEFAULT_REL_TOL)
    }
}

impl TruncationConfig {
    /// As koopman-linalg's type (evaluation).
    pub fn linalg(self) -> koopman_linalg::Truncation {
        match self {
            TruncationConfig::RelTol(r) => koopman_linalg::Truncation::RelTol(r),
            TruncationConfig::AbsTol(a) => koopman_linalg::Truncation::AbsTol(a),
            TruncationConfig::Rank(r) => koopman_linalg::Truncation::Rank(r),
        }
    }

    /// As koopman-autodiff's type (the differentiable fit inside the loss).
    pub fn autodiff(self) -> koopman_autodiff::Truncation {
        match self {
            TruncationConfig::RelTol(r) => koopman_autodiff::Truncation::RelTol(r),
            TruncationConfig::AbsTol(a) => koopman_autodiff::Truncation::AbsTol(a),
            TruncationConfig::Rank(r) => koopman_autodiff::Truncation::Rank(r),
        }
    }

    /// From koopman-linalg's type.
    pub fn from_linalg(t: koopman_linalg::Truncation) -> Self {
        match t {
            koopman_linalg::Truncation::RelTol(r) => TruncationConfig::RelTol(r),
            koopman_linalg::Truncation::AbsTol(a) => TruncationConfig::AbsTol(a),
            koopman_linalg::Truncation::Rank(r) => TruncationConfig::Rank(r),
        }
    }

    /// Validates the truncation with [`koopman_linalg::Truncation::check`], the one owner of that
    /// rule, and names the TOML field in the error.
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] naming `truncation.rel_tol`, `truncation.abs_tol` or
    /// `truncation.rank`.
    fn check(self) -> Result<()> {
        match self.linalg().check() {
            Ok(_) => Ok(()),
            Err(koopman_linalg::Error::InvalidParameter { .. }) => Err(match self {
                TruncationConfig::RelTol(r) => {
                    invalid("truncation.rel_tol", r, "must be in [0, 1)")
                }
                TruncationConfig::AbsTol(a) => {
                    invalid("truncation.abs_tol", a, "must be finite and >= 0")
                }
                TruncationConfig::Rank(k) => invalid("truncation.rank", k, "must be >= 1"),
            }),
            Err(e) => Err(e.into()),
        }
    }
}

/// How the evaluation fits each letter's `K` from the frozen encoder's codes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Noisy-codes setting: number of noise-augmented copies of the letter whose codes are stacked
    /// beside the clean ones as extra snapshot pairs (the clean-codes setting uses none).
    #[serde(alias = "noisy_fit_draws")]
    pub noisy_fit_copies: usize,
    /// Standard deviation of that augmentation (default: the training sigma, 0.05).
    pub noisy_fit_sigma: f64,
    /// Seed of that augmentation (per letter, stream = `metrics::stream_for_name(name)`).
    pub noisy_fit_seed: u64,
    /// Tolerance of the eigenmode filters: modes with `|lambda| > 1 + tol` are dropped/stabilised.
    pub filter_tol: f64,
    /// Noisy-codes column budget for long letters (`None`, the default: always
    /// `noisy_fit_copies` copies). With `Some(b)`, a letter of `N` delay states draws
    /// `k = crate::eval::noisy_copies(N, noisy_fit_copies, Some(b))` = `ceil(b / N)` copies
    /// (clamped to `1..=noisy_fit_copies`) and weights each copy's pairs by `noisy_fit_copies / k`,
    /// so the noisy pairs keep the total weight of `noisy_fit_copies` copies (same expected Gram
    /// matrices, fewer Monte-Carlo samples). `k = noisy_fit_copies` (e.g. 80 states with
    /// `b = 800`) is exactly the unbudgeted fit. The `kdmp` tool sets 800.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noisy_fit_column_budget: Option<usize>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            noisy_fit_copies: metrics::DEFAULT_NOISY_COPIES,
            noisy_fit_sigma: 0.05,
            noisy_fit_seed: metrics::DEFAULT_NOISY_SEED,
            filter_tol: 1e-6,
            noisy_fit_column_budget: None,
        }
    }
}

/// A complete training run.
///
/// ```toml
/// epochs = 50000
/// seed = 1
/// checkpoint_every = 1000
/// threads = 2
/// engine = "native"
/// truncation = { rel_tol = 1e-10 }
/// [model]
/// input_dim = 42
/// latent_dim = 20
/// hidden = [20, 20]
/// activation = { kind = "elu", alpha = 1.0 }
/// [loss]
/// alpha = 100.0
/// beta = 1e-12
/// [optimizer]
/// lr = 1e-3
/// beta1 = 0.9
/// beta2 = 0.999
/// eps = 1e-8
/// lr_final = 1e-3
/// [noise]
/// sigma = 0.05
/// [eval]
/// noisy_fit_copies = 10
/// noisy_fit_sigma = 0.05
/// noisy_fit_seed = 7
/// filter_tol = 1e-6
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Architecture.
    pub model: AutoencoderConfig,
    /// Loss weights.
    pub loss: LossConfig,
    /// Optimiser.
    pub optimizer: AdamConfig,
    /// Number of full-batch epochs (one Adam step each).
    pub epochs: usize,
    /// Noise augmentation.
    pub noise: NoiseConfig,
    /// Seed of the weight initialisation (ChaCha8 stream 0) and of the per-epoch noise
    /// (stream `1 + epoch`, one position per trajectory: [`crate::EpochNoise`]).
    pub seed: u64,
    /// Write a checkpoint every this many epochs (0: only at the end).
    pub checkpoint_every: usize,
    /// Truncation of the differentiable `K = Y2 pinv(Y1)` in the loss.
    pub truncation: TruncationConfig,
    /// Threads of the native engine (1 or 2; capped at the machine's cores): the trajectories are
    /// split into two fixed groups whatever the count, so 1 and 2 give bit-identical results
    /// (`NativeEngine::with_threads`). The candle engine always runs on the calling thread.
    pub threads: usize,
    /// Evaluation settings (used after training).
    pub eval: EvalConfig,
    /// How the loss gradient is computed: `"native"` (default: [`crate::engine::NativeEngine`],
    /// loss and exact gradient in one pass on faer) or `"candle"` (the reference candle graph,
    /// [`crate::batch_loss`] + autograd). Both give the same numbers to rounding. May be omitted.
    #[serde(default)]
    pub engine: Engine,
}

impl Default for RunConfig {
    /// The paper's model and loss, Adam at 1e-3, sigma = 0.05, and this crate's measured default
    /// budget (see the crate docs).
    fn default() -> Self {
        Self {
            model: AutoencoderConfig::default(),
            loss: LossConfig::default(),
            optimizer: AdamConfig::default(),
            epochs: DEFAULT_EPOCHS,
            noise: NoiseConfig::default(),
            seed: 1,
            checkpoint_every: 1000,
            truncation: TruncationConfig::default(),
            threads: 2,
            eval: EvalConfig::default(),
            engine: Engine::Native,
        }
    }
}

/// Default epoch budget: 50 000 full-batch steps, about 2.5 minutes on 2 cores with the native
/// engine at the paper's sizes (7 letters, T = 100). Measured (docs/generalisation.md, seed 1):
/// 30 000 epochs gave a mean single E_pred of 0.0100 on the training letters and 0.141 on unseen
/// ones, 50 000 gave 0.0067 and 0.124; 100 000 ended worse (0.27 on the training letters), as
/// full-batch Adam at a constant rate is not stable that long.
pub const DEFAULT_EPOCHS: usize = 50_000;

fn invalid(field: &'static str, value: impl std::fmt::Display, reason: &'static str) -> Error {
    Error::InvalidConfig {
        field,
        value: value.to_string(),
        reason,
    }
}

impl RunConfig {
    /// Parses TOML (unknown keys rejected). Call [`RunConfig::check`] afterwards.
    pub fn from_toml(text: &str) -> Result<Self> {
        Ok(toml::from_str(text)?)
    }

    /// The configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("RunConfig serialises to TOML")
    }

    /// Validates every value.
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] naming the field (for example `optimizer.lr` must be finite and > 0,
    /// `noise.sigma` finite and >= 0, `threads` 1 or 2), or the model's own check.
    pub fn check(&self) -> Result<ValidRunConfig> {
        let model = self.model.check()?;
        self.check_reals()?;
        self.truncation.check()?;
        if !(1..=2).contains(&self.threads) {
            return Err(invalid(
                "threads",
                self.threads,
                "must be 1 or 2: the native engine splits the trajectories into two fixed groups",
            ));
        }
        if self.eval.noisy_fit_copies == 0 {
            return Err(invalid("eval.noisy_fit_copies", 0, "must be >= 1"));
        }
        if self.eval.noisy_fit_column_budget == Some(0) {
            return Err(invalid(
                "eval.noisy_fit_column_budget",
                0,
                "must be >= 1 (omit it for no budget)",
            ));
        }
        for (field, value) in [
            ("eval.noisy_fit_sigma", self.eval.noisy_fit_sigma),
            ("eval.filter_tol", self.eval.filter_tol),
        ] {
            RealRule::NonNegative.check(field, value)?;
        }
        Ok(ValidRunConfig {
            config: self.clone(),
            model,
        })
    }
}

impl RunConfig {
    /// The loss weights, the optimiser's reals and the noise, in that order (the first that
    /// fails is the error).
    fn check_reals(&self) -> Result<()> {
        let (loss, opt) = (&self.loss, &self.optimizer);
        for (field, value, rule) in [
            ("loss.alpha", loss.alpha, RealRule::NonNegative),
            ("loss.beta", loss.beta, RealRule::NonNegative),
            ("optimizer.lr", opt.lr, RealRule::Positive),
            ("optimizer.lr_final", opt.lr_final, RealRule::Positive),
            ("optimizer.beta1", opt.beta1, RealRule::UnitInterval),
            ("optimizer.beta2", opt.beta2, RealRule::UnitInterval),
            ("optimizer.eps", opt.eps, RealRule::Positive),
            ("noise.sigma", self.noise.sigma, RealRule::NonNegative),
        ] {
            rule.check(field, value)?;
        }
        Ok(())
    }
}

/// What a real-valued field of [`RunConfig`] must be.
#[derive(Debug, Clone, Copy)]
enum RealRule {
    /// Finite and > 0.
    Positive,
    /// Finite and >= 0.
    NonNegative,
    /// Finite and in `[0, 1)`.
    UnitInterval,
}

impl RealRule {
    fn check(self, field: &'static str, value: f64) -> Result<()> {
        let (ok, reason) = match self {
            RealRule::Positive => (value.is_finite() && value > 0.0, "must be finite and > 0"),
            RealRule::NonNegative => (value.is_finite() && value >= 0.0, "must be finite and >= 0"),
            RealRule::UnitInterval => (
                value.is_finite() && (0.0..1.0).contains(&value),
                "must be in [0, 1)",
            ),
        };
        if ok {
            Ok(())
        } else {
            Err(invalid(field, value, reason))
        }
    }
}

/// Which implementation computes the loss gradient during training (`RunConfig::engine`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// [`crate::NativeEngine`]: loss and exact gradient in one pass on faer (the default).
    #[default]
    Native,
    /// The candle graph ([`crate::batch_loss`] and autograd), the reference.
    Candle,
}

/// A run configuration that passed [`RunConfig::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidRunConfig {
    config: RunConfig,
    model: ValidAutoencoderConfig,
}

impl ValidRunConfig {
    /// The checked configuration.
    pub fn get(&self) -> &RunConfig {
        &self.config
    }

    /// The checked model configuration.
    pub fn model(&self) -> &ValidAutoencoderConfig {
        &self.model
    }
}

impl std::ops::Deref for ValidRunConfig {
    type Target = RunConfig;
    fn deref(&self) -> &RunConfig {
        &self.config
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_round_trips_through_toml() {
        let c = RunConfig::default();
        let back = RunConfig::from_toml(&c.to_toml()).expect("parses");
        assert_eq!(back, c);
        back.check().expect("default is valid");
    }

    #[test]
    fn doc_example_parses() {
        let text = r#"
epochs = 50000
seed = 1
checkpoint_every = 1000
threads = 2
truncation = { rel_tol = 1e-10 }
[model]
input_dim = 42
latent_dim = 20
hidden = [20, 20]
activation = { kind = "elu", alpha = 1.0 }
[loss]
alpha = 100.0
beta = 1e-12
[optimizer]
lr = 1e-3
beta1 = 0.9
beta2 = 0.999
eps = 1e-8
lr_final = 1e-3
[noise]
sigma = 0.05
[eval]
noisy_fit_copies = 10
noisy_fit_sigma = 0.05
noisy_fit_seed = 7
filter_tol = 1e-6
"#;
        let c = RunConfig::from_toml(text).expect("parses");
        assert_eq!(c, RunConfig::default());
    }

    #[test]
    fn unknown_key_is_rejected() {
        let mut text = RunConfig::default().to_toml();
        text = text.replace("[loss]\n", "[loss]\ngamma = 3.0\n");
        let e = RunConfig::from_toml(&text).unwrap_err().to_string();
        assert!(e.contains("gamma"), "{e}");
        let text = format!("learning_rate = 0.1\n{}", RunConfig::default().to_toml());
        assert!(RunConfig::from_toml(&text).is_err());
    }

    #[test]
    fn missing_key_is_rejected() {
        let text = RunConfig::default().to_toml().replace("seed = 1\n", "");
        let e = RunConfig::from_toml(&text).unwrap_err().to_string();
        assert!(e.contains("seed"), "{e}");
    }

    #[test]
    fn invalid_values_name_the_field() {
        type Mutation = Box<dyn Fn(&mut RunConfig)>;
        let cases: Vec<(&str, Mutation)> = vec![
            ("optimizer.lr", Box::new(|c| c.optimizer.lr = -1.0)),
            ("optimizer.beta2", Box::new(|c| c.optimizer.beta2 = 1.0)),
            ("noise.sigma", Box::new(|c| c.noise.sigma = f64::NAN)),
            ("loss.alpha", Box::new(|c| c.loss.alpha = f64::INFINITY)),
            ("threads", Box::new(|c| c.threads = 0)),
            (
                "truncation.rank",
                Box::new(|c| c.truncation = TruncationConfig::Rank(0)),
            ),
            ("latent_dim", Box::new(|c| c.model.latent_dim = 0)),
        ];
        for (field, mutate) in cases {
            let mut c = RunConfig::default();
            mutate(&mut c);
            let e = c.check().unwrap_err().to_string();
            assert!(e.contains(field), "{field}: {e}");
        }
    }

    #[test]
    fn learning_rate_follows_a_cosine_from_lr_to_lr_final() {
        let adam = AdamConfig {
            lr_final: 1e-4,
            ..AdamConfig::default()
        };
        assert_eq!(adam.lr_at(1, 101), adam.lr);
        assert!((adam.lr_at(101, 101) - adam.lr_final).abs() < 1e-18);
        let mid = adam.lr_at(51, 101);
        assert!((mid - 0.5 * (adam.lr + adam.lr_final)).abs() < 1e-15);
        let constant = AdamConfig {
            lr_final: adam.lr,
            ..adam
        };
        assert_eq!(constant.lr_at(70, 101), adam.lr);
        assert_eq!(adam.lr_at(5, 1), adam.lr);
    }
}
