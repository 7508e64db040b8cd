//! Polynomial eDMD on real LASA data: every single-stroke letter, degree-1 agreement with DMD,
//! and reproducible noisy errors. Letters are prepared as in `docs/protocol.md` (demo 1, every
//! 10th sample, divided by the max |pos| over the shape's 7 demos).

use faer::Mat;
use koopman_linalg::{FilterPolicy, Truncation};
use metrics::{aggregate_mean, e_pred, stream_for_name, Measured, NoisyIcParams};
use poly_edmd::PolyEdmdParams;

const TRUNCATION: Truncation = Truncation::RelTol(1e-10);

fn letter(shape: &lasa::Shape) -> Mat<f64> {
    let all: Vec<_> = shape.demos.iter().map(|d| d.pos.as_ref()).collect();
    let scaling = delay_coordinates::scale_by_max_abs(&all).expect("scaling");
    let sub = delay_coordinates::subsample(shape.demos[0].pos.as_ref(), 10).expect("subsample");
    scaling.apply(sub.as_ref())
}

fn shapes() -> Vec<lasa::Shape> {
    lasa::Lasa::open_default()
        .expect("LASA data")
        .single_stroke()
        .expect("26 shapes")
}

#[test]
fn pedmd_3_and_4_run_on_all_26_letters() {
    let shapes = shapes();
    assert_eq!(shapes.len(), 26);
    for shape in &shapes {
        let x = letter(shape);
        assert_eq!((x.nrows(), x.ncols()), (2, 100), "{}", shape.name);
        for (degree, k) in [(3, 10), (4, 15)] {
            let model = PolyEdmdParams::new(degree)
                .truncation(TRUNCATION)
                .check()
                .unwrap()
                .fit(x.as_ref())
                .unwrap_or_else(|e| panic!("{} degree {degree}: {e}", shape.name));
            assert_eq!(model.dictionary.len(), k);
            assert_eq!((model.fit.k.nrows(), model.fit.k.ncols()), (k, k));
            // Least squares: when no direction is truncated, the one-step residual of K cannot
            // exceed that of the identity map (persistence), which is a feasible K.
            let y = model.dictionary.lift(x.as_ref()).unwrap();
            let (y1, y2) = (y.subcols(0, 99), y.subcols(1, 99));
            if model.fit.rank == k {
                let res_k = (y2 - &model.fit.k * y1).norm_l2();
                let res_id = (y2 - y1).norm_l2();
                assert!(
                    res_k <= res_id * (1.0 + 1e-8),
                    "{} degree {degree}: residual {res_k} > persistence {res_id}",
                    shape.name
                );
            }
            let r = model
                .reconstruct(&[x[(0, 0)], x[(1, 0)]], 99, FilterPolicy::None)
                .unwrap();
            assert_eq!((r.measurement.nrows(), r.measurement.ncols()), (2, 99));
            // Either a finite error or a typed divergence; never a NaN error value.
            match e_pred(r.measurement.as_ref(), x.subcols(1, 99)) {
                Measured::Finite(e) => assert!(e.sum.is_finite() && e.sum >= 0.0),
                Measured::Diverged(d) => assert!(d.first_step >= 1 && d.first_step <= 99),
            }
        }
    }
}

#[test]
fn degree_one_is_dmd_on_one_and_x_for_a_real_letter() {
    let shapes = shapes();
    let shape = shapes.iter().find(|s| s.name == "Sine").expect("Sine");
    let x = letter(shape);
    let model = PolyEdmdParams::new(1)
        .truncation(TRUNCATION)
        .check()
        .unwrap()
        .fit(x.as_ref())
        .unwrap();
    let aug = Mat::from_fn(
        3,
        x.ncols(),
        |i, j| if i == 0 { 1.0 } else { x[(i - 1, j)] },
    );
    let dmd = koopman_linalg::fit_dmd_shifted(aug.as_ref(), TRUNCATION).unwrap();
    let diff = (&model.fit.k - &dmd.k).norm_max();
    assert!(
        diff <= 1e-10 * dmd.k.norm_max().max(1.0),
        "K differs by {diff}"
    );
    let r = model
        .reconstruct(&[x[(0, 0)], x[(1, 0)]], 99, FilterPolicy::None)
        .unwrap();
    let want = koopman_linalg::rollout(dmd.k.as_ref(), &[1.0, x[(0, 0)], x[(1, 0)]], 99);
    assert!((&r.lifted - &want).norm_max() <= 1e-9 * want.norm_max().max(1.0));
}

fn noisy_e_pred(x: &Mat<f64>, degree: usize, seed: u64) -> Measured {
    let model = PolyEdmdParams::new(degree)
        .truncation(TRUNCATION)
        .check()
        .unwrap()
        .fit(x.as_ref())
        .unwrap();
    let sampler = NoisyIcParams {
        seed,
        ..NoisyIcParams::default()
    }
    .check()
    .unwrap();
    let ics = sampler
        .sample(&[x[(0, 0)], x[(1, 0)]], stream_for_name("Angle"))
        .unwrap();
    let errs: Vec<Measured> = (0..ics.ncols())
        .map(|c| {
            let r = model
                .reconstruct(&[ics[(0, c)], ics[(1, c)]], 99, FilterPolicy::None)
                .unwrap();
            e_pred(r.measurement.as_ref(), x.subcols(1, 99))
        })
        .collect();
    aggregate_mean(&errs)
}

#[test]
fn noisy_errors_are_reproducible_with_the_same_seed() {
    let shapes = shapes();
    let x = letter(shapes.iter().find(|s| s.name == "Angle").expect("Angle"));
    let a = noisy_e_pred(&x, 3, 11);
    let b = noisy_e_pred(&x, 3, 11);
    let c = noisy_e_pred(&x, 3, 12);
    assert_eq!(a, b, "same seed must give bit-identical noisy errors");
    assert_ne!(a, c, "a different seed must change the noisy errors");
}
