//! Finite-difference and agreement tests of both ops.

use candle_core::{DType, Device, Tensor, Var};
use faer::linalg::solvers::SolveLstsq;
use faer::{Mat, MatRef};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::fit;
use crate::ops::to_row_major;
use crate::*;

/// Relative FD step (times the max-abs entry of the point) of the fourth-order stencil.
/// Measured on the spiral rollout K: h = 1e-5 gives 7e-5 relative truncation error, 1e-6 gives
/// 7e-9, 1e-7 gives 1.5e-10 but round-off 1e-7 on linear parts; 1e-6 balances both everywhere.
const FD_H: f64 = 1e-6;

type R<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn rand_mat(r: &mut ChaCha8Rng, m: usize, n: usize) -> Mat<f64> {
    Mat::from_fn(m, n, |_, _| r.random_range(-1.0..1.0))
}

fn tensor(a: MatRef<'_, f64>) -> Tensor {
    Tensor::from_vec(to_row_major(a), a.shape(), &Device::Cpu).expect("tensor")
}

fn to_mat(t: &Tensor) -> Mat<f64> {
    let v = t.to_vec2::<f64>().expect("2-D f64");
    Mat::from_fn(v.len(), v[0].len(), |i, j| v[i][j])
}

/// Orthonormal m x k from a QR of a random matrix.
fn orth(r: &mut ChaCha8Rng, m: usize, k: usize) -> Mat<f64> {
    let a = rand_mat(r, m, k);
    a.qr().compute_thin_Q()
}

/// `U diag(s) V^T` with random orthonormal U (m x p), V (n x p).
fn with_singular_values(r: &mut ChaCha8Rng, m: usize, n: usize, s: &[f64]) -> Mat<f64> {
    let p = s.len();
    let u = orth(r, m, p);
    let v = orth(r, n, p);
    let us = Mat::from_fn(m, p, |i, j| u[(i, j)] * s[j]);
    &us * v.transpose()
}

/// Compare the autograd gradient of `loss` at `x0` with central differences:
/// on `n_entries` random entries and along 3 random directions.
/// Returns the worst relative error (scaled by the gradient's max-norm / the directional
/// derivative's magnitude).
fn fd_check(
    x0: &Mat<f64>,
    loss: &dyn Fn(&Tensor) -> candle_core::Result<Tensor>,
    loss_fd: &dyn Fn(&Tensor) -> candle_core::Result<Tensor>,
    n_entries: usize,
    h_rel: f64,
    seed: u64,
) -> R<f64> {
    let var = Var::from_tensor(&tensor(x0.as_ref()))?;
    let l = loss(var.as_tensor())?;
    let grads = l.backward()?;
    let g = to_mat(grads.get(var.as_tensor()).ok_or("no gradient")?);
    let (m, n) = x0.shape();
    let scale = x0.norm_max().max(1e-300);
    let h = h_rel * scale;
    let eval = |x: &Mat<f64>| -> R<f64> { Ok(loss_fd(&tensor(x.as_ref()))?.to_scalar::<f64>()?) };
    // Fourth-order central stencil (f(-2h) - 8 f(-h) + 8 f(h) - f(2h)) / 12h: truncation error
    // O(h^4 f^(5)), so high-curvature losses (ill-conditioned Y1, 80-step rollouts) stay
    // well below the 1e-6 tolerance while round-off stays at ~eps |L| / h.
    let central = |d: &Mat<f64>| -> R<f64> {
        let at = |c: f64| eval(&(x0 + d * faer::Scale(c * h)));
        Ok((at(-2.0)? - 8.0 * at(-1.0)? + 8.0 * at(1.0)? - at(2.0)?) / (12.0 * h))
    };
    let gmax = g.norm_max();
    let mut worst: f64 = 0.0;
    let mut r = rng(seed);
    for _ in 0..n_entries {
        let (i, j) = (r.random_range(0..m), r.random_range(0..n));
        let mut d = Mat::<f64>::zeros(m, n);
        d[(i, j)] = 1.0;
        let fd = central(&d)?;
        worst = worst.max((fd - g[(i, j)]).abs() / gmax);
    }
    for _ in 0..3 {
        let d = rand_mat(&mut r, m, n);
        let fd = central(&d)?;
        let an: f64 = (0..n)
            .map(|j| (0..m).map(|i| g[(i, j)] * d[(i, j)]).sum::<f64>())
            .sum();
        let denom = an.abs().max(gmax * d.norm_l2() * 1e-3);
        worst = worst.max((fd - an).abs() / denom);
    }
    Ok(worst)
}

fn weighted_k(
    y1: &Tensor,
    y2: &Tensor,
    cfg: &KoopmanFitConfig,
    w: &Tensor,
) -> candle_core::Result<Tensor> {
    (koopman_fit_with(y1, y2, cfg)?.k * w)?.sum_all()
}

fn check_fit_grads(
    y1: &Mat<f64>,
    y2: &Mat<f64>,
    cfg: KoopmanFitConfig,
    seed: u64,
) -> R<(f64, f64)> {
    let m = y1.nrows();
    let w = tensor(rand_mat(&mut rng(seed), m, m).as_ref());
    // Finite differences always use the SVD forward (accurate to eps cond(Y1)): the Gram paths
    // compute the same function but with forward noise eps cond^2 |L|, which divided by h would
    // dominate the FD error. So the Gram-path gradients are checked against the accurate function.
    let fd_cfg = KoopmanFitParams {
        solver: Solver::Svd,
        ..*cfg.params()
    }
    .check()?;
    let t2 = tensor(y2.as_ref());
    let e1 = fd_check(
        y1,
        &|y| weighted_k(y, &t2, &cfg, &w),
        &|y| weighted_k(y, &t2, &fd_cfg, &w),
        30,
        FD_H,
        seed + 1,
    )?;
    let t1 = tensor(y1.as_ref());
    let e2 = fd_check(
        y2,
        &|y| weighted_k(&t1, y, &cfg, &w),
        &|y| weighted_k(&t1, y, &fd_cfg, &w),
        30,
        FD_H,
        seed + 2,
    )?;
    Ok((e1, e2))
}

fn cfg(t: Truncation, s: Solver) -> KoopmanFitConfig {
    KoopmanFitParams::new(t)
        .solver(s)
        .check()
        .expect("valid params")
}

/// A smooth "real-like" latent trajectory: a decaying 2-D spiral, delay-embedded (d = 5) and
/// pushed through 20 random tanh features of gain `gain`; 20 x `n`. The angular speed is 0.3 rad
/// per sample; gain 2 gives cond(Y1) ~ 6e2, gain 1 ~ 1e4 (smaller gains are more ill-conditioned).
fn spiral_latent(n: usize, seed: u64, gain: f64) -> Mat<f64> {
    let d = 5;
    let x = Mat::from_fn(2, n + d, |i, t| {
        let tt = t as f64 * 0.3;
        let rad = (-0.03 * t as f64).exp();
        if i == 0 {
            rad * tt.cos()
        } else {
            rad * tt.sin()
        }
    });
    let xd = Mat::from_fn(2 * (d + 1), n, |i, t| x[(i % 2, t + i / 2)]);
    let mut r = rng(seed);
    let w = rand_mat(&mut r, 20, 2 * (d + 1)) * faer::Scale(gain);
    let b = rand_mat(&mut r, 20, 1);
    let z = &w * &xd;
    Mat::from_fn(20, n, |i, t| (z[(i, t)] + 0.5 * b[(i, 0)]).tanh())
}

fn cond(a: MatRef<'_, f64>) -> f64 {
    let s = a.singular_values().expect("svd");
    s[0] / s[s.len() - 1]
}

#[test]
fn random_full_rank_all_solvers_match_fd() -> R<()> {
    let mut r = rng(1);
    let y1 = rand_mat(&mut r, 20, 80);
    let y2 = rand_mat(&mut r, 20, 80);
    for s in [
        Solver::Auto,
        Solver::Cholesky,
        Solver::Qr,
        Solver::GramEigen,
        Solver::Svd,
    ] {
        let (e1, e2) = check_fit_grads(&y1, &y2, cfg(Truncation::RelTol(1e-10), s), 10)?;
        eprintln!("random {s:?}: {e1:e} {e2:e}");
        assert!(
            e1 < 1e-6 && e2 < 1e-6,
            "{s:?}: dY1 err {e1:e}, dY2 err {e2:e}"
        );
    }
    Ok(())
}

#[test]
fn forward_agrees_across_solvers_and_with_least_squares() -> R<()> {
    let mut r = rng(2);
    let y1 = rand_mat(&mut r, 20, 80);
    let y2 = rand_mat(&mut r, 20, 80);
    // Reference: K^T = lstsq(Y1^T, Y2^T) by Householder QR (faer), independent of our code.
    let kt = y1.transpose().qr().solve_lstsq(y2.transpose());
    let kref = kt.transpose().to_owned();
    for s in [Solver::Cholesky, Solver::Qr, Solver::GramEigen, Solver::Svd] {
        let f = fit::forward(y1.as_ref(), y2.as_ref(), &cfg(Truncation::RelTol(1e-10), s))?;
        let err = (&f.k - &kref).norm_max() / kref.norm_max();
        // normal equations: error ~ eps * cond^2; QR and SVD: ~ eps * cond
        let c = cond(y1.as_ref());
        let tol = match s {
            Solver::Qr | Solver::Svd => 1e-14 * c,
            _ => 1e-14 * c * c,
        };
        assert!(err < tol, "{s:?}: rel err {err:e} > {tol:e}");
        assert_eq!(f.rank, 20);
    }
    Ok(())
}

#[test]
fn spiral_latent_shifted_fit_matches_fd() -> R<()> {
    for gain in [2.0, 1.0] {
        let y = spiral_latent(81, 3, gain);
        let y1 = y.subcols(0, 80);
        let k = cond(y1);
        assert!(
            k > 100.0,
            "spiral latent should be ill-conditioned-ish, cond {k:e}"
        );
        let w = tensor(rand_mat(&mut rng(4), 20, 20).as_ref());
        // Forced Gram paths only inside their accuracy regime (cond <= gram_max_cond).
        let solvers: &[Solver] = if k <= DEFAULT_GRAM_MAX_COND {
            &[
                Solver::Auto,
                Solver::Cholesky,
                Solver::Qr,
                Solver::GramEigen,
                Solver::Svd,
            ]
        } else {
            &[Solver::Auto, Solver::Qr, Solver::Svd]
        };
        for &s in solvers {
            let c = cfg(Truncation::RelTol(1e-10), s);
            let c_fd = cfg(Truncation::RelTol(1e-10), Solver::Svd);
            let out = koopman_fit_shifted_with(&tensor(y.as_ref()), &c)?;
            let e = fd_check(
                &y,
                &|t| (koopman_fit_shifted_with(t, &c)?.k * &w)?.sum_all(),
                &|t| (koopman_fit_shifted_with(t, &c_fd)?.k * &w)?.sum_all(),
                30,
                FD_H,
                5,
            )?;
            eprintln!(
                "spiral gain {gain} {s:?} ({:?}, rank {}, cond {k:e}): rel err {e:e}",
                out.method, out.rank
            );
            assert!(
                e < 1e-6,
                "{s:?} ({:?}, rank {}, cond {k:e}): rel err {e:e}",
                out.method,
                out.rank
            );
        }
    }
    Ok(())
}

/// Y1 with singular values [1 .. 0.1] (r kept) and a tail `tail` (discarded).
fn gapped(r: usize, tail: f64, seed: u64) -> (Mat<f64>, Mat<f64>) {
    let mut g = rng(seed);
    let s: Vec<f64> = (0..20)
        .map(|j| {
            if j < r {
                1.0 - 0.9 * j as f64 / (r - 1) as f64
            } else {
                tail * (1.0 - 0.05 * (j - r) as f64)
            }
        })
        .collect();
    let y1 = with_singular_values(&mut g, 20, 80, &s);
    let y2 = rand_mat(&mut g, 20, 80);
    (y1, y2)
}

#[test]
fn truncated_exact_gradient_matches_fd() -> R<()> {
    for (t, tail) in [
        (Truncation::Rank(12), 1e-2),
        (Truncation::RelTol(0.05), 1e-2),
        (Truncation::AbsTol(0.05), 1e-3),
    ] {
        let (y1, y2) = gapped(12, tail, 6);
        for s in [Solver::Auto, Solver::GramEigen, Solver::Svd] {
            let c = cfg(t, s);
            let f = fit::forward(y1.as_ref(), y2.as_ref(), &c)?;
            assert_eq!(f.rank, 12, "{t:?} {s:?}");
            let (e1, e2) = check_fit_grads(&y1, &y2, c, 7)?;
            eprintln!("truncated {t:?} {s:?} {:?}: {e1:e} {e2:e}", f.method);
            assert!(
                e1 < 1e-6 && e2 < 1e-6,
                "{t:?} {s:?} ({:?}): dY1 err {e1:e}, dY2 err {e2:e}",
                f.method
            );
        }
    }
    Ok(())
}

#[test]
fn golub_pereyra_equals_exact_at_exact_rank_and_differs_otherwise() -> R<()> {
    // Exactly rank 12: both conventions are the derivative and match FD.
    let (y1, y2) = gapped(12, 0.0, 8);
    for s in [Solver::GramEigen, Solver::Svd] {
        let c = KoopmanFitParams::new(Truncation::Rank(12))
            .solver(s)
            .gradient(TruncatedGradient::GolubPereyra)
            .check()?;
        let (e1, e2) = check_fit_grads(&y1, &y2, c, 9)?;
        assert!(
            e1 < 1e-6 && e2 < 1e-6,
            "GP {s:?}: dY1 err {e1:e}, dY2 err {e2:e}"
        );
    }
    // With a discarded tail of 1e-2 (gap 0.1 / 0.01), GP deviates from the exact gradient by
    // O(tail / sigma_r) but not more.
    let (y1, y2) = gapped(12, 1e-2, 8);
    let g = rand_mat(&mut rng(10), 20, 20);
    let grad = |mode| -> R<(Mat<f64>, Mat<f64>)> {
        let c = KoopmanFitParams::new(Truncation::Rank(12))
            .solver(Solver::Svd)
            .gradient(mode)
            .check()?;
        let f = fit::forward(y1.as_ref(), y2.as_ref(), &c)?;
        let (a, b) = fit::backward(&f, y1.as_ref(), y2.as_ref(), g.as_ref());
        Ok((a.to_mat(), b.to_mat()))
    };
    let (ex1, ex2) = grad(TruncatedGradient::Exact)?;
    let (gp1, gp2) = grad(TruncatedGradient::GolubPereyra)?;
    let d1 = (&ex1 - &gp1).norm_max() / ex1.norm_max();
    assert!(d1 > 1e-4 && d1 < 0.5, "GP vs exact dY1 rel diff {d1:e}");
    assert!(
        (&ex2 - &gp2).norm_max() == 0.0,
        "dY2 does not depend on the convention"
    );
    Ok(())
}

#[test]
fn wide_rank_deficient_and_tall_inputs() -> R<()> {
    // m > N: Y1 20 x 12 has rank 12; RelTol keeps 12.
    let mut r = rng(11);
    let y1 = rand_mat(&mut r, 20, 12);
    let y2 = rand_mat(&mut r, 20, 12);
    let c = cfg(Truncation::RelTol(1e-10), Solver::Auto);
    let f = fit::forward(y1.as_ref(), y2.as_ref(), &c)?;
    assert_eq!((f.rank, f.method), (12, FitMethod::Svd));
    let (e1, e2) = check_fit_grads(&y1, &y2, c, 12)?;
    assert!(
        e1 < 1e-6 && e2 < 1e-6,
        "m > N: dY1 err {e1:e}, dY2 err {e2:e}"
    );
    Ok(())
}

#[test]
fn gradients_flow_to_upstream_encoder() -> R<()> {
    // y = tanh(W X), W a Var; L = sum(K .* R1) + sum(rollout(K, y[:, 0], 80) .* R2).
    let mut r = rng(13);
    let x = spiral_latent(81, 14, 2.0).subrows(0, 12).to_owned();
    let w0 = rand_mat(&mut r, 20, 12);
    let r1 = tensor(rand_mat(&mut r, 20, 20).as_ref());
    let r2 = tensor(rand_mat(&mut r, 20, 80).as_ref());
    let xt = tensor(x.as_ref());
    let loss = |w: &Tensor, c: &KoopmanFitConfig| -> candle_core::Result<Tensor> {
        let y = w.matmul(&xt)?.tanh()?;
        let k = koopman_fit_shifted_with(&y, c)?.k;
        let z = rollout(&k, &y.narrow(1, 0, 1)?.squeeze(1)?, 80)?;
        (k * &r1)?.sum_all()? + (z * &r2)?.sum_all()?
    };
    let c_auto = cfg(Truncation::RelTol(1e-10), Solver::Auto);
    let c_fd = cfg(Truncation::RelTol(1e-10), Solver::Svd);
    // one shared FD step (see FD_H)
    let e = fd_check(
        &w0,
        &|w| loss(w, &c_auto),
        &|w| loss(w, &c_fd),
        30,
        FD_H,
        15,
    )?;
    eprintln!("upstream dL/dW rel err {e:e}");
    assert!(e < 1e-6, "upstream dL/dW rel err {e:e}");
    Ok(())
}

fn rollout_loss(k: &Tensor, z0: &Tensor, steps: usize, w: &Tensor) -> candle_core::Result<Tensor> {
    (rollout(k, z0, steps)? * w)?.sum_all()
}

#[test]
fn rollout_matches_fd_and_repeated_products() -> R<()> {
    let mut r = rng(16);
    let m = 20;
    // K with spectral radius about 1: K = Y2 pinv(Y1) of the spiral latent.
    let y = spiral_latent(81, 17, 2.0);
    let k = fit::forward(
        y.subcols(0, 80),
        y.subcols(1, 80),
        &cfg(Truncation::RelTol(1e-10), Solver::Svd),
    )?
    .k;
    let z0 = Mat::from_fn(m, 1, |i, _| y[(i, 0)]);
    let steps = 80;
    let w = tensor(rand_mat(&mut r, m, steps).as_ref());
    // forward = repeated products
    let z = rollout(&tensor(k.as_ref()), &tensor(z0.as_ref()), steps)?;
    let zm = to_mat(&z);
    let mut zj = z0.clone();
    for j in 0..steps {
        zj = &k * &zj;
        for i in 0..m {
            assert!((zm[(i, j)] - zj[(i, 0)]).abs() <= 1e-12 * (1.0 + zj.norm_max()));
        }
    }
    let z0t = tensor(z0.as_ref());
    let lk = |kk: &Tensor| rollout_loss(kk, &z0t, steps, &w);
    let ek = fd_check(&k, &lk, &lk, 30, FD_H, 18)?;
    let kt = tensor(k.as_ref());
    let lz = |zz: &Tensor| rollout_loss(&kt, zz, steps, &w);
    let ez = fd_check(&z0, &lz, &lz, 20, FD_H, 19)?;
    eprintln!(
        "rollout dK err {ek:e}, dz0 err {ez:e}, |K| {:e}",
        k.norm_max()
    );
    assert!(
        ek < 1e-6 && ez < 1e-6,
        "rollout dK err {ek:e}, dz0 err {ez:e}"
    );
    // random K (spectral radius ~ 0.6) and 1-D z0
    let kr = rand_mat(&mut r, m, m) * faer::Scale(0.25);
    let z0r: Vec<f64> = (0..m).map(|_| r.random_range(-1.0..1.0)).collect();
    let z0v = Var::from_tensor(&Tensor::from_vec(z0r, m, &Device::Cpu)?)?;
    let ktr = tensor(kr.as_ref());
    let l = rollout_loss(&ktr, z0v.as_tensor(), 30, &w.narrow(1, 0, 30)?)?;
    let g = l.backward()?;
    assert_eq!(g.get(z0v.as_tensor()).ok_or("no grad")?.dims(), &[m]);
    let lr = |kk: &Tensor| rollout_loss(kk, z0v.as_tensor(), 30, &w.narrow(1, 0, 30)?);
    let ek = fd_check(&kr, &lr, &lr, 30, FD_H, 20)?;
    eprintln!("random K rollout dK err {ek:e}");
    assert!(ek < 1e-6, "random K rollout dK err {ek:e}");
    Ok(())
}

#[test]
fn errors_are_reported() -> R<()> {
    let dev = Device::Cpu;
    let a = Tensor::ones((3, 5), DType::F64, &dev)?;
    let b = Tensor::ones((3, 4), DType::F64, &dev)?;
    assert!(koopman_fit(&a, &b, Truncation::RelTol(1e-10)).is_err());
    let f = Tensor::ones((3, 5), DType::F32, &dev)?;
    let e = koopman_fit(&f, &f, Truncation::RelTol(1e-10))
        .unwrap_err()
        .to_string();
    assert!(e.contains("f64"), "{e}");
    let z = Tensor::zeros((3, 5), DType::F64, &dev)?;
    let e = koopman_fit(&z, &z, Truncation::RelTol(1e-10))
        .unwrap_err()
        .to_string();
    assert!(e.contains("keeps no singular value"), "{e}");
    let nan = Tensor::new(&[[1.0, f64::NAN], [0.0, 1.0]], &dev)?;
    for s in [Solver::Auto, Solver::Svd] {
        let e = koopman_fit_with(
            &nan,
            &z.narrow(0, 0, 2)?.narrow(1, 0, 2)?,
            &cfg(Truncation::RelTol(1e-10), s),
        );
        assert!(e.unwrap_err().to_string().contains("non-finite"));
        let e = koopman_fit_with(
            &Tensor::eye(2, DType::F64, &dev)?,
            &nan,
            &cfg(Truncation::RelTol(1e-10), s),
        );
        assert!(e
            .unwrap_err()
            .to_string()
            .contains("Y2 contains a non-finite"));
    }
    assert!(koopman_fit(&nan, &nan, Truncation::RelTol(1e-10))
        .unwrap_err()
        .to_string()
        .contains("non-finite"));
    assert!(KoopmanFitParams::new(Truncation::Rank(0)).check().is_err());
    assert!(KoopmanFitParams::new(Truncation::RelTol(-1.0))
        .check()
        .is_err());
    assert!(KoopmanFitParams::new(Truncation::RelTol(1e-10))
        .gram_max_cond(0.5)
        .check()
        .is_err());
    assert!(rollout(
        &Tensor::eye(3, DType::F64, &dev)?,
        &Tensor::ones(3, DType::F64, &dev)?,
        0
    )
    .is_err());
    assert!(rollout(
        &Tensor::eye(3, DType::F64, &dev)?,
        &Tensor::ones(4, DType::F64, &dev)?,
        2
    )
    .is_err());
    // forced Cholesky on a truncation that discards: typed error
    let mut r = rng(21);
    let y = tensor(rand_mat(&mut r, 4, 9).as_ref());
    let c = cfg(Truncation::Rank(2), Solver::Cholesky);
    assert!(koopman_fit_with(&y, &y, &c)
        .unwrap_err()
        .to_string()
        .contains("Cholesky"));
    Ok(())
}

#[test]
fn forward_matches_koopman_linalg_fit_dmd() -> R<()> {
    // Reference: koopman_linalg::fit_dmd (thin SVD + truncated pinv), on random, spiral and
    // truncated inputs; tolerance eps * cond^2 for the Gram paths (Auto), 1e-12 for Svd.
    let mut r = rng(23);
    let (g1, g2) = gapped(12, 1e-2, 24);
    let sp = spiral_latent(81, 25, 2.0);
    let cases = [
        (
            rand_mat(&mut r, 20, 80),
            rand_mat(&mut r, 20, 80),
            Truncation::default_rel(),
        ),
        (
            sp.subcols(0, 80).to_owned(),
            sp.subcols(1, 80).to_owned(),
            Truncation::default_rel(),
        ),
        (g1.clone(), g2.clone(), Truncation::Rank(12)),
        (g1, g2, Truncation::RelTol(0.05)),
    ];
    for (y1, y2, t) in cases {
        let reference = koopman_linalg::fit_dmd(y1.as_ref(), y2.as_ref(), t)?;
        let kc = cond(y1.as_ref()).min(DEFAULT_GRAM_MAX_COND);
        for (s, tol) in [(Solver::Auto, 1e-14 * kc * kc), (Solver::Svd, 1e-12)] {
            let c = cfg(t, s);
            let out = koopman_fit_with(&tensor(y1.as_ref()), &tensor(y2.as_ref()), &c)?;
            let err = (&to_mat(&out.k) - &reference.k).norm_max() / reference.k.norm_max();
            assert_eq!(out.rank, reference.rank, "{t:?} {s:?}");
            assert!(
                err < tol.max(1e-13),
                "{t:?} {s:?} ({:?}): rel err {err:e}",
                out.method
            );
        }
    }
    Ok(())
}

#[test]
fn rank_is_reported() -> R<()> {
    let (y1, y2) = gapped(12, 1e-2, 22);
    let (k, rank) = koopman_fit_with_rank(
        &tensor(y1.as_ref()),
        &tensor(y2.as_ref()),
        Truncation::RelTol(0.05),
    )?;
    assert_eq!((rank, k.dims2()?), (12, (20, 20)));
    Ok(())
}

#[test]
fn auto_picks_the_tier_by_conditioning_and_the_eigen_skip_changes_nothing() -> R<()> {
    // cond(Y1) = 1e2 (< gram_max_cond = 1e3): Cholesky. cond(Y1) = 2e3 and 1e4 at RelTol(1e-10):
    // the QR's bounds (||R||_F ||R^-1||_F <= sqrt(m) cond) certify full rank: QR, equal to the
    // SVD solver's K to eps cond. Last case: singular values 10 x 1 and 10 x 1e-4 at
    // RelTol(2e-5): all are kept, but the QR bound (cond_F = 1e5) cannot certify it; the
    // Cholesky tier's Rayleigh bounds prove cond(W) = 1e8 > 1e6, the eigen tier is skipped, and
    // the result is the SVD solver's, bit for bit.
    let mut r = rng(41);
    let geometric =
        |cond: f64| -> Vec<f64> { (0..20).map(|i| cond.powf(-(i as f64) / 19.0)).collect() };
    let two_level: Vec<f64> = (0..20).map(|i| if i < 10 { 1.0 } else { 1e-4 }).collect();
    for (s, t, want) in [
        (
            geometric(1e2),
            Truncation::RelTol(1e-10),
            FitMethod::Cholesky,
        ),
        (geometric(2e3), Truncation::RelTol(1e-10), FitMethod::Qr),
        (geometric(1e4), Truncation::RelTol(1e-10), FitMethod::Qr),
        (two_level, Truncation::RelTol(2e-5), FitMethod::Svd),
    ] {
        let y1 = with_singular_values(&mut r, 20, 79, &s);
        let y2 = rand_mat(&mut r, 20, 79);
        let c = s[0] / s[19];
        let auto = fit::forward(y1.as_ref(), y2.as_ref(), &cfg(t, Solver::Auto))?;
        assert_eq!((auto.method, auto.rank), (want, 20), "cond {c:e}");
        let svd = fit::forward(y1.as_ref(), y2.as_ref(), &cfg(t, Solver::Svd))?;
        match want {
            FitMethod::Svd => assert_eq!(auto.k, svd.k, "cond {c:e}"),
            FitMethod::Qr => {
                let err = (&auto.k - &svd.k).norm_max() / svd.k.norm_max();
                assert!(err < 1e-14 * c, "cond {c:e}: QR vs SVD {err:e}");
            }
            _ => {}
        }
    }
    // Forced QR refuses what it cannot certify.
    let (y1, y2) = gapped(12, 1e-2, 42);
    assert!(fit::forward(
        y1.as_ref(),
        y2.as_ref(),
        &cfg(Truncation::RelTol(0.05), Solver::Qr)
    )
    .is_err());
    Ok(())
}

/// The real training codes' case: an ill-conditioned `Y1` (cond 1e5, like the LASA training codes) with a fit
/// residual `Y2 - K Y1` far from zero and a large, unstructured `dL/dK`. The QR tier's backward
/// must agree with the SVD tier's (the two compute the same derivative; the SVD's works on
/// orthonormal factors) to `eps cond(Y1)`-level accuracy. The normal-equation form
/// `W^{-1} G^T (Y2 - K Y1) - K^T G W^{-1} Y1` that the QR tier used before missed by ~1e-6 here
/// (and by 1e-4 to 1e-1 on the real letters' encoder gradient, where the chain rule cancels).
#[test]
fn qr_backward_is_accurate_on_ill_conditioned_codes_with_a_large_residual() -> R<()> {
    let mut r = rng(12);
    let (m, n) = (20, 79);
    let s: Vec<f64> = (0..m)
        .map(|i| 14.0 * (1e-5f64).powf(i as f64 / (m - 1) as f64))
        .collect();
    let y1 = with_singular_values(&mut r, m, n, &s);
    let y2 = rand_mat(&mut r, m, n);
    let g = &rand_mat(&mut r, m, m) * faer::Scale(5e5);
    let run = |solver: Solver| -> R<(Mat<f64>, Mat<f64>)> {
        let st = dense::fit_forward(
            y1.as_ref(),
            y2.as_ref(),
            &cfg(Truncation::RelTol(1e-12), solver),
        )?;
        assert_eq!(st.rank(), m);
        let (mut d1, mut d2) = (Mat::zeros(m, n), Mat::zeros(m, n));
        dense::fit_backward(
            &st,
            y1.as_ref(),
            y2.as_ref(),
            g.as_ref(),
            d1.as_mut(),
            d2.as_mut(),
        );
        Ok((d1, d2))
    };
    let (q1, q2) = run(Solver::Qr)?;
    let (s1, s2) = run(Solver::Svd)?;
    let e1 = (&q1 - &s1).norm_l2() / s1.norm_l2();
    let e2 = (&q2 - &s2).norm_l2() / s2.norm_l2();
    // eps * cond(Y1) = 2e-11; allow 50x.
    assert!(
        e1 < 1e-9 && e2 < 1e-9,
        "QR vs SVD backward: dY1 {e1:e}, dY2 {e2:e}"
    );
    // And a direction of the data: <dL/dY, D> against central differences of <G, K(Y)> on the
    // SVD forward (the oracle), fourth-order stencil.
    let (dir1, dir2) = (rand_mat(&mut r, m, n), rand_mat(&mut r, m, n));
    let an: f64 = (0..n)
        .map(|j| {
            (0..m)
                .map(|i| q1[(i, j)] * dir1[(i, j)] + q2[(i, j)] * dir2[(i, j)])
                .sum::<f64>()
        })
        .sum();
    let f = |c: f64| -> R<f64> {
        let a = &y1 + &dir1 * faer::Scale(c);
        let b = &y2 + &dir2 * faer::Scale(c);
        let st = dense::fit_forward(
            a.as_ref(),
            b.as_ref(),
            &cfg(Truncation::RelTol(1e-12), Solver::Svd),
        )?;
        let k = st.k();
        Ok((0..m)
            .map(|j| (0..m).map(|i| g[(i, j)] * k[(i, j)]).sum::<f64>())
            .sum())
    };
    let h = 1e-9;
    let fd = (f(-2.0 * h)? - 8.0 * f(-h)? + 8.0 * f(h)? - f(2.0 * h)?) / (12.0 * h);
    assert!(
        (an - fd).abs() <= 1e-4 * an.abs(),
        "directional derivative {an:e} vs fd {fd:e}"
    );
    Ok(())
}
