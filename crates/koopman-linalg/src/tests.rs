//! Unit and property tests of the whole crate (they exercise several modules together).

use faer::linalg::solvers::DenseSolveCore;
use faer::{c64, Mat, MatRef};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::*;

const EPS: f64 = f64::EPSILON;

fn random(m: usize, n: usize, seed: u64) -> Mat<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mat::from_fn(m, n, |_, _| rng.random_range(-1.0..1.0))
}

fn mul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    a * b
}

fn diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    (a - b).norm_max()
}

/// Random matrix of exact rank r (product of m x r and r x n factors).
fn low_rank(m: usize, n: usize, r: usize, seed: u64) -> Mat<f64> {
    mul(random(m, r, seed).as_ref(), random(r, n, seed + 1).as_ref())
}

/// Checks the four Moore-Penrose conditions with tolerance c * eps * max(m, n) * cond * scale.
fn check_moore_penrose(a: MatRef<'_, f64>, p: &Pinv) {
    let x = p.pinv.as_ref();
    let s = &p.singular_values;
    let cond = s[0] / s[p.rank - 1];
    let size = a.nrows().max(a.ncols()) as f64;
    let tol = 100.0 * EPS * size * cond;
    let axa = mul(mul(a, x).as_ref(), a);
    assert!(diff(axa.as_ref(), a) <= tol * s[0], "A A+ A = A");
    let xax = mul(mul(x, a).as_ref(), x);
    assert!(diff(xax.as_ref(), x) <= tol / s[p.rank - 1], "A+ A A+ = A+");
    let ax = mul(a, x);
    assert!(diff(ax.as_ref(), ax.transpose()) <= tol, "A A+ symmetric");
    let xa = mul(x, a);
    assert!(diff(xa.as_ref(), xa.transpose()) <= tol, "A+ A symmetric");
}

#[test]
fn thin_svd_reconstructs() {
    let a = random(7, 30, 3);
    let svd = thin_svd(a.as_ref()).unwrap();
    assert_eq!(
        (svd.u.nrows(), svd.u.ncols(), svd.v.nrows(), svd.s.len()),
        (7, 7, 30, 7)
    );
    assert!(svd.s.windows(2).all(|w| w[0] >= w[1]));
    let us = Mat::from_fn(7, 7, |i, j| svd.u[(i, j)] * svd.s[j]);
    let back = mul(us.as_ref(), svd.v.transpose());
    assert!(diff(back.as_ref(), a.as_ref()) <= 50.0 * EPS * 30.0 * svd.s[0]);
}

#[test]
fn moore_penrose_on_random_and_rank_deficient() {
    for (m, n, seed) in [(5, 40, 1), (40, 5, 2), (12, 12, 3)] {
        let a = random(m, n, seed);
        let p = pinv(a.as_ref(), Truncation::default_rel()).unwrap();
        assert_eq!(p.rank, m.min(n));
        check_moore_penrose(a.as_ref(), &p);
    }
    let a = low_rank(10, 50, 4, 7);
    let p = pinv(a.as_ref(), Truncation::default_rel()).unwrap();
    assert_eq!(p.rank, 4);
    check_moore_penrose(a.as_ref(), &p);
}

#[test]
fn truncation_rules_keep_the_right_rank() {
    // A = U diag(10, 1, 1e-3, 1e-8, 1e-14) V^T with orthonormal U, V from a QR of random data.
    let sv = [10.0, 1.0, 1e-3, 1e-8, 1e-14];
    // Square 5 x 5 so that there are exactly 5 singular values (no rounding-level sixth one).
    let q1 = thin_svd(random(5, 5, 11).as_ref()).unwrap().u;
    let q2 = thin_svd(random(5, 5, 12).as_ref()).unwrap().u;
    let us = Mat::from_fn(5, 5, |i, j| q1[(i, j)] * sv[j]);
    let a = mul(us.as_ref(), q2.transpose());
    let svd = thin_svd(a.as_ref()).unwrap();
    for (t, r) in [
        (Truncation::RelTol(1e-10), 4), // 1e-8 / 10 = 1e-9 > 1e-10; 1e-15 not
        (Truncation::RelTol(1e-5), 3),
        (Truncation::RelTol(0.5), 1),
        (Truncation::AbsTol(0.5), 2),
        (Truncation::AbsTol(1e-9), 4),
        (Truncation::Rank(3), 3),
        (Truncation::Rank(99), 5),
    ] {
        assert_eq!(svd.kept_rank(t), r, "{t:?}");
        assert_eq!(pinv(a.as_ref(), t).unwrap().rank, r, "{t:?}");
    }
    assert_eq!(Truncation::Rank(4).kept_rank(&[2.0, 1.0, 0.0]), 2);
    assert_eq!(Truncation::default(), Truncation::RelTol(1e-10));
    // Truncations that can keep nothing are invalid parameters (Truncation::check), not rank 0.
    for t in [
        Truncation::Rank(0),
        Truncation::RelTol(1.0),
        Truncation::AbsTol(f64::NAN),
    ] {
        assert!(
            matches!(pinv(a.as_ref(), t), Err(Error::InvalidParameter { .. })),
            "{t:?}"
        );
        assert!(t.check().is_err(), "{t:?}");
    }
    for t in [
        Truncation::Rank(1),
        Truncation::RelTol(0.0),
        Truncation::AbsTol(0.0),
    ] {
        assert_eq!(t.check().unwrap(), t);
    }
    assert!(matches!(
        pinv(a.as_ref(), Truncation::RelTol(-1.0)),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        pinv(Mat::<f64>::zeros(3, 4).as_ref(), Truncation::default_rel()),
        Err(Error::RankZero { .. })
    ));
}

/// A random stable A with spectral radius <= rho (random scaled by rho / its radius).
fn stable(n: usize, rho: f64, seed: u64) -> Mat<f64> {
    let a = random(n, n, seed);
    let r = spectral_radius(a.as_ref()).unwrap();
    a * faer::Scale(rho / r)
}

fn trajectory(a: MatRef<'_, f64>, x0: &[f64], n: usize) -> Mat<f64> {
    let mut y = Mat::<f64>::zeros(a.nrows(), n);
    for i in 0..a.nrows() {
        y[(i, 0)] = x0[i];
    }
    let r = rollout(a, x0, n - 1);
    for j in 1..n {
        for i in 0..a.nrows() {
            y[(i, j)] = r[(i, j - 1)];
        }
    }
    y
}

#[test]
fn dmd_recovers_a_known_linear_system() {
    let a = stable(6, 0.98, 21);
    // Several trajectories so that Y1 is well conditioned (x_{k+1} = A x_k, seed 22..).
    let mut y1 = Mat::<f64>::zeros(6, 0);
    let mut y2 = Mat::<f64>::zeros(6, 0);
    for s in 0..4 {
        let x0: Vec<f64> = random(6, 1, 22 + s).col(0).iter().copied().collect();
        let y = trajectory(a.as_ref(), &x0, 30);
        y1 = faer::concat![[y1, y.subcols(0, 29)]];
        y2 = faer::concat![[y2, y.subcols(1, 29)]];
    }
    let fit = fit_dmd(y1.as_ref(), y2.as_ref(), Truncation::default_rel()).unwrap();
    assert_eq!(fit.rank, 6);
    let cond = fit.singular_values[0] / fit.singular_values[5];
    assert!(diff(fit.k.as_ref(), a.as_ref()) <= 100.0 * EPS * cond * 120.0);
    // One trajectory: Krylov data; still exact when 6 + 1 samples span the space.
    let x0: Vec<f64> = (0..6).map(|i| 1.0 + i as f64).collect();
    let y = trajectory(a.as_ref(), &x0, 40);
    let fit = fit_dmd_shifted(y.as_ref(), Truncation::default_rel()).unwrap();
    assert_eq!(fit.rank, 6);
    let cond = fit.singular_values[0] / fit.singular_values[5];
    assert!(diff(fit.k.as_ref(), a.as_ref()) <= 100.0 * EPS * cond * 40.0);
}

#[test]
fn normal_equations_agree_with_svd_on_well_conditioned_data() {
    for seed in 0..5 {
        let y = random(20, 981, 100 + seed);
        let (y1, y2) = (y.subcols(0, 980), y.subcols(1, 980));
        let svd = fit_dmd(y1, y2, Truncation::default_rel()).unwrap();
        let ne = fit_dmd_with(
            y1,
            y2,
            FitMethod::NormalEquations {
                min_pivot_ratio_sq: 1e-10,
            },
        )
        .unwrap();
        let cond = svd.singular_values[0] / svd.singular_values[19];
        assert!(cond < 10.0, "random 20 x 980 data is well conditioned");
        // Normal equations: error ~ eps cond^2; scale by size.
        let tol = 100.0 * EPS * cond * cond * 20.0;
        assert!(diff(svd.k.as_ref(), ne.k.as_ref()) <= tol);
        assert_eq!(ne.rank, 20);
        assert!(ne.singular_values.is_empty());
    }
}

/// Checks a QR fit against the SVD fit: same rank, singular values within
/// `c eps size s_max`, `K` within `c eps size cond_r ||K||` (perturbation bound of the truncated
/// least-squares solution, `cond_r = s_1 / s_r`).
fn check_qr_fit(y1: MatRef<'_, f64>, y2: MatRef<'_, f64>, t: Truncation) {
    let svd = fit_dmd(y1, y2, t).unwrap();
    let qr = fit_dmd_qr(y1, y2, t).unwrap();
    assert_eq!(qr.rank, svd.rank);
    assert_eq!(qr.singular_values.len(), svd.singular_values.len());
    let size = y1.nrows().max(y1.ncols()) as f64;
    let smax = svd.singular_values[0];
    for (a, b) in qr.singular_values.iter().zip(&svd.singular_values) {
        assert!((a - b).abs() <= 100.0 * EPS * size * smax, "{a} vs {b}");
    }
    let cond = smax / svd.singular_values[svd.rank - 1];
    let tol = 100.0 * EPS * size * cond * svd.k.norm_max().max(1.0);
    let d = diff(qr.k.as_ref(), svd.k.as_ref());
    assert!(d <= tol, "K differs by {d} > {tol} (cond {cond:e})");
}

#[test]
fn qr_fit_gives_the_same_bits_on_every_vector_path() {
    // Every path this CPU has, forced in turn (cpu_dispatch::with_isa).
    for (m, n, seed) in [(20, 980, 31), (7, 13, 32), (1, 5, 33)] {
        let y = random(m, n + 1, seed);
        let (y1, y2) = (y.subcols(0, n), y.subcols(1, n));
        let want = fit_dmd_qr(y1, y2, Truncation::default_rel()).unwrap();
        for isa in cpu_dispatch::Isa::supported() {
            let got = cpu_dispatch::with_isa(isa, || {
                fit_dmd_qr(y1, y2, Truncation::default_rel()).unwrap()
            });
            let bits = |m: &Mat<f64>| -> Vec<u64> {
                (0..m.ncols())
                    .flat_map(|j| (0..m.nrows()).map(move |i| (i, j)))
                    .map(|(i, j)| m[(i, j)].to_bits())
                    .collect()
            };
            assert_eq!(bits(&got.k), bits(&want.k), "{isa:?}: m {m} n {n}");
            assert_eq!(got.singular_values, want.singular_values, "{isa:?}");
        }
    }
}

#[test]
fn qr_fit_agrees_with_svd_fit() {
    // Random (well conditioned) short-wide snapshots, and a known linear system.
    for (m, n, seed) in [(10, 99, 1), (15, 99, 2), (20, 980, 3), (3, 3, 4), (1, 7, 5)] {
        let y = random(m, n + 1, seed);
        check_qr_fit(y.subcols(0, n), y.subcols(1, n), Truncation::default_rel());
    }
    let a = stable(6, 0.95, 9);
    let y = random(6, 40, 10);
    let y2 = mul(a.as_ref(), y.as_ref());
    check_qr_fit(y.as_ref(), y2.as_ref(), Truncation::default_rel());
    let fit = fit_dmd_qr(y.as_ref(), y2.as_ref(), Truncation::default_rel()).unwrap();
    let cond = fit.singular_values[0] / fit.singular_values[5];
    assert!(diff(fit.k.as_ref(), a.as_ref()) <= 100.0 * EPS * cond * 40.0);
    // Different output dimension (m2 != m1).
    let y2 = random(4, 50, 11);
    let y1 = random(7, 50, 12);
    check_qr_fit(y1.as_ref(), y2.as_ref(), Truncation::default_rel());
}

#[test]
fn qr_fit_agrees_with_svd_fit_on_rank_deficient_data() {
    // Exact rank 3 of 8 (truncated by RelTol), a duplicated row, an all-zero row, and
    // Rank/AbsTol truncations; plus a tall Y1 (m1 > N), which takes the SVD path.
    let y = low_rank(8, 100, 3, 5);
    let (y1, y2) = (y.subcols(0, 99), y.subcols(1, 99));
    check_qr_fit(y1, y2, Truncation::default_rel());
    assert_eq!(
        fit_dmd_qr(y1, y2, Truncation::default_rel()).unwrap().rank,
        3
    );
    check_qr_fit(y1, y2, Truncation::Rank(2));
    check_qr_fit(y1, y2, Truncation::AbsTol(1e-6));
    let mut d = random(6, 60, 6);
    for j in 0..60 {
        d[(4, j)] = d[(1, j)];
        d[(5, j)] = 0.0;
    }
    check_qr_fit(
        d.subcols(0, 59),
        d.subcols(1, 59),
        Truncation::default_rel(),
    );
    assert_eq!(
        fit_dmd_qr_shifted(d.as_ref(), Truncation::default_rel())
            .unwrap()
            .rank,
        4
    );
    let tall = random(12, 9, 7);
    check_qr_fit(
        tall.subcols(0, 8),
        tall.subcols(1, 8),
        Truncation::default_rel(),
    );
    // Errors as for the SVD fit.
    let z = Mat::<f64>::zeros(3, 10);
    assert!(matches!(
        fit_dmd_qr(z.as_ref(), z.as_ref(), Truncation::default_rel()),
        Err(Error::RankZero { .. })
    ));
    assert!(fit_dmd_qr_shifted(z.subcols(0, 1), Truncation::default_rel()).is_err());
}

#[test]
fn normal_equations_reject_rank_deficient_data() {
    let y = low_rank(8, 100, 3, 5);
    let r = fit_dmd_with(
        y.subcols(0, 99),
        y.subcols(1, 99),
        FitMethod::NormalEquations {
            min_pivot_ratio_sq: 1e-10,
        },
    );
    assert!(matches!(r, Err(Error::IllConditioned { .. })), "{r:?}");
    // The SVD path handles it, truncating to rank 3.
    let fit = fit_dmd_shifted(y.as_ref(), Truncation::default_rel()).unwrap();
    assert_eq!(fit.rank, 3);
}

#[test]
fn input_errors() {
    let mut a = random(3, 5, 1);
    a[(1, 2)] = f64::NAN;
    assert!(matches!(
        thin_svd(a.as_ref()),
        Err(Error::NonFinite { row: 1, col: 2, .. })
    ));
    assert!(matches!(
        fit_dmd(a.as_ref(), a.as_ref(), Truncation::default_rel()),
        Err(Error::NonFinite { .. })
    ));
    assert!(matches!(
        eigen(a.subcols(0, 3)),
        Err(Error::NonFinite { .. })
    ));
    let e = Mat::<f64>::zeros(0, 4);
    assert!(matches!(
        thin_svd(e.as_ref()),
        Err(Error::EmptyInput { .. })
    ));
    assert!(matches!(
        pinv(e.as_ref(), Truncation::default_rel()),
        Err(Error::EmptyInput { .. })
    ));
    assert!(matches!(
        eigen(Mat::<f64>::zeros(0, 0).as_ref()),
        Err(Error::EmptyInput { .. })
    ));
    assert!(matches!(
        fit_dmd_shifted(random(3, 1, 2).as_ref(), Truncation::default_rel()),
        Err(Error::EmptyInput { .. })
    ));
    let b = random(3, 5, 3);
    assert!(matches!(
        fit_dmd(b.as_ref(), b.subcols(0, 4), Truncation::default_rel()),
        Err(Error::ShapeMismatch { .. })
    ));
    assert!(matches!(
        eigen(b.as_ref()),
        Err(Error::ShapeMismatch { .. })
    ));
    let k = stable(3, 0.9, 4);
    let eig = eigen(k.as_ref()).unwrap();
    assert!(matches!(
        eig.amplitudes(&[1.0, 2.0]),
        Err(Error::ShapeMismatch { .. })
    ));
    assert!(matches!(
        eig.amplitudes(&[1.0, f64::INFINITY, 0.0]),
        Err(Error::NonFinite { .. })
    ));
    assert!(matches!(
        filtered_rollout(
            k.as_ref(),
            &[1.0, 0.0, 0.0],
            3,
            FilterPolicy::Drop { tol: -1.0 }
        ),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        filtered_rollout(k.as_ref(), &[1.0, f64::NAN, 0.0], 3, FilterPolicy::None),
        Err(Error::NonFinite { .. })
    ));
}

fn check_eigen(k: MatRef<'_, f64>, eig: &Eigen) {
    let n = k.nrows();
    let kc = Mat::from_fn(n, n, |i, j| c64::new(k[(i, j)], 0.0));
    let kv = &kc * &eig.modes;
    let vl = Mat::from_fn(n, n, |i, j| eig.modes[(i, j)] * eig.eigenvalues[j]);
    let err = (&kv - &vl).norm_max();
    assert!(
        err <= 1e3 * EPS * n as f64 * k.norm_max().max(1.0),
        "K V = V L: {err}"
    );
    // Documented order and pair structure.
    for w in eig.eigenvalues.windows(2) {
        assert!(w[0].norm() >= w[1].norm());
    }
    let mut j = 0;
    while j < n {
        let l = eig.eigenvalues[j];
        if l.im == 0.0 {
            assert!((0..n).all(|i| eig.modes[(i, j)].im == 0.0));
            j += 1;
        } else {
            assert!(l.im > 0.0);
            assert_eq!(eig.eigenvalues[j + 1], l.conj());
            assert!((0..n).all(|i| eig.modes[(i, j + 1)] == eig.modes[(i, j)].conj()));
            j += 2;
        }
    }
    for j in 0..n {
        let norm: f64 = (0..n).map(|i| eig.modes[(i, j)].norm_sqr()).sum();
        assert!((norm - 1.0).abs() <= 10.0 * EPS * n as f64);
    }
}

#[test]
fn eigen_of_rotation_and_known_spectrum() {
    // Rotation by 0.3 scaled by 0.95: eigenvalues 0.95 e^{+-0.3i} (hand computation).
    let (c, s) = (0.95 * 0.3f64.cos(), 0.95 * 0.3f64.sin());
    let k = Mat::from_fn(3, 3, |i, j| {
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 0.5]][i][j]
    });
    let eig = eigen(k.as_ref()).unwrap();
    check_eigen(k.as_ref(), &eig);
    assert!((eig.eigenvalues[0] - c64::new(c, s)).norm() <= 10.0 * EPS);
    assert!((eig.eigenvalues[2] - c64::new(0.5, 0.0)).norm() <= 10.0 * EPS);
    assert!((eig.spectral_radius() - 0.95).abs() <= 10.0 * EPS);
    assert!((spectral_radius(k.as_ref()).unwrap() - 0.95).abs() <= 10.0 * EPS);
    for seed in 0..10 {
        let k = random(12, 12, 300 + seed);
        let eig = eigen(k.as_ref()).unwrap();
        check_eigen(k.as_ref(), &eig);
        let r = spectral_radius(k.as_ref()).unwrap();
        assert!((r - eig.spectral_radius()).abs() <= 1e-12 * r);
    }
}

#[test]
fn modal_and_direct_propagation_agree() {
    for seed in 0..10 {
        let k = stable(10, 1.0, 400 + seed);
        let z0: Vec<f64> = (0..10).map(|i| (i as f64 * 0.7).cos()).collect();
        let direct = rollout(k.as_ref(), &z0, 50);
        let eig = eigen(k.as_ref()).unwrap();
        let modal = rollout_modal(&eig, &z0, 50).unwrap();
        // Reconstruct z0 from the amplitudes: sum a_j v_j.
        let a = eig.amplitudes(&z0).unwrap();
        for (i, &z) in z0.iter().enumerate() {
            let zi: c64 = (0..10).map(|j| a[j] * eig.modes[(i, j)]).sum();
            assert!((zi - c64::new(z, 0.0)).norm() <= 1e-12);
        }
        // Rounding grows with cond(V) and the number of steps; random V here has cond < 1e3.
        assert!(
            diff(direct.as_ref(), modal.as_ref()) <= 1e-10,
            "seed {seed}"
        );
    }
}

#[test]
fn filtering_leaves_a_stable_rollout_unchanged() {
    let k = stable(8, 0.97, 500);
    let z0: Vec<f64> = (0..8).map(|i| 1.0 - 0.2 * i as f64).collect();
    let plain = rollout(k.as_ref(), &z0, 60);
    for policy in [
        FilterPolicy::None,
        FilterPolicy::Drop { tol: 0.0 },
        FilterPolicy::Stabilize { tol: 0.0 },
        FilterPolicy::Drop { tol: 1e-6 },
    ] {
        let f = filtered_rollout(k.as_ref(), &z0, 60, policy).unwrap();
        assert_eq!(f.n_filtered, 0, "{policy:?}");
        assert_eq!(f.eigenvalues_after, f.eigenvalues_before);
        assert!(
            diff(f.trajectory.as_ref(), plain.as_ref()) <= 1e-11,
            "{policy:?}"
        );
    }
    let none = filtered_rollout(k.as_ref(), &z0, 60, FilterPolicy::None).unwrap();
    assert_eq!(none.trajectory, plain);
}

/// K = V diag(1.05, 0.9 e^{+-0.4i}, 0.5) V^{-1} in real form, with a random V (seed 600).
fn unstable_k() -> Mat<f64> {
    let (c, s) = (0.9 * 0.4f64.cos(), 0.9 * 0.4f64.sin());
    let d = Mat::from_fn(4, 4, |i, j| {
        [
            [1.05, 0.0, 0.0, 0.0],
            [0.0, c, -s, 0.0],
            [0.0, s, c, 0.0],
            [0.0, 0.0, 0.0, 0.5],
        ][i][j]
    });
    let v = random(4, 4, 600) + Mat::<f64>::identity(4, 4) * faer::Scale(2.0);
    let vinv = v.partial_piv_lu().inverse();
    mul(mul(v.as_ref(), d.as_ref()).as_ref(), vinv.as_ref())
}

#[test]
fn filtering_bounds_an_unstable_rollout() {
    let k = unstable_k();
    let z0 = [1.0, -0.5, 0.25, 2.0];
    let steps = 200;
    let plain = filtered_rollout(k.as_ref(), &z0, steps, FilterPolicy::None).unwrap();
    assert!(
        plain.trajectory.col(steps - 1).norm_l2() > 1e3,
        "1.05^200 = 1.7e4 growth"
    );
    assert!((plain.eigenvalues_before[0] - c64::new(1.05, 0.0)).norm() <= 1e-12);

    let drop = filtered_rollout(k.as_ref(), &z0, steps, FilterPolicy::Drop { tol: 1e-3 }).unwrap();
    assert_eq!(drop.n_filtered, 1);
    assert_eq!(drop.eigenvalues_after.len(), 3);
    assert!(drop.eigenvalues_after.iter().all(|l| l.norm() < 1.0));
    // Without the 1.05 mode the remainder decays like 0.9^m.
    assert!(drop.trajectory.col(steps - 1).norm_l2() < 1e-6);
    // Drop equals the direct rollout of the filtered operator.
    let (kf, nf) = filtered_operator(k.as_ref(), FilterPolicy::Drop { tol: 1e-3 }).unwrap();
    assert_eq!(nf, 1);
    let via_kf = rollout(kf.as_ref(), &z0, 50);
    assert!(diff(via_kf.as_ref(), drop.trajectory.subcols(0, 50)) <= 1e-10);

    let stab = filtered_rollout(
        k.as_ref(),
        &z0,
        steps,
        FilterPolicy::Stabilize { tol: 1e-3 },
    )
    .unwrap();
    assert_eq!(stab.n_filtered, 1);
    assert!((stab.eigenvalues_after[0] - c64::new(1.0, 0.0)).norm() <= 1e-12);
    assert_eq!(stab.eigenvalues_after.len(), 4);
    let first = stab.trajectory.col(0).norm_l2();
    let max = (0..steps)
        .map(|s| stab.trajectory.col(s).norm_l2())
        .fold(0.0, f64::max);
    assert!(max < 10.0 * first.max(1.0), "bounded: max {max}");
    // The stabilised mode persists: the rollout tends to a constant nonzero vector.
    let last = stab.trajectory.col(steps - 1).to_owned();
    let prev = stab.trajectory.col(steps - 2).to_owned();
    assert!((&last - &prev).norm_l2() < 1e-6 && last.norm_l2() > 1e-3);
}

#[test]
fn unstable_conjugate_pair_is_filtered_together_and_stays_real() {
    // Eigenvalues 1.1 e^{+-0.5i} (unstable pair) and 0.8, 0.3 (hand construction, real block form).
    let (c, s) = (1.1 * 0.5f64.cos(), 1.1 * 0.5f64.sin());
    let d = Mat::from_fn(4, 4, |i, j| {
        [
            [c, -s, 0.0, 0.0],
            [s, c, 0.0, 0.0],
            [0.0, 0.0, 0.8, 0.0],
            [0.0, 0.0, 0.0, 0.3],
        ][i][j]
    });
    let v = random(4, 4, 700) + Mat::<f64>::identity(4, 4) * faer::Scale(2.0);
    let k = mul(
        mul(v.as_ref(), d.as_ref()).as_ref(),
        v.partial_piv_lu().inverse().as_ref(),
    );
    let z0 = [0.3, 1.0, -1.0, 0.5];
    let drop = filtered_rollout(k.as_ref(), &z0, 100, FilterPolicy::Drop { tol: 0.0 }).unwrap();
    assert_eq!(drop.n_filtered, 2);
    assert_eq!(drop.eigenvalues_after.len(), 2);
    assert!(drop.trajectory.col(99).norm_l2() < 1e-6);
    let stab =
        filtered_rollout(k.as_ref(), &z0, 100, FilterPolicy::Stabilize { tol: 0.0 }).unwrap();
    assert_eq!(stab.n_filtered, 2);
    assert!((stab.eigenvalues_after[0].norm() - 1.0).abs() <= 10.0 * EPS);
    assert_eq!(stab.eigenvalues_after[1], stab.eigenvalues_after[0].conj());
    assert!(stab.trajectory.norm_max() < 1e2);
    // Amplitudes of a pair are exact conjugates, so the sum is real by construction; cross-check against
    // the full complex modal sum, whose imaginary part must be at rounding level.
    let eig = eigen(k.as_ref()).unwrap();
    let a = eig.amplitudes(&z0).unwrap();
    assert_eq!(a[1], a[0].conj());
    let direct = rollout(k.as_ref(), &z0, 5);
    for m in 1..=5 {
        for i in 0..4 {
            let zc: c64 = (0..4)
                .map(|j| a[j] * eig.eigenvalues[j].powi(m as i32) * eig.modes[(i, j)])
                .sum();
            assert!(zc.im.abs() <= 1e-12 && (zc.re - direct[(i, m - 1)]).abs() <= 1e-10);
        }
    }
}

fn arb_matrix(max: usize) -> impl Strategy<Value = (Mat<f64>, usize)> {
    (1usize..max, 1usize..max, 1usize..max, any::<u64>()).prop_map(|(m, n, r, seed)| {
        let r = r.min(m).min(n);
        (low_rank(m, n, r, seed), r)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn prop_moore_penrose((a, r) in arb_matrix(25)) {
        let p = pinv(a.as_ref(), Truncation::default_rel()).unwrap();
        // The product of random factors has rank r exactly; cond of its nonzero part is moderate.
        prop_assert_eq!(p.rank, r);
        check_moore_penrose(a.as_ref(), &p);
    }

    #[test]
    fn prop_qr_fit_agrees_with_svd_fit((a, _r) in arb_matrix(20), extra in 0usize..30, seed in any::<u64>()) {
        // Low-rank Y1 of any shape with some extra columns; Y2 random.
        let y1 = if extra > 0 {
            let more = random(a.nrows(), extra, seed);
            Mat::from_fn(a.nrows(), a.ncols() + extra, |i, j| {
                if j < a.ncols() { a[(i, j)] } else { more[(i, j - a.ncols())] * 1e-3 }
            })
        } else {
            a.clone()
        };
        let y2 = random(3, y1.ncols(), seed ^ 0x77);
        check_qr_fit(y1.as_ref(), y2.as_ref(), Truncation::default_rel());
    }

    #[test]
    fn prop_dmd_recovers_linear_system(n in 2usize..8, seed in any::<u64>()) {
        let a = stable(n, 0.95, seed);
        let y = random(n, 3 * n, seed ^ 0x55);
        let y2 = mul(a.as_ref(), y.as_ref());
        let fit = fit_dmd(y.as_ref(), y2.as_ref(), Truncation::default_rel()).unwrap();
        prop_assert_eq!(fit.rank, n);
        let cond = fit.singular_values[0] / fit.singular_values[n - 1];
        prop_assert!(diff(fit.k.as_ref(), a.as_ref()) <= 100.0 * EPS * cond * (3 * n) as f64);
    }
}

#[test]
fn filtered_operator_reproduces_k_and_stabilized_rollout() {
    let k = unstable_k();
    let (k0, n0) = filtered_operator(k.as_ref(), FilterPolicy::None).unwrap();
    assert_eq!(n0, 0);
    // V diag(lambda) V^{-1} = K up to cond(V) eps (V = random + 2 I is well conditioned).
    assert!(diff(k0.as_ref(), k.as_ref()) <= 1e-12);
    let z0 = [1.0, -0.5, 0.25, 2.0];
    let p = FilterPolicy::Stabilize { tol: 1e-3 };
    let (ks, ns) = filtered_operator(k.as_ref(), p).unwrap();
    assert_eq!(ns, 1);
    let stab = filtered_rollout(k.as_ref(), &z0, 40, p).unwrap();
    let via = rollout(ks.as_ref(), &z0, 40);
    assert!(diff(via.as_ref(), stab.trajectory.as_ref()) <= 1e-10);
    assert!(spectral_radius(ks.as_ref()).unwrap() <= 1.0 + 1e-10);
}

#[test]
fn eigenvalues_only_match_eigen() {
    // Random 20 x 20 (complex pairs and real eigenvalues) and a rotation-plus-decay block
    // diagonal with known eigenvalues 0.9 e^{+-0.3i}, 0.5, -0.2.
    for seed in [1u64, 2, 3] {
        let k = random(20, 20, seed);
        let want = eigen(k.as_ref()).unwrap().eigenvalues;
        let got = eigenvalues(k.as_ref()).unwrap();
        assert_eq!(got.len(), 20);
        let scale = want[0].norm();
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).norm() <= 1e3 * EPS * scale, "{a} vs {b}");
            assert_eq!(a.im == 0.0, b.im == 0.0);
        }
    }
    let (c, s) = (0.9 * 0.3f64.cos(), 0.9 * 0.3f64.sin());
    let k = Mat::from_fn(4, 4, |i, j| match (i, j) {
        (0, 0) | (1, 1) => c,
        (0, 1) => -s,
        (1, 0) => s,
        (2, 2) => -0.2,
        (3, 3) => 0.5,
        _ => 0.0,
    });
    let got = eigenvalues(k.as_ref()).unwrap();
    let want = [
        c64::new(c, s),
        c64::new(c, -s),
        c64::new(0.5, 0.0),
        c64::new(-0.2, 0.0),
    ];
    for (a, b) in got.iter().zip(&want) {
        assert!((a - b).norm() <= 10.0 * EPS, "{a} vs {b}");
    }
}
