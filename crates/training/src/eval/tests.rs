use super::codes::encode_blocks;
use super::fit::fit_pairs;
use super::*;
use crate::config::EvalConfig;
use crate::data::noise_rng;
use crate::Error;
use autoencoder::Autoencoder;
use autoencoder::AutoencoderConfig;
use faer::{Mat, MatRef};
use koopman_linalg::{FilterPolicy, StableFit, Truncation};
use rand_distr::{Distribution, StandardNormal};

fn model() -> Autoencoder {
    let config = AutoencoderConfig::default().check().expect("valid");
    Autoencoder::new(&config, 3).expect("model")
}

/// A planar spiral of `t` samples, delay-embedded with the default 20 delays (`42 x (t - 20)`).
fn spiral(t: usize) -> Mat<f64> {
    let x = Mat::from_fn(2, t, |i, j| {
        let u = j as f64 / (t - 1) as f64;
        let r = 1.0 - 0.8 * u;
        if i == 0 {
            r * (6.0 * u).cos()
        } else {
            r * (6.0 * u).sin()
        }
    });
    delay_coordinates::embed(x.as_ref(), 20).expect("embeds")
}

/// `max |a - b| / max |b|`.
fn rel_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    let (mut d, mut s) = (0.0f64, 0.0f64);
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            d = d.max((a[(i, j)] - b[(i, j)]).abs());
            s = s.max(b[(i, j)].abs());
        }
    }
    d / s
}

fn run(
    xd: MatRef<'_, f64>,
    kfit: KFit,
    noisy: &EvalConfig,
    route: FitRoute,
) -> (DemoFit, StableFit, FitRoute) {
    let model = model();
    let f = DemoFitParams {
        kfit,
        noisy: *noisy,
        stream: 11,
        stable_rho_max: Some(1.0),
        route,
        ..DemoFitParams::default()
    }
    .check()
    .expect("valid")
    .fit(&model, xd)
    .expect("fits");
    let stable = f.stable.clone().expect("stable fit asked").stable;
    let route = f.route;
    (f, stable, route)
}

#[test]
fn observables_are_the_codes_then_the_state_rows() {
    let model = model();
    let xd = spiral(60);
    let codes = model.encode_mat(xd.as_ref()).expect("encodes");
    let z = observables(&model, xd.as_ref(), 2).expect("observables");
    assert_eq!(z.shape(), (codes.nrows() + 2, xd.ncols()));
    assert_eq!(z.subrows(0, codes.nrows()), codes);
    assert_eq!(z.subrows(codes.nrows(), 2), xd.subrows(0, 2));
    assert_eq!(observables(&model, xd.as_ref(), 0).expect("codes"), codes);
}

#[test]
fn state_inclusive_fit_predicts_a_linear_system_exactly() {
    // x_{t+1} = A x_t (a damped rotation): the state rows of Y2 are A times those of Y1, so the
    // least-squares K on [codes; x] (Y1 of full row rank: 22 x 79) predicts the state part
    // with zero residual in exact arithmetic, whatever the (random) codes. Reference: the
    // normal equations' unique solution has state rows [0 A].
    let (c, s) = (0.05f64.cos(), 0.05f64.sin());
    let a = [[0.995 * c, -0.995 * s], [0.995 * s, 0.995 * c]];
    let mut x = Mat::<f64>::zeros(2, 100);
    x[(0, 0)] = 1.0;
    for j in 1..100 {
        for i in 0..2 {
            x[(i, j)] = a[i][0] * x[(0, j - 1)] + a[i][1] * x[(1, j - 1)];
        }
    }
    let xd = delay_coordinates::embed(x.as_ref(), 20).expect("embeds");
    let model = model();
    let fit = DemoFitParams {
        state: StateRows::oldest(2),
        stream: 1,
        ..DemoFitParams::default()
    }
    .check()
    .expect("valid")
    .fit(&model, xd.as_ref())
    .expect("fits");
    assert!(fit.stable.is_none());
    let dim = model.config().get().latent_dim + 2;
    assert_eq!(fit.fit.k.shape(), (dim, dim));
    assert_eq!(fit.codes.nrows(), dim);
    let z = &fit.codes;
    let next = &fit.fit.k * z.subcols(0, z.ncols() - 1);
    let mut worst = 0.0f64;
    for j in 0..next.ncols() {
        for i in 0..2 {
            worst = worst.max((next[(dim - 2 + i, j)] - x[(i, j + 1)]).abs());
        }
    }
    assert!(worst < 1e-8, "one-step state residual {worst}");
    // The codes' own rows are only approximated: not exact (the encoder is random).
    let mut code_res = 0.0f64;
    for j in 0..next.ncols() {
        code_res = code_res.max((next[(0, j)] - z[(0, j + 1)]).abs());
    }
    assert!(code_res > worst, "codes {code_res} vs state {worst}");
}

#[test]
fn gram_route_agrees_with_the_stacked_svd() {
    // The protocol's shape (80 delay states, 10 copies), a long demo with a budget (3 copies of
    // weight 10/3), and a clean fit: whenever the Gram route is certified, K, the stable K and
    // the singular values match the stack's truncated SVD to the bound of the squared
    // conditioning, eps cond^2 (the normal equations' first-order error).
    let cases = [
        (100, KFit::NoisyCodes, None),
        (300, KFit::NoisyCodes, Some(800)),
        (100, KFit::Clean, None),
    ];
    let mut gram_used = 0;
    for (t, kfit, budget) in cases {
        let xd = spiral(t);
        let noisy = EvalConfig {
            noisy_fit_column_budget: budget,
            ..EvalConfig::default()
        };
        let (fa, sa, route) = run(xd.as_ref(), kfit, &noisy, FitRoute::Gram);
        let (fb, sb, stack) = run(xd.as_ref(), kfit, &noisy, FitRoute::Stack);
        assert_eq!(stack, FitRoute::Stack);
        let s = &fb.fit.singular_values;
        let cond = s[0] / s[s.len() - 1];
        assert_eq!(
            route == FitRoute::Gram,
            cond <= GRAM_MAX_COND / (1.0 + 1e-6)
        );
        if route == FitRoute::Stack {
            assert_eq!(fa.fit.k, fb.fit.k, "the fallback is the stack route");
            continue;
        }
        gram_used += 1;
        let tol = 100.0 * f64::EPSILON * cond * cond;
        let dk = rel_diff(fa.fit.k.as_ref(), fb.fit.k.as_ref());
        assert!(dk <= tol, "T = {t} {kfit:?}: K differs by {dk:e} > {tol:e}");
        let ds = rel_diff(sa.k.as_ref(), sb.k.as_ref());
        assert!(ds <= 10.0 * tol, "stable K differs by {ds:e}");
        assert_eq!((sa.n_clipped, sa.method), (sb.n_clipped, sb.method));
        assert_eq!(fa.fit.rank, fb.fit.rank);
        for (a, b) in fa.fit.singular_values.iter().zip(s) {
            assert!((a - b).abs() <= tol * s[0], "singular value {a} vs {b}");
        }
        assert_eq!(fa.codes, fb.codes);
    }
    assert!(gram_used >= 2, "the noisy cases must take the Gram route");
}

#[test]
fn gram_max_cond_chooses_the_route_and_is_checked() {
    // The protocol's shape takes the Gram route at the default; a max_cond of 1 forces the
    // stack's SVD (the same K as FitRoute::Stack); values below 1 and NaN are rejected.
    let model = model();
    let xd = spiral(100);
    let params = |gram_max_cond: f64| DemoFitParams {
        kfit: KFit::NoisyCodes,
        stream: 11,
        gram_max_cond,
        ..DemoFitParams::default()
    };
    let fit = |p: DemoFitParams| {
        p.check()
            .expect("valid")
            .fit(&model, xd.as_ref())
            .expect("fits")
    };
    assert_eq!(fit(params(GRAM_MAX_COND)).route, FitRoute::Gram);
    let forced = fit(params(1.0));
    assert_eq!(forced.route, FitRoute::Stack);
    let stack = fit(DemoFitParams {
        route: FitRoute::Stack,
        ..params(GRAM_MAX_COND)
    });
    assert_eq!(forced.fit.k, stack.fit.k);
    for bad in [-0.1, 0.5, f64::NAN] {
        assert!(matches!(
            params(bad).check(),
            Err(Error::Linalg(koopman_linalg::Error::InvalidParameter {
                what: "max_cond",
                ..
            }))
        ));
    }
}

#[test]
fn rank_deficient_codes_fall_back_to_the_stack() {
    // A constant demo: every code column is the same, G has rank 1, so the Gram route is not
    // certified and the result is exactly the stack's rank-1 truncated fit.
    let xd = Mat::from_fn(42, 30, |i, _| 0.01 * i as f64);
    let noisy = EvalConfig::default();
    let (fa, sa, route) = run(xd.as_ref(), KFit::Clean, &noisy, FitRoute::Gram);
    let (fb, sb, _) = run(xd.as_ref(), KFit::Clean, &noisy, FitRoute::Stack);
    assert_eq!(route, FitRoute::Stack);
    assert_eq!(fa.fit.rank, 1);
    assert_eq!(fa.fit.k, fb.fit.k);
    assert_eq!(fa.fit.singular_values, fb.fit.singular_values);
    assert_eq!(sa.k, sb.k);
}

#[test]
fn blocks_are_the_codes_of_the_clean_states_and_of_each_noisy_copy() {
    // Reference: the noisy copies drawn copy by copy, state by state, component by component
    // from ChaCha8(seed, stream), all of them encoded in one `encode_mat` call.
    let model = model();
    let xd = spiral(40);
    let (nd, n) = (xd.nrows(), xd.ncols());
    let noisy = EvalConfig {
        noisy_fit_copies: 3,
        ..EvalConfig::default()
    };
    let mut rng = noise_rng(noisy.noisy_fit_seed, 5);
    let mut copies = Mat::<f64>::zeros(nd, 3 * n);
    for c in 0..3 {
        for j in 0..n {
            for i in 0..nd {
                let z: f64 = StandardNormal.sample(&mut rng);
                copies[(i, c * n + j)] = xd[(i, j)] + noisy.noisy_fit_sigma * z;
            }
        }
    }
    let want_clean = model.encode_mat(xd.as_ref()).expect("encodes");
    let want_noisy = model.encode_mat(copies.as_ref()).expect("encodes");
    let codes = encode_blocks(&model, xd.as_ref(), 3, &noisy, 5, 1.0, StateRows::oldest(0))
        .expect("encodes");
    assert_eq!(codes.block(0).to_owned(), want_clean);
    for c in 0..3 {
        assert_eq!(
            codes.block(c + 1).to_owned(),
            want_noisy.as_ref().subcols(c * n, n).to_owned()
        );
    }
}

#[test]
fn a_budget_that_keeps_every_copy_changes_nothing() {
    // The protocol: 80 states, budget 800 -> exactly 10 copies of weight 1, bit for bit.
    let xd = spiral(100);
    assert_eq!(xd.ncols(), 80);
    let budget = EvalConfig {
        noisy_fit_column_budget: Some(DEFAULT_NOISY_COLUMN_BUDGET),
        ..EvalConfig::default()
    };
    let (fa, sa, _) = run(xd.as_ref(), KFit::NoisyCodes, &budget, FitRoute::Gram);
    let none = EvalConfig::default();
    let (fb, sb, _) = run(xd.as_ref(), KFit::NoisyCodes, &none, FitRoute::Gram);
    assert_eq!(fa.fit.k, fb.fit.k);
    assert_eq!(sa.k, sb.k);
}

#[test]
fn unchanged_shortcut_is_the_stable_fit() {
    // With every |lambda| <= rho_max the shortcut returns what `fit_dmd_stable_from` returns
    // (the plain K, unchanged), up to the rounding of the eigenvalue-only spectral radius;
    // with a small rho_max the clipping path runs and bounds the radius.
    let model = model();
    let xd = spiral(100);
    let noisy = EvalConfig::default();
    let params = |rho_max: f64| DemoFitParams {
        kfit: KFit::NoisyCodes,
        noisy,
        stream: 11,
        stable_rho_max: Some(rho_max),
        ..DemoFitParams::default()
    };
    let fit = |rho_max: f64| {
        params(rho_max)
            .check()
            .expect("valid")
            .fit(&model, xd.as_ref())
            .expect("fits")
            .stable
            .expect("stable fit asked")
    };
    // Just above the radius, so rounding cannot make either path clip.
    let rho = fit(1.0).eigenvalues[0].norm() * (1.0 + 1e-9);
    let p = fit_pairs(
        &model,
        xd.as_ref(),
        KFit::NoisyCodes,
        Truncation::default_rel(),
        &noisy,
        11,
        FitRoute::Gram,
        GramRoute::default(),
        StateRows::oldest(0),
    )
    .expect("fits");
    let reference = koopman_linalg::fit_dmd_stable_from(&p.fit, p.y1.as_ref(), p.y2.as_ref(), rho)
        .expect("stable fit");
    let shortcut = fit(rho);
    assert_eq!(
        shortcut.stable.method,
        koopman_linalg::StableMethod::Unchanged
    );
    assert_eq!(shortcut.stable.k, reference.k);
    assert_eq!(shortcut.stable.n_clipped, reference.n_clipped);
    assert!((shortcut.stable.spectral_radius - reference.spectral_radius).abs() <= 1e-12);
    let clipped = fit(0.5 * rho);
    assert!(clipped.stable.n_clipped > 0);
    assert!(clipped.stable.spectral_radius <= 0.5 * rho * (1.0 + 1e-9));
    for bad in [1.5, 0.0, f64::NAN] {
        assert!(matches!(
            params(bad).check(),
            Err(Error::Linalg(
                koopman_linalg::Error::InvalidParameter { .. }
            ))
        ));
    }
    let bad_sigma = DemoFitParams {
        noisy: EvalConfig {
            noisy_fit_sigma: -1.0,
            ..EvalConfig::default()
        },
        ..params(1.0)
    };
    assert!(matches!(
        bad_sigma.check(),
        Err(Error::InvalidConfig { .. })
    ));
}

/// One synthetic letter as the protocol prepares it (T = 100, d = 20, scaled by its max
/// |pos| = 10): a line in x, a sine in y; the default noisy-IC sampler.
fn letter() -> (
    Mat<f64>,
    delay_coordinates::Scaling,
    metrics::NoisyIcSampler,
) {
    let traj = Mat::from_fn(2, 100, |i, j| {
        let s = 1.0 - (10 * j) as f64 / 999.0;
        if i == 0 {
            s
        } else {
            0.5 * (3.0 * s).sin()
        }
    });
    let scaling = delay_coordinates::Scaling::new(10.0).expect("scaling");
    let sampler = metrics::NoisyIcParams::default().check().expect("sampler");
    (traj, scaling, sampler)
}

#[test]
fn demo_horizon_scores_every_sample_like_pedmd() {
    // Horizon::Demo: the reconstruction spans all T samples (the first window's d + 1 are the
    // inputs), E sums the N_d - 1 predicted samples d + 1 .. T - 1 (checked against the
    // stored reconstruction), and the literature metrics compare all T; Horizon::Windows is
    // the paper's N_d-sample span.
    let model = model();
    let (traj, scaling, sampler) = letter();
    let x = traj.as_ref();
    let (t, d) = (x.ncols(), 20);
    let demo = Demo {
        name: "Angle",
        traj: x,
        delays: d,
        scaling: &scaling,
        dt: 0.1,
        sampler: &sampler,
    };
    for readout in [Readout::StateInclusive, Readout::Decoder, Readout::Linear] {
        let settings = EvalSettings {
            kfit: KFit::NoisyCodes,
            policy: FilterPolicy::None,
            truncation: Truncation::default_rel(),
            noisy: EvalConfig {
                noisy_fit_sigma: 0.015,
                ..EvalConfig::default()
            },
            stable_rho_max: None,
            readout,
        };
        let (r, rec) = evaluate_demo(&model, &demo, &settings, Horizon::Demo).expect("evaluates");
        assert_eq!(r.samples, t);
        assert_eq!(rec.single.ncols(), t);
        assert_eq!(rec.single.subcols(0, d + 1), x.subcols(0, d + 1));
        assert!(rec.noisy.iter().all(|m| m.ncols() == t));
        let e = r.single.pred.finite().expect("finite");
        assert_eq!(e.steps, t - d - 1);
        let mut sum = 0.0;
        for j in d + 1..t {
            let mut sq = 0.0;
            for i in 0..2 {
                sq += (rec.single[(i, j)] - x[(i, j)]).powi(2);
            }
            sum += sq / 2.0;
        }
        assert!(
            (sum - e.sum).abs() <= 1e-12 * e.sum.max(1e-300),
            "{sum} vs {}",
            e.sum
        );
        assert!(r.literature.is_some());
        let (w, wrec) =
            evaluate_demo(&model, &demo, &settings, Horizon::Windows).expect("evaluates");
        assert_eq!(w.samples, t - d);
        assert_eq!(wrec.single.ncols(), t - d);
        assert_eq!(w.single.pred.finite().expect("finite").steps, t - d - 1);
        // The paper's horizon scores the windows' oldest samples: its reconstruction starts
        // with the first window's oldest sample and predicts samples 1 .. N_d - 1.
        assert_eq!(wrec.single.col(0), x.col(0));
        // Deterministic: the same demo gives the same result.
        let (again, _) =
            evaluate_demo(&model, &demo, &settings, Horizon::Windows).expect("evaluates");
        assert_eq!(again, w);
    }
}

#[test]
fn noisy_copies_rule() {
    assert_eq!(noisy_copies(80, 10, Some(800)), 10);
    assert_eq!(noisy_copies(79, 10, Some(800)), 10); // ceil(10.1) capped
    assert_eq!(noisy_copies(90, 10, Some(800)), 9);
    assert_eq!(noisy_copies(400, 10, Some(800)), 2);
    assert_eq!(noisy_copies(980, 10, Some(800)), 1);
    assert_eq!(noisy_copies(5000, 10, Some(800)), 1);
    assert_eq!(noisy_copies(80, 3, Some(800)), 3);
    assert_eq!(noisy_copies(980, 10, None), 10);
    assert_eq!(noisy_copies(980, 0, Some(800)), 0);
}

#[test]
fn the_codes_fit_and_errors_do_not_depend_on_the_threads() {
    // The fit forks its two encoder calls on the caller's pool: one thread runs them one after
    // the other, two concurrently; the codes, both fits and the whole evaluation are the same
    // bits either way.
    let model = model();
    let xd = spiral(100);
    let noisy = EvalConfig::default();
    let (traj, scaling, sampler) = letter();
    let demo = Demo {
        name: "Angle",
        traj: traj.as_ref(),
        delays: 20,
        scaling: &scaling,
        dt: 0.1,
        sampler: &sampler,
    };
    let settings = EvalSettings {
        kfit: KFit::NoisyCodes,
        policy: FilterPolicy::None,
        truncation: Truncation::default_rel(),
        noisy,
        stable_rho_max: Some(1.0),
        readout: Readout::StateInclusive,
    };
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            assert_eq!(rayon::current_num_threads(), threads);
            let codes = encode_blocks(&model, xd.as_ref(), 10, &noisy, 5, 1.0, StateRows::none())
                .expect("encodes");
            let (fit, stable, _) = run(xd.as_ref(), KFit::NoisyCodes, &noisy, FitRoute::Gram);
            let (r, rec) =
                evaluate_demo(&model, &demo, &settings, Horizon::Demo).expect("evaluates");
            (
                codes.clean().to_owned(),
                codes.copies().to_owned(),
                fit.fit.k,
                stable.k,
                r,
                rec.single,
                rec.noisy,
            )
        })
    };
    let (one, two) = (on(1), on(FIT_THREADS));
    assert_eq!(one.0, two.0);
    assert_eq!(one.1, two.1);
    assert_eq!(one.2, two.2);
    assert_eq!(one.3, two.3);
    assert_eq!(one.4, two.4);
    assert_eq!(one.5, two.5);
    assert_eq!(one.6, two.6);
}

#[test]
fn the_fit_label_names_the_stable_fit_and_the_filter() {
    // The method names of Table 1 (`aDMD[state_inclusive, stable_fit, sigma 0.015]`,
    // `aDMD[decoder, drop, sigma 0.05]`) and the combination neither row uses.
    assert_eq!(fit_label(true, FilterName::None), "stable_fit");
    assert_eq!(fit_label(false, FilterName::Drop), "drop");
    assert_eq!(fit_label(false, FilterName::None), "none");
    assert_eq!(
        fit_label(true, FilterName::Stabilize),
        "stable_fit+stabilize"
    );
}
