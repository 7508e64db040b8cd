//! The whole MLP as one candle op (forward and backward on faer), f64 only.
//!
//! candle records every matmul, transpose, bias add and activation of a layer as its own graph node,
//! and at the paper's sizes (a few hundred rows of width 20) the per-op overhead costs more than the
//! arithmetic. This op takes the input `x` (`N x in`, rows = samples) and all parameters packed into
//! one flat tensor `theta` (per layer: `W` row-major `out x in`, then `b`), and returns `N x out`.
//! The numerics are [`crate::dense::DenseMlp`] (samples as rows; candle's row-major `x` is used in
//! place as a strided faer view); the forward's tape is cached in the op for the backward.
//! Results agree with candle's layer-by-layer graph to rounding (tested).

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};
use cpu_dispatch::clear_upper_avx_state;
use faer::{MatMut, MatRef};

use crate::config::Activation;
use crate::dense::{DenseMlp, Tape};

/// The forward's tape, kept for the backward.
type Cache = Arc<Mutex<Option<Tape>>>;

/// The fused MLP op: `(x, theta) -> y`.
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

impl FusedMlp {
    fn dense(&self) -> DenseMlp {
        DenseMlp::new(self.layers.clone(), self.activation)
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
        let mlp = self.dense();
        if fin != mlp.input_dim() {
            candle_core::bail!(
                "fused mlp: input has {fin} columns, layer 0 takes {}",
                mlp.input_dim()
            );
        }
        if theta.len() != mlp.n_params() {
            candle_core::bail!(
                "fused mlp: {} parameters, the layers need {}",
                theta.len(),
                mlp.n_params()
            );
        }
        // candle's row-major N x in, used in place.
        let xv = MatRef::from_row_major_slice(x, n, fin);
        let mut tape = Tape::new();
        mlp.forward(theta, xv, &mut tape);
        let y = tape.output();
        let fo = y.ncols();
        let mut out = vec![0.0; fo * n];
        MatMut::from_row_major_slice_mut(&mut out, n, fo).copy_from(y);
        clear_upper_avx_state();
        *self.cache.lock().unwrap_or_else(|e| e.into_inner()) = Some(tape);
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
        let mlp = self.dense();
        let xm = MatRef::from_row_major_slice(&xv, n, fin);
        let cached = self.cache.lock().unwrap_or_else(|e| e.into_inner()).take();
        let mut tape = match cached {
            Some(t) if t.rows() == n => t,
            _ => {
                let mut t = Tape::new();
                mlp.forward(&tv, xm, &mut t);
                t
            }
        };
        let g = MatRef::from_row_major_slice(&gv, n, mlp.output_dim());
        let mut dtheta = vec![0.0; tv.len()];
        let mut dxv = vec![0.0; n * fin];
        mlp.backward(
            &tv,
            xm,
            &mut tape,
            g,
            &mut dtheta,
            Some(MatMut::from_row_major_slice_mut(&mut dxv, n, fin)),
        );
        clear_upper_avx_state();
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(dxv, (n, fin), dev)?),
            Some(Tensor::from_vec(dtheta, theta.shape().clone(), dev)?),
        ))
    }
}
