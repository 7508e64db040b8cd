//! Adam (Kingma & Ba 2015) over the model's variables, with its state in the open so checkpoints
//! can store it and resume exactly.
//!
//! Per parameter entry, at step t (1-based):
//! `m = b1 m + (1 - b1) g`, `v = b2 v + (1 - b2) g^2`,
//! `theta -= lr (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)`
//! (the bias-corrected form of PyTorch's `Adam` and candle's `AdamW` with zero weight decay; candle
//! keeps its moments private, hence this implementation).

use autoencoder::Param;
use candle_core::backprop::GradStore;
use candle_core::Tensor;

use crate::config::AdamConfig;
use crate::{Error, Result};

/// Adam's state: step count and both moments, one `Vec` per parameter in the model's order.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    config: AdamConfig,
    /// Steps taken so far.
    pub step: u64,
    /// First moments.
    pub m: Vec<Vec<f64>>,
    /// Second moments.
    pub v: Vec<Vec<f64>>,
}

impl Adam {
    /// Zero moments for `params`.
    pub fn new(config: AdamConfig, params: &[Param]) -> Self {
        let zeros: Vec<Vec<f64>> = params
            .iter()
            .map(|p| vec![0.0; p.var.elem_count()])
            .collect();
        Self {
            config,
            step: 0,
            m: zeros.clone(),
            v: zeros,
        }
    }

    /// The hyper-parameters.
    pub fn config(&self) -> AdamConfig {
        self.config
    }

    /// Reads every gradient, checks it is finite, and updates the parameters in place.
    ///
    /// A parameter without a gradient (not reached by the loss) gets a zero gradient.
    ///
    /// # Errors
    /// [`Error::NonFiniteGradient`] (`epoch` is only used for the message) before anything is
    /// changed, so a failed step leaves parameters and moments untouched.
    pub fn step(&mut self, params: &[Param], grads: &GradStore, epoch: usize) -> Result<()> {
        self.step_with_lr(params, grads, epoch, self.config.lr)
    }

    /// [`Adam::step`] with the learning rate `lr` in place of the configured one (schedules).
    ///
    /// # Errors
    /// As [`Adam::step`].
    pub fn step_with_lr(
        &mut self,
        params: &[Param],
        grads: &GradStore,
        epoch: usize,
        lr: f64,
    ) -> Result<()> {
        let mut gs = Vec::with_capacity(params.len());
        for p in params {
            let g: Vec<f64> = match grads.get(p.var.as_tensor()) {
                Some(g) => g.flatten_all()?.to_vec1()?,
                None => vec![0.0; p.var.elem_count()],
            };
            if g.iter().any(|x| !x.is_finite()) {
                return Err(Error::NonFiniteGradient {
                    epoch,
                    param: p.name.clone(),
                });
            }
            gs.push(g);
        }
        self.step += 1;
        let AdamConfig {
            beta1, beta2, eps, ..
        } = self.config;
        let t = i32::try_from(self.step).unwrap_or(i32::MAX);
        let c1 = 1.0 - beta1.powi(t);
        let c2 = 1.0 - beta2.powi(t);
        for (i, (p, g)) in params.iter().zip(gs).enumerate() {
            let mut theta: Vec<f64> = p.var.as_tensor().flatten_all()?.to_vec1()?;
            let (m, v) = (&mut self.m[i], &mut self.v[i]);
            update(&mut theta, &g, m, v, [beta1, beta2, eps, lr, c1, c2]);
            p.var
                .set(&Tensor::from_vec(theta, p.var.shape(), p.var.device())?)?;
        }
        Ok(())
    }
}

impl Adam {
    /// The same update as [`Adam::step_with_lr`] on flat slices: `theta` and `grad` hold every
    /// parameter in the model's order, `ranges[i]` is parameter i's range (the native engine's
    /// layout). The caller checks that `grad` is finite. Bit-identical to `step_with_lr` for the
    /// same gradient.
    ///
    /// # Panics
    /// If `ranges` does not match the moments' sizes (caller bug).
    #[track_caller]
    pub fn step_flat(
        &mut self,
        theta: &mut [f64],
        grad: &[f64],
        ranges: &[std::ops::Range<usize>],
        lr: f64,
    ) {
        assert_eq!(
            ranges.len(),
            self.m.len(),
            "Adam::step_flat: parameter count"
        );
        self.step += 1;
        let AdamConfig {
            beta1, beta2, eps, ..
        } = self.config;
        let t = i32::try_from(self.step).unwrap_or(i32::MAX);
        let c1 = 1.0 - beta1.powi(t);
        let c2 = 1.0 - beta2.powi(t);
        for (i, r) in ranges.iter().enumerate() {
            let (m, v) = (&mut self.m[i], &mut self.v[i]);
            assert_eq!(m.len(), r.len(), "Adam::step_flat: parameter {i} size");
            let (th, g) = (&mut theta[r.clone()], &grad[r.clone()]);
            update(th, g, m, v, [beta1, beta2, eps, lr, c1, c2]);
        }
    }
}

cpu_dispatch::multiversion! {
    /// One Adam update of a parameter's entries ([`update_kernel`]), on the vector unit
    /// [`cpu_dispatch::Isa::active`] picks (elementwise IEEE operations without contraction, so
    /// every variant gives the same bits).
    fn update(theta: &mut [f64], g: &[f64], m: &mut [f64], v: &mut [f64], k: [f64; 6]) => update_kernel
}

/// `m = b1 m + (1 - b1) g`, `v = b2 v + (1 - b2) g^2`,
/// `theta -= lr (m / c1) / (sqrt(v / c2) + eps)` entrywise, `k = [b1, b2, eps, lr, c1, c2]`.
#[inline(always)]
fn update_kernel(theta: &mut [f64], g: &[f64], m: &mut [f64], v: &mut [f64], k: [f64; 6]) {
    let [beta1, beta2, eps, lr, c1, c2] = k;
    let n = theta.len();
    assert!(
        g.len() == n && m.len() == n && v.len() == n,
        "Adam: parameter {n} entries, gradient {}, moments {} / {}",
        g.len(),
        m.len(),
        v.len()
    );
    for (((th, &g), m), v) in theta.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = beta1 * *m + (1.0 - beta1) * g;
        *v = beta2 * *v + (1.0 - beta2) * g * g;
        *th -= lr * (*m / c1) / ((*v / c2).sqrt() + eps);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use autoencoder::{Activation, Autoencoder, AutoencoderConfig};
    use candle_core::Var;
    use candle_nn::Optimizer;

    #[test]
    fn matches_candle_adamw_without_weight_decay() -> Result<()> {
        // Reference: candle_nn::AdamW with weight_decay = 0 is bias-corrected Adam.
        let cfg = AutoencoderConfig {
            input_dim: 3,
            latent_dim: 2,
            hidden: vec![4],
            activation: Activation::Tanh,
        }
        .check()?;
        let ours = Autoencoder::new(&cfg, 9)?;
        let theirs = Autoencoder::new(&cfg, 9)?;
        let x = Tensor::from_vec(
            (0..15)
                .map(|i| (i as f64 * 0.37).sin())
                .collect::<Vec<f64>>(),
            (5, 3),
            ours.device(),
        )?;
        let config = AdamConfig::default();
        let mut adam = Adam::new(config, ours.params());
        let vars: Vec<Var> = theirs.params().iter().map(|p| p.var.clone()).collect();
        let mut reference = candle_nn::AdamW::new(
            vars,
            candle_nn::ParamsAdamW {
                lr: config.lr,
                beta1: config.beta1,
                beta2: config.beta2,
                eps: config.eps,
                weight_decay: 0.0,
            },
        )?;
        for epoch in 1..=5 {
            let l1 = ours.decode(&ours.encode(&x)?)?.sqr()?.sum_all()?;
            adam.step(ours.params(), &l1.backward()?, epoch)?;
            let l2 = theirs.decode(&theirs.encode(&x)?)?.sqr()?.sum_all()?;
            reference.backward_step(&l2)?;
        }
        for (a, b) in ours.params().iter().zip(theirs.params()) {
            let d = (a.var.as_tensor() - b.var.as_tensor())?
                .abs()?
                .max_all()?
                .to_scalar::<f64>()?;
            assert!(d < 1e-15, "{}: {d}", a.name);
        }
        Ok(())
    }

    #[test]
    fn update_gives_the_same_bits_on_every_vector_path() {
        // Oracle: the update written out for one entry, in scalar code.
        let k = [0.9, 0.999, 1e-8, 1e-3, 0.19, 0.002];
        for n in [0, 1, 3, 4, 5, 17, 1722] {
            let g: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin() * 1e-2).collect();
            let m0: Vec<f64> = (0..n).map(|i| (i as f64 * 0.11).cos() * 1e-3).collect();
            let v0: Vec<f64> = (0..n)
                .map(|i| (i as f64 * 0.23).sin().powi(2) * 1e-5)
                .collect();
            let th0: Vec<f64> = (0..n).map(|i| (i as f64 * 0.05).cos()).collect();
            let mut want = (th0.clone(), m0.clone(), v0.clone());
            for j in 0..n {
                let [b1, b2, eps, lr, c1, c2] = k;
                want.1[j] = b1 * m0[j] + (1.0 - b1) * g[j];
                want.2[j] = b2 * v0[j] + (1.0 - b2) * g[j] * g[j];
                want.0[j] = th0[j] - lr * (want.1[j] / c1) / ((want.2[j] / c2).sqrt() + eps);
            }
            for isa in cpu_dispatch::Isa::supported() {
                let (mut th, mut m, mut v) = (th0.clone(), m0.clone(), v0.clone());
                cpu_dispatch::with_isa(isa, || update(&mut th, &g, &mut m, &mut v, k));
                let bits = |a: &[f64]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&th), bits(&want.0), "{isa:?} theta, n {n}");
                assert_eq!(bits(&m), bits(&want.1), "{isa:?} m, n {n}");
                assert_eq!(bits(&v), bits(&want.2), "{isa:?} v, n {n}");
            }
        }
    }
}
