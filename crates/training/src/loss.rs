//! The aDMD loss of Han & Henshaw (eqs. "singleloss" to "reconsloss"), batched over trajectories.
//!
//! For one delay-embedded trajectory with columns `x_1..x_N` (here `N = N_d`):
//! `Y = Phi(X)`, `K = Y2 pinv(Y1)` from the shifted codes (differentiated through), and
//! `z_m = K^m Phi(x_1)` for `m = 1..N-1`;
//! - `L_lin   = sum_{m=1}^{N-1} mse(z_m, Phi(x_{m+1}))`,
//! - `L_pred  = sum_{m=1}^{N-1} mse(Psi(z_m), x_{m+1})`,
//! - `L_recon = sum_{i=1}^{N}   mse(Psi(Phi(x_i)), x_i)`,
//!
//! where `mse(a, b)` is the mean over the vector's components of `(a - b)^2` (so `L_lin` divides by
//! m and the other two by n_d). The paper writes the sums up to N, but `x_{N+1}` does not exist, so
//! they stop at N-1. The run's loss is the sum over trajectories plus `beta ||W||^2` (once; squared
//! entries of every weight matrix, biases excluded):
//! `L = L_lin + alpha L_pred + L_recon + beta ||W||^2`.
//!
//! Implementation: the encoder runs once on all trajectories' states stacked as rows, the decoder
//! once on the codes and all rollouts stacked, so the MLPs see a few hundred rows per call instead of
//! 2 x (number of trajectories) small calls; only the fit and the rollout are per trajectory.

use autoencoder::Autoencoder;
use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::config::{LossConfig, TruncationConfig};
use crate::Result;

/// The loss terms (summed over trajectories) and their weighted total.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossTerms<T> {
    /// `L_lin`, summed over trajectories.
    pub lin: T,
    /// `L_pred`, summed over trajectories (not multiplied by alpha).
    pub pred: T,
    /// `L_recon`, summed over trajectories.
    pub recon: T,
    /// `||W||^2` (not multiplied by beta).
    pub weight_norm: T,
    /// `L_lin + alpha L_pred + L_recon + beta ||W||^2`.
    pub total: T,
}

impl LossTerms<Tensor> {
    /// The scalar values.
    pub fn values(&self) -> Result<LossTerms<f64>> {
        let v = |t: &Tensor| -> Result<f64> { Ok(t.to_scalar::<f64>()?) };
        Ok(LossTerms {
            lin: v(&self.lin)?,
            pred: v(&self.pred)?,
            recon: v(&self.recon)?,
            weight_norm: v(&self.weight_norm)?,
            total: v(&self.total)?,
        })
    }
}

impl LossTerms<f64> {
    /// The first non-finite term, in the order lin, pred, recon, `||W||^2`, total.
    pub fn first_non_finite(&self) -> Option<(&'static str, f64)> {
        [
            ("L_lin", self.lin),
            ("L_pred", self.pred),
            ("L_recon", self.recon),
            ("||W||^2", self.weight_norm),
            ("total", self.total),
        ]
        .into_iter()
        .find(|(_, v)| !v.is_finite())
    }
}

/// The loss of a batch of trajectories.
///
/// `x` stacks every trajectory's delay states as rows (`sum_i N_i x n_d`, trajectory by trajectory,
/// oldest state first); `lengths[i] = N_i >= 2`.
///
/// # Errors
/// Candle errors, including those of the differentiable fit (for example non-finite codes).
///
/// # Panics
/// If `lengths` does not add up to the rows of `x` or a length is below 2 (caller bug).
#[track_caller]
pub fn batch_loss(
    model: &Autoencoder,
    x: &Tensor,
    lengths: &[usize],
    weights: LossConfig,
    truncation: TruncationConfig,
) -> Result<LossTerms<Tensor>> {
    let (rows, nd) = x.dims2()?;
    assert_eq!(
        lengths.iter().sum::<usize>(),
        rows,
        "batch_loss: lengths do not add up to the rows of x"
    );
    assert!(
        lengths.iter().all(|&n| n >= 2),
        "batch_loss: a trajectory has < 2 states"
    );
    let m = model.config().latent_dim;
    let t = truncation.autodiff();
    let y = model.encode(x)?;
    let mut z_parts = Vec::with_capacity(lengths.len());
    let mut y_next = Vec::with_capacity(lengths.len());
    let mut x_next = Vec::with_capacity(lengths.len());
    let mut off = 0;
    for &n in lengths {
        let yl = y.narrow(0, off, n)?;
        let k = koopman_autodiff::koopman_fit_shifted(&yl.t()?, t)?;
        let z = koopman_autodiff::rollout(&k, &yl.get(0)?, n - 1)?;
        z_parts.push(z.t()?);
        y_next.push(yl.narrow(0, 1, n - 1)?);
        x_next.push(x.narrow(0, off + 1, n - 1)?);
        off += n;
    }
    let z = Tensor::cat(&z_parts, 0)?;
    let y_next = Tensor::cat(&y_next, 0)?;
    let x_next = Tensor::cat(&x_next, 0)?;
    let decoded = model.decode(&Tensor::cat(&[&y, &z], 0)?)?;
    let recon = decoded.narrow(0, 0, rows)?;
    let pred = decoded.narrow(0, rows, rows - lengths.len())?;
    let lin = ((z - y_next)?.sqr()?.sum_all()? / m as f64)?;
    let pred = ((pred - x_next)?.sqr()?.sum_all()? / nd as f64)?;
    let recon = ((recon - x)?.sqr()?.sum_all()? / nd as f64)?;
    let weight_norm = model.squared_weight_norm()?;
    let total = (((&lin + (&pred * weights.alpha)?)? + &recon)? + (&weight_norm * weights.beta)?)?;
    Ok(LossTerms {
        lin,
        pred,
        recon,
        weight_norm,
        total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use autoencoder::{Activation, AutoencoderConfig};

    /// A model with no hidden layer (Phi, Psi affine) and weights set by hand.
    fn linear_model(dim: usize, enc: f64, dec: f64) -> Autoencoder {
        let cfg = AutoencoderConfig {
            input_dim: dim,
            latent_dim: dim,
            hidden: vec![],
            activation: Activation::Tanh,
        }
        .check()
        .expect("valid");
        let model = Autoencoder::new(&cfg, 0).expect("model");
        let eye = |s: f64| {
            Tensor::from_vec(
                (0..dim * dim)
                    .map(|k| if k % (dim + 1) == 0 { s } else { 0.0 })
                    .collect::<Vec<f64>>(),
                (dim, dim),
                model.device(),
            )
            .expect("tensor")
        };
        model.params()[0].var.set(&eye(enc)).expect("set");
        model.params()[2].var.set(&eye(dec)).expect("set");
        model
    }

    #[test]
    fn hand_checked_scalar_case() -> Result<()> {
        // Phi(x) = x, Psi(z) = 2 z, trajectory x = 1, 2, 3 (one component, N = 3).
        // K = (1*2 + 2*3) / (1 + 4) = 1.6 (least squares); z_1 = 1.6, z_2 = 2.56.
        // L_lin = 0.4^2 + 0.44^2 = 0.3536; L_pred = (3.2 - 2)^2 + (5.12 - 3)^2 = 5.9344;
        // L_recon = 1 + 4 + 9 = 14; ||W||^2 = 1 + 4 = 5.
        let model = linear_model(1, 1.0, 2.0);
        let x = Tensor::from_vec(vec![1.0f64, 2.0, 3.0], (3, 1), model.device())?;
        let w = LossConfig {
            alpha: 100.0,
            beta: 0.5,
        };
        let l = batch_loss(&model, &x, &[3], w, TruncationConfig::RelTol(1e-10))?.values()?;
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12 * b.abs().max(1.0);
        assert!(close(l.lin, 0.3536), "{l:?}");
        assert!(close(l.pred, 5.9344), "{l:?}");
        assert!(close(l.recon, 14.0), "{l:?}");
        assert!(close(l.weight_norm, 5.0), "{l:?}");
        assert!(close(l.total, 0.3536 + 593.44 + 14.0 + 2.5), "{l:?}");
        Ok(())
    }

    #[test]
    fn per_step_mse_is_a_mean_over_components_and_trajectories_add() -> Result<()> {
        // Two identical components: every per-step MSE equals the scalar case's (the mean, not the
        // sum, over the 2 components). Y1 = [[1, 2], [1, 2]] is rank 1; the truncated pinv gives
        // K = 0.8 * ones(2, 2), so K^m y_1 = (1.6, 1.6), (2.56, 2.56) as in the scalar case.
        let model = linear_model(2, 1.0, 2.0);
        let one = vec![1.0f64, 1.0, 2.0, 2.0, 3.0, 3.0];
        let x = Tensor::from_vec(one.clone(), (3, 2), model.device())?;
        let w = LossConfig {
            alpha: 100.0,
            beta: 0.0,
        };
        let t = TruncationConfig::RelTol(1e-10);
        let l = batch_loss(&model, &x, &[3], w, t)?.values()?;
        assert!((l.lin - 0.3536).abs() < 1e-12, "{l:?}");
        assert!((l.pred - 5.9344).abs() < 1e-12, "{l:?}");
        assert!((l.recon - 14.0).abs() < 1e-12, "{l:?}");
        // Two trajectories: the terms add.
        let two: Vec<f64> = one.iter().chain(&one).copied().collect();
        let x2 = Tensor::from_vec(two, (6, 2), model.device())?;
        let l2 = batch_loss(&model, &x2, &[3, 3], w, t)?.values()?;
        assert!((l2.lin - 2.0 * l.lin).abs() < 1e-12);
        assert!((l2.pred - 2.0 * l.pred).abs() < 1e-12);
        assert!((l2.recon - 2.0 * l.recon).abs() < 1e-12);
        Ok(())
    }
}
