//! Autoencoder for aDMD: encoder Phi: R^{n_d} -> R^m and decoder Psi: R^m -> R^{n_d}, on candle.
//!
//! # Maths
//! Both networks are multilayer perceptrons. With hidden widths `w_1..w_k` and activation `f`,
//! `Phi(x) = A_{k+1} f(A_k ... f(A_1 x))`, `A_j(u) = W_j u + b_j`, and Psi mirrors the widths. The
//! output layers are affine (no activation), so the latent codes and reconstructions are unbounded.
//! The paper (Han & Henshaw, appendix "Training Details") uses n_d = 42 (two coordinates, 20 delays),
//! m = 20, two hidden layers of width 20 and ELU; that is [`AutoencoderConfig::default`].
//!
//! # Design
//! - Hyper-parameters follow the unchecked -> [`AutoencoderConfig::check`] -> [`ValidAutoencoderConfig`]
//!   pattern; errors name the field and value.
//! - Layers are `candle_nn::linear` built through a `VarBuilder` over a `VarMap`; the variables are
//!   created first with a seeded Glorot-uniform draw (ChaCha8), so initialisation is reproducible
//!   (candle's own CPU initialisers cannot be seeded).
//! - f64 throughout. Candle tensors hold samples as rows (`N x n_d`); [`Autoencoder::encode_mat`] /
//!   [`Autoencoder::decode_mat`] take faer matrices with samples as columns (the workspace convention).
//! - [`dense::DenseMlp`] is the MLP on faer matrices (samples as rows, flat parameter slice,
//!   reusable [`dense::Tape`], exact backward, vectorised ELU); the training crate's native engine
//!   calls it directly.
//! - For f64, `Mlp::forward` runs the whole network as one fused candle op (the [`dense`]
//!   numerics, the forward's tape cached for the backward); `Mlp::forward_layers` is the
//!   plain layer-by-layer candle graph, tested equal to it (1e-13). ELU alone is also a fused op
//!   ([`elu`]). Both clear the AVX upper state after faer kernels (`vzeroupper`), without which
//!   `exp` on the same thread runs about 10-35x slower.
//! - [`Autoencoder::save`] / [`Autoencoder::load`] use safetensors with the config as JSON in the
//!   metadata; [`Autoencoder::load_expecting`] refuses a file built by another config.
//!
//! # Example
//! ```
//! use autoencoder::{Autoencoder, AutoencoderConfig};
//! let config = AutoencoderConfig::default().check()?;
//! let model = Autoencoder::new(&config, 7)?;
//! let x = faer::Mat::from_fn(42, 5, |i, j| ((i + j) as f64 * 0.1).sin()); // 5 delay states
//! let z = model.encode_mat(x.as_ref())?; // 20 x 5
//! let x_hat = model.decode_mat(z.as_ref())?; // 42 x 5
//! assert_eq!((z.nrows(), x_hat.nrows(), x_hat.ncols()), (20, 42, 5));
//! # let dir = tempfile::tempdir()?;
//! # let path = dir.path().join("ae.safetensors");
//! model.save(&path)?;
//! let back = Autoencoder::load_expecting(&path, config.get())?;
//! assert_eq!(back.encode_mat(x.as_ref())?, z);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod config;
pub mod dense;
pub mod elu;
mod error;
mod fused;
mod kernels;
mod model;
pub mod store;

pub use config::{Activation, AutoencoderConfig, ValidAutoencoderConfig, MAX_WIDTH};
pub use error::{Error, Result};
pub use model::{mat_to_rows, rows_to_mat, Autoencoder, Mlp, Param, ParamKind};

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Module, Tensor};

    fn paper() -> ValidAutoencoderConfig {
        AutoencoderConfig::default()
            .check()
            .expect("default is valid")
    }

    #[test]
    fn shapes_and_names_follow_the_config() -> Result<()> {
        let m = Autoencoder::new(&paper(), 1)?;
        let names: Vec<&str> = m.params().iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "enc0.weight",
                "enc0.bias",
                "enc1.weight",
                "enc1.bias",
                "enc2.weight",
                "enc2.bias",
                "dec0.weight",
                "dec0.bias",
                "dec1.weight",
                "dec1.bias",
                "dec2.weight",
                "dec2.bias"
            ]
        );
        assert_eq!(m.params()[0].var.dims(), [20, 42]);
        assert_eq!(m.params()[10].var.dims(), [42, 20]);
        let x = Tensor::zeros((3, 42), candle_core::DType::F64, m.device())?;
        assert_eq!(m.encode(&x)?.dims(), [3, 20]);
        assert_eq!(m.decode(&m.encode(&x)?)?.dims(), [3, 42]);
        Ok(())
    }

    #[test]
    fn init_is_seeded_and_glorot_bounded() -> Result<()> {
        let a = Autoencoder::new(&paper(), 5)?;
        let b = Autoencoder::new(&paper(), 5)?;
        let c = Autoencoder::new(&paper(), 6)?;
        let w = |m: &Autoencoder| -> Vec<f64> {
            m.params()[0]
                .var
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap()
        };
        assert_eq!(w(&a), w(&b));
        assert_ne!(w(&a), w(&c));
        // Glorot bound for 42 -> 20: sqrt(6 / 62).
        let bound = (6.0f64 / 62.0).sqrt();
        assert!(w(&a).iter().all(|v| v.abs() <= bound));
        let bias: Vec<f64> = a.params()[1].var.as_tensor().to_vec1()?;
        assert!(bias.iter().all(|&v| v == 0.0));
        Ok(())
    }

    #[test]
    fn forward_matches_a_hand_computed_mlp() -> Result<()> {
        // 1 -> [1] -> 1 with tanh, weights set by hand: Phi(x) = w1 tanh(w0 x + b0) + b1.
        let cfg = AutoencoderConfig {
            input_dim: 1,
            latent_dim: 1,
            hidden: vec![1],
            activation: Activation::Tanh,
        }
        .check()?;
        let m = Autoencoder::new(&cfg, 0)?;
        let dev = m.device().clone();
        let vals = [0.5, 0.1, -2.0, 0.3];
        for (p, v) in m.params()[..4].iter().zip(vals) {
            p.var.set(&Tensor::full(v, p.var.dims(), &dev)?)?;
        }
        let z = m
            .encode(&Tensor::new(&[[0.7f64]], &dev)?)?
            .to_vec2::<f64>()?[0][0];
        let expect = -2.0 * (0.5f64 * 0.7 + 0.1).tanh() + 0.3;
        assert!((z - expect).abs() < 1e-15);
        Ok(())
    }

    #[test]
    fn fused_mlp_matches_the_layer_graph_in_value_and_gradient() -> Result<()> {
        for activation in [
            Activation::Elu { alpha: 1.0 },
            Activation::Tanh,
            Activation::Relu,
        ] {
            let cfg = AutoencoderConfig {
                input_dim: 7,
                latent_dim: 3,
                hidden: vec![5, 4],
                activation,
            }
            .check()?;
            let m = Autoencoder::new(&cfg, 21)?;
            for p in m.params().iter().filter(|p| p.kind == ParamKind::Bias) {
                let n = p.var.elem_count();
                let v: Vec<f64> = (0..n).map(|i| 0.1 * (i as f64 + 1.0).sin()).collect();
                p.var.set(&Tensor::from_vec(v, n, m.device())?)?;
            }
            let xv: Vec<f64> = (0..11 * 7).map(|i| (i as f64 * 0.61).cos()).collect();
            let x = candle_core::Var::from_tensor(&Tensor::from_vec(xv, (11, 7), m.device())?)?;
            let w = Tensor::from_vec(
                (0..11 * 7)
                    .map(|i| (i as f64 * 0.3).sin())
                    .collect::<Vec<f64>>(),
                (11, 7),
                m.device(),
            )?;
            let loss = |fused: bool| -> Result<(f64, candle_core::backprop::GradStore)> {
                let run = |mlp: &Mlp, t: &Tensor| {
                    if fused {
                        mlp.forward(t)
                    } else {
                        mlp.forward_layers(t)
                    }
                };
                let y = run(m.decoder(), &run(m.encoder(), x.as_tensor())?)?;
                let l = (y * &w)?.sum_all()?;
                Ok((l.to_scalar::<f64>()?, l.backward()?))
            };
            let (l1, g1) = loss(true)?;
            let (l2, g2) = loss(false)?;
            assert!((l1 - l2).abs() < 1e-13 * l2.abs().max(1.0), "{l1} vs {l2}");
            let mut vars: Vec<&candle_core::Var> = m.params().iter().map(|p| &p.var).collect();
            vars.push(&x);
            for v in vars {
                let a = g1.get(v.as_tensor()).expect("fused grad");
                let b = g2.get(v.as_tensor()).expect("graph grad");
                let d = (a - b)?.abs()?.max_all()?.to_scalar::<f64>()?;
                assert!(d < 1e-13, "{activation:?}: gradient differs by {d}");
            }
        }
        Ok(())
    }

    #[test]
    fn squared_weight_norm_excludes_biases() -> Result<()> {
        let m = Autoencoder::new(&paper(), 3)?;
        for p in m.params() {
            let v = if p.kind == ParamKind::Weight {
                0.5
            } else {
                9.0
            };
            p.var.set(&Tensor::full(v, p.var.dims(), m.device())?)?;
        }
        // weights: 42*20 + 20*20 + 20*20 (enc) + the same (dec) = 2 * 1640 entries of 0.25.
        let n = m.squared_weight_norm()?.to_scalar::<f64>()?;
        assert_eq!(n, 2.0 * 1640.0 * 0.25);
        Ok(())
    }

    #[test]
    fn config_validation_names_the_field() {
        let c = AutoencoderConfig {
            latent_dim: 0,
            ..Default::default()
        };
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains("latent_dim"), "{e}");
        let c = AutoencoderConfig {
            activation: Activation::Elu { alpha: f64::NAN },
            ..Default::default()
        };
        assert!(c.check().unwrap_err().to_string().contains("alpha"));
        let c = AutoencoderConfig {
            hidden: vec![20, 0],
            ..Default::default()
        };
        assert!(c.check().unwrap_err().to_string().contains("hidden"));
        let bad = r#"{"input_dim":42,"latent_dim":20,"hidden":[20],"activation":{"kind":"elu","alpha":1.0},"extra":1}"#;
        assert!(serde_json::from_str::<AutoencoderConfig>(bad).is_err());
    }

    #[test]
    fn save_load_round_trip_is_exact() -> Result<()> {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("m.safetensors");
        let m = Autoencoder::new(&paper(), 11)?;
        m.save(&path)?;
        let back = Autoencoder::load(&path)?;
        assert_eq!(back.config(), m.config());
        for (p, q) in m.params().iter().zip(back.params()) {
            let a: Vec<f64> = p.var.as_tensor().flatten_all()?.to_vec1()?;
            let b: Vec<f64> = q.var.as_tensor().flatten_all()?.to_vec1()?;
            assert_eq!(a, b, "{}", p.name);
        }
        // The atomic write leaves only the file itself (no temporary beside it).
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .expect("read_dir")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(names, ["m.safetensors"]);
        Ok(())
    }

    #[test]
    fn load_reports_config_and_shape_mismatch() -> Result<()> {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("m.safetensors");
        Autoencoder::new(&paper(), 11)?.save(&path)?;
        let other = AutoencoderConfig {
            latent_dim: 10,
            ..Default::default()
        };
        match Autoencoder::load_expecting(&path, &other) {
            Err(Error::ConfigMismatch { .. }) => {}
            r => panic!("expected ConfigMismatch, got {r:?}"),
        }
        // A file whose tensors disagree with its own metadata: write latent-10 tensors under the
        // default config.
        let small = Autoencoder::new(&other.check()?, 0)?;
        let (tensors, _) = small.to_named_tensors();
        let (_, meta) = Autoencoder::new(&paper(), 0)?.to_named_tensors();
        let bytes = store::to_safetensors_bytes(&tensors, meta, &path)?;
        store::write_atomic(&path, &bytes)?;
        match Autoencoder::load(&path) {
            Err(Error::ShapeMismatch { name, .. }) => assert_eq!(name, "enc2.weight"),
            r => panic!("expected ShapeMismatch, got {r:?}"),
        }
        // No metadata at all.
        let bytes = store::to_safetensors_bytes(&tensors, Default::default(), &path)?;
        store::write_atomic(&path, &bytes)?;
        assert!(matches!(
            Autoencoder::load(&path),
            Err(Error::MissingConfig { .. })
        ));
        Ok(())
    }

    #[test]
    fn mat_conversions_keep_columns_as_samples() -> Result<()> {
        let x = faer::Mat::from_fn(3, 4, |i, j| (10 * i + j) as f64);
        let t = mat_to_rows(x.as_ref(), &candle_core::Device::Cpu)?;
        assert_eq!(t.to_vec2::<f64>()?[2], vec![2.0, 12.0, 22.0]);
        assert_eq!(rows_to_mat(&t)?, x);
        Ok(())
    }
}
