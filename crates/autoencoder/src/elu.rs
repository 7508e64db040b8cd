//! A fused ELU for candle: one pass forward, one pass backward.
//!
//! candle's own `Tensor::elu` is exact but its backward builds about nine tensor ops (masks, casts,
//! products); at the paper's sizes (a few hundred rows of width 20) that overhead dominates training.
//! This op computes the same function, `x` for `x > 0` and `alpha (e^x - 1)` for `x <= 0` (candle's
//! and Flux's definition, evaluated as `exp(x) - 1` like both), and its derivative
//! `1` for `x > 0`, `y + alpha` for `x <= 0` (with `y` the output), each in one loop.
//!
//! The forward also clears the upper AVX register state before calling `exp`: after faer's AVX-512
//! kernels have run on a thread, glibc's `exp` runs about 35x slower until `vzeroupper`
//! (measured, see the workspace's dependency notes).

use candle_core::{CpuStorage, CustomOp1, CustomOp3, DType, Layout, Shape, Tensor};
use cpu_dispatch::clear_upper_avx_state;

/// ELU with a fused forward and backward; falls back to `Tensor::elu` for dtypes other than f32/f64.
pub fn elu(x: &Tensor, alpha: f64) -> candle_core::Result<Tensor> {
    match x.dtype() {
        DType::F64 | DType::F32 => x.contiguous()?.apply_op1(Elu { alpha }),
        _ => x.elu(alpha),
    }
}

struct Elu {
    alpha: f64,
}

fn contiguous<'a, T>(s: &'a [T], l: &Layout) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&s[a..b]),
        None => candle_core::bail!("fused elu: non-contiguous input"),
    }
}

impl CustomOp1 for Elu {
    fn name(&self) -> &'static str {
        "kdmp-elu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        clear_upper_avx_state();
        let out = match s {
            CpuStorage::F64(v) => {
                let a = self.alpha;
                let x = contiguous(v, l)?;
                CpuStorage::F64(
                    x.iter()
                        .map(|&x| if x > 0.0 { x } else { a * (x.exp() - 1.0) })
                        .collect(),
                )
            }
            CpuStorage::F32(v) => {
                let a = self.alpha as f32;
                let x = contiguous(v, l)?;
                CpuStorage::F32(
                    x.iter()
                        .map(|&x| if x > 0.0 { x } else { a * (x.exp() - 1.0) })
                        .collect(),
                )
            }
            _ => candle_core::bail!("fused elu: only f32/f64"),
        };
        Ok((out, l.shape().clone()))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let grad = grad.contiguous()?;
        // The sign of x picks the branch; y + alpha = alpha e^x on the negative side.
        Ok(Some(grad.apply_op3_no_bwd(
            &arg.contiguous()?,
            &res.contiguous()?,
            &EluBwd { alpha: self.alpha },
        )?))
    }
}

struct EluBwd {
    alpha: f64,
}

impl CustomOp3 for EluBwd {
    fn name(&self) -> &'static str {
        "kdmp-elu-bwd"
    }

    fn cpu_fwd(
        &self,
        g: &CpuStorage,
        gl: &Layout,
        x: &CpuStorage,
        xl: &Layout,
        y: &CpuStorage,
        yl: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let out = match (g, x, y) {
            (CpuStorage::F64(g), CpuStorage::F64(x), CpuStorage::F64(y)) => {
                let g = contiguous(g, gl)?;
                let x = contiguous(x, xl)?;
                let y = contiguous(y, yl)?;
                let a = self.alpha;
                CpuStorage::F64(
                    g.iter()
                        .zip(x.iter().zip(y))
                        .map(|(&g, (&x, &y))| if x > 0.0 { g } else { g * (y + a) })
                        .collect(),
                )
            }
            (CpuStorage::F32(g), CpuStorage::F32(x), CpuStorage::F32(y)) => {
                let g = contiguous(g, gl)?;
                let x = contiguous(x, xl)?;
                let y = contiguous(y, yl)?;
                let a = self.alpha as f32;
                CpuStorage::F32(
                    g.iter()
                        .zip(x.iter().zip(y))
                        .map(|(&g, (&x, &y))| if x > 0.0 { g } else { g * (y + a) })
                        .collect(),
                )
            }
            _ => candle_core::bail!("fused elu backward: dtype mismatch"),
        };
        Ok((out, gl.shape().clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn matches_candle_elu_value_and_gradient() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        let data: Vec<f64> = (0..60).map(|i| (i as f64 - 30.0) * 0.13).collect();
        let x = Var::from_tensor(&Tensor::from_vec(data, (6, 10), &dev)?)?;
        let w = Tensor::from_vec((0..60).map(|i| (i as f64).sin()).collect(), (6, 10), &dev)?;
        for alpha in [1.0, 0.5] {
            let ours = elu(x.as_tensor(), alpha)?;
            let theirs = x.as_tensor().elu(alpha)?;
            let diff = (&ours - &theirs)?.abs()?.max_all()?.to_scalar::<f64>()?;
            // Same formula as candle (alpha (e^x - 1)): equal to rounding.
            assert!(diff < 1e-15, "forward differs by {diff}");
            let g1 = (ours * &w)?.sum_all()?.backward()?;
            let g2 = (theirs * &w)?.sum_all()?.backward()?;
            let d = (g1.get(&x).expect("grad") - g2.get(&x).expect("grad"))?
                .abs()?
                .max_all()?
                .to_scalar::<f64>()?;
            assert!(d < 1e-15, "gradient differs by {d}");
        }
        Ok(())
    }
}
