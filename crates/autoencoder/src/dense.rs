//! The MLP on faer matrices, without candle: forward with a reusable tape, exact backward.
//!
//! Samples are **rows**: the input `X` is `N x in` (any strides), every layer's pre-activation
//! `Z_l = A_{l-1} W_l^T + 1 b_l^T` and activation `A_l = f(Z_l)` are `N x out_l` column-major
//! (`A_0 = X`, last layer affine). This is the layout in which faer's kernels run fastest at these
//! shapes (the long dimension N is the output's row count). Parameters are one flat slice `theta`,
//! per layer `W_l` row-major (`out x in`) then `b_l` (the order of [`crate::Autoencoder::params`]
//! within one network). The backward, with `D_L = G = dL/dY`:
//! `dW_l = D_l^T A_{l-1}`, `db_l = D_l^T 1`, `D_{l-1} = (D_l W_l) .* f'(Z_{l-1})`,
//! `dX = D_1 W_1`.
//!
//! The candle op behind [`crate::Mlp`]'s `forward` calls these functions; the training crate's
//! native engine calls them directly. Everything runs on the calling thread (`Par::Seq`), and
//! ELU uses a branch-free, vectorised `exp` (relative error below 1e-15, see [`exp_nonpos`]).

use cpu_dispatch::clear_upper_avx_state;
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::config::Activation;

/// `dst (+)= lhs rhs` on one thread, then `vzeroupper` (faer's AVX-512 kernels leave the upper
/// register state dirty, which makes later SSE code on the thread, libm's `exp` included, many
/// times slower).
pub fn matmul(
    dst: MatMut<'_, f64>,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    alpha: f64,
) {
    faer::linalg::matmul::matmul(dst, accum, lhs, rhs, alpha, Par::Seq);
    clear_upper_avx_state();
}

/// An MLP's shape: `(in, out)` per layer and the hidden activation.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseMlp {
    layers: Vec<(usize, usize)>,
    activation: Activation,
}

/// The forward's pre-activations and activations, kept for the backward and reused across calls
/// (buffers are resized only when the row count changes).
#[derive(Debug, Clone)]
pub struct Tape {
    rows: usize,
    /// `Z_l` per layer (`N x out_l`).
    z: Vec<Mat<f64>>,
    /// `A_l = f(Z_l)` per hidden layer (`N x out_l`); the output is `z.last()`.
    a: Vec<Mat<f64>>,
    /// Backward scratch: `D_l` and `D_l W_l`.
    d: Mat<f64>,
    da: Mat<f64>,
}

impl Default for Tape {
    fn default() -> Self {
        Self::new()
    }
}

impl Tape {
    /// An empty tape (buffers are allocated by the first forward).
    pub fn new() -> Self {
        Self {
            rows: 0,
            z: Vec::new(),
            a: Vec::new(),
            d: Mat::zeros(0, 0),
            da: Mat::zeros(0, 0),
        }
    }

    /// The output of the last forward (`N x out`).
    ///
    /// # Panics
    /// If no forward has run.
    pub fn output(&self) -> MatRef<'_, f64> {
        self.z
            .last()
            .expect("Tape::output before a forward")
            .as_ref()
    }

    /// Rows of the last forward.
    pub fn rows(&self) -> usize {
        self.rows
    }
}

impl DenseMlp {
    /// An MLP with `(in, out)` per layer (consecutive layers must chain) and `activation` between
    /// layers.
    ///
    /// # Panics
    /// If there is no layer or the widths do not chain (caller bug).
    #[track_caller]
    pub fn new(layers: Vec<(usize, usize)>, activation: Activation) -> Self {
        assert!(!layers.is_empty(), "DenseMlp: no layer");
        assert!(
            layers.windows(2).all(|w| w[0].1 == w[1].0),
            "DenseMlp: layer widths do not chain: {layers:?}"
        );
        Self { layers, activation }
    }

    /// `(in, out)` per layer.
    pub fn layers(&self) -> &[(usize, usize)] {
        &self.layers
    }

    /// The hidden activation.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.layers[0].0
    }

    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].1
    }

    /// Length of the flat parameter slice.
    pub fn n_params(&self) -> usize {
        self.layers.iter().map(|&(i, o)| i * o + o).sum()
    }

    /// Offsets of each layer's `W` and `b` in `theta`.
    pub fn offsets(&self) -> Vec<(usize, usize)> {
        let mut off = 0;
        self.layers
            .iter()
            .map(|&(i, o)| {
                let w = off;
                off += i * o + o;
                (w, w + i * o)
            })
            .collect()
    }

    fn resize(&self, tape: &mut Tape, n: usize) {
        if tape.rows == n && tape.z.len() == self.layers.len() {
            return;
        }
        let nl = self.layers.len();
        tape.rows = n;
        tape.z = self.layers.iter().map(|&(_, o)| Mat::zeros(n, o)).collect();
        tape.a = self.layers[..nl - 1]
            .iter()
            .map(|&(_, o)| Mat::zeros(n, o))
            .collect();
        let wmax = self
            .layers
            .iter()
            .map(|&(i, o)| i.max(o))
            .max()
            .unwrap_or(0);
        tape.d = Mat::zeros(n, wmax);
        tape.da = Mat::zeros(n, wmax);
    }

    /// Forward: fills `tape` (its [`Tape::output`] is the result, `N x out`).
    ///
    /// # Panics
    /// If `theta` or `x` has the wrong size (caller bug).
    #[track_caller]
    pub fn forward(&self, theta: &[f64], x: MatRef<'_, f64>, tape: &mut Tape) {
        assert_eq!(theta.len(), self.n_params(), "DenseMlp::forward: theta");
        assert_eq!(x.ncols(), self.input_dim(), "DenseMlp::forward: x columns");
        let n = x.nrows();
        self.resize(tape, n);
        let last = self.layers.len() - 1;
        let Tape { z, a, .. } = tape;
        for (l, (&(fi, fo), (wo, bo))) in self.layers.iter().zip(self.offsets()).enumerate() {
            let w = MatRef::from_row_major_slice(&theta[wo..wo + fi * fo], fo, fi);
            let b = &theta[bo..bo + fo];
            let (prev_a, rest) = a.split_at_mut(l.min(last));
            let zl = &mut z[l];
            for (c, &bc) in b.iter().enumerate() {
                col_mut(zl.as_mut(), c).fill(bc);
            }
            let a_prev = if l == 0 { x } else { prev_a[l - 1].as_ref() };
            matmul(zl.as_mut(), Accum::Add, a_prev, w.transpose(), 1.0);
            if l < last {
                let al = &mut rest[0];
                for c in 0..fo {
                    let zc = col(zl.as_ref(), c);
                    let ac = col_mut(al.as_mut(), c);
                    activate(self.activation, zc, ac);
                }
            }
        }
    }

    /// Backward for the last [`DenseMlp::forward`] (same `theta` and `x`): `dtheta` is
    /// overwritten with `dL/dtheta`, and `dx` (if given, `N x in`) with `dL/dX`.
    ///
    /// # Panics
    /// If the sizes disagree with the forward (caller bug).
    #[track_caller]
    pub fn backward(
        &self,
        theta: &[f64],
        x: MatRef<'_, f64>,
        tape: &mut Tape,
        g: MatRef<'_, f64>,
        dtheta: &mut [f64],
        dx: Option<MatMut<'_, f64>>,
    ) {
        let n = tape.rows;
        assert!(
            theta.len() == self.n_params() && dtheta.len() == theta.len(),
            "DenseMlp::backward: theta/dtheta length"
        );
        assert!(
            x.nrows() == n && g.nrows() == n && g.ncols() == self.output_dim(),
            "DenseMlp::backward: x is {:?}, G {:?}, the forward had {n} rows",
            x.shape(),
            g.shape()
        );
        let nl = self.layers.len();
        let offs = self.offsets();
        let Tape { z, a, d, da, .. } = tape;
        let mut dx = dx;
        for l in (0..nl).rev() {
            let (fi, fo) = self.layers[l];
            let (wo, bo) = offs[l];
            // D_l: G for the last layer, else the scratch filled by the previous iteration.
            let dl = if l == nl - 1 {
                g
            } else {
                d.as_ref().subcols(0, fo)
            };
            let a_prev = if l == 0 { x } else { a[l - 1].as_ref() };
            let (dtw, dtb) = dtheta[wo..bo + fo].split_at_mut(fi * fo);
            // dW (out x in, row-major) == its transpose (in x out) column-major: A_prev^T D.
            let dw = MatMut::from_column_major_slice_mut(dtw, fi, fo);
            matmul(dw, Accum::Replace, a_prev.transpose(), dl, 1.0);
            for (c, db) in dtb.iter_mut().enumerate() {
                *db = col_sum(dl, c);
            }
            let w = MatRef::from_row_major_slice(&theta[wo..wo + fi * fo], fo, fi);
            if l == 0 {
                if let Some(dx) = dx.as_mut() {
                    matmul(dx.as_mut(), Accum::Replace, dl, w, 1.0);
                }
            } else {
                let mut dam = da.as_mut().subcols_mut(0, fi);
                matmul(dam.as_mut(), Accum::Replace, dl, w, 1.0);
                let (zp, ap) = (&z[l - 1], &a[l - 1]);
                for c in 0..fi {
                    let dac = col(da.as_ref(), c);
                    let zc = col(zp.as_ref(), c);
                    let ac = col(ap.as_ref(), c);
                    let dc = col_mut(d.as_mut(), c);
                    activation_backward(self.activation, dac, zc, ac, dc);
                }
            }
        }
    }
}

/// Column `c` of a column-major matrix as a slice.
fn col(m: MatRef<'_, f64>, c: usize) -> &[f64] {
    m.col(c)
        .try_as_col_major()
        .expect("column-major tape")
        .as_slice()
}

fn col_mut(m: MatMut<'_, f64>, c: usize) -> &mut [f64] {
    m.col_mut(c)
        .try_as_col_major_mut()
        .expect("column-major tape")
        .as_slice_mut()
}

/// Sum of column `c` (any strides); contiguous columns use 8 partial sums (fixed order), so the
/// reduction is not one serial chain of additions.
fn col_sum(m: MatRef<'_, f64>, c: usize) -> f64 {
    match m.col(c).try_as_col_major() {
        Some(s) => sum8(s.as_slice()),
        None => m.col(c).iter().sum(),
    }
}

cpu_dispatch::multiversion! {
    /// `sum s` with 8 partial sums in a fixed order ([`sum8_kernel`]), compiled for the vector unit
    /// [`cpu_dispatch::Isa::active`] picks (same bits on every path).
    fn sum8(s: &[f64]) -> f64 => sum8_kernel
}

#[inline(always)]
fn sum8_kernel(s: &[f64]) -> f64 {
    let mut acc = [0.0; 8];
    let mut chunks = s.chunks_exact(8);
    for ch in &mut chunks {
        for k in 0..8 {
            acc[k] += ch[k];
        }
    }
    acc.iter().sum::<f64>() + chunks.remainder().iter().sum::<f64>()
}

/// `a = f(z)` elementwise.
pub fn activate(activation: Activation, z: &[f64], a: &mut [f64]) {
    match activation {
        Activation::Elu { alpha } => elu_forward(z, a, alpha),
        Activation::Tanh => {
            clear_upper_avx_state();
            for (a, z) in a.iter_mut().zip(z) {
                *a = z.tanh();
            }
        }
        Activation::Relu => {
            for (a, z) in a.iter_mut().zip(z) {
                *a = z.max(0.0);
            }
        }
    }
}

/// `d = da .* f'(z)` elementwise, given `a = f(z)`.
pub fn activation_backward(
    activation: Activation,
    da: &[f64],
    z: &[f64],
    a: &[f64],
    d: &mut [f64],
) {
    let it = d.iter_mut().zip(da.iter().zip(z.iter().zip(a)));
    match activation {
        Activation::Elu { alpha } => elu_backward(da, z, a, d, alpha),
        Activation::Tanh => {
            for (d, (&g, (_, &a))) in it {
                *d = g * (1.0 - a * a);
            }
        }
        Activation::Relu => {
            for (d, (&g, (&z, _))) in it {
                *d = if z > 0.0 { g } else { 0.0 };
            }
        }
    }
}

cpu_dispatch::multiversion! {
    /// ELU's backward `d = da` where `z > 0`, `da (a + alpha)` elsewhere
    /// ([`elu_backward_kernel`]), for the vector unit [`cpu_dispatch::Isa::active`] picks
    /// (elementwise, so every variant gives the same bits).
    fn elu_backward(da: &[f64], z: &[f64], a: &[f64], d: &mut [f64], alpha: f64) => elu_backward_kernel
}

#[inline(always)]
fn elu_backward_kernel(da: &[f64], z: &[f64], a: &[f64], d: &mut [f64], alpha: f64) {
    let it = d.iter_mut().zip(da.iter().zip(z.iter().zip(a)));
    for (d, (&g, (&z, &a))) in it {
        *d = if z > 0.0 { g } else { g * (a + alpha) };
    }
}

cpu_dispatch::multiversion! {
    /// ELU: `a = z` for `z > 0`, `alpha (exp(z) - 1)` otherwise (the formula of candle and Flux;
    /// [`elu_generic`] on the vector unit [`cpu_dispatch::Isa::active`] picks, same bits on every
    /// path).
    pub fn elu_forward(z: &[f64], a: &mut [f64], alpha: f64) => elu_generic
}

#[inline(always)]
fn elu_generic(z: &[f64], a: &mut [f64], alpha: f64) {
    for (a, &z) in a.iter_mut().zip(z) {
        // Written so that NaN propagates (comparisons with NaN are false).
        let e = exp_nonpos(if z > 0.0 { 0.0 } else { z });
        *a = if z > 0.0 { z } else { alpha * (e - 1.0) };
    }
}

/// `exp(x)` for `x <= 0`, branch-free so that loops over it vectorise: `x = k ln2 + r`,
/// `|r| <= ln2 / 2` (Cody-Waite, two-part ln2), `e^r` by its Taylor polynomial to degree 13
/// (truncation error below `0.35^14 / 14! < 3e-18`), times `2^k` built from the exponent bits.
/// Relative error about 2 ulp; arguments below -708 return `exp(-708)` (about 3e-308, where
/// `e^x - 1 = -1` to double precision anyway). NaN propagates.
#[inline(always)]
pub fn exp_nonpos(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2: LN2_HI has 32 significant bits, so k * LN2_HI is exact.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
    let x = if x < -708.0 { -708.0 } else { x }; // not `max`: NaN must stay NaN
    let t = x * LOG2E + SHIFT;
    let k = t - SHIFT;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Taylor coefficients 1/j!, Horner.
    let mut p = 1.0 / 6_227_020_800.0; // 1/13!
    p = p * r + 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // 2^k: t's low mantissa bits hold k (two's complement, offset by SHIFT's bits).
    let kbits = t.to_bits().wrapping_sub(SHIFT.to_bits());
    let scale = f64::from_bits(kbits.wrapping_add(1023) << 52);
    p * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_nonpos_is_accurate() {
        // Reference: libm's exp (correctly rounded to within 1 ulp).
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -(i as f64) * 3.7e-3;
            let (a, b) = (exp_nonpos(x), x.exp());
            if b > 1e-300 {
                worst = worst.max(((a - b) / b).abs());
            }
        }
        assert!(worst < 1e-15, "worst relative error {worst}");
        assert_eq!(exp_nonpos(0.0), 1.0);
        assert!(exp_nonpos(-1000.0) < 1e-300);
        assert!(exp_nonpos(f64::NAN).is_nan());
        let mut a = [0.0];
        elu_forward(&[f64::NAN], &mut a, 1.0);
        assert!(a[0].is_nan());
    }

    #[test]
    fn elu_matches_the_scalar_formula() {
        let z: Vec<f64> = (0..1001).map(|i| (i as f64 - 500.0) * 0.013).collect();
        let mut a = vec![0.0; z.len()];
        elu_forward(&z, &mut a, 0.7);
        for (&z, &a) in z.iter().zip(&a) {
            let want = if z > 0.0 { z } else { 0.7 * (z.exp() - 1.0) };
            assert!(
                (a - want).abs() <= 2e-16 * want.abs().max(1.0),
                "{z}: {a} vs {want}"
            );
        }
    }

    #[test]
    fn vector_paths_give_the_same_bits_as_the_baseline() {
        // Every path this CPU has, forced in turn (cpu_dispatch::with_isa), against the kernels
        // compiled for the baseline target.
        let z: Vec<f64> = (0..1003)
            .map(|i| ((i * 7919 % 1009) as f64 - 504.0) * 0.011)
            .collect();
        let da: Vec<f64> = z.iter().map(|v| (v * 3.1).sin()).collect();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let mut a0 = vec![0.0; z.len()];
        elu_generic(&z, &mut a0, 0.7);
        let mut d0 = vec![0.0; z.len()];
        elu_backward_kernel(&da, &z, &a0, &mut d0, 0.7);
        let s0 = sum8_kernel(&z);
        for isa in cpu_dispatch::Isa::supported() {
            cpu_dispatch::with_isa(isa, || {
                let mut a = vec![0.0; z.len()];
                elu_forward(&z, &mut a, 0.7);
                assert_eq!(bits(&a), bits(&a0), "{isa:?}: elu forward");
                let mut d = vec![0.0; z.len()];
                elu_backward(&da, &z, &a0, &mut d, 0.7);
                assert_eq!(bits(&d), bits(&d0), "{isa:?}: elu backward");
                assert_eq!(sum8(&z).to_bits(), s0.to_bits(), "{isa:?}: sum8");
            });
        }
    }
}
