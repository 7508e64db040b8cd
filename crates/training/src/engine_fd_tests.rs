//! The native engine's gradient against central finite differences of its own loss, on the real
//! training problem: the protocol's 7 LASA training letters (T = 100, d = 20, 80 delay states
//! each), at the initial weights, after 1 000 epochs and after 6 000 epochs (a partly trained
//! model), on clean and noise-augmented batches, with every factorisation tier of the fit forced
//! in turn (and the truncated-rank paths).
//!
//! The oracle is independent of the backward code: the loss value [`NativeEngine::forward`]
//! evaluated at perturbed parameters, always with the SVD forward (`Solver::Svd`: accurate to
//! `eps cond(Y1)`; every tier computes the same mathematical `K = Y2 pinv_r(Y1)`, and the Gram
//! tiers' forwards are only `eps cond(Y1)^2` accurate, which on the clean codes, `cond(Y1)` ~ 1e5,
//! would be FD noise, not signal). Only the forward is shared with the code under test, and the
//! forward's value was checked against an independent implementation (least squares by QR plus
//! reverse-mode autodiff: the loss at the seed-0 initial weights equal to 1e-11).
//!
//! Which tiers are forced where: QR and SVD on every batch; the Gram tiers (Cholesky of `W`,
//! eigen-decomposition of `W`) only on batches whose every letter has
//! `cond(Y1) <= DEFAULT_GRAM_MAX_COND` (their accuracy certificate, the same test `Solver::Auto`
//! applies before it picks them): elsewhere their forward is not an accurate `K`, and `Auto`
//! never takes them. The test asserts that every tier was checked somewhere.
//!
//! Stencil: fourth order, `(f(-2h) - 8 f(-h) + 8 f(h) - f(2h)) / 12h` at `h = H` (parameter
//! units; measured on these letters, the truncation error is below ~1e-6 relative from h = 3e-5
//! down, while larger steps meet the loss's high curvature: 1e-5 relative at 1e-4, 1e-3 at 1e-3).
//! Its round-off is the loss's own rounding noise `nu` divided by `h`: the clean codes' `K` has a
//! spectral radius above 1 and `cond(Y1)` ~ 1e5, so the 79-step rollouts amplify rounding and one
//! loss evaluation is only good to ~1e-9 relative at a trained model (thousands of ulps). `nu` is
//! *measured* along each direction from three fourth differences at a step of `NOISE_H` (where the
//! smooth part is ~`NOISE_H^4 f''''`, far below rounding): for independent rounding of standard
//! deviation `nu`, `Delta^4 L` has standard deviation `sqrt(70) nu`, and the stencil's round-off
//! has `ROUNDOFF_GAIN nu / H`. The tolerance is therefore
//! `|analytic - fd| <= REL_TOL * max(|analytic|, |fd|) + NOISE_SIGMAS * ROUNDOFF_GAIN * nu / H`,
//! with `REL_TOL = 1e-5` (the bar). A probe that misses it at `H` is measured again at
//! `H / 2` (round-off allowance doubled), and again at `H / 4` and `H / 8` while it still misses
//! and the round-off stays below `MAX_NOISE_SHARE` of the derivative: where the loss's curvature
//! makes the stencil's truncation error matter, successive estimates differ, and the last two's
//! difference `|fd(h) - fd(h/2)|` (about 15 times the truncation error left at `h / 2`, for a
//! fourth-order stencil in its asymptotic range) is added to the tolerance; an analytic value
//! outside that spread fails. (Measured after the Box-Muller training noise moved the 6 000-epoch
//! model: on the clean batch enc0.weight[337], enc1.weight[20] and
//! enc1.bias[1], derivatives of about 3e10, missed at `H / 2` by 9e-4 relative with the three
//! tiers' backward formulas agreeing to 1e-9, and passed at `H / 4`: the stencil was not yet
//! in its asymptotic range at `H / 2` there.) (Measured: at 6 000 epochs on the
//! clean batch, enc2.bias[16] gave fd -696.3618 at `H` and -696.3426 at `H / 2`, converging on
//! the value -696.3380 that the QR, SVD and automatic tiers, three different backward formulas,
//! agree on to 2e-8.) A probe whose
//! round-off allowance (plus that spread) exceeds
//! `MAX_NOISE_SHARE` of the derivative is still required to agree, but counts as uninformative;
//! at most a tenth of the probes may be (measured: 6 of 1584, all on the clean batch at 6 000
//! epochs, small entries of the last encoder layer), so the check never passes on noise.

use super::*;
use crate::config::RunConfig;
use crate::data::TrainingData;
use crate::trainer::Trainer;
use autoencoder::AutoencoderConfig;
use koopman_autodiff::{FitMethod, Solver};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Relative agreement required between analytic and finite-difference derivatives.
const REL_TOL: f64 = 1e-5;
/// Finite-difference step (parameter units; unit-norm directions).
const H: f64 = 3e-5;
/// Standard deviation of the stencil's round-off in units of `nu / H`: `sqrt(1 + 64 + 64 + 1) / 12`.
const ROUNDOFF_GAIN: f64 = 0.9501;
/// Halvings of the step a probe that misses may take (`H / 2`, `H / 4`, `H / 8`).
const MAX_HALVINGS: usize = 3;
/// Step of the fourth difference that measures the loss's rounding noise.
const NOISE_H: f64 = 1e-9;
/// Standard deviations of round-off allowed.
const NOISE_SIGMAS: f64 = 5.0;
/// Largest share of `max(|analytic|, |fd|)` the round-off allowance may take (beyond it the
/// check is reported as uninformative, and the test fails).
const MAX_NOISE_SHARE: f64 = 1e-3;

/// The protocol's 7 training letters at T = 100 (80 delay states of dimension 42 each).
fn letters() -> TrainingData {
    let lasa = lasa::Lasa::open_default().expect("LASA dataset (run `cargo xtask fetch-data`)");
    let shapes = lasa.single_stroke().expect("LASA files");
    let protocol = protocol::ProtocolParams::default()
        .check()
        .expect("protocol");
    let letters = protocol.prepare(&shapes).expect("letters");
    TrainingData::from_trajectories(
        &letters
            .iter()
            .filter(|l| l.train)
            .map(|l| (l.name.clone(), l.traj.as_ref()))
            .collect::<Vec<_>>(),
        protocol.params().delays,
    )
    .expect("data")
}

/// One derivative compared.
#[derive(Debug)]
struct Probe {
    what: String,
    analytic: f64,
    fd: f64,
    /// The round-off allowance `NOISE_SIGMAS ROUNDOFF_GAIN nu / h` of the step `fd` used.
    noise: f64,
    /// `|fd(h) - fd(h/2)|` of the last halving when the probe was measured again, else 0.
    spread: f64,
}

impl Probe {
    fn scale(&self) -> f64 {
        self.analytic.abs().max(self.fd.abs())
    }
    fn tol(&self) -> f64 {
        REL_TOL * self.scale() + self.noise + self.spread
    }
    /// The part of the tolerance the finite differences' own uncertainty takes.
    fn fd_uncertainty(&self) -> f64 {
        self.noise + self.spread
    }
}

/// Probes `theta`'s gradient: per tensor, `entries` single entries (the largest-gradient entry
/// first, then random ones) and `dirs` random unit directions inside the tensor.
fn probe(
    eng: &mut NativeEngine,
    oracle: &mut NativeEngine,
    theta: &[f64],
    x: MatRef<'_, f64>,
    entries: usize,
    dirs: usize,
    seed: u64,
) -> Vec<Probe> {
    let mut grad = vec![0.0; eng.n_params()];
    eng.loss_and_grad(theta, x, None, &mut grad).expect("loss");
    let ranges = eng.param_ranges().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    let mut t = theta.to_vec();
    let eval = |eng: &mut NativeEngine, t: &[f64]| eng.forward(t, x).expect("loss").total;
    let eng = oracle;
    for (name, r) in &ranges {
        let n = r.len();
        // Directions: unit vectors e_i and random unit vectors, both within the tensor.
        let mut directions: Vec<(String, Vec<f64>)> = Vec::new();
        let imax = (0..n)
            .max_by(|&a, &b| grad[r.start + a].abs().total_cmp(&grad[r.start + b].abs()))
            .expect("non-empty tensor");
        let mut picks = vec![imax];
        while picks.len() < entries.min(n) {
            let i = rng.random_range(0..n);
            if !picks.contains(&i) {
                picks.push(i);
            }
        }
        for i in picks {
            let mut d = vec![0.0; n];
            d[i] = 1.0;
            directions.push((format!("{name}[{i}]"), d));
        }
        for k in 0..dirs {
            let mut d: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let norm = d.iter().map(|v| v * v).sum::<f64>().sqrt();
            d.iter_mut().for_each(|v| *v /= norm);
            directions.push((format!("{name} direction {k}"), d));
        }
        for (what, d) in directions {
            let analytic: f64 = d.iter().zip(&grad[r.clone()]).map(|(a, b)| a * b).sum();
            let mut at = |c: f64| {
                for (k, dk) in d.iter().enumerate() {
                    t[r.start + k] = theta[r.start + k] + c * dk;
                }
                let v = eval(eng, &t);
                t[r.clone()].copy_from_slice(&theta[r.clone()]);
                v
            };
            let stencil = |at: &mut dyn FnMut(f64) -> f64, h: f64| {
                (at(-2.0 * h) - 8.0 * at(-h) + 8.0 * at(h) - at(2.0 * h)) / (12.0 * h)
            };
            let fd = stencil(&mut at, H);
            let q = NOISE_H;
            // Three fourth differences (centred at 0, q, 2q) from 7 evaluations: their RMS over
            // sqrt(70) estimates the rounding noise's standard deviation.
            let f: Vec<f64> = (-2..=4).map(|k| at(f64::from(k) * q)).collect();
            let ms: f64 = (0..3)
                .map(|c| {
                    let d = f[c] - 4.0 * f[c + 1] + 6.0 * f[c + 2] - 4.0 * f[c + 3] + f[c + 4];
                    d * d
                })
                .sum::<f64>()
                / 3.0;
            let nu = (ms / 70.0).sqrt();
            let mut p = Probe {
                what,
                analytic,
                fd,
                noise: NOISE_SIGMAS * ROUNDOFF_GAIN * nu / H,
                spread: 0.0,
            };
            // Truncation check: a probe that misses is measured again at half the step, up to
            // `MAX_HALVINGS` times while it still misses and the round-off allowance stays an
            // informative share of the derivative; `spread` is the last two estimates'
            // difference.
            let mut h = H;
            for _ in 0..MAX_HALVINGS {
                if (p.analytic - p.fd).abs() <= p.tol()
                    || p.fd_uncertainty() > MAX_NOISE_SHARE * p.scale()
                {
                    break;
                }
                h /= 2.0;
                let fd_half = stencil(&mut at, h);
                eprintln!(
                    "  re-measured {}: analytic {analytic:.10e}, fd({:.1e}) {:.10e}, fd({h:.1e}) {fd_half:.10e}",
                    p.what,
                    2.0 * h,
                    p.fd
                );
                p.spread = (p.fd - fd_half).abs();
                p.fd = fd_half;
                p.noise *= 2.0;
            }
            out.push(p);
        }
    }
    out
}

/// Every tier forced in turn (and the automatic choice), at full rank and truncated.
fn fit_settings() -> Vec<(&'static str, KoopmanFitParams)> {
    use koopman_autodiff::Truncation;
    let full = Truncation::RelTol(1e-10);
    vec![
        ("auto", KoopmanFitParams::new(full)),
        (
            "cholesky",
            KoopmanFitParams::new(full).solver(Solver::Cholesky),
        ),
        ("qr", KoopmanFitParams::new(full).solver(Solver::Qr)),
        (
            "gram-eigen",
            KoopmanFitParams::new(full).solver(Solver::GramEigen),
        ),
        ("svd", KoopmanFitParams::new(full).solver(Solver::Svd)),
        (
            "gram-eigen rank 12",
            KoopmanFitParams::new(Truncation::Rank(12)).solver(Solver::GramEigen),
        ),
        (
            "svd rank 12",
            KoopmanFitParams::new(Truncation::Rank(12)).solver(Solver::Svd),
        ),
    ]
}

/// `cond(Y1)` of every trajectory's codes in the engine's last forward.
fn code_conds(eng: &NativeEngine) -> Vec<f64> {
    let mut out = Vec::new();
    for g in &eng.groups {
        let y = g.dec_in.as_ref().subrows(0, g.ntot);
        for t in &g.trajs {
            let y1 = y.subrows(t.off, t.len - 1).transpose().to_owned();
            let s = y1.singular_values().expect("svd");
            out.push(s[0] / s[s.len() - 1]);
        }
    }
    out
}

/// Tallies over every probe.
#[derive(Debug, Default)]
struct Tally {
    /// Probes compared.
    checked: usize,
    /// Probes whose round-off allowance exceeded `MAX_NOISE_SHARE` (still required to agree
    /// within their tolerance, but not counted as evidence).
    uninformative: usize,
    /// Worst `|analytic - fd| / max(|analytic|, |fd|)` over the informative probes, per batch.
    worst_clean: f64,
    worst_noisy: f64,
    /// Informative probes off by more than `REL_TOL` relative (they pass on their measured
    /// round-off allowance), per batch.
    over_rel_clean: usize,
    over_rel_noisy: usize,
    /// The methods the fits took.
    methods: Vec<FitMethod>,
    failures: Vec<String>,
}

/// Runs every fit setting on clean and noisy batches at `model`.
fn check_point(
    label: &str,
    model: &Autoencoder,
    data: &TrainingData,
    cfg: &RunConfig,
    tally: &mut Tally,
) {
    let mut theta = Vec::new();
    read_theta(model, &mut theta).expect("theta");
    let engine = |lengths: &[usize]| {
        NativeEngine::new(model, lengths, cfg.loss, cfg.truncation)
            .expect("engine")
            .with_threads(1)
            .expect("threads")
    };
    for (batch, sigma) in [("clean", 0.0), ("noisy", cfg.noise.sigma)] {
        let mut xv = Vec::new();
        data.noisy_into(sigma, cfg.seed, 1, &mut xv);
        let nd = data.state_dim();
        let mut auto = engine(data.lengths());
        auto.forward(
            &theta,
            MatRef::from_row_major_slice(&xv, data.total_states(), nd),
        )
        .expect("loss");
        let conds = code_conds(&auto);
        // The letters on which the Gram tiers are certified accurate (cond(Y1) <= gram_max_cond).
        let mut offs = vec![0];
        for n in data.lengths() {
            offs.push(offs.last().expect("offsets") + n);
        }
        let gram_ok: Vec<usize> = (0..conds.len())
            .filter(|&i| conds[i] <= koopman_autodiff::DEFAULT_GRAM_MAX_COND)
            .collect();
        eprintln!(
            "{label} {batch}: cond(Y1) {:?}, auto fits {:?}",
            conds.iter().map(|c| format!("{c:.2e}")).collect::<Vec<_>>(),
            auto.fits()
        );
        for (tier, params) in fit_settings() {
            let gram = matches!(params.solver, Solver::Cholesky | Solver::GramEigen);
            let letters: Vec<usize> = if gram {
                gram_ok.clone()
            } else {
                (0..conds.len()).collect()
            };
            if letters.is_empty() {
                continue;
            }
            let lengths: Vec<usize> = letters.iter().map(|&i| data.lengths()[i]).collect();
            let rows: Vec<f64> = letters
                .iter()
                .flat_map(|&i| xv[offs[i] * nd..offs[i + 1] * nd].iter().copied())
                .collect();
            let x = MatRef::from_row_major_slice(&rows, lengths.iter().sum(), nd);
            let mut eng = engine(&lengths);
            eng.fit = params.check().expect("fit params");
            let mut oracle = engine(&lengths);
            oracle.fit = KoopmanFitParams {
                solver: Solver::Svd,
                ..params
            }
            .check()
            .expect("fit params");
            let what = format!("{label} {batch} {tier} (letters {letters:?})");
            if let Err(e) = eng.forward(&theta, x) {
                tally
                    .failures
                    .push(format!("{what}: the forced tier refused: {e}"));
                continue;
            }
            tally
                .methods
                .extend(eng.fits().iter().flatten().map(|&(_, m)| m));
            for p in probe(&mut eng, &mut oracle, &theta, x, 2, 2, 17) {
                tally.checked += 1;
                let rel = (p.analytic - p.fd).abs() / p.scale();
                if p.fd_uncertainty() > MAX_NOISE_SHARE * p.scale() {
                    tally.uninformative += 1;
                } else if batch == "clean" {
                    tally.worst_clean = tally.worst_clean.max(rel);
                    tally.over_rel_clean += usize::from(rel > REL_TOL);
                } else {
                    tally.worst_noisy = tally.worst_noisy.max(rel);
                    tally.over_rel_noisy += usize::from(rel > REL_TOL);
                }
                if (p.analytic - p.fd).abs() > p.tol() {
                    tally.failures.push(format!(
                        "{what}: {}: analytic {:.10e} fd {:.10e} (|diff| {:.2e}, tol {:.2e}, of which round-off {:.2e} and step spread {:.2e})",
                        p.what,
                        p.analytic,
                        p.fd,
                        (p.analytic - p.fd).abs(),
                        p.tol(),
                        p.noise,
                        p.spread
                    ));
                }
            }
        }
    }
    eprintln!(
        "{label}: worst informative |analytic - fd| / |derivative|: clean {:.2e}, noisy {:.2e}; {} of {} probes so far uninformative; informative ones beyond {REL_TOL:e} relative (inside their round-off allowance): clean {}, noisy {}",
        tally.worst_clean, tally.worst_noisy, tally.uninformative, tally.checked, tally.over_rel_clean, tally.over_rel_noisy
    );
}

/// Trains to each of `points` (epochs) and checks the gradient there; panics with every failure.
fn check_training_run(points: &[(&str, usize)]) {
    let data = letters();
    assert_eq!(data.lengths(), &[80; 7]);
    let mut cfg = RunConfig {
        model: AutoencoderConfig::default(),
        seed: 0,
        threads: 1,
        ..Default::default()
    };
    cfg.epochs = points.iter().map(|p| p.1).max().unwrap_or(0);
    cfg.checkpoint_every = 0;
    let valid = cfg.check().expect("config");
    let mut trainer = Trainer::new(&valid, data.clone()).expect("trainer");
    let mut tally = Tally::default();
    for &(label, epochs) in points {
        while trainer.epoch() < epochs {
            trainer.step().expect("epoch");
        }
        check_point(label, trainer.model(), &data, valid.get(), &mut tally);
    }
    assert!(
        tally.failures.is_empty(),
        "{} of the {} derivative checks failed:\n{}",
        tally.failures.len(),
        tally.checked,
        tally.failures.join("\n")
    );
    // Round-off may dominate only a few probes (the clean batches at trained weights).
    assert!(
        tally.uninformative * 10 <= tally.checked,
        "{} of {} probes were dominated by the loss's rounding noise",
        tally.uninformative,
        tally.checked
    );
    for f in [
        FitMethod::Cholesky,
        FitMethod::Qr,
        FitMethod::GramEigen,
        FitMethod::Svd,
    ] {
        assert!(tally.methods.contains(&f), "{f:?} never ran");
    }
}

#[test]
fn gradient_matches_finite_differences_on_the_lasa_training_letters() {
    check_training_run(&[("init", 0), ("epoch 1000", 1_000), ("epoch 6000", 6_000)]);
}

/// The same at the default budget's trained model (50 000 epochs, about two minutes of training:
/// run with `cargo test -p training --lib fd_tests -- --ignored`).
#[test]
#[ignore = "trains the default 50 000 epochs; run by hand"]
fn gradient_matches_finite_differences_at_the_trained_model() {
    check_training_run(&[("epoch 50000", crate::config::DEFAULT_EPOCHS)]);
}
