use super::errors::{centred_errors, explicit_errors};
use super::*;
use crate::{ProtocolParams, CENTRED_MAX_COND, CERTIFIED_MAX_STEP_SUM};
use metrics::Measured;

fn letters() -> (Protocol, Vec<Letter>) {
    // Two synthetic shapes (the crate example's): a line in x, a sine in y.
    let shapes: Vec<lasa::Shape> = ["Angle", "Sine"]
        .iter()
        .map(|&name| lasa::Shape {
            name: name.into(),
            demos: vec![lasa::Demo {
                pos: Mat::from_fn(2, 1000, |i, j| {
                    let s = 1.0 - j as f64 / 999.0;
                    if i == 0 {
                        10.0 * s
                    } else {
                        5.0 * (3.0 * s).sin()
                    }
                }),
                vel: Mat::zeros(2, 1000),
                acc: Mat::zeros(2, 1000),
                t: (0..1000).map(|j| j as f64 * 0.01).collect(),
                dt: 0.01,
            }],
        })
        .collect();
    let protocol = ProtocolParams {
        shapes: vec!["Angle".into(), "Sine".into()],
        ..Default::default()
    }
    .check()
    .unwrap();
    let letters = protocol.prepare(&shapes).unwrap();
    (protocol, letters)
}

#[test]
fn noisy_pedmd_fit_is_the_explicit_stacked_least_squares() {
    // Reference: the stack written out by hand, every sample of the letter perturbed by
    // sigma z, z from ChaCha8(seed) on the letter's stream, copy by copy, sample by sample,
    // component by component (the draws of aDMD's noisy-codes fit), lifted, shifted within
    // each copy, and K = Y2 pinv(Y1) by the truncated SVD.
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let (protocol, letters) = letters();
    let noisy = metrics::NoisyFitParams {
        copies: 10,
        sigma: 0.015,
        seed: 7,
        column_budget: None,
    }
    .check()
    .unwrap();
    // The synthetic letter, and a real one (LASA's GShape under the default protocol).
    let real = ProtocolParams::default()
        .check()
        .unwrap()
        .prepare(&lasa_shapes())
        .unwrap();
    let gshape = real.iter().find(|l| l.name == "GShape").unwrap();
    for (degree, letter) in [(3, &letters[0]), (4, &letters[0]), (3, gshape), (4, gshape)] {
        let method = PolyEdmdParams::new(degree)
            .truncation(protocol.params().truncation)
            .check()
            .unwrap();
        let x = letter.traj.as_ref();
        let (n, t) = (x.nrows(), x.ncols());
        let model = fit_pedmd_letter(&method, letter, PedmdFit::Noisy(noisy)).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        rng.set_stream(metrics::stream_for_name(&letter.name));
        let mut blocks = vec![x.to_owned()];
        for _ in 0..10 {
            let mut c = Mat::<f64>::zeros(n, t);
            for j in 0..t {
                for i in 0..n {
                    let z: f64 = rand_distr::StandardNormal.sample(&mut rng);
                    c[(i, j)] = x[(i, j)] + 0.015 * z;
                }
            }
            blocks.push(c);
        }
        let dict = &model.dictionary;
        let k = dict.len();
        let mut y1 = Mat::<f64>::zeros(k, 11 * (t - 1));
        let mut y2 = Mat::<f64>::zeros(k, 11 * (t - 1));
        for (b, blk) in blocks.iter().enumerate() {
            let g = dict.lift(blk.as_ref()).unwrap();
            y1.subcols_mut(b * (t - 1), t - 1)
                .copy_from(g.subcols(0, t - 1));
            y2.subcols_mut(b * (t - 1), t - 1)
                .copy_from(g.subcols(1, t - 1));
        }
        let reference =
            koopman_linalg::fit_dmd(y1.as_ref(), y2.as_ref(), protocol.params().truncation)
                .unwrap();
        let s = &reference.singular_values;
        let cond = s[0] / s[s.len() - 1];
        // The Gram route's first-order error bound, eps cond^2 (or exact: the stack route).
        let tol = (100.0 * f64::EPSILON * cond * cond).max(1e-12);
        let d = (&model.fit.k - &reference.k).norm_max() / reference.k.norm_max();
        assert!(d <= tol, "degree {degree}: K differs by {d:e} > {tol:e}");
        // Below the certification threshold the fit is the stack itself, bit for bit
        // (measured: the synthetic letter's degree 4, cond 2.1e4; elsewhere <= 1.6e-11).
        if cond > koopman_linalg::GRAM_MAX_COND {
            assert_eq!(d, 0.0);
        }
        assert_eq!(model.fit.rank, reference.rank);
        // The clean fit differs: the copies do enter.
        let clean = method.fit(x).unwrap();
        assert!((&clean.fit.k - &reference.k).norm_max() > 1e3 * tol);
    }
    // The evaluation over every letter uses exactly this fit, over all T samples.
    let results = evaluate_pedmd_fit(
        &protocol,
        &letters,
        3,
        FilterPolicy::None,
        PedmdFit::Noisy(noisy),
    )
    .unwrap();
    assert!(results.iter().all(|r| r.samples == letters[0].traj.ncols()));
}

#[test]
fn reconstructions_match_the_table_path_and_single_rollouts() {
    let (protocol, letters) = letters();
    for degree in [3, 4] {
        let plain = evaluate_pedmd(&protocol, &letters, degree, FilterPolicy::None).unwrap();
        let with =
            evaluate_pedmd_with_reconstructions(&protocol, &letters, degree, FilterPolicy::None)
                .unwrap();
        assert_eq!(plain.len(), with.len());
        for ((p, (r, rec)), letter) in plain.iter().zip(&with).zip(&letters) {
            assert_eq!(p, r, "same results as evaluate_pedmd");
            let x = letter.traj.as_ref();
            let t = x.ncols();
            let model = PolyEdmdParams::new(degree).check().unwrap().fit(x).unwrap();
            let k = model.dictionary.len();
            assert_eq!(rec.eigenvalues_before.len(), k);
            assert_eq!(rec.eigenvalues_after, rec.eigenvalues_before);
            assert_eq!(rec.noisy.len(), protocol.sampler().params().count);
            // Every stored reconstruction equals, bit for bit, the batched rollout of its
            // start alone (rows of the kernel are independent; the kernel itself is checked
            // against `reconstruct` in poly-edmd).
            let ics = std::iter::once(&rec.single).chain(&rec.noisy);
            for m in ics {
                assert_eq!((m.nrows(), m.ncols()), (2, t));
                let x0 = m.subcols(0, 1);
                let mut alone = Mat::<f64>::zeros(2, t);
                alone.col_mut(0).copy_from(x0.col(0));
                model
                    .rollout_batch(x0, t - 1, |s, z| {
                        alone[(0, s)] = z[(0, 1)];
                        alone[(1, s)] = z[(0, 2)];
                    })
                    .unwrap();
                assert_eq!(m, &alone, "{}", letter.name);
            }
            assert_eq!(rec.single[(0, 0)], x[(0, 0)]);
            // The single error recomputed from the stored reconstruction.
            let e = metrics::e_pred(rec.single.subcols(1, t - 1), x.subcols(1, t - 1));
            let (a, b) = (e.sum().unwrap(), r.single.pred.sum().unwrap());
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1e-300), "{a} vs {b}");
        }
    }
}

/// The letter's inputs to [`letter_errors`]: filtered-free model, `x_1`, noisy ICs, truth.
fn inputs(
    protocol: &Protocol,
    letter: &Letter,
    degree: usize,
) -> (PolyEdmdModel, Vec<f64>, Mat<f64>, Mat<f64>) {
    let x = letter.traj.as_ref();
    let model = PolyEdmdParams::new(degree)
        .truncation(protocol.params().truncation)
        .check()
        .unwrap()
        .fit(x)
        .unwrap();
    let truth = model.dictionary.lift(x.subcols(1, x.ncols() - 1)).unwrap();
    let ics = protocol
        .sampler()
        .sample_column(x, 0, metrics::stream_for_name(&letter.name))
        .unwrap();
    let x1 = (0..x.nrows()).map(|i| x[(i, 0)]).collect();
    (model, x1, ics, truth)
}

/// Relative difference of two finite noisy aggregates (sum and mean).
fn rel_diff(a: Measured, b: Measured) -> f64 {
    let (a, b) = (a.finite().unwrap(), b.finite().unwrap());
    assert_eq!(a.steps, b.steps);
    let r = |x: f64, y: f64| (x - y).abs() / y.abs().max(f64::MIN_POSITIVE);
    r(a.sum, b.sum).max(r(a.mean, b.mean))
}

/// The fit's `cond_r`, as tested by [`letter_errors`].
fn cond(model: &PolyEdmdModel) -> f64 {
    let s = &model.fit.singular_values;
    s[0] / s[model.fit.rank - 1]
}

/// Checks the centred route against the explicit one for every well-conditioned letter
/// (`cond_r <= CENTRED_MAX_COND`, the ones `letter_errors` sends to it) and degree 3 and 4,
/// and that `letter_errors` takes it; returns the largest relative difference of the noisy
/// aggregates and the number of letters compared.
fn compare_routes(protocol: &Protocol, letters: &[Letter]) -> (f64, usize) {
    let (mut worst, mut compared) = (0.0f64, 0);
    for degree in [3, 4] {
        for letter in letters {
            let (model, x1, ics, truth) = inputs(protocol, letter, degree);
            if cond(&model) > CENTRED_MAX_COND {
                continue;
            }
            compared += 1;
            let explicit = explicit_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
            let centred = centred_errors(
                &model,
                &x1,
                ics.as_ref(),
                truth.as_ref(),
                CERTIFIED_MAX_STEP_SUM,
            )
            .unwrap()
            .expect("certified");
            assert_eq!(centred.single, explicit.single, "{}", letter.name);
            assert_eq!(centred.single_traj, explicit.single_traj, "{}", letter.name);
            let chosen =
                letter_errors(protocol.params(), &model, &x1, ics.as_ref(), truth.as_ref())
                    .unwrap();
            assert_eq!(chosen, centred, "{}", letter.name);
            for (c, e) in [
                (centred.noisy.pred, explicit.noisy.pred),
                (centred.noisy.lin, explicit.noisy.lin),
            ] {
                worst = worst.max(rel_diff(c, e));
            }
        }
    }
    (worst, compared)
}

fn lasa_shapes() -> Vec<lasa::Shape> {
    let lasa = lasa::Lasa::open_default().expect("LASA dataset (run `cargo xtask fetch-data`)");
    lasa.single_stroke().expect("LASA files")
}

#[test]
fn centred_route_matches_the_explicit_one_on_lasa() {
    // The 26 LASA letters under the default protocol (the table's inputs), all but the two
    // `Line` fits well conditioned. Tolerance 1e-9 relative (the table's reproducibility
    // target); measured worst 1.7e-11.
    let protocol = ProtocolParams::default().check().unwrap();
    let letters = protocol.prepare(&lasa_shapes()).unwrap();
    let (worst, compared) = compare_routes(&protocol, &letters);
    assert_eq!(compared, 50);
    assert!(worst <= 1e-9, "{worst:e}");
}

#[test]
fn centred_route_matches_the_explicit_one_with_tiny_errors() {
    // Noise sigma 1e-7 instead of 0.05: the noisy errors are then ~1e-14 of the squared
    // norms that the uncentred form `tr(S_m) - 2 y.K^m s + c ||y||^2` would cancel; the
    // centred form has none. What remains is the rounding of the mean, amplified by K^m and
    // coherent over the 100 ICs (`centred_errors`: ~ eps ||K^m|| ||zb|| / ||e_m||): measured
    // worst 2.5e-9 (Angle, degree 4, cond_r 3.8e5; 2.2e-9 against a double-double
    // reference, where the explicit route is off by 3e-10), tolerance 1e-8.
    let protocol = ProtocolParams {
        noise_sigma: 1e-7,
        ..Default::default()
    }
    .check()
    .unwrap();
    let letters = protocol.prepare(&lasa_shapes()).unwrap();
    let (worst, compared) = compare_routes(&protocol, &letters);
    assert_eq!(compared, 50);
    assert!(worst <= 1e-8, "{worst:e}");
}

#[test]
fn route_thresholds_are_parameters() {
    // On well-conditioned LASA letters the defaults take the centred route; a
    // centred_max_cond of 1 or a certified_max_step_sum below every step's total sends them to
    // the explicit route.
    let protocol = ProtocolParams {
        shapes: vec!["GShape".into(), "Angle".into()],
        ..Default::default()
    }
    .check()
    .unwrap();
    let letters = protocol.prepare(&lasa_shapes()).unwrap();
    let forced = [
        ProtocolParams {
            centred_max_cond: 1.0,
            ..protocol.params().clone()
        },
        ProtocolParams {
            certified_max_step_sum: f64::MIN_POSITIVE,
            ..protocol.params().clone()
        },
    ];
    let mut centred_used = 0;
    for letter in &letters {
        let (model, x1, ics, truth) = inputs(&protocol, letter, 3);
        let explicit = explicit_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
        let centred = centred_errors(
            &model,
            &x1,
            ics.as_ref(),
            truth.as_ref(),
            CERTIFIED_MAX_STEP_SUM,
        )
        .unwrap();
        let default_route =
            letter_errors(protocol.params(), &model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
        if cond(&model) <= CENTRED_MAX_COND && centred.is_some() {
            centred_used += 1;
            assert_eq!(Some(&default_route), centred.as_ref());
            // The routes differ in rounding, so the explicit result is recognisable.
            assert_ne!(default_route, explicit, "{}", letter.name);
        }
        for p in &forced {
            let got = letter_errors(p, &model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
            assert_eq!(got, explicit, "{}: {p:?}", letter.name);
        }
    }
    assert_eq!(centred_used, 2, "both letters must take the centred route");
}

#[test]
fn ill_conditioned_and_uncertified_letters_take_the_explicit_route() {
    let protocol = ProtocolParams::default().check().unwrap();
    let letters = protocol.prepare(&lasa_shapes()).unwrap();
    // The straight Line: cond_r > CENTRED_MAX_COND, explicit route.
    let line = letters.iter().find(|l| l.name == "Line").unwrap();
    let (model, x1, ics, truth) = inputs(&protocol, line, 4);
    assert!(cond(&model) > CENTRED_MAX_COND);
    let explicit = explicit_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
    let got = letter_errors(protocol.params(), &model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
    assert_eq!(got, explicit);
    // A well-conditioned letter with K scaled up: by 30 the rollouts stay finite but the
    // step totals pass the certificate's bound (1e250) before step 99; by 1e4 they
    // overflow. Neither may certify, and `letter_errors` must return the explicit result,
    // with its exact divergence typing.
    let gshape = letters.iter().find(|l| l.name == "GShape").unwrap();
    for (scale, diverges) in [(30.0, false), (1e4, true)] {
        let (mut model, x1, ics, truth) = inputs(&protocol, gshape, 3);
        assert!(cond(&model) <= CENTRED_MAX_COND);
        model.fit.k = Mat::from_fn(model.fit.k.nrows(), model.fit.k.ncols(), |i, j| {
            scale * model.fit.k[(i, j)]
        });
        let centred = centred_errors(
            &model,
            &x1,
            ics.as_ref(),
            truth.as_ref(),
            CERTIFIED_MAX_STEP_SUM,
        )
        .unwrap();
        assert!(centred.is_none(), "scale {scale}: must not certify");
        let explicit = explicit_errors(&model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
        let got =
            letter_errors(protocol.params(), &model, &x1, ics.as_ref(), truth.as_ref()).unwrap();
        // Debug text: the diverged single reconstruction holds NaN (never `==`).
        assert_eq!(format!("{got:?}"), format!("{explicit:?}"));
        for noisy in [got.noisy.lin, got.noisy.pred] {
            assert_eq!(noisy.is_diverged(), diverges, "scale {scale}: {noisy:?}");
            if let Measured::Diverged(d) = noisy {
                assert_eq!((d.diverged, d.total), (100, 100));
                assert!(d.first_step > 1, "{d:?}");
            }
        }
    }
}

#[test]
fn filtered_eigenvalues_are_reported() {
    let (protocol, letters) = letters();
    let policy = FilterPolicy::Stabilize { tol: 1e-6 };
    let with = evaluate_pedmd_with_reconstructions(&protocol, &letters, 3, policy).unwrap();
    for (r, rec) in &with {
        assert_eq!(rec.eigenvalues_after.len(), rec.eigenvalues_before.len());
        let unstable = rec
            .eigenvalues_before
            .iter()
            .filter(|l| l.norm() > 1.0 + 1e-6)
            .count();
        assert_eq!(r.n_filtered, unstable);
        assert!(rec.eigenvalues_after.iter().all(|l| l.norm() <= 1.0 + 1e-6));
    }
}
