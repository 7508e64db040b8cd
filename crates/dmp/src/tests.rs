//! Tests of fitting, generalisation and the RK4 integrator on synthetic demos.

use faer::Mat;
use proptest::prelude::*;

use crate::dmp::{basis_layout, normalised_basis};
use crate::{Dmp, DmpParams, Error, FitMethod, ForcingScaling};

/// Minimum-jerk time profile `m(s) = 10 s^3 - 15 s^4 + 6 s^5` (Flash and Hogan 1985).
fn min_jerk(s: f64) -> f64 {
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// A smooth 2-D curve ending at the origin, inside [-1, 1]^2, with a non-zero start velocity,
/// sampled at T points (like a LASA letter after the protocol's scaling).
fn curve(t: usize) -> Mat<f64> {
    Mat::from_fn(2, t, |i, k| {
        let s = k as f64 / (t - 1) as f64;
        let env = 1.0 - min_jerk(s);
        if i == 0 {
            env * (-0.9 + 0.3 * (6.0 * s).sin())
        } else {
            env * 0.7 * (4.0 * s).cos()
        }
    })
}

/// Mean over steps of the per-step MSE (mean over dimensions) of `pred` against `demo`
/// columns `1..`.
fn mean_step_mse(pred: &Mat<f64>, demo: &Mat<f64>) -> f64 {
    let (n, steps) = (pred.nrows(), pred.ncols());
    let mut s = 0.0;
    for j in 0..steps {
        for i in 0..n {
            let r = pred[(i, j)] - demo[(i, j + 1)];
            s += r * r / n as f64;
        }
    }
    s / steps as f64
}

fn col(m: &Mat<f64>, j: usize) -> Vec<f64> {
    (0..m.nrows()).map(|i| m[(i, j)]).collect()
}

const DT: f64 = 0.01;

#[test]
fn reproduces_smooth_2d_demo() {
    let demo = curve(100);
    let dmp = Dmp::fit(demo.as_ref(), DT, &DmpParams::new().check().unwrap()).unwrap();
    let pred = dmp.reconstruct(&col(&demo, 0), 99);
    let mse = mean_step_mse(&pred, &demo);
    // Measured 8.3e-9 with the defaults (50 basis functions, least squares, 4 RK4 substeps).
    assert!(mse < 1e-7, "mean per-step MSE {mse:e}");
    // Least squares beats locally weighted regression at the same basis size (measured
    // LWR: 2.2e-6, 270x worse), the reason it is the default.
    let lwr = Dmp::fit(
        demo.as_ref(),
        DT,
        &DmpParams::new().fit_method(FitMethod::Lwr).check().unwrap(),
    )
    .unwrap();
    let mse_lwr = mean_step_mse(&lwr.reconstruct(&col(&demo, 0), 99), &demo);
    assert!(mse_lwr > 10.0 * mse, "LWR {mse_lwr:e} vs LS {mse:e}");
    assert_eq!(dmp.start(), &col(&demo, 0)[..]);
    assert_eq!(dmp.goal(), &col(&demo, 99)[..]);
    assert_eq!(dmp.weights().nrows(), 2);
    assert_eq!(dmp.weights().ncols(), 50);
    assert_eq!(dmp.scaled_dims(), &[true, true]);
    assert!((dmp.tau() - 0.99).abs() < 1e-15);
}

#[test]
fn reconstruct_is_rollout_without_the_start() {
    let demo = curve(60);
    let dmp = Dmp::fit(demo.as_ref(), DT, &DmpParams::new().check().unwrap()).unwrap();
    let y0 = [0.1, -0.2];
    let r = dmp.reconstruct(&y0, 30);
    let full = dmp.rollout(&y0, dmp.goal(), 31);
    assert_eq!(col(&full, 0), y0.to_vec());
    for j in 0..30 {
        assert_eq!(col(&r, j), col(&full, j + 1));
    }
    assert_eq!(dmp.rollout(&y0, dmp.goal(), 0).ncols(), 0);
}

#[test]
fn generalises_affinely_to_new_start_and_goal() {
    // With f scaled by (g - y0) and z0 scaled alike, the equations are invariant under
    // y -> g' + s (y - g), s = (g' - y0') / (g - y0) per dimension: the new rollout is the old
    // one mapped affinely, and it settles on the new goal.
    let demo = curve(100);
    let dmp = Dmp::fit(demo.as_ref(), DT, &DmpParams::new().check().unwrap()).unwrap();
    let steps = 300;
    let base = dmp.rollout(dmp.start(), dmp.goal(), steps);
    let (y0n, gn) = ([0.4, 1.5], [-0.7, 0.3]);
    let new = dmp.rollout(&y0n, &gn, steps);
    for d in 0..2 {
        let s = (gn[d] - y0n[d]) / (dmp.goal()[d] - dmp.start()[d]);
        for j in 0..steps {
            let expect = gn[d] + s * (base[(d, j)] - dmp.goal()[d]);
            assert!((new[(d, j)] - expect).abs() < 1e-10, "d {d} j {j}");
        }
        assert!((new[(d, steps - 1)] - gn[d]).abs() < 1e-4);
    }
}

#[test]
fn minimum_jerk_demo_and_its_generalisation() {
    // A minimum-jerk reach is affine in its end points, so the DMP's affine generalisation of
    // it must be the minimum-jerk reach between the new end points.
    let t = 100;
    let (a, b) = ([0.8, -0.5], [0.0, 0.0]);
    let mj = |a: [f64; 2], b: [f64; 2]| {
        Mat::from_fn(2, t, |i, k| {
            a[i] + (b[i] - a[i]) * min_jerk(k as f64 / (t - 1) as f64)
        })
    };
    let demo = mj(a, b);
    let dmp = Dmp::fit(demo.as_ref(), DT, &DmpParams::new().check().unwrap()).unwrap();
    let mse = mean_step_mse(&dmp.reconstruct(&a, t - 1), &demo);
    // Measured 8.7e-10.
    assert!(mse < 1e-8, "min-jerk reproduction MSE {mse:e}");
    let (a2, b2) = ([-0.3, 0.9], [0.5, -0.4]);
    let target = mj(a2, b2);
    let pred = dmp.rollout(&a2, &b2, t);
    let mut worst = 0.0f64;
    for j in 0..t {
        for i in 0..2 {
            worst = worst.max((pred[(i, j)] - target[(i, j)]).abs());
        }
    }
    // Measured 9.1e-5.
    assert!(worst < 5e-4, "new min-jerk max error {worst:e}");
}

/// Max-norm distance between two rollouts.
fn dist(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    (a - b).norm_max()
}

#[test]
fn rk4_converges_with_order_four() {
    let demo = curve(100);
    let dmp = Dmp::fit(demo.as_ref(), DT, &DmpParams::new().check().unwrap()).unwrap();
    let y0 = col(&demo, 0);
    let reference = dmp.with_substeps(256).reconstruct(&y0, 99);
    let errs: Vec<f64> = [1, 2, 4, 8]
        .iter()
        .map(|&s| dist(&dmp.with_substeps(s).reconstruct(&y0, 99), &reference))
        .collect();
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        // Halving the step of a fourth-order method divides the error by 2^4 = 16 (measured
        // errors 5.5e-7, 3.2e-8, 1.9e-9, 1.2e-10: ratios 17.1, 16.5, 16.3).
        assert!(
            (12.0..21.0).contains(&ratio),
            "errors {errs:?}, ratio {ratio}"
        );
    }
}

#[test]
fn one_step_ahead_forcing_is_the_trap() {
    // Evaluating the forcing term at the next sample's phase for every stage (instead of each
    // stage's own phase) is a first-order error in dt that substeps cannot remove.
    let demo = curve(100);
    let dmp = Dmp::fit(demo.as_ref(), DT, &DmpParams::new().check().unwrap()).unwrap();
    let y0 = col(&demo, 0);
    let good = mean_step_mse(&dmp.reconstruct(&y0, 99), &demo);
    let trap = mean_step_mse(&dmp.reconstruct_one_step_ahead(&y0, 99), &demo);
    // Measured: 2.7e-5 with 4 and with 64 substeps, against 8.3e-9 for the correct RK4.
    let trap_fine = mean_step_mse(
        &dmp.with_substeps(64).reconstruct_one_step_ahead(&y0, 99),
        &demo,
    );
    assert!(trap > 100.0 * good, "trap {trap:e}, correct {good:e}");
    assert!(
        trap_fine > 100.0 * good,
        "trap with 64 substeps {trap_fine:e}"
    );
}

#[test]
fn small_goal_span_falls_back_to_unit_scale() {
    // Dimension 1 returns to its start: g - y0 = 0, so (g - y0) scaling would erase its
    // forcing term. It is fitted and replayed with scale 1 instead.
    let t = 100;
    let demo = Mat::from_fn(2, t, |i, k| {
        let s = k as f64 / (t - 1) as f64;
        if i == 0 {
            1.0 - min_jerk(s)
        } else {
            0.5 * (std::f64::consts::PI * min_jerk(s)).sin()
        }
    });
    let dmp = Dmp::fit(demo.as_ref(), DT, &DmpParams::new().check().unwrap()).unwrap();
    assert_eq!(dmp.scaled_dims(), &[true, false]);
    let mse = mean_step_mse(&dmp.reconstruct(dmp.start(), t - 1), &demo);
    // Measured 9.8e-9.
    assert!(mse < 1e-7, "reproduction MSE {mse:e}");
    let r = dmp.rollout(&[1.05, 0.03], dmp.goal(), 400);
    assert!(r.norm_max().is_finite());
    assert!((r[(1, 399)] - dmp.goal()[1]).abs() < 1e-6);
    // Unit scaling everywhere: no dimension is scaled.
    let unit = Dmp::fit(
        demo.as_ref(),
        DT,
        &DmpParams::new()
            .scaling(ForcingScaling::Unit)
            .check()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(unit.scaled_dims(), &[false, false]);
}

#[test]
fn typed_errors() {
    let p = DmpParams::new().check().unwrap();
    let d = curve(10);
    assert_eq!(
        Dmp::fit(Mat::<f64>::zeros(0, 10).as_ref(), DT, &p).unwrap_err(),
        Error::EmptyDemo
    );
    assert_eq!(
        Dmp::fit(curve(3).as_ref(), DT, &p).unwrap_err(),
        Error::DemoTooShort { samples: 3, min: 4 }
    );
    for dt in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            Dmp::fit(d.as_ref(), dt, &p),
            Err(Error::InvalidDt(_))
        ));
    }
    let mut bad = d.clone();
    bad[(1, 7)] = f64::NAN;
    assert!(matches!(
        Dmp::fit(bad.as_ref(), DT, &p),
        Err(Error::NonFiniteDemo { row: 1, col: 7, .. })
    ));
}

#[test]
#[should_panic(expected = "`y0` has 3 entries, the DMP has 2 dimensions")]
fn wrong_start_length_panics() {
    let dmp = Dmp::fit(curve(20).as_ref(), DT, &DmpParams::new().check().unwrap()).unwrap();
    let _ = dmp.reconstruct(&[0.0, 0.0, 0.0], 5);
}

#[test]
fn basis_layout_and_normalisation() {
    let (c, h) = basis_layout(5, 2.0);
    // Centres at evenly spaced times: c_i = exp(-alpha_x i / (n - 1)).
    for (i, ci) in c.iter().enumerate() {
        assert!((ci - (-2.0 * i as f64 / 4.0).exp()).abs() < 1e-15);
    }
    // Each Gaussian has fallen to exp(-1) at the next centre.
    for i in 0..4 {
        assert!(((-h[i] * (c[i + 1] - c[i]).powi(2)).exp() - (-1.0f64).exp()).abs() < 1e-14);
    }
    assert_eq!(h[4], h[3]);
    // The normalised basis sums to x, also far from every centre (no 0/0).
    let (c, h) = basis_layout(300, 1.0);
    let mut out = vec![0.0; 300];
    for x in [1.0, 0.5, 1e-3, 0.0] {
        normalised_basis(x, &c, &h, &mut out);
        let s: f64 = out.iter().sum();
        assert!((s - x).abs() <= 1e-14, "x {x} sum {s}");
    }
}

#[test]
fn single_basis_function_works() {
    let demo = curve(50);
    let dmp = Dmp::fit(
        demo.as_ref(),
        DT,
        &DmpParams::new().n_basis(1).check().unwrap(),
    )
    .unwrap();
    let r = dmp.rollout(dmp.start(), dmp.goal(), 500);
    assert!((r[(0, 499)] - dmp.goal()[0]).abs() < 1e-6);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Whatever the start, goal and settings, the rollout settles on the goal: the phase
    /// decays, the forcing term vanishes with it, and the critically damped spring remains.
    #[test]
    fn rollouts_converge_to_the_goal(
        y0 in prop::array::uniform2(-2.0f64..2.0),
        g in prop::array::uniform2(-2.0f64..2.0),
        n_basis in 1usize..80,
        unit in any::<bool>(),
        lwr in any::<bool>(),
        t in 10usize..120,
    ) {
        let p = DmpParams::new()
            .n_basis(n_basis)
            .scaling(if unit { ForcingScaling::Unit } else { ForcingScaling::GoalSpan })
            .fit_method(if lwr { FitMethod::Lwr } else { FitMethod::LeastSquares })
            .substeps(1)
            .check()
            .unwrap();
        let dmp = Dmp::fit(curve(t).as_ref(), DT, &p).unwrap();
        let r = dmp.rollout(&y0, &g, 10 * t);
        for d in 0..2 {
            let e = (r[(d, 10 * t - 1)] - g[d]).abs();
            prop_assert!(e < 1e-7, "dim {} final error {:e}", d, e);
        }
    }
}

#[test]
fn a_run_steps_like_the_rollout_recovers_from_a_push_and_samples_any_rate() {
    let demo = curve(200);
    let dmp = Dmp::fit(demo.as_ref(), 0.01, &DmpParams::new().check().unwrap()).unwrap();
    let (y0, g) = (col(&demo, 0), col(&demo, 199));
    let r = dmp.rollout(&y0, &g, 400);
    let mut run = dmp.run(&y0, &g, 0.01);
    for j in 1..400 {
        let y = run.step().to_vec();
        // Same operations: the same bits.
        assert_eq!(y, col(&r, j), "sample {j}");
    }
    // A push at mid-motion: the run continues from the pushed position and arrives.
    let mut run = dmp.run(&y0, &g, 0.01);
    for j in 1..2000 {
        let mut y = run.step().to_vec();
        if j == 100 {
            y[0] += 0.1;
            run.set_position(&y);
        }
    }
    let end = run.position();
    assert!((end[0] - g[0]).hypot(end[1] - g[1]) < 1e-6, "{end:?}");
    // Ten times the output rate: every 10th sample close to the rollout's.
    let mut run = dmp.run(&y0, &g, 0.001);
    let mut worst = 0.0f64;
    for j in 1..=1990 {
        let y = run.step().to_vec();
        if j % 10 == 0 {
            let q = col(&r, j / 10);
            worst = worst.max((y[0] - q[0]).hypot(y[1] - q[1]));
        }
    }
    assert!(worst < 1e-6, "{worst}");
    assert!(run.phase() < 1.0 && run.phase() > 0.0);
}
