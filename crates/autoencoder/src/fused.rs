//! The whole MLP as one candle op (forward and backward on faer), f64 only.
//!
//! candle records every matmul, transpose, bias add and activation of a layer as its own graph node,
//! and at the paper's sizes (a few hundred rows of width 20) the per-op overhead costs more than the
//! arithmetic. This op takes the input `x` (`N x in`, rows = samples) and all parameters packed into
//! one flat tensor `theta` (per layer: `W` row-major `out x in`, then `b`), and returns `N x out`.
//! In the column convention `A_0 = X^T`, `Z_l = W_l A_{l-1} + b_l 1^T`, `A_l = f(Z_l)` (last layer
//! affine). The backward reuses the forward's `Z_l`, `A_l` (cached in the op), then with `D_L = G`:
//! `dW_l = D_l A_{l-1}^T`, `db_l = D_l 1`, `D_{l-1} = (W_l^T D_l) .* f'(Z_{l-1})`, `dX^T = W_1^T D_1`.
//! Results agree with candle's layer-by-layer graph to rounding (tested).

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::config::Activation;
use crate::elu::clear_upper_avx_state;

/// The fused MLP op: `(x, theta) -> y`.
/// Pre-activations and activations of every layer, kept from the forward for the backward.
type Cache = Arc<Mutex<Option<(Vec<Mat<f64>>, Vec<Mat<f64>>)>>>;

#[derive(Debug, Clone)]
pub(crate) struct FusedMlp {
    /// `(in, out)` per layer.
    pub(crate) layers: Vec<(usize, usize)>,
    pub(crate) activation: Activation,
    /// Filled by the forward (one op instance per call), taken by the backward; the backward
    /// recomputes the forward if it is empty.
    pub(crate) cache: Cache,
}

fn slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f64]> {
    let v = match s {
        CpuStorage::F64(v) => v.as_slice(),
        _ => candle_core::bail!("fused mlp: {what} must be f64"),
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("fused mlp: {what} must be contiguous"),
    }
}

/// `dst = (dst if Add) + lhs rhs` on one thread, then `vzeroupper`: faer's AVX-512 kernels leave the
/// upper register state dirty and every later non-VEX (SSE) instruction on this thread, libm's `exp`
/// included, then runs many times slower (measured: 11,200 `exp_m1` after a matmul 2845 us -> 241 us).
fn mm(
    dst: MatMut<'_, f64>,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    alpha: f64,
    par: Par,
) {
    faer::linalg::matmul::matmul(dst, accum, lhs, rhs, alpha, par);
    clear_upper_avx_state();
}

impl FusedMlp {
    fn act(&self, z: MatRef<'_, f64>) -> Mat<f64> {
        clear_upper_avx_state();
        match self.activation {
            Activation::Elu { alpha } => Mat::from_fn(z.nrows(), z.ncols(), |i, j| {
                let x = z[(i, j)];
                if x > 0.0 {
                    x
                } else {
                    alpha * (x.exp() - 1.0)
                }
            }),
            Activation::Tanh => Mat::from_fn(z.nrows(), z.ncols(), |i, j| z[(i, j)].tanh()),
            Activation::Relu => Mat::from_fn(z.nrows(), z.ncols(), |i, j| z[(i, j)].max(0.0)),
        }
    }

    /// `f'(z)` given `z` and `a = f(z)`.
    fn dact(&self, z: f64, a: f64) -> f64 {
        match self.activation {
            Activation::Elu { alpha } => {
                if z > 0.0 {
                    1.0
                } else {
                    a + alpha
                }
            }
            Activation::Tanh => 1.0 - a * a,
            Activation::Relu => {
                if z > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }

    /// Offsets of each layer's `W` and `b` in `theta`.
    fn offsets(&self) -> Vec<(usize, usize)> {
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

    /// Forward in the column convention; returns every `Z_l` and `A_l` (`A_0 = X^T` excluded).
    fn forward(&self, x: MatRef<'_, f64>, theta: &[f64]) -> (Vec<Mat<f64>>, Vec<Mat<f64>>) {
        let n = x.ncols();
        let last = self.layers.len() - 1;
        let mut zs = Vec::with_capacity(self.layers.len());
        let mut acts: Vec<Mat<f64>> = Vec::with_capacity(self.layers.len());
        for (l, (&(fi, fo), (wo, bo))) in self.layers.iter().zip(self.offsets()).enumerate() {
            let w = MatRef::from_row_major_slice(&theta[wo..wo + fi * fo], fo, fi);
            let b = &theta[bo..bo + fo];
            let mut z = Mat::from_fn(fo, n, |i, _| b[i]);
            let a_prev = if l == 0 { x } else { acts[l - 1].as_ref() };
            mm(z.as_mut(), Accum::Add, w, a_prev, 1.0, Par::Seq);
            let a = if l < last {
                self.act(z.as_ref())
            } else {
                z.clone()
            };
            zs.push(z);
            acts.push(a);
        }
        (zs, acts)
    }
}

impl CustomOp2 for FusedMlp {
    fn name(&self) -> &'static str {
        "kdmp-fused-mlp"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, fin) = l1.shape().dims2()?;
        let x = slice(s1, l1, "x")?;
        let theta = slice(s2, l2, "theta")?;
        if fin != self.layers[0].0 {
            candle_core::bail!(
                "fused mlp: input has {fin} columns, layer 0 takes {}",
                self.layers[0].0
            );
        }
        // Row-major N x in == column-major in x N.
        let xt = MatRef::from_column_major_slice(x, fin, n);
        let (zs, acts) = self.forward(xt, theta);
        let y = acts.last().expect("at least one layer");
        let fo = y.nrows();
        let mut out = Vec::with_capacity(fo * n);
        for j in 0..n {
            out.extend_from_slice(y.col(j).try_as_col_major().expect("contiguous").as_slice());
        }
        clear_upper_avx_state();
        *self.cache.lock().unwrap_or_else(|e| e.into_inner()) = Some((zs, acts));
        Ok((CpuStorage::F64(out), Shape::from((n, fo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        theta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (n, fin) = x.dims2()?;
        let xv: Vec<f64> = x.flatten_all()?.to_vec1()?;
        let tv: Vec<f64> = theta.flatten_all()?.to_vec1()?;
        let gv: Vec<f64> = grad.flatten_all()?.to_vec1()?;
        let xt = MatRef::from_column_major_slice(&xv, fin, n);
        let cached = self.cache.lock().unwrap_or_else(|e| e.into_inner()).take();
        let (zs, acts) = match cached {
            Some(c) => c,
            None => self.forward(xt, &tv),
        };
        let nl = self.layers.len();
        let offs = self.offsets();
        let mut dtheta = vec![0.0; tv.len()];
        let fo_last = self.layers[nl - 1].1;
        let mut d = MatRef::from_column_major_slice(&gv, fo_last, n).to_owned();
        let mut dx = Mat::<f64>::zeros(fin, n);
        for l in (0..nl).rev() {
            let (fi, fo) = self.layers[l];
            let (wo, bo) = offs[l];
            let a_prev = if l == 0 { xt } else { acts[l - 1].as_ref() };
            // dW = D A_prev^T, written row-major (out x in) == column-major (in x out) of its transpose.
            let dw = MatMut::from_column_major_slice_mut(&mut dtheta[wo..wo + fi * fo], fi, fo);
            mm(dw, Accum::Replace, a_prev, d.transpose(), 1.0, Par::Seq);
            for i in 0..fo {
                dtheta[bo + i] = (0..n).map(|j| d[(i, j)]).sum();
            }
            let w = MatRef::from_row_major_slice(&tv[wo..wo + fi * fo], fo, fi);
            if l == 0 {
                mm(
                    dx.as_mut(),
                    Accum::Replace,
                    w.transpose(),
                    d.as_ref(),
                    1.0,
                    Par::Seq,
                );
            } else {
                let mut da = Mat::<f64>::zeros(fi, n);
                mm(
                    da.as_mut(),
                    Accum::Replace,
                    w.transpose(),
                    d.as_ref(),
                    1.0,
                    Par::Seq,
                );
                let (z, a) = (&zs[l - 1], &acts[l - 1]);
                d = Mat::from_fn(fi, n, |i, j| da[(i, j)] * self.dact(z[(i, j)], a[(i, j)]));
            }
        }
        clear_upper_avx_state();
        let mut dxv = Vec::with_capacity(fin * n);
        for j in 0..n {
            dxv.extend_from_slice(dx.col(j).try_as_col_major().expect("contiguous").as_slice());
        }
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(dxv, (n, fin), dev)?),
            Some(Tensor::from_vec(dtheta, theta.shape().clone(), dev)?),
        ))
    }
}
