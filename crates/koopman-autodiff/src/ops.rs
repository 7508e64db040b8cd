//! candle custom ops: [`KoopmanFitOp`] (CustomOp2 on (Y1, Y2)) and [`RolloutOp`] (CustomOp2 on
//! (K, z0)), plus the layout <-> faer plumbing.

use std::sync::{Arc, Mutex};

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Storage, Tensor};
use cpu_dispatch::clear_upper_avx_state;
use faer::{Mat, MatRef};

use crate::error::Error;
use crate::fit::{self, FitCache};
use crate::params::KoopmanFitConfig;
use crate::rollout as ro;

/// A strided view of a 2-D (or 1-D, as a column) CPU f64 tensor, or an owned copy when the
/// strides cannot be expressed as a faer view.
pub(crate) enum View<'a> {
    Borrowed(MatRef<'a, f64>),
    Owned(Mat<f64>),
}

impl View<'_> {
    pub(crate) fn mat(&self) -> MatRef<'_, f64> {
        match self {
            View::Borrowed(v) => *v,
            View::Owned(m) => m.as_ref(),
        }
    }
}

pub(crate) fn view<'a>(
    s: &'a CpuStorage,
    l: &Layout,
    what: &'static str,
) -> candle_core::Result<View<'a>> {
    let data = match s {
        CpuStorage::F64(d) => d.as_slice(),
        other => {
            return Err(Error::DType {
                what,
                got: format!("{:?}", other.dtype()),
            }
            .into())
        }
    };
    let (r, c, s0, s1) = match (l.dims(), l.stride()) {
        (&[r, c], &[s0, s1]) => (r, c, s0, s1),
        (&[r], &[s0]) => (r, 1, s0, 1),
        (dims, _) => {
            return Err(Error::Shape {
                what: format!("{what} must be 2-D (or 1-D), got shape {dims:?}"),
            }
            .into())
        }
    };
    let off = l.start_offset();
    if r == 0 || c == 0 {
        return Ok(View::Owned(Mat::zeros(r, c)));
    }
    let tail = &data[off..];
    if s1 == 1 || c == 1 {
        let rs = if r == 1 { c } else { s0 };
        if (r - 1) * rs + c <= tail.len() && rs >= c {
            return Ok(View::Borrowed(MatRef::from_row_major_slice_with_stride(
                tail, r, c, rs,
            )));
        }
    }
    if s0 == 1 || r == 1 {
        let cs = if c == 1 { r } else { s1 };
        if (c - 1) * cs + r <= tail.len() && cs >= r {
            return Ok(View::Borrowed(MatRef::from_column_major_slice_with_stride(
                tail, r, c, cs,
            )));
        }
    }
    Ok(View::Owned(Mat::from_fn(r, c, |i, j| {
        tail[i * s0 + j * s1]
    })))
}

/// Row-major copy of a faer matrix (candle's contiguous layout).
pub(crate) fn to_row_major(a: MatRef<'_, f64>) -> Vec<f64> {
    let (m, n) = a.shape();
    let mut out = Vec::with_capacity(m * n);
    for i in 0..m {
        for j in 0..n {
            out.push(a[(i, j)]);
        }
    }
    out
}

fn cpu<'a>(s: &'a Storage, what: &'static str) -> candle_core::Result<&'a CpuStorage> {
    match s {
        Storage::Cpu(c) => Ok(c),
        _ => Err(Error::Device { what }.into()),
    }
}

/// `K = Y2 pinv_r(Y1)` as a candle op. Holds the forward factorisation for the backward pass,
/// so one instance is used for exactly one application (the public functions create it).
pub struct KoopmanFitOp {
    cfg: KoopmanFitConfig,
    pub(crate) cache: Arc<Mutex<Option<FitCache>>>,
}

impl KoopmanFitOp {
    /// A new op with validated parameters.
    pub fn new(cfg: KoopmanFitConfig) -> Self {
        Self {
            cfg,
            cache: Arc::new(Mutex::new(None)),
        }
    }
}

impl CustomOp2 for KoopmanFitOp {
    fn name(&self) -> &'static str {
        "koopman-fit"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let y1 = view(s1, l1, "Y1")?;
        let y2 = view(s2, l2, "Y2")?;
        let res = fit::forward(y1.mat(), y2.mat(), &self.cfg);
        clear_upper_avx_state();
        let cache = res?;
        let m = cache.k.nrows();
        let out = to_row_major(cache.k.as_ref());
        *self.cache.lock().unwrap_or_else(|e| e.into_inner()) = Some(cache);
        Ok((CpuStorage::F64(out), Shape::from((m, m))))
    }

    fn bwd(
        &self,
        a1: &Tensor,
        a2: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let guard = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        let cache = guard
            .as_ref()
            .ok_or(Error::MissingForward { op: "koopman-fit" })?;
        let (st1, l1) = a1.storage_and_layout();
        let (st2, l2) = a2.storage_and_layout();
        let (stg, lg) = grad.storage_and_layout();
        let y1 = view(cpu(&st1, "Y1")?, l1, "Y1")?;
        let y2 = view(cpu(&st2, "Y2")?, l2, "Y2")?;
        let g = view(cpu(&stg, "dL/dK")?, lg, "dL/dK")?;
        let (dy1, dy2) = fit::backward(cache, y1.mat(), y2.mat(), g.mat());
        clear_upper_avx_state();
        let (m, n) = (dy1.nrows, dy1.ncols);
        let dev = a1.device();
        let t1 = Tensor::from_vec(dy1.data, (m, n), dev)?;
        let t2 = Tensor::from_vec(dy2.data, (m, n), dev)?;
        Ok((Some(t1), Some(t2)))
    }
}

/// The fused rollout `Z = [K z0, K^2 z0, ..., K^steps z0]` as a candle op.
pub struct RolloutOp {
    steps: usize,
}

impl RolloutOp {
    /// A rollout over `steps` (>= 1) steps.
    pub fn new(steps: usize) -> crate::Result<Self> {
        if steps == 0 {
            return Err(Error::ZeroSteps);
        }
        Ok(Self { steps })
    }
}

impl CustomOp2 for RolloutOp {
    fn name(&self) -> &'static str {
        "koopman-rollout"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let k = view(s1, l1, "K")?;
        let z0 = view(s2, l2, "z0")?;
        let (k, z0) = (k.mat(), z0.mat());
        let m = k.nrows();
        if k.ncols() != m || z0.nrows() != m || z0.ncols() != 1 || l1.dims().len() != 2 {
            return Err(Error::Shape {
                what: format!(
                    "rollout needs K m x m and z0 of length m (or m x 1); got K {:?}, z0 {:?}",
                    l1.dims(),
                    l2.dims()
                ),
            }
            .into());
        }
        let z0v: Vec<f64> = (0..m).map(|i| z0[(i, 0)]).collect();
        let z = ro::forward(k, &z0v, self.steps);
        Ok((
            CpuStorage::F64(to_row_major(z.as_ref())),
            Shape::from((m, self.steps)),
        ))
    }

    fn bwd(
        &self,
        a1: &Tensor,
        a2: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (stk, lk) = a1.storage_and_layout();
        let (stz0, lz0) = a2.storage_and_layout();
        let (stz, lz) = res.storage_and_layout();
        let (stg, lg) = grad.storage_and_layout();
        let k = view(cpu(&stk, "K")?, lk, "K")?;
        let z0 = view(cpu(&stz0, "z0")?, lz0, "z0")?;
        let z = view(cpu(&stz, "Z")?, lz, "Z")?;
        let g = view(cpu(&stg, "dL/dZ")?, lg, "dL/dZ")?;
        let z0m = z0.mat();
        let z0v: Vec<f64> = (0..z0m.nrows()).map(|i| z0m[(i, 0)]).collect();
        let (dk, dz0) = ro::backward(k.mat(), &z0v, z.mat(), g.mat());
        clear_upper_avx_state();
        let m = dk.nrows();
        let dev = a1.device();
        let tk = Tensor::from_vec(to_row_major(dk.as_ref()), (m, m), dev)?;
        let tz0 = Tensor::from_vec(dz0, a2.shape().clone(), dev)?;
        Ok((Some(tk), Some(tz0)))
    }
}
