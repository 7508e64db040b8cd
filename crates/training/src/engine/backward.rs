//! The backward, in reverse order of the forward: the decoder's backward, each trajectory's
//! `L_lin` term, rollout adjoint and fit adjoint, the encoder's backward, then the groups'
//! gradients added in group order and the weight decay.

use autoencoder::dense::DenseMlp;
use faer::{MatMut, MatRef};
use koopman_autodiff::dense as kd;

use super::buffers::{col, col_mut, copy, Group, Traj};
use super::pool::each_group;
use super::NativeEngine;

impl Group {
    /// The group's backward: `self.grad = dL_g/dtheta` (weight decay excluded).
    pub(super) fn backward(
        &mut self,
        mlps: (&DenseMlp, &DenseMlp),
        theta: (&[f64], &[f64]),
        lin_scale: f64,
    ) {
        let (enc, dec) = mlps;
        let (te, td) = theta;
        let ntot = self.ntot;
        let (ge, gd) = self.grad.split_at_mut(te.len());
        dec.backward(
            td,
            self.dec_in.as_ref(),
            &mut self.dec_tape,
            self.g_out.as_ref(),
            gd,
            Some(self.d_in.as_mut()),
        );
        copy(self.dy.as_mut(), self.d_in.as_ref().subrows(0, ntot));
        let y = self.dec_in.as_ref().subrows(0, ntot);
        for t in &mut self.trajs {
            let dz = self.d_in.as_ref().subrows(ntot + t.zoff, t.len - 1);
            let dy = self.dy.as_mut().subrows_mut(t.off, t.len);
            traj_backward(t, y, dz, dy, lin_scale);
        }
        enc.backward(
            te,
            self.x.as_ref(),
            &mut self.enc_tape,
            self.dy.as_ref(),
            ge,
            None,
        );
    }
}

impl NativeEngine {
    /// `grad = dL/dtheta` (overwritten) for the last [`NativeEngine::forward`] (same `theta`; the
    /// forward kept its own copy of `x`).
    ///
    /// # Panics
    /// If no forward has run or the sizes differ (caller bug).
    #[track_caller]
    pub fn backward(&mut self, theta: &[f64], grad: &mut [f64]) {
        assert_eq!(grad.len(), self.n_params(), "NativeEngine: grad length");
        assert!(
            self.groups
                .iter()
                .all(|g| g.trajs.iter().all(|t| t.fit.is_some())),
            "NativeEngine::backward before forward"
        );
        let th = theta.split_at(self.n_enc);
        let lin_scale = 2.0 / self.m as f64;
        self.run(|e, par| {
            let mlps = (&e.enc, &e.dec);
            each_group(&mut e.groups, par, |g| g.backward(mlps, th, lin_scale));
        });
        self.sum_gradients(theta, grad);
    }

    /// `grad` = the groups' gradients added in group order, plus the weight decay `2 beta W`.
    pub(super) fn sum_gradients(&self, theta: &[f64], grad: &mut [f64]) {
        grad.copy_from_slice(&self.groups[0].grad);
        for g in &self.groups[1..] {
            for (a, b) in grad.iter_mut().zip(&g.grad) {
                *a += b;
            }
        }
        let beta2 = 2.0 * self.weights.beta;
        for r in &self.weight_ranges {
            for (g, w) in grad[r.clone()].iter_mut().zip(&theta[r.clone()]) {
                *g += beta2 * w;
            }
        }
    }
}

/// One trajectory's backward: `dz` = `dL/dZ` from the decoder ((N-1) x m), `dy` = its rows of
/// `dL/dY` (N x m, accumulated: the `L_lin` term, the rollout adjoint's `dL/dy_1`, the fit's).
fn traj_backward(
    t: &mut Traj,
    y: MatRef<'_, f64>,
    dz: MatRef<'_, f64>,
    mut dy: MatMut<'_, f64>,
    lin_scale: f64,
) {
    let s = t.len - 1;
    for i in 0..y.ncols() {
        let dc = col(dz, i);
        let rc = col(t.r.as_ref(), i);
        let gc = col_mut(t.gz.as_mut(), i);
        let dyc = &mut col_mut(dy.as_mut(), i)[1..][..s];
        for (((g, dy), &d), &r) in gc.iter_mut().zip(dyc).zip(dc).zip(rc) {
            let l = lin_scale * r;
            *g = d + l;
            *dy -= l;
        }
    }
    let fit = t
        .fit
        .as_ref()
        .expect("NativeEngine::backward before forward");
    t.dk.fill(0.0);
    t.dz0.fill(0.0);
    kd::rollout_backward(
        fit.k(),
        &t.y0,
        t.zt.as_ref().transpose(),
        t.gz.as_ref().transpose(),
        t.dk.as_mut(),
        &mut t.dz0,
    );
    for (i, v) in t.dz0.iter().enumerate() {
        dy[(0, i)] += v;
    }
    let yl = y.subrows(t.off, t.len).transpose();
    kd::fit_backward_shifted(fit, yl, t.dk.as_ref(), dy.transpose_mut());
}
