//! A cost model of one training epoch of the native engine ([`crate::NativeEngine`] inside
//! [`crate::Trainer::step`]): floating-point operations and bytes moved, as a function of the
//! shapes only. Pure arithmetic, no timing; `docs/performance.md` sets it beside the measured
//! epoch times.
//!
//! # What is counted
//! Every kernel the engine runs, with the count of the code as written (not of an ideal
//! algorithm): `L` trajectories of `N_i = T_i - d` delay states (`s_i = N_i - 1` snapshot pairs),
//! input width `n_d = n (d + 1)`, latent `m`, hidden widths `h_1..h_k`, `N = sum N_i` stacked
//! states, `R = sum (2 N_i - 1)` decoder rows (`[Y; Z]`), `P` parameters.
//! - **MLP** ([`mlp_forward`], [`mlp_backward`]; `autoencoder::dense`): per layer `i -> o` on `r`
//!   rows, forward `2 r i o` (product) plus the activation on hidden layers
//!   ([`ELU_FORWARD_FLOP`] per element: the vectorised `exp` polynomial); backward `2 r i o` for
//!   `dW`, `r o` for `db`, and `2 r i o` for `D W` on every layer but the first (there only when
//!   the input gradient is wanted: the decoder's, not the encoder's) with [`ELU_BACKWARD_FLOP`]
//!   per element. The encoder runs on `N` rows, the decoder on `R`.
//! - **Fit** ([`fit_forward`], [`fit_backward`]; koopman-autodiff's `fit` and `qr`, on
//!   koopman-linalg's factorisation kernels) per trajectory, `Y1` of `m x s`: the Gram matrix
//!   `W = Y1 Y1^T` (`2 m^2 s`, always formed by the `Auto` solver), the Cholesky inverse and its
//!   certification (`~6.7 m^3`); the Cholesky tier then `C = Y2 Y1^T` (`2 m^2 s`) and
//!   `K = C Q` (`2 m^3`); the QR tier instead (no `C`) the Householder QR of the `s x m` block `Y1^T` with its reflectors applied
//!   to `Y2^T` too ([`householder`]: `s x 2m`, `m` reflectors, `2 m^2 (3 s - 4 m / 3)` to leading
//!   order), `V^T [V | C]` (`4 m^2 (s - m)`), `R^{-1}`, `K`, the compact-WY factor and
//!   `T [..]` (`~8.7 m^3`): `12 m^2 s + 8.7 m^3` in all. Backward: `8` (Cholesky) or `12` (QR)
//!   `m^3` of coefficient products and three `m x m x s` products (`6 m^2 s`). `GramEigen` and
//!   `Svd` (truncated ranks only) use textbook counts (Golub & Van Loan: symmetric
//!   eigen-decomposition with vectors `9 m^3`, thin SVD with vectors `4 m^2 s + 22 m^3`) and are
//!   rough.
//! - **Rollout** ([`rollout_forward`], [`rollout_backward`]; `koopman_autodiff::rollout`):
//!   `z_j = K z_{j-1}`, `s` matrix-vector products (`2 m^2 s`); backward the adjoint recurrence
//!   (`2 m^2 s + m s`) and `dK = A Z_prev^T` (`2 m^2 s`).
//! - **Residuals**: `4` flop per element of the decoder output (`R x n_d`) and of `Z - Y_next`
//!   (`s m` per trajectory), `3` per element of the `L_lin` backward.
//! - **Optimizer** ([`adam`]): [`ADAM_FLOP_PER_PARAM`] per parameter, plus `||W||^2` and its
//!   gradient (`2 + 2` per weight entry) and the sum of the two groups' gradients (`P`).
//! - **Noise**: `2` flop per element of the `N x n_d` states (`x + sigma z`) and one normal draw
//!   ([`EpochCost::normal_draws`], ChaCha8 + Box-Muller, not counted as flop); off: a copy.
//! - **Copies**: the states into the groups, `Y` and `Z` into the decoder input, `dL/dY`, and
//!   `theta` to and from the candle model (0 flop).
//!
//! Division and square root count 1 flop each; comparisons and copies count none.
//!
//! # Bytes
//! `bytes` is the kernel-level traffic: each kernel reads its operands and writes its result
//! once (8 bytes per f64; a product `C (+)= A B` moves `A`, `B` and `C`, `C` twice when it
//! accumulates), summed over kernels. It ignores reuse between kernels and blocking inside them,
//! so it is the traffic between the kernels and the cache hierarchy, not DRAM traffic:
//! [`EpochCost::working_set_bytes`] (every buffer the engine and trainer keep) says which cache
//! level holds the data (at the paper's sizes, 7 x 80 states, about 4.7 MB: L3, not L2).

use std::ops::{Add, AddAssign};

use koopman_autodiff::FitMethod;

use crate::RunConfig;

/// Flop of one ELU forward element: the branch-free `exp` (`autoencoder::dense::exp_nonpos`:
/// reduction 7, degree-13 Horner 26, scaling 1) and `alpha (e - 1)` (2).
pub const ELU_FORWARD_FLOP: u64 = 36;
/// Flop of one ELU backward element (`da (a + alpha)`; counted for every element).
pub const ELU_BACKWARD_FLOP: u64 = 2;
/// Flop of one Adam update per parameter (`adam::Adam::step_flat`: first moment 3, second
/// moment 4, bias-corrected step 7 with one square root and two divisions).
pub const ADAM_FLOP_PER_PARAM: u64 = 14;

const F64: u64 = 8;

/// Floating-point operations and bytes moved (see the module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cost {
    /// Floating-point operations (a fused multiply-add counts 2).
    pub flop: u64,
    /// Bytes read and written by the kernels (kernel-level traffic).
    pub bytes: u64,
}

impl Cost {
    /// Flop per byte.
    pub fn intensity(&self) -> f64 {
        self.flop as f64 / self.bytes.max(1) as f64
    }
}

impl Add for Cost {
    type Output = Cost;
    fn add(self, o: Cost) -> Cost {
        Cost {
            flop: self.flop + o.flop,
            bytes: self.bytes + o.bytes,
        }
    }
}

impl AddAssign for Cost {
    fn add_assign(&mut self, o: Cost) {
        *self = *self + o;
    }
}

impl std::ops::Mul<u64> for Cost {
    type Output = Cost;
    fn mul(self, k: u64) -> Cost {
        Cost {
            flop: self.flop * k,
            bytes: self.bytes * k,
        }
    }
}

impl std::iter::Sum for Cost {
    fn sum<I: Iterator<Item = Cost>>(iter: I) -> Cost {
        iter.fold(Cost::default(), Add::add)
    }
}

/// `C (+)= A B` with `A` `r x k`, `B` `k x c`.
fn mm(r: usize, k: usize, c: usize, accumulate: bool) -> Cost {
    let (r, k, c) = (r as u64, k as u64, c as u64);
    Cost {
        flop: 2 * r * k * c,
        bytes: F64 * (r * k + k * c + r * c * (1 + u64::from(accumulate))),
    }
}

/// An elementwise pass over `n` elements touching `arrays` arrays.
fn elem(n: usize, flop_per: u64, arrays: u64) -> Cost {
    Cost {
        flop: n as u64 * flop_per,
        bytes: F64 * n as u64 * arrays,
    }
}

/// Dense `m x m` work of `flop` operations on `mats` matrices of `m x m`.
fn small(m: usize, flop: f64, mats: u64) -> Cost {
    Cost {
        flop: flop.round() as u64,
        bytes: F64 * mats * (m * m) as u64,
    }
}

/// Shapes of one epoch: what the cost depends on.
#[derive(Debug, Clone, PartialEq)]
pub struct EpochShape {
    /// Delay states per trajectory, `N_i = T_i - d` (each >= 2).
    pub lengths: Vec<usize>,
    /// The factorisation each trajectory's fit took (same length as `lengths`;
    /// [`crate::NativeEngine::fits`] reports it after a forward).
    pub methods: Vec<FitMethod>,
    /// `n_d = n (d + 1)`.
    pub input_dim: usize,
    /// `m`.
    pub latent_dim: usize,
    /// Encoder hidden widths, input side first (the decoder mirrors them).
    pub hidden: Vec<usize>,
    /// Noise augmentation on (`sigma > 0`).
    pub noise: bool,
}

impl EpochShape {
    /// `trajectories` trajectories of `states` delay states each, every fit by `method`, the
    /// architecture and noise of `config`.
    pub fn uniform(
        config: &RunConfig,
        trajectories: usize,
        states: usize,
        method: FitMethod,
    ) -> Self {
        Self::from_config(config, &vec![states; trajectories], method)
    }

    /// Trajectories of `lengths` delay states, every fit by `method`, the architecture and noise
    /// of `config`.
    pub fn from_config(config: &RunConfig, lengths: &[usize], method: FitMethod) -> Self {
        Self {
            lengths: lengths.to_vec(),
            methods: vec![method; lengths.len()],
            input_dim: config.model.input_dim,
            latent_dim: config.model.latent_dim,
            hidden: config.model.hidden.clone(),
            noise: config.noise.sigma > 0.0,
        }
    }

    /// `(in, out)` of the encoder's layers.
    pub fn encoder_layers(&self) -> Vec<(usize, usize)> {
        let mut dims = vec![self.input_dim];
        dims.extend(&self.hidden);
        dims.push(self.latent_dim);
        dims.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// `(in, out)` of the decoder's layers.
    pub fn decoder_layers(&self) -> Vec<(usize, usize)> {
        let mut dims = vec![self.latent_dim];
        dims.extend(self.hidden.iter().rev());
        dims.push(self.input_dim);
        dims.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// Number of parameters `P` (weights and biases of both networks).
    pub fn n_params(&self) -> usize {
        let count = |l: Vec<(usize, usize)>| l.iter().map(|&(i, o)| i * o + o).sum::<usize>();
        count(self.encoder_layers()) + count(self.decoder_layers())
    }

    /// Number of weight entries (counted in `||W||^2`).
    pub fn n_weights(&self) -> usize {
        let count = |l: Vec<(usize, usize)>| l.iter().map(|&(i, o)| i * o).sum::<usize>();
        count(self.encoder_layers()) + count(self.decoder_layers())
    }
}

/// The cost of one epoch by part ([`epoch_cost`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EpochCost {
    /// Noise augmentation (or the copy of the clean states).
    pub noise: Cost,
    /// Copies between the trainer's and the engine's buffers.
    pub copies: Cost,
    /// Encoder forward on the `N` states.
    pub encoder_forward: Cost,
    /// Encoder backward (no input gradient).
    pub encoder_backward: Cost,
    /// Decoder forward on `[Y; Z]`.
    pub decoder_forward: Cost,
    /// Decoder backward with its input gradient.
    pub decoder_backward: Cost,
    /// The loss residuals and the `L_lin` backward.
    pub residuals: Cost,
    /// Per-trajectory fits `K = Y2 pinv(Y1)`.
    pub fit_forward: Cost,
    /// Their backward.
    pub fit_backward: Cost,
    /// Per-trajectory rollouts `K^j y_1`.
    pub rollout_forward: Cost,
    /// Their backward.
    pub rollout_backward: Cost,
    /// Adam, `||W||^2` and its gradient, the groups' gradient sum.
    pub optimizer: Cost,
    /// Normal draws of the noise (not counted as flop).
    pub normal_draws: u64,
    /// Bytes of every buffer the engine and the trainer keep across the epoch.
    pub working_set_bytes: u64,
}

impl EpochCost {
    /// `(name, cost)` of every part, in the order of the epoch.
    pub fn parts(&self) -> [(&'static str, Cost); 12] {
        [
            ("noise", self.noise),
            ("copies", self.copies),
            ("encoder forward", self.encoder_forward),
            ("fit forward", self.fit_forward),
            ("rollout forward", self.rollout_forward),
            ("decoder forward", self.decoder_forward),
            ("residuals", self.residuals),
            ("decoder backward", self.decoder_backward),
            ("rollout backward", self.rollout_backward),
            ("fit backward", self.fit_backward),
            ("encoder backward", self.encoder_backward),
            ("optimizer", self.optimizer),
        ]
    }

    /// The sum of the parts.
    pub fn total(&self) -> Cost {
        self.parts().iter().map(|&(_, c)| c).sum()
    }
}

/// MLP forward of `layers` (`(in, out)` each, hidden layers ELU) on `rows` rows.
pub fn mlp_forward(layers: &[(usize, usize)], rows: usize) -> Cost {
    let last = layers.len().saturating_sub(1);
    layers
        .iter()
        .enumerate()
        .map(|(l, &(i, o))| {
            let bias = elem(rows * o, 0, 1);
            let act = if l < last {
                elem(rows * o, ELU_FORWARD_FLOP, 2)
            } else {
                Cost::default()
            };
            bias + mm(rows, i, o, true) + act
        })
        .sum()
}

/// MLP backward of `layers` on `rows` rows: `dW`, `db` and `D W` with the activation's
/// derivative for every layer, the first layer's `D W` only if `input_gradient`.
pub fn mlp_backward(layers: &[(usize, usize)], rows: usize, input_gradient: bool) -> Cost {
    layers
        .iter()
        .enumerate()
        .map(|(l, &(i, o))| {
            let grads = mm(i, rows, o, false) + elem(rows * o, 1, 1);
            let down = if l > 0 {
                mm(rows, o, i, false) + elem(rows * i, ELU_BACKWARD_FLOP, 4)
            } else if input_gradient {
                mm(rows, o, i, false)
            } else {
                Cost::default()
            };
            grads + down
        })
        .sum()
}

/// Householder QR (the QR tier's unblocked kernel, LAPACK `dgeqr2` order) of the first `reduced`
/// columns of a `rows x cols` column-major block, every reflector applied to all later columns:
/// reflector `k` on `len = rows - k` entries costs `3 (len - 1) + 5` and each of the
/// `cols - k - 1` trailing columns `4 (len - 1) + 3` (a dot product and an axpy).
pub fn householder(rows: usize, reduced: usize, cols: usize) -> Cost {
    let mut c = Cost::default();
    for k in 0..reduced.min(rows) {
        let len = (rows - k) as u64;
        let trailing = (cols - k - 1) as u64;
        c.flop += 3 * (len - 1) + 5 + trailing * (4 * (len - 1) + 3);
        // The reflector read twice and written once; each trailing column read twice, written
        // once (the pair loop reads the reflector once per pair for the dot, once for the axpy).
        c.bytes += F64 * len * (3 + trailing.div_ceil(2) * 2 + trailing * 3);
    }
    c
}

/// Forward of one trajectory's fit `K = Y2 pinv(Y1)`, `Y1` of `m x s`, by `method` (see the
/// module docs; the `Auto` solver's order: `W`, Cholesky attempt, then the tier; `C` only for
/// the tiers that use it).
pub fn fit_forward(m: usize, s: usize, method: FitMethod) -> Cost {
    let mf = m as f64;
    let m3 = mf * mf * mf;
    let w = mm(m, s, m, false);
    let gram = w + mm(m, s, m, false);
    // Cholesky (m^3/3), L^{-1} (m^3/3), Q = L^{-T} L^{-1} (2 m^3), certification W W and Q Q
    // (4 m^3) and their norms.
    let chol_attempt = small(m, m3 * (2.0 / 3.0 + 6.0) + 4.0 * mf * mf, 6);
    match method {
        FitMethod::Cholesky => gram + chol_attempt + mm(m, m, m, false),
        FitMethod::Qr => {
            let copy_in = elem(2 * m * s, 0, 2);
            let qr = householder(s, m, 2 * m);
            // R^{-1} (m^3/3), K (2 m^3), V_top^T V_top (2 m^3), compact WY (m^3/3),
            // [P | TS] = T [..] (4 m^3).
            let tail =
                small(m, m3 * (2.0 / 3.0 + 8.0), 8) + mm(m, s.saturating_sub(m), 2 * m, false);
            w + chol_attempt + copy_in + qr + tail
        }
        FitMethod::GramEigen => {
            // Symmetric eigen-decomposition with vectors (9 m^3), then C U, K, U^T C U.
            gram + chol_attempt + small(m, 9.0 * m3 + 6.0 * m3, 6)
        }
        FitMethod::Svd => {
            // Thin SVD with vectors (4 m^2 s + 22 m^3), Y2 V, K, U^T C U.
            let svd = Cost {
                flop: (4.0 * mf * mf * s as f64 + 22.0 * m3).round() as u64,
                bytes: F64 * (3 * m * s + 2 * m * m) as u64,
            };
            gram + chol_attempt + svd + mm(m, s, m, false) + small(m, 4.0 * m3, 4)
        }
    }
}

/// Backward of one trajectory's fit: the `m x m` coefficients of the gradient terms, then their
/// products with `Y1`, `Y2` or the factor (`m x s` each, accumulated into `dL/dY`).
pub fn fit_backward(m: usize, s: usize, method: FitMethod) -> Cost {
    let m3 = (m * m * m) as f64;
    match method {
        // G Q, Q G^T, T K, K^T G Q; then T Y2, S Y1, GQ Y1.
        FitMethod::Cholesky => small(m, 8.0 * m3, 8) + mm(m, m, s, true) * 3,
        // D1, Gw^T, X, [X; D1] K (2m x m x m), Gw^T TS^T; then coef1 [V | C]^T (m x 2m x s),
        // coef2 V^T (m x m x s).
        FitMethod::Qr => {
            small(m, 12.0 * m3, 12)
                + mm(m, 2 * m, s, true)
                + mm(m, m, s, true)
                + elem(2 * m * m, 1, 2)
        }
        // Gamma, M, T, U X, S; then three m x m x s products.
        FitMethod::GramEigen => small(m, 16.0 * m3, 12) + mm(m, m, s, true) * 3,
        FitMethod::Svd => small(m, 18.0 * m3, 14) + mm(m, m, s, true) * 4,
    }
}

/// Forward of one rollout: `s` products `z_j = K z_{j-1}` (`K` copied once, the result copied
/// out of the kernel's buffer).
pub fn rollout_forward(m: usize, s: usize) -> Cost {
    let (m64, s64) = (m as u64, s as u64);
    Cost {
        flop: 2 * m64 * m64 * s64,
        bytes: F64 * (3 * m64 * m64 + 3 * m64 * s64),
    }
}

/// Backward of one rollout: the adjoint recurrence (`s` products with `K^T` and `s` additions)
/// and `dK = A Z_prev^T`.
pub fn rollout_backward(m: usize, s: usize) -> Cost {
    let (m64, s64) = (m as u64, s as u64);
    let adjoint = Cost {
        flop: 2 * m64 * m64 * s64 + m64 * s64,
        bytes: F64 * (3 * m64 * m64 + 5 * m64 * s64),
    };
    adjoint + mm(m, s, m, false) + elem(m * m, 1, 3)
}

/// Adam on `params` parameters ([`ADAM_FLOP_PER_PARAM`]; reads and writes `theta`, both moments,
/// reads the gradient).
pub fn adam(params: usize) -> Cost {
    elem(params, ADAM_FLOP_PER_PARAM, 7)
}

/// The cost of one epoch of the native engine for `shape` (see the module docs).
///
/// # Panics
/// If a length is below 2 or `methods` and `lengths` differ in length (caller bug).
#[track_caller]
pub fn epoch_cost(shape: &EpochShape) -> EpochCost {
    assert!(
        shape.lengths.iter().all(|&n| n >= 2) && shape.methods.len() == shape.lengths.len(),
        "epoch_cost: every trajectory needs >= 2 states and one fit method"
    );
    let (nd, m) = (shape.input_dim, shape.latent_dim);
    let n: usize = shape.lengths.iter().sum();
    let nz = n - shape.lengths.len();
    let rdec = n + nz;
    let p = shape.n_params();
    let (enc, dec) = (shape.encoder_layers(), shape.decoder_layers());
    let groups = if shape.lengths.len() > 1 { 2 } else { 1 };
    let mut c = EpochCost {
        noise: if shape.noise {
            elem(n * nd, 2, 2)
        } else {
            elem(n * nd, 0, 2)
        },
        normal_draws: if shape.noise { (n * nd) as u64 } else { 0 },
        // x into the groups; Y, Z into [Y; Z]; dL/dY out of dL/d[Y; Z]; theta read from and
        // written to the model, the gradient copied out of group 0.
        copies: elem(n * nd, 0, 2) + elem(rdec * m, 0, 2) + elem(n * m, 0, 2) + elem(p, 0, 6),
        encoder_forward: mlp_forward(&enc, n),
        encoder_backward: mlp_backward(&enc, n, false),
        decoder_forward: mlp_forward(&dec, rdec),
        decoder_backward: mlp_backward(&dec, rdec, true),
        residuals: elem(rdec * nd, 4, 3) + elem(nz * m, 4, 3) + elem(nz * m, 3, 4),
        optimizer: adam(p)
            + elem(shape.n_weights(), 4, 2)
            + elem(p * (groups - 1), 1, 3)
            + elem(p, 0, 1),
        ..EpochCost::default()
    };
    for (&len, &method) in shape.lengths.iter().zip(&shape.methods) {
        let s = len - 1;
        c.fit_forward += fit_forward(m, s, method);
        c.fit_backward += fit_backward(m, s, method);
        c.rollout_forward += rollout_forward(m, s);
        c.rollout_backward += rollout_backward(m, s);
    }
    c.working_set_bytes = working_set(shape, &enc, &dec, n, rdec, p);
    c
}

/// Bytes of the buffers kept across an epoch: the trainer's two state buffers and the engine's
/// copy, the tapes, `[Y; Z]` and its gradients, the per-trajectory scratch and fit factors,
/// `theta`, the gradient (and one per group) and Adam's moments.
fn working_set(
    shape: &EpochShape,
    enc: &[(usize, usize)],
    dec: &[(usize, usize)],
    n: usize,
    rdec: usize,
    p: usize,
) -> u64 {
    let (nd, m) = (shape.input_dim, shape.latent_dim);
    let tape = |layers: &[(usize, usize)], rows: usize| {
        let acts: usize = layers.iter().map(|&(_, o)| o).sum::<usize>() * 2
            - layers.last().map_or(0, |&(_, o)| o);
        let wmax = layers.iter().map(|&(i, o)| i.max(o)).max().unwrap_or(0);
        rows * (acts + 2 * wmax)
    };
    let per_traj: usize = shape
        .lengths
        .iter()
        .zip(&shape.methods)
        .map(|(&len, &method)| {
            let s = len - 1;
            let factor = match method {
                FitMethod::Qr => s * 2 * m + 3 * m * m,
                FitMethod::Svd => s * m + 3 * m * m,
                FitMethod::Cholesky | FitMethod::GramEigen => 3 * m * m,
            };
            3 * s * m + 2 * m * m + factor
        })
        .sum();
    let groups = if shape.lengths.len() > 1 { 2 } else { 1 };
    let words = 3 * n * nd
        + tape(enc, n)
        + tape(dec, rdec)
        + rdec * (2 * m + nd)
        + n * m
        + per_traj
        + p * (4 + groups);
    F64 * words as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mlp_counts_match_a_hand_count() {
        // 3 -> 4 -> 2 on 5 rows. Forward: 2*5*3*4 + 2*5*4*2 = 120 + 80 products, 5*4 ELU
        // elements. Backward without the input gradient: dW 120 + 80, db 5*4 + 5*2 = 30,
        // D W of layer 2 (2*5*2*4 = 80) and the ELU derivative on 5*4 elements.
        let layers = [(3, 4), (4, 2)];
        let f = mlp_forward(&layers, 5);
        assert_eq!(f.flop, 200 + 20 * ELU_FORWARD_FLOP);
        let b = mlp_backward(&layers, 5, false);
        assert_eq!(b.flop, 200 + 30 + 80 + 20 * ELU_BACKWARD_FLOP);
        // The input gradient adds D_1 W_1: 2*5*4*3.
        assert_eq!(mlp_backward(&layers, 5, true).flop, b.flop + 120);
        // Bytes of the forward: layer 1 bias 5*4, product 5*3 + 3*4 + 2*5*4, ELU 2*5*4; layer 2
        // bias 5*2, product 5*4 + 4*2 + 2*5*2.
        assert_eq!(f.bytes, 8 * (20 + (15 + 12 + 40) + 40 + 10 + (20 + 8 + 20)));
    }

    #[test]
    fn householder_matches_the_textbook_leading_term() {
        // Reducing an s x m block alone: 2 m^2 (s - m/3) (Golub & Van Loan, Alg. 5.2.1);
        // applying the reflectors to m more columns adds 4 m^2 (s - m/2): together
        // 2 m^2 (3 s - 4 m / 3) to leading order, here within 5 %.
        let (s, m) = (4000, 20);
        let want = 2.0 * (m * m) as f64 * (3.0 * s as f64 - 4.0 * m as f64 / 3.0);
        let got = householder(s, m, 2 * m).flop as f64;
        assert!((got / want - 1.0).abs() < 0.05, "{got} vs {want}");
        // One reflector of a 3 x 1 block: 3 * 2 + 5, no trailing column.
        assert_eq!(householder(3, 1, 1).flop, 11);
    }

    #[test]
    fn epoch_cost_adds_up_and_scales() {
        let config = RunConfig::default();
        let shape = EpochShape::uniform(&config, 7, 80, FitMethod::Qr);
        assert_eq!(
            shape.n_params(),
            2 * (42 * 20 + 20 * 20 + 20 * 20) + 2 * (20 + 20) + 20 + 42
        );
        let c = epoch_cost(&shape);
        let sum: u64 = c.parts().iter().map(|(_, p)| p.flop).sum();
        assert_eq!(c.total().flop, sum);
        assert_eq!(c.normal_draws, 7 * 80 * 42);
        // Encoder: 560 rows of 42 -> 20 -> 20 -> 20 products, 2 ELU layers.
        assert_eq!(
            c.encoder_forward.flop,
            2 * 560 * (42 * 20 + 400 + 400) + 2 * 560 * 20 * ELU_FORWARD_FLOP
        );
        // Ten times the states: every O(N) part about ten times, the total between 9x and 11x.
        let long = epoch_cost(&EpochShape::uniform(&config, 7, 800, FitMethod::Qr));
        let r = long.total().flop as f64 / c.total().flop as f64;
        assert!((9.0..11.0).contains(&r), "{r}");
        // Noise off: no draws, fewer flop.
        let mut quiet = shape.clone();
        quiet.noise = false;
        let q = epoch_cost(&quiet);
        assert_eq!(q.normal_draws, 0);
        assert_eq!(c.total().flop - q.total().flop, 2 * 560 * 42);
        // The paper's sizes: about 4.7 MB (the decoder's 1113-row tape and gradients dominate),
        // more than a 512 KiB L2, well within a 32 MiB L3.
        assert!(
            (4_000_000..5_500_000).contains(&c.working_set_bytes),
            "{}",
            c.working_set_bytes
        );
    }
}
