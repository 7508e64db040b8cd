//! The MLP on faer matrices, without candle: forward with a reusable tape, exact backward.
//!
//! Samples are **rows**: the input `X` is `N x in` (any strides), every layer's pre-activation
//! `Z_l = A_{l-1} W_l^T + 1 b_l^T` and activation `A_l = f(Z_l)` are `N x out_l` column-major
//! (`A_0 = X`, last layer affine). Parameters are one flat slice `theta`, per layer `W_l`
//! row-major (`out x in`) then `b_l` (the order of [`crate::Autoencoder::params`] within one
//! network). The backward, with `D_L = G = dL/dY`:
//! `dW_l = D_l^T A_{l-1}`, `db_l = D_l^T 1`, `D_{l-1} = (D_l W_l) .* f'(Z_{l-1})`,
//! `dX = D_1 W_1`.
//!
//! # Kernels
//! At the training shapes (a few hundred rows, widths 20-42) a general GEMM spends most of its
//! time on packing and edge handling, and the elementwise passes (bias fill, activation,
//! derivative) each stream the matrices once more. So every layer runs on the register-blocked
//! kernels of `kernels.rs` (module doc there): the forward is one pass per layer,
//! `A_l = f(A_{l-1} W_l^T + b_l)` with the bias as the accumulators' start and the activation
//! applied to each register block (8 x 5 on AVX2) while it is in registers (no pre-activation is stored, no buffer
//! is zero-filled); the backward is `dW_l` by a blocked `D^T A` reduction, `db_l` by fixed-order
//! column sums, and `D_{l-1} = (D_l W_l) .* f'(A_{l-1})` in one pass, the derivative taken from the
//! activation (ELU: `1` if `a > 0`, else `a + alpha`, equal to the `z`-form for `alpha >= 0`, the
//! values [`crate::AutoencoderConfig::check`] admits; tanh `1 - a^2`; ReLU `a > 0`). Inputs with
//! other strides (candle's row-major `x`, `G`, `dX`) go through a copy kept in the [`Tape`].
//!
//! # Bits
//! Everything runs on the calling thread, in a fixed order: one seed gives the same results run
//! to run. The AVX2 (+FMA) and AVX-512 paths use fused multiply-adds and give the same bits as
//! each other; the baseline path on x86_64 (no FMA) rounds the multiply and the add separately, so
//! its results differ from theirs by rounding (aarch64's baseline has FMA and matches them).
//! ELU uses a branch-free, vectorised `exp` (relative error below 1e-15, see [`exp_nonpos`]).

use cpu_dispatch::clear_upper_avx_state;
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::config::Activation;
use crate::kernels::{self, Act, Epi};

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

/// The forward's activations, kept for the backward, and the backward's scratch; reused across
/// calls (buffers are resized only when the row count changes).
#[derive(Debug, Clone)]
pub struct Tape {
    rows: usize,
    /// `A_l = f(Z_l)` per hidden layer (`N x out_l`; the pre-activations are not kept: every
    /// activation's derivative is computed from `A_l`).
    a: Vec<Mat<f64>>,
    /// The output `Z_L` (`N x out`).
    out: Mat<f64>,
    /// Backward scratch: `D_l`, alternating between the two.
    d: [Mat<f64>; 2],
    /// Unit-row-stride copies of an `x` or `G` given with other strides (else unused).
    xbuf: Mat<f64>,
    gbuf: Mat<f64>,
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
            a: Vec::new(),
            out: Mat::zeros(0, 0),
            d: [Mat::zeros(0, 0), Mat::zeros(0, 0)],
            xbuf: Mat::zeros(0, 0),
            gbuf: Mat::zeros(0, 0),
        }
    }

    /// The output of the last forward (`N x out`).
    ///
    /// # Panics
    /// If no forward has run.
    pub fn output(&self) -> MatRef<'_, f64> {
        assert!(self.out.ncols() > 0, "Tape::output before a forward");
        self.out.as_ref()
    }

    /// Rows of the last forward.
    pub fn rows(&self) -> usize {
        self.rows
    }
}

/// Whether the kernels can read `m` in place (unit row stride, or at most one row).
fn unit_rows(m: MatRef<'_, f64>) -> bool {
    m.nrows() <= 1 || m.row_stride() == 1
}

/// `m`, or a unit-row-stride copy of it in `buf`.
fn unit_view<'a>(m: MatRef<'a, f64>, buf: &'a mut Mat<f64>) -> MatRef<'a, f64> {
    if unit_rows(m) {
        m
    } else {
        if buf.shape() != m.shape() {
            *buf = Mat::zeros(m.nrows(), m.ncols());
        }
        buf.copy_from(m);
        buf.as_ref()
    }
}

impl DenseMlp {
    /// An MLP with `(in, out)` per layer (consecutive layers must chain) and `activation` between
    /// layers.
    ///
    /// # Panics
    /// If there is no layer, the widths do not chain, or an ELU's `alpha` is negative or NaN
    /// (caller bugs; [`crate::AutoencoderConfig::check`] refuses such an `alpha`).
    #[track_caller]
    pub fn new(layers: Vec<(usize, usize)>, activation: Activation) -> Self {
        assert!(!layers.is_empty(), "DenseMlp: no layer");
        if let Activation::Elu { alpha } = activation {
            // The backward takes ELU's derivative from the activation's sign, which is the
            // pre-activation's sign only for alpha >= 0.
            assert!(alpha >= 0.0, "DenseMlp: ELU alpha {alpha} must be >= 0");
        }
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
        let nl = self.layers.len();
        if tape.rows == n && tape.a.len() == nl - 1 && tape.out.ncols() == self.output_dim() {
            return;
        }
        tape.rows = n;
        tape.a = self.layers[..nl - 1]
            .iter()
            .map(|&(_, o)| Mat::zeros(n, o))
            .collect();
        tape.out = Mat::zeros(n, self.output_dim());
        // D_l for l < L: at most the widest hidden width (the inputs of layers 1..L).
        let wmax = self.layers[1..].iter().map(|&(i, _)| i).max().unwrap_or(0);
        tape.d = [Mat::zeros(n, wmax), Mat::zeros(n, wmax)];
    }

    /// The epilogue activation.
    fn act(&self) -> Act {
        match self.activation {
            Activation::Elu { alpha } => Act::Elu(alpha),
            Activation::Relu => Act::Relu,
            Activation::Tanh => Act::Tanh,
        }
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
        let act = self.act();
        let Tape { a, out, xbuf, .. } = tape;
        let x = unit_view(x, xbuf);
        for (l, (&(fi, fo), (wo, bo))) in self.layers.iter().zip(self.offsets()).enumerate() {
            // B = W^T (in x out) over W's row-major storage.
            let wt = MatRef::from_row_major_slice(&theta[wo..wo + fi * fo], fo, fi).transpose();
            let b = &theta[bo..bo + fo];
            let (prev_a, rest) = a.split_at_mut(l.min(last));
            let a_prev = if l == 0 { x } else { prev_a[l - 1].as_ref() };
            if l == last {
                kernels::gemm(out.as_mut(), a_prev, wt, Some(b), Epi::Store);
            } else if act == Act::Tanh {
                let al = &mut rest[0];
                kernels::gemm(al.as_mut(), a_prev, wt, Some(b), Epi::Store);
                clear_upper_avx_state();
                for c in 0..fo {
                    col_mut(al.as_mut(), c)
                        .iter_mut()
                        .for_each(|v| *v = v.tanh());
                }
            } else {
                kernels::gemm(rest[0].as_mut(), a_prev, wt, Some(b), Epi::Act(act));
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
            x.nrows() == n
                && x.ncols() == self.input_dim()
                && g.nrows() == n
                && g.ncols() == self.output_dim()
                && tape.a.len() == self.layers.len() - 1,
            "DenseMlp::backward: x is {:?}, G {:?}, the forward had {n} rows",
            x.shape(),
            g.shape()
        );
        if let Some(dx) = dx.as_ref() {
            assert_eq!(dx.shape(), x.shape(), "DenseMlp::backward: dx shape");
        }
        let nl = self.layers.len();
        let offs = self.offsets();
        let act = self.act();
        let Tape {
            a, d, xbuf, gbuf, ..
        } = tape;
        let x = unit_view(x, xbuf);
        let g = unit_view(g, gbuf);
        let (d0, d1) = d.split_at_mut(1);
        let (d0, d1) = (&mut d0[0], &mut d1[0]);
        let mut dx = dx;
        for l in (0..nl).rev() {
            let (fi, fo) = self.layers[l];
            let (wo, bo) = offs[l];
            // D_l is G for the last layer, else the buffer the previous iteration wrote; this
            // iteration writes D_{l-1} into the other one.
            let (src, dst) = if (nl - 1 - l).is_multiple_of(2) {
                (&*d1, &mut *d0)
            } else {
                (&*d0, &mut *d1)
            };
            let dl = if l == nl - 1 {
                g
            } else {
                src.as_ref().subcols(0, fo)
            };
            let a_prev = if l == 0 { x } else { a[l - 1].as_ref() };
            let (dtw, dtb) = dtheta[wo..bo + fo].split_at_mut(fi * fo);
            // dW = D^T A_prev, row-major out x in.
            kernels::gemm_tn(dtw, dl, a_prev);
            for (c, db) in dtb.iter_mut().enumerate() {
                *db = col_sum(dl, c);
            }
            let w = MatRef::from_row_major_slice(&theta[wo..wo + fi * fo], fo, fi);
            if l > 0 {
                let grad = Epi::Grad(act, a[l - 1].as_ref());
                kernels::gemm(dst.as_mut().subcols_mut(0, fi), dl, w, None, grad);
            } else if let Some(dx) = dx.as_mut() {
                if unit_rows(dx.as_ref()) {
                    kernels::gemm(dx.as_mut(), dl, w, None, Epi::Store);
                } else {
                    let mut buf = Mat::zeros(n, fi);
                    kernels::gemm(buf.as_mut(), dl, w, None, Epi::Store);
                    dx.copy_from(&buf);
                }
            }
        }
    }
}

/// Column `c` of a column-major matrix as a mutable slice.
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

/// ELU: `a = z` for `z > 0`, `alpha (exp(z) - 1)` otherwise (the formula of candle and Flux),
/// on the vector unit [`cpu_dispatch::Isa::active`] picks, with the `exp` and the bits of the
/// forward's fused epilogue on that unit (the vector paths use fused multiply-adds, so their bits
/// may differ from the baseline's by rounding; see the module doc).
pub fn elu_forward(z: &[f64], a: &mut [f64], alpha: f64) {
    kernels::elu_slice(z, a, alpha);
}

/// `exp(x)` for `x <= 0`, branch-free so that loops over it vectorise: `x = k ln2 + r`,
/// `|r| <= ln2 / 2` (Cody-Waite, two-part ln2), `e^r` by its Taylor polynomial to degree 12
/// (truncation error below `0.35^13 / 13! < 2e-16`), times `2^k` built from the exponent bits.
/// Relative error below 1e-15 (tested against `f64::exp`); arguments below -708 return
/// `exp(-708)` (about 3e-308, where `e^x - 1 = -1` to double precision anyway). NaN propagates.
/// This is the baseline target's flavour (separate multiply and add unless the baseline has FMA);
/// the vector paths of [`elu_forward`] and [`DenseMlp::forward`] evaluate the same formula with
/// fused multiply-adds.
#[inline(always)]
pub fn exp_nonpos(x: f64) -> f64 {
    kernels::exp_nonpos_with::<kernels::Baseline>(x)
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
    fn column_sums_give_the_same_bits_on_every_vector_path() {
        // Every path this CPU has, forced in turn (cpu_dispatch::with_isa), against the kernel
        // compiled for the baseline target (the column sums: no multiply-add, so the same bits
        // everywhere; the fused forward and backward epilogues are tested in `kernels`).
        let z: Vec<f64> = (0..1003)
            .map(|i| ((i * 7919 % 1009) as f64 - 504.0) * 0.011)
            .collect();
        let s0 = sum8_kernel(&z);
        for isa in cpu_dispatch::Isa::supported() {
            cpu_dispatch::with_isa(isa, || {
                assert_eq!(sum8(&z).to_bits(), s0.to_bits(), "{isa:?}: sum8");
            });
        }
    }

    /// The oracle: a naive layer-by-layer forward and backward with libm's `exp` and `tanh`,
    /// samples as rows, keeping the pre-activations.
    fn naive(
        mlp: &DenseMlp,
        theta: &[f64],
        x: &Mat<f64>,
        g: &Mat<f64>,
    ) -> (Mat<f64>, Vec<f64>, Mat<f64>) {
        let act = mlp.activation();
        let f = |z: f64| match act {
            Activation::Elu { alpha } => {
                if z > 0.0 {
                    z
                } else {
                    alpha * (z.exp() - 1.0)
                }
            }
            Activation::Tanh => z.tanh(),
            Activation::Relu => z.max(0.0),
        };
        let df = |z: f64| match act {
            Activation::Elu { alpha } => {
                if z > 0.0 {
                    1.0
                } else {
                    alpha * z.exp()
                }
            }
            Activation::Tanh => 1.0 - z.tanh() * z.tanh(),
            Activation::Relu => f64::from(z > 0.0),
        };
        let n = x.nrows();
        let offs = mlp.offsets();
        let nl = mlp.layers().len();
        let (mut acts, mut pres) = (vec![x.clone()], Vec::new());
        for (l, &(fi, fo)) in mlp.layers().iter().enumerate() {
            let (wo, bo) = offs[l];
            let prev = &acts[l];
            let z = Mat::from_fn(n, fo, |i, j| {
                let mut s = theta[bo + j];
                for k in 0..fi {
                    s += prev[(i, k)] * theta[wo + j * fi + k];
                }
                s
            });
            let a = if l + 1 < nl {
                Mat::from_fn(n, fo, |i, j| f(z[(i, j)]))
            } else {
                z.clone()
            };
            pres.push(z);
            acts.push(a);
        }
        let mut dtheta = vec![0.0; theta.len()];
        let mut d = g.clone();
        for l in (0..nl).rev() {
            let (fi, fo) = mlp.layers()[l];
            let (wo, bo) = offs[l];
            for j in 0..fo {
                for k in 0..fi {
                    dtheta[wo + j * fi + k] = (0..n).map(|i| d[(i, j)] * acts[l][(i, k)]).sum();
                }
                dtheta[bo + j] = (0..n).map(|i| d[(i, j)]).sum();
            }
            let da = Mat::from_fn(n, fi, |i, k| {
                (0..fo).map(|j| d[(i, j)] * theta[wo + j * fi + k]).sum()
            });
            d = if l > 0 {
                Mat::from_fn(n, fi, |i, k| da[(i, k)] * df(pres[l - 1][(i, k)]))
            } else {
                da
            };
        }
        (acts.pop().expect("output"), dtheta, d)
    }

    #[test]
    fn forward_and_backward_match_a_naive_oracle_on_every_path() {
        let layers = vec![(42, 20), (20, 20), (20, 20)];
        let acts = [
            Activation::Elu { alpha: 1.0 },
            Activation::Elu { alpha: 0.5 },
            Activation::Tanh,
            Activation::Relu,
        ];
        for activation in acts {
            let mlp = DenseMlp::new(layers.clone(), activation);
            let theta: Vec<f64> = (0..mlp.n_params())
                .map(|i| ((i * 7919 % 613) as f64 / 613.0 - 0.5) * 0.6)
                .collect();
            for n in [1usize, 5, 13, 250] {
                let x = Mat::from_fn(n, 42, |i, j| ((i * 31 + j * 17) as f64 * 0.173).sin() * 2.0);
                let g = Mat::from_fn(n, 20, |i, j| ((i * 13 + j * 7) as f64 * 0.311).cos());
                let (want_y, want_dt, want_dx) = naive(&mlp, &theta, &x, &g);
                // Row-major copies: the strided inputs candle's op passes.
                let xr: Vec<f64> = (0..n * 42).map(|p| x[(p / 42, p % 42)]).collect();
                let gr: Vec<f64> = (0..n * 20).map(|p| g[(p / 20, p % 20)]).collect();
                for isa in cpu_dispatch::Isa::supported() {
                    for strided in [false, true] {
                        let mut tape = Tape::new();
                        let mut dt = vec![f64::NAN; theta.len()];
                        let mut dx = Mat::<f64>::zeros(n, 42);
                        let mut dxr = vec![0.0; n * 42];
                        cpu_dispatch::with_isa(isa, || {
                            let (xv, gv) = if strided {
                                (
                                    MatRef::from_row_major_slice(&xr, n, 42),
                                    MatRef::from_row_major_slice(&gr, n, 20),
                                )
                            } else {
                                (x.as_ref(), g.as_ref())
                            };
                            mlp.forward(&theta, xv, &mut tape);
                            let dxv = if strided {
                                MatMut::from_row_major_slice_mut(&mut dxr, n, 42)
                            } else {
                                dx.as_mut()
                            };
                            mlp.backward(&theta, xv, &mut tape, gv, &mut dt, Some(dxv));
                        });
                        if strided {
                            dx = Mat::from_fn(n, 42, |i, j| dxr[i * 42 + j]);
                        }
                        let what = format!("{activation:?} n {n} {isa:?} strided {strided}");
                        let err = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
                        let y = tape.output();
                        for i in 0..n {
                            for j in 0..20 {
                                assert!(err(y[(i, j)], want_y[(i, j)]) < 1e-13, "{what}: y");
                            }
                            for j in 0..42 {
                                assert!(err(dx[(i, j)], want_dx[(i, j)]) < 1e-13, "{what}: dx");
                            }
                        }
                        for (p, (&a, &b)) in dt.iter().zip(&want_dt).enumerate() {
                            assert!(err(a, b) < 1e-12, "{what}: dtheta[{p}] {a} vs {b}");
                        }
                    }
                }
            }
        }
    }
}
