//! The forward: the encoder on a group's states, each trajectory's fit and rollout, the decoder
//! on `[Y; Z]`, and the residuals of the loss terms (stored as `dL/d(decoder output)`).

use autoencoder::dense::DenseMlp;
use faer::MatRef;
use koopman_autodiff::dense as kd;
use koopman_autodiff::KoopmanFitConfig;

use super::buffers::{col, col_mut, copy, Group, Sums, Traj};
use super::pool::each_group;
use super::NativeEngine;
use crate::data::EpochNoise;
use crate::loss::LossTerms;
use crate::Result;

impl Group {
    /// The group's forward on its rows of `x` plus, if given, its trajectories' noise; fills
    /// `g_out` with `dL/d(decoder output)`.
    pub(super) fn forward(
        &mut self,
        mlps: (&DenseMlp, &DenseMlp),
        theta: (&[f64], &[f64]),
        (x, noise): (MatRef<'_, f64>, Option<&EpochNoise>),
        fit: &KoopmanFitConfig,
        alpha: f64,
    ) -> Result<Sums> {
        let (enc, dec) = mlps;
        let (te, td) = theta;
        let ntot = self.ntot;
        let nd = x.ncols();
        match noise {
            None => copy(self.x.as_mut(), x.subrows(self.row0, ntot)),
            Some(noise) => {
                // Clean rows plus each trajectory's draws in row-major order (contiguous), then
                // one blocked transpose into the column-major states.
                let rows = &mut self.noisy_rows;
                rows.clear();
                for (k, t) in self.trajs.iter().enumerate() {
                    let clean = x.subrows(self.row0 + t.off, t.len);
                    let start = rows.len();
                    for r in 0..t.len {
                        rows.extend(clean.row(r).iter());
                    }
                    noise.add(self.traj0 + k, 0, &mut rows[start..]);
                }
                copy(
                    self.x.as_mut(),
                    MatRef::from_row_major_slice(rows, ntot, nd),
                );
            }
        }
        enc.forward(te, self.x.as_ref(), &mut self.enc_tape);
        copy(
            self.dec_in.as_mut().subrows_mut(0, ntot),
            self.enc_tape.output(),
        );
        let y = self.dec_in.as_ref().subrows(0, ntot);
        let mut lin = 0.0;
        for t in &mut self.trajs {
            lin += traj_forward(t, y, fit)?;
        }
        for t in &self.trajs {
            copy(
                self.dec_in.as_mut().subrows_mut(ntot + t.zoff, t.len - 1),
                t.zt.as_ref(),
            );
        }
        dec.forward(td, self.dec_in.as_ref(), &mut self.dec_tape);
        let out = self.dec_tape.output();
        let x = self.x.as_ref();
        // Residuals of the decoder output, stored as dL/d(output).
        let (mut recon, mut pred) = (0.0, 0.0);
        let scale = 2.0 / nd as f64;
        let ascale = alpha * scale;
        for c in 0..nd {
            let oc = col(out, c);
            let xc = col(x, c);
            let gc = col_mut(self.g_out.as_mut(), c);
            recon += residual(&oc[..ntot], xc, &mut gc[..ntot], scale);
            for t in &self.trajs {
                let s = t.len - 1;
                let r0 = ntot + t.zoff;
                let xs = &xc[t.off + 1..][..s];
                pred += residual(&oc[r0..r0 + s], xs, &mut gc[r0..r0 + s], ascale);
            }
        }
        Ok((lin, pred, recon))
    }
}

impl NativeEngine {
    /// The loss terms at `theta` for the stacked states `x` (`sum N_i x n_d`, any strides), keeping
    /// everything [`NativeEngine::backward`] needs.
    ///
    /// # Errors
    /// The fit's errors ([`crate::Error::Autodiff`], e.g. non-finite codes; the first failing
    /// trajectory in order).
    ///
    /// # Panics
    /// If `theta` or `x` has the wrong size (caller bug).
    #[track_caller]
    pub fn forward(&mut self, theta: &[f64], x: MatRef<'_, f64>) -> Result<LossTerms<f64>> {
        self.check_inputs(theta, x);
        let th = theta.split_at(self.n_enc);
        let sums: Vec<Result<Sums>> = self.run(|e, par| {
            let mlps = (&e.enc, &e.dec);
            let (fit, alpha) = (&e.fit, e.weights.alpha);
            each_group(&mut e.groups, par, |g| {
                g.forward(mlps, th, (x, None), fit, alpha)
            })
        });
        self.terms(theta, sums)
    }

    /// The loss terms from the groups' raw sums (the first error in group order, if any).
    pub(super) fn terms(&self, theta: &[f64], sums: Vec<Result<Sums>>) -> Result<LossTerms<f64>> {
        let (mut lin, mut pred, mut recon) = (0.0, 0.0, 0.0);
        for s in sums {
            let (l, p, r) = s?;
            lin += l;
            pred += p;
            recon += r;
        }
        let (m, nd) = (self.m as f64, self.nd as f64);
        let (lin, pred, recon) = (lin / m, pred / nd, recon / nd);
        let (alpha, beta) = (self.weights.alpha, self.weights.beta);
        let weight_norm: f64 = self
            .weight_ranges
            .iter()
            .map(|r| theta[r.clone()].iter().map(|w| w * w).sum::<f64>())
            .sum();
        Ok(LossTerms {
            lin,
            pred,
            recon,
            weight_norm,
            total: lin + alpha * pred + recon + beta * weight_norm,
        })
    }
}

/// One trajectory's forward: its fit, its rollout `t.zt`, `t.r = Z - Y_next`; returns its
/// `sum |Z - Y_next|^2`. `y` is all codes (N x m, column-major).
fn traj_forward(t: &mut Traj, y: MatRef<'_, f64>, fit: &KoopmanFitConfig) -> Result<f64> {
    let (n, s) = (t.len, t.len - 1);
    let yl = y.subrows(t.off, n).transpose();
    let f = kd::fit_forward_shifted(yl, fit)?;
    for (i, v) in t.y0.iter_mut().enumerate() {
        *v = y[(t.off, i)];
    }
    kd::rollout_forward(f.k(), &t.y0, t.zt.as_mut().transpose_mut());
    t.fit = Some(f);
    let mut lin = 0.0;
    for i in 0..y.ncols() {
        let zc = col(t.zt.as_ref(), i);
        let yc = &col(y, i)[t.off + 1..][..s];
        let rc = col_mut(t.r.as_mut(), i);
        lin += residual(zc, yc, rc, 1.0);
    }
    Ok(lin)
}

cpu_dispatch::multiversion! {
    /// `g = scale (a - b)` and the return value `sum (a - b)^2` ([`residual_kernel`]: 8
    /// independent partial sums, combined in a fixed order, so that the reduction is not one
    /// serial chain of additions), on the vector unit [`cpu_dispatch::Isa::active`] picks (the
    /// sums are explicit, so every variant gives the same bits).
    fn residual(a: &[f64], b: &[f64], g: &mut [f64], scale: f64) -> f64 => residual_kernel
}

#[inline(always)]
fn residual_kernel(a: &[f64], b: &[f64], g: &mut [f64], scale: f64) -> f64 {
    const L: usize = 8;
    let n = a.len();
    assert!(b.len() == n && g.len() == n, "residual: lengths");
    let mut acc = [0.0; L];
    let split = n - n % L;
    for ((ga, aa), ba) in g[..split]
        .chunks_exact_mut(L)
        .zip(a[..split].chunks_exact(L))
        .zip(b[..split].chunks_exact(L))
    {
        for k in 0..L {
            let d = aa[k] - ba[k];
            acc[k] += d * d;
            ga[k] = scale * d;
        }
    }
    let mut tail = 0.0;
    for k in split..n {
        let d = a[k] - b[k];
        tail += d * d;
        g[k] = scale * d;
    }
    acc.iter().sum::<f64>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn residual_gives_the_same_bits_on_every_vector_path() {
        // Every path this CPU has, forced in turn, against the kernel compiled for the baseline.
        for n in [0, 1, 7, 8, 803] {
            let a: Vec<f64> = (0..n).map(|i| (i as f64 * 0.731).sin()).collect();
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.277).cos() / 3.0).collect();
            let mut g0 = vec![0.0; n];
            let s0 = residual_kernel(&a, &b, &mut g0, 0.3);
            for isa in cpu_dispatch::Isa::supported() {
                let mut g = vec![0.0; n];
                let s = cpu_dispatch::with_isa(isa, || residual(&a, &b, &mut g, 0.3));
                assert_eq!(s.to_bits(), s0.to_bits(), "{isa:?}: n {n}");
                assert!(
                    g.iter().zip(&g0).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{isa:?}"
                );
            }
        }
    }
}
