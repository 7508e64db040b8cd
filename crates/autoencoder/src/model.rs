//! The encoder/decoder pair as candle modules, with seeded initialisation and faer conversions.

use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::{Linear, VarBuilder, VarMap};
use faer::{Mat, MatRef};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{Activation, ValidAutoencoderConfig};
use crate::{Error, Result};

/// Whether a parameter is a weight matrix (counted in `||W||^2`) or a bias vector (not counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// A layer's `out x in` weight matrix.
    Weight,
    /// A layer's bias vector.
    Bias,
}

/// One trainable tensor with its stable name (`enc0.weight`, `dec2.bias`, ...).
#[derive(Debug, Clone)]
pub struct Param {
    /// Name used in safetensors files.
    pub name: String,
    /// Weight or bias.
    pub kind: ParamKind,
    /// The candle variable (shared storage with the layers).
    pub var: Var,
}

/// A multilayer perceptron: affine layers with `activation` between them, the last one linear.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Linear>,
    activation: Activation,
}

impl Mlp {
    /// The layer-by-layer candle graph (`Linear`, activation, ...): the reference the fused op is
    /// tested against, and the path for non-f64 inputs.
    pub fn forward_layers(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h)?;
            if i < last {
                h = self.activation.apply(&h)?;
            }
        }
        Ok(h)
    }

    /// All parameters packed into one flat tensor (per layer: weight row-major, then bias); a
    /// differentiable `cat`, so gradients flow back to each layer's variables.
    fn packed_params(&self) -> candle_core::Result<Tensor> {
        let mut parts = Vec::with_capacity(2 * self.layers.len());
        for layer in &self.layers {
            parts.push(layer.weight().flatten_all()?);
            if let Some(b) = layer.bias() {
                parts.push(b.clone());
            }
        }
        Tensor::cat(&parts, 0)
    }
}

impl Module for Mlp {
    /// `x` is `N x in` (rows = samples); the result is `N x out`. For f64 the whole network is one
    /// fused op (`fused` module: forward and backward on faer); otherwise the layer-by-layer graph.
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        if x.dtype() != DType::F64 {
            return self.forward_layers(x);
        }
        let op = crate::fused::FusedMlp {
            layers: self
                .layers
                .iter()
                .map(|l| {
                    let (o, i) = l.weight().dims2().expect("2-D weight");
                    (i, o)
                })
                .collect(),
            activation: self.activation,
            cache: Default::default(),
        };
        x.contiguous()?.apply_op2(&self.packed_params()?, op)
    }
}

/// Encoder Phi: R^{n_d} -> R^m and decoder Psi: R^m -> R^{n_d}, f64 on the CPU.
///
/// Candle tensors hold samples as **rows** (`N x n_d`), as candle's `Linear` expects;
/// the `*_mat` methods take and return faer matrices with samples as **columns**, the workspace
/// convention.
///
/// Not `Clone`: the layers share storage with their `Var`s, so a clone would silently alias them.
pub struct Autoencoder {
    config: ValidAutoencoderConfig,
    varmap: VarMap,
    params: Vec<Param>,
    encoder: Mlp,
    decoder: Mlp,
    device: Device,
}

impl std::fmt::Debug for Autoencoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Autoencoder")
            .field("config", self.config.get())
            .field("params", &self.params.len())
            .finish()
    }
}

/// Glorot (Xavier) uniform bound `sqrt(6 / (fan_in + fan_out))` (Flux's default `Dense` init).
fn glorot_bound(fan_in: usize, fan_out: usize) -> f64 {
    (6.0 / (fan_in + fan_out) as f64).sqrt()
}

impl Autoencoder {
    /// A freshly initialised model: weights Glorot-uniform (Flux's default, which the paper used),
    /// biases zero, drawn from `ChaCha8Rng::seed_from_u64(seed)` in layer order
    /// (encoder first, then decoder; each weight row-major). Same seed, same weights.
    pub fn new(config: &ValidAutoencoderConfig, seed: u64) -> Result<Self> {
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = Vec::new();
        let mut init = |prefix: &str, layers: &[(usize, usize)]| -> Result<()> {
            for (i, &(fan_in, fan_out)) in layers.iter().enumerate() {
                let b = glorot_bound(fan_in, fan_out);
                let w: Vec<f64> = (0..fan_in * fan_out)
                    .map(|_| rng.random_range(-b..b))
                    .collect();
                let w = Var::from_tensor(&Tensor::from_vec(w, (fan_out, fan_in), &device)?)?;
                let bias = Var::from_tensor(&Tensor::zeros(fan_out, DType::F64, &device)?)?;
                for (suffix, kind, var) in [
                    ("weight", ParamKind::Weight, w),
                    ("bias", ParamKind::Bias, bias),
                ] {
                    let name = format!("{prefix}{i}.{suffix}");
                    varmap
                        .data()
                        .lock()
                        .expect("varmap lock poisoned")
                        .insert(name.clone(), var.clone());
                    params.push(Param { name, kind, var });
                }
            }
            Ok(())
        };
        init("enc", &config.encoder_layers())?;
        init("dec", &config.decoder_layers())?;
        let vb = VarBuilder::from_varmap(&varmap, DType::F64, &device);
        let build = |prefix: &str, layers: &[(usize, usize)]| -> Result<Mlp> {
            let layers = layers
                .iter()
                .enumerate()
                .map(|(i, &(fan_in, fan_out))| {
                    candle_nn::linear(fan_in, fan_out, vb.pp(format!("{prefix}{i}")))
                })
                .collect::<candle_core::Result<Vec<_>>>()?;
            Ok(Mlp {
                layers,
                activation: config.activation,
            })
        };
        let encoder = build("enc", &config.encoder_layers())?;
        let decoder = build("dec", &config.decoder_layers())?;
        Ok(Self {
            config: config.clone(),
            varmap,
            params,
            encoder,
            decoder,
            device,
        })
    }

    /// The configuration that built this model.
    pub fn config(&self) -> &ValidAutoencoderConfig {
        &self.config
    }

    /// The device (always the CPU in this crate).
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The candle `VarMap` holding every parameter.
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// Every parameter in a fixed order (encoder layers, then decoder layers; weight before bias).
    pub fn params(&self) -> &[Param] {
        &self.params
    }

    /// The encoder Phi as a module (`N x n_d -> N x m`).
    pub fn encoder(&self) -> &Mlp {
        &self.encoder
    }

    /// The decoder Psi as a module (`N x m -> N x n_d`).
    pub fn decoder(&self) -> &Mlp {
        &self.decoder
    }

    /// Phi on rows: `x` is `N x n_d`, the result `N x m`.
    pub fn encode(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.encoder.forward(x)
    }

    /// Psi on rows: `z` is `N x m`, the result `N x n_d`.
    pub fn decode(&self, z: &Tensor) -> candle_core::Result<Tensor> {
        self.decoder.forward(z)
    }

    /// `||W||^2`: the sum of the squares of every **weight matrix** entry, encoder and decoder.
    /// Biases are not included (the usual L2 regularisation; the paper does not say).
    pub fn squared_weight_norm(&self) -> candle_core::Result<Tensor> {
        let mut total: Option<Tensor> = None;
        for p in self.params.iter().filter(|p| p.kind == ParamKind::Weight) {
            let s = p.var.as_tensor().sqr()?.sum_all()?;
            total = Some(match total {
                None => s,
                Some(t) => (t + s)?,
            });
        }
        match total {
            Some(t) => Ok(t),
            None => Tensor::new(0f64, &self.device),
        }
    }

    /// Phi on columns: `x` is `n_d x N` (samples as columns), the result `m x N`.
    ///
    /// # Panics
    /// If `x.nrows() != input_dim` (caller shape misuse).
    #[track_caller]
    pub fn encode_mat(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        assert_eq!(
            x.nrows(),
            self.config.input_dim,
            "encode_mat: x has {} rows, the encoder takes {}",
            x.nrows(),
            self.config.input_dim
        );
        let t = mat_to_rows(x, &self.device)?;
        rows_to_mat(&self.encode(&t)?)
    }

    /// Psi on columns: `z` is `m x N`, the result `n_d x N`.
    ///
    /// # Panics
    /// If `z.nrows() != latent_dim` (caller shape misuse).
    #[track_caller]
    pub fn decode_mat(&self, z: MatRef<'_, f64>) -> Result<Mat<f64>> {
        assert_eq!(
            z.nrows(),
            self.config.latent_dim,
            "decode_mat: z has {} rows, the decoder takes {}",
            z.nrows(),
            self.config.latent_dim
        );
        let t = mat_to_rows(z, &self.device)?;
        rows_to_mat(&self.decode(&t)?)
    }

    /// Replaces every parameter value; `values` must hold exactly this architecture's names and shapes.
    ///
    /// `origin` names the source in error messages (a file path).
    pub fn set_params(
        &self,
        values: &std::collections::HashMap<String, Tensor>,
        origin: &std::path::Path,
    ) -> Result<()> {
        for name in values.keys() {
            if !self.params.iter().any(|p| &p.name == name) {
                return Err(Error::UnexpectedTensor {
                    path: origin.to_path_buf(),
                    name: name.clone(),
                });
            }
        }
        for p in &self.params {
            let t = values.get(&p.name).ok_or_else(|| Error::MissingTensor {
                path: origin.to_path_buf(),
                name: p.name.clone(),
            })?;
            if t.dims() != p.var.dims() {
                return Err(Error::ShapeMismatch {
                    path: origin.to_path_buf(),
                    name: p.name.clone(),
                    expected: p.var.dims().to_vec(),
                    found: t.dims().to_vec(),
                });
            }
            if t.dtype() != DType::F64 {
                return Err(Error::WrongDtype {
                    path: origin.to_path_buf(),
                    name: p.name.clone(),
                    found: format!("{:?}", t.dtype()),
                });
            }
            p.var.set(t)?;
        }
        Ok(())
    }
}

/// faer `r x N` (samples as columns) -> candle `N x r` (samples as rows), f64.
pub fn mat_to_rows(x: MatRef<'_, f64>, device: &Device) -> Result<Tensor> {
    let (r, n) = (x.nrows(), x.ncols());
    let mut v = Vec::with_capacity(r * n);
    for j in 0..n {
        for i in 0..r {
            let e = x[(i, j)];
            if !e.is_finite() {
                return Err(Error::NonFinite {
                    what: "input matrix",
                });
            }
            v.push(e);
        }
    }
    Ok(Tensor::from_vec(v, (n, r), device)?)
}

/// candle `N x r` (samples as rows), f64 -> faer `r x N` (samples as columns).
pub fn rows_to_mat(t: &Tensor) -> Result<Mat<f64>> {
    let (n, r) = t.dims2()?;
    let v: Vec<f64> = t.flatten_all()?.to_vec1()?;
    Ok(Mat::from_fn(r, n, |i, j| v[j * r + i]))
}
