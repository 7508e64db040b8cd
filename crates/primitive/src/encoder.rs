//! A frozen copy of the encoder `Phi` on faer (`autoencoder::dense`), so a [`crate::Primitive`]
//! is self-contained (serialisable, no candle at run time) and `step` costs a few small matmuls.

use autoencoder::dense::{DenseMlp, Tape};
use autoencoder::{Activation, Autoencoder};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// The encoder's layers `(in, out)`, activation and flat parameters (per layer: weight
/// row-major `out x in`, then bias), the layout of `autoencoder::dense`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrozenEncoder {
    layers: Vec<(usize, usize)>,
    activation: Activation,
    theta: Vec<f64>,
}

impl FrozenEncoder {
    /// Checks that the layers chain from `input_dim` inputs to `latent_dim` codes and that
    /// `theta` holds exactly their weights and biases (a stored encoder, [`crate::Lifting`]'s checks).
    pub(crate) fn check_shape(&self, input_dim: usize, latent_dim: usize) -> Result<()> {
        let chained = self.layers.windows(2).all(|w| w[0].1 == w[1].0);
        let ends = (
            self.layers.first().map(|l| l.0),
            self.layers.last().map(|l| l.1),
        );
        if !chained || ends != (Some(input_dim), Some(latent_dim)) {
            return Err(crate::Error::Inconsistent(format!(
                "the encoder's layers {:?} must chain from n (d + 1) = {input_dim} inputs to m = {latent_dim} codes",
                self.layers
            )));
        }
        let weights: usize = self.layers.iter().map(|&(i, o)| o * i + o).sum();
        if self.theta.len() != weights {
            return Err(crate::Error::Inconsistent(format!(
                "the encoder's theta holds {} values, its layers need {weights}",
                self.theta.len()
            )));
        }
        crate::error::check_finite("the encoder's theta", &self.theta)
    }

    /// Copies `model`'s encoder weights.
    ///
    /// # Errors
    /// [`Error::Encoder`] if a weight tensor cannot be read.
    pub fn from_model(model: &Autoencoder) -> Result<Self> {
        let layers = model.config().encoder_layers();
        let mut theta = Vec::new();
        for l in 0..layers.len() {
            for suffix in ["weight", "bias"] {
                let name = format!("enc{l}.{suffix}");
                let p = model
                    .params()
                    .iter()
                    .find(|p| p.name == name)
                    .ok_or_else(|| Error::Encoder(format!("missing parameter {name}")))?;
                let v: Vec<f64> = p.var.as_tensor().flatten_all()?.to_vec1()?;
                theta.extend(v);
            }
        }
        let enc = Self {
            layers,
            activation: model.config().get().activation,
            theta,
        };
        if enc.theta.len() != enc.mlp().n_params() {
            return Err(Error::Encoder("parameter count mismatch".into()));
        }
        Ok(enc)
    }

    /// The identity map on windows of `input_dim` values (one affine layer, weight `I`, bias 0):
    /// with it a [`crate::Primitive`]'s observables are the delay window itself, a Hankel-DMD
    /// primitive with no learnt encoder (the baseline between the autoencoder and the DMP).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for `input_dim == 0`.
    pub fn identity(input_dim: usize) -> Result<Self> {
        if input_dim == 0 {
            return Err(Error::InvalidParameter {
                field: "input_dim",
                value: "0".into(),
                reason: "must be >= 1",
            });
        }
        let mut theta = vec![0.0; input_dim * input_dim + input_dim];
        for i in 0..input_dim {
            theta[i * input_dim + i] = 1.0;
        }
        Ok(Self {
            layers: vec![(input_dim, input_dim)],
            activation: Activation::Tanh,
            theta,
        })
    }

    /// The MLP shape.
    pub(crate) fn mlp(&self) -> DenseMlp {
        DenseMlp::new(self.layers.clone(), self.activation)
    }

    /// Input width `n (d + 1)`.
    #[must_use]
    pub fn input_dim(&self) -> usize {
        self.layers[0].0
    }

    /// Code width `m`.
    #[must_use]
    pub fn latent_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].1
    }

    /// Codes of windows given as rows (`N x input_dim`), returned as `N x m`.
    ///
    /// # Panics
    /// If `rows` does not have `input_dim` columns (caller bug).
    #[track_caller]
    pub(crate) fn encode_rows(&self, rows: MatRef<'_, f64>, tape: &mut Tape) -> Mat<f64> {
        self.mlp().forward(&self.theta, rows, tape);
        tape.output().to_owned()
    }

    /// Codes of one window into `out` (length `m`), reusing `tape`.
    #[track_caller]
    pub(crate) fn encode_one(
        &self,
        mlp: &DenseMlp,
        window: &[f64],
        tape: &mut Tape,
        out: &mut [f64],
    ) {
        let x = MatRef::from_row_major_slice(window, 1, window.len());
        mlp.forward(&self.theta, x, tape);
        let o = tape.output();
        for (i, v) in out.iter_mut().enumerate() {
            *v = o[(0, i)];
        }
    }
}
