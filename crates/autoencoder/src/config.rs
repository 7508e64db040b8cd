//! Architecture configuration: unchecked [`AutoencoderConfig`] -> [`AutoencoderConfig::check`] ->
//! [`ValidAutoencoderConfig`].

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Activation of the hidden layers (output layers are always linear).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Activation {
    /// ELU: `x` for `x > 0`, `alpha (e^x - 1)` otherwise (the paper: alpha = 1, Flux's `elu`).
    Elu {
        /// The negative saturation value, must be finite and >= 0.
        alpha: f64,
    },
    /// Hyperbolic tangent.
    Tanh,
    /// max(x, 0).
    Relu,
}

impl Activation {
    /// Applies the activation elementwise (differentiable through candle's autograd).
    pub fn apply(&self, x: &candle_core::Tensor) -> candle_core::Result<candle_core::Tensor> {
        match *self {
            Activation::Elu { alpha } => crate::elu::elu(x, alpha),
            Activation::Tanh => x.tanh(),
            Activation::Relu => x.relu(),
        }
    }
}

/// Architecture of the autoencoder.
///
/// Encoder Phi: `input_dim -> hidden[0] -> ... -> hidden[k-1] -> latent_dim`; decoder Psi mirrors it:
/// `latent_dim -> hidden[k-1] -> ... -> hidden[0] -> input_dim`. Hidden layers use `activation`; the
/// last layer of each network is affine (no activation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AutoencoderConfig {
    /// n_d, the dimension of a delay state (the paper: n (d + 1) = 2 * 21 = 42).
    pub input_dim: usize,
    /// m, the latent (Koopman) dimension (the paper: 20).
    pub latent_dim: usize,
    /// Widths of the encoder's hidden layers, input side first (the paper: `[20, 20]`).
    pub hidden: Vec<usize>,
    /// Hidden-layer activation (the paper: ELU with alpha = 1).
    pub activation: Activation,
}

impl Default for AutoencoderConfig {
    /// The paper's architecture (appendix "Training Details"): n_d = 42, m = 20, two hidden layers of
    /// width 20, ELU(1.0).
    fn default() -> Self {
        Self {
            input_dim: 42,
            latent_dim: 20,
            hidden: vec![20, 20],
            activation: Activation::Elu { alpha: 1.0 },
        }
    }
}

/// Largest accepted layer width; guards against typos such as `20000000`.
pub const MAX_WIDTH: usize = 1 << 16;

impl AutoencoderConfig {
    /// Validates every field.
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] naming the field: zero or huge dimensions, more than 64 hidden layers,
    /// a non-finite or negative ELU alpha.
    pub fn check(&self) -> Result<ValidAutoencoderConfig> {
        let dim_ok = |d: usize| (1..=MAX_WIDTH).contains(&d);
        if !dim_ok(self.input_dim) {
            return Err(invalid("input_dim", self.input_dim, "must be in 1..=65536"));
        }
        if !dim_ok(self.latent_dim) {
            return Err(invalid(
                "latent_dim",
                self.latent_dim,
                "must be in 1..=65536",
            ));
        }
        if self.hidden.len() > 64 {
            return Err(invalid(
                "hidden",
                self.hidden.len(),
                "at most 64 hidden layers",
            ));
        }
        if let Some(w) = self.hidden.iter().find(|&&w| !dim_ok(w)) {
            return Err(invalid("hidden", w, "every width must be in 1..=65536"));
        }
        if let Activation::Elu { alpha } = self.activation {
            if !alpha.is_finite() || alpha < 0.0 {
                return Err(invalid(
                    "activation.alpha",
                    alpha,
                    "must be finite and >= 0",
                ));
            }
        }
        Ok(ValidAutoencoderConfig(self.clone()))
    }
}

fn invalid(field: &'static str, value: impl std::fmt::Display, reason: &'static str) -> Error {
    Error::InvalidConfig {
        field,
        value: value.to_string(),
        reason,
    }
}

/// A configuration that passed [`AutoencoderConfig::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidAutoencoderConfig(AutoencoderConfig);

impl ValidAutoencoderConfig {
    /// The checked configuration.
    pub fn get(&self) -> &AutoencoderConfig {
        &self.0
    }

    /// Layer sizes `(in, out)` of the encoder, input side first.
    pub fn encoder_layers(&self) -> Vec<(usize, usize)> {
        let c = &self.0;
        let mut dims = vec![c.input_dim];
        dims.extend(&c.hidden);
        dims.push(c.latent_dim);
        dims.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// Layer sizes `(in, out)` of the decoder, latent side first.
    pub fn decoder_layers(&self) -> Vec<(usize, usize)> {
        let c = &self.0;
        let mut dims = vec![c.latent_dim];
        dims.extend(c.hidden.iter().rev());
        dims.push(c.input_dim);
        dims.windows(2).map(|w| (w[0], w[1])).collect()
    }
}

impl std::ops::Deref for ValidAutoencoderConfig {
    type Target = AutoencoderConfig;
    fn deref(&self) -> &AutoencoderConfig {
        &self.0
    }
}
