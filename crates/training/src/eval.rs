//! Evaluation with the frozen encoder: every letter (trained on or not) gets its own `K` from one
//! pseudo-inverse of its own latent codes, then the paper's single and noisy reconstructions.
//!
//! For a letter with delay states `x^(d)_1..x^(d)_N`:
//! 1. codes `Y = Phi(X^(d))` (`m x N`), and `K = Y2 pinv(Y1)` (koopman-linalg, truncated SVD) from
//!    either the clean codes ([`KFit::Clean`]) or the clean codes plus `draws` noise-augmented copies
//!    of the letter (`N(0, sigma^2)` on every delay-state component, as in training), their shifted
//!    pairs stacked side by side ([`KFit::NoisyCodes`]);
//!    Or, with [`EvalSettings::stable_rho_max`] set, the *stable* fit of the same snapshot pairs
//!    (`koopman_linalg::fit_dmd_stable`: eigenvalues clipped to the radius and re-fitted by
//!    constrained least squares, so `rho(K) <= rho_max` by construction);
//! 2. optionally the eigenmode filter (`FilterPolicy`), applied to `K` once
//!    (`koopman_linalg::filtered_operator`, so every initial condition shares it);
//! 3. `z_m = K^m Phi(x^(d)_1)`, `m = 1..N-1`, and the measurement-space prediction
//!    `h(Psi(z_m))` = the first `n` rows of `Psi(z_m)`;
//! 4. `E_pred = sum_m mse(h(Psi(z_m)), x_{m+1})` and `E_lin = sum_m mse(z_m, Phi(x^(d)_{m+1}))`
//!    (metrics crate); the noisy versions average over the protocol's noisy initial conditions
//!    (every component of `x^(d)_1` perturbed, stream `metrics::stream_for_name(name)`).

use autoencoder::Autoencoder;
use candle_core::Tensor;
use faer::{Mat, MatRef};
use koopman_linalg::{DmdFit, FilterPolicy, StableFit, Truncation};
use metrics::{ErrorAccumulator, Measured};
use protocol::{Errors, Letter, LetterResult, Protocol};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::EvalConfig;
use crate::data::noise_rng;
use crate::{Error, Result};

/// Which codes `K` is fitted from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum KFit {
    /// The letter's clean codes only: `Y1 = Y[:, 0..N-1]`, `Y2 = Y[:, 1..N]`.
    Clean,
    /// The clean pairs plus the pairs of `draws` noise-augmented copies, stacked as extra columns.
    NoisyCodes,
}

/// How rolled-out codes are mapped back to the measurement space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Readout {
    /// The paper's `h(Psi(z))`: the first `n` rows of the decoded delay state.
    Decoder,
    /// A per-demo linear readout `x ~= C [z; 1]`, `C = X pinv([Y; 1])` from the demo's own clean
    /// codes `Y` and samples `X` (eDMD's reconstruction through Koopman modes, Williams et al.
    /// 2015): one more pseudo-inverse, no retraining; the decoder is not used.
    Linear,
    /// The decoder plus a per-demo linear correction of its residual:
    /// `x ~= h(Psi(z)) + C [z; 1]`, `C = (X - h(Psi(Y))) pinv([Y; 1])`.
    DecoderPlusLinear,
}

/// Everything the evaluation of one letter needs besides the model and the protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalSettings {
    /// The K-fitting setting.
    pub kfit: KFit,
    /// Eigenmode filtering.
    pub policy: FilterPolicy,
    /// Pseudo-inverse truncation (the protocol's).
    pub truncation: Truncation,
    /// Noise-augmentation settings for [`KFit::NoisyCodes`].
    pub noisy: EvalConfig,
    /// `Some(rho_max)`: fit `K` with `koopman_linalg::fit_dmd_stable` (spectral radius at most
    /// `rho_max`, in `(0, 1]`) instead of the plain pseudo-inverse; `None`: the plain fit.
    pub stable_rho_max: Option<f64>,
    /// The map from codes back to measurements.
    pub readout: Readout,
}

/// A new demonstration's own Koopman operator from the frozen encoder.
#[derive(Debug, Clone)]
pub struct DemoFit {
    /// `K`, its kept rank and the singular values of `Y1`.
    pub fit: DmdFit,
    /// The clean codes `Phi(X^(d))`, `m x N`.
    pub codes: Mat<f64>,
}

/// "A new demo gets its own K": encodes the delay-embedded demonstration `traj_delay`
/// (`n_d x N`, columns = delay states) and fits `K = Y2 pinv(Y1)` from its clean codes with one
/// truncated pseudo-inverse.
///
/// # Errors
/// Encoder errors (non-finite input), fit errors (rank zero, ...).
///
/// # Panics
/// If `traj_delay` does not have the encoder's input dimension as rows (caller bug).
#[track_caller]
pub fn fit_new_demo(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    truncation: Truncation,
) -> Result<DemoFit> {
    let codes = model.encode_mat(traj_delay)?;
    let fit = koopman_linalg::fit_dmd_shifted(codes.as_ref(), truncation)?;
    Ok(DemoFit { fit, codes })
}

/// [`fit_new_demo`] with a K-fitting setting; for [`KFit::NoisyCodes`] the noise is drawn from
/// `ChaCha8(noisy.noisy_fit_seed)` on stream `stream`, copy by copy, state by state.
///
/// # Errors
/// As [`fit_new_demo`].
#[track_caller]
pub fn fit_new_demo_with(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
) -> Result<DemoFit> {
    if kfit == KFit::Clean {
        return fit_new_demo(model, traj_delay, truncation);
    }
    let pairs = snapshot_pairs(model, traj_delay, kfit, noisy, stream)?;
    let fit = koopman_linalg::fit_dmd(pairs.y1.as_ref(), pairs.y2.as_ref(), truncation)?;
    Ok(DemoFit {
        fit,
        codes: pairs.codes,
    })
}

/// [`fit_new_demo_with`] plus the stable fit (`koopman_linalg::fit_dmd_stable`) of the same
/// snapshot pairs: [`StableFit::k`] has spectral radius at most `rho_max` by construction (an
/// already stable fit is returned unchanged), and the [`StableFit`] reports the radius before and
/// after and the clipped count. The [`DemoFit`] holds the plain fit `Y2 pinv(Y1)` and the codes.
///
/// # Errors
/// As [`fit_new_demo`]; `rho_max` outside `(0, 1]`; a defective fitted `K` (singular modes).
#[track_caller]
pub fn fit_new_demo_stable(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
    rho_max: f64,
) -> Result<(DemoFit, StableFit)> {
    let pairs = snapshot_pairs(model, traj_delay, kfit, noisy, stream)?;
    let (y1, y2) = (pairs.y1.as_ref(), pairs.y2.as_ref());
    let fit = koopman_linalg::fit_dmd(y1, y2, truncation)?;
    let stable = koopman_linalg::fit_dmd_stable_from(&fit, y1, y2, rho_max)?;
    Ok((
        DemoFit {
            fit,
            codes: pairs.codes,
        },
        stable,
    ))
}

/// A letter's clean codes and the snapshot pairs `K` is fitted from.
struct SnapshotPairs {
    codes: Mat<f64>,
    y1: Mat<f64>,
    y2: Mat<f64>,
}

/// The clean shifted pairs, then (for [`KFit::NoisyCodes`]) those of `draws` noise-augmented copies
/// side by side.
#[track_caller]
fn snapshot_pairs(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    kfit: KFit,
    noisy: &EvalConfig,
    stream: u64,
) -> Result<SnapshotPairs> {
    let (nd, n) = (traj_delay.nrows(), traj_delay.ncols());
    if n < 2 {
        // The same error the plain shifted fit gives.
        return Err(koopman_linalg::Error::EmptyInput {
            what: "shifted snapshots (need >= 2 delay states)",
            rows: nd,
            cols: n,
        }
        .into());
    }
    let codes = model.encode_mat(traj_delay)?;
    let draws = match kfit {
        KFit::Clean => 0,
        KFit::NoisyCodes => noisy.noisy_fit_draws,
    };
    let mut rng = noise_rng(noisy.noisy_fit_seed, stream);
    // All noisy copies side by side, encoded in one call.
    let mut copies = Mat::<f64>::zeros(nd, n * draws);
    for c in 0..draws {
        for j in 0..n {
            for i in 0..nd {
                let z: f64 = StandardNormal.sample(&mut rng);
                copies[(i, c * n + j)] = traj_delay[(i, j)] + noisy.noisy_fit_sigma * z;
            }
        }
    }
    let noisy_codes = if draws > 0 {
        model.encode_mat(copies.as_ref())?
    } else {
        Mat::zeros(codes.nrows(), 0)
    };
    let m = codes.nrows();
    let pairs = (n - 1) * (draws + 1);
    let mut y1 = Mat::<f64>::zeros(m, pairs);
    let mut y2 = Mat::<f64>::zeros(m, pairs);
    for c in 0..=draws {
        let (src, base) = if c == 0 {
            (codes.as_ref(), 0)
        } else {
            (noisy_codes.as_ref(), (c - 1) * n)
        };
        for j in 0..n - 1 {
            for i in 0..m {
                y1[(i, c * (n - 1) + j)] = src[(i, base + j)];
                y2[(i, c * (n - 1) + j)] = src[(i, base + j + 1)];
            }
        }
    }
    Ok(SnapshotPairs { codes, y1, y2 })
}

/// Decodes columns (any values, divergent ones included) without the finiteness check of
/// `Autoencoder::decode_mat`.
fn decode_cols(model: &Autoencoder, z: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let (m, b) = (z.nrows(), z.ncols());
    let mut v = Vec::with_capacity(m * b);
    for j in 0..b {
        for i in 0..m {
            v.push(z[(i, j)]);
        }
    }
    let t = Tensor::from_vec(v, (b, m), model.device())?;
    Ok(autoencoder::rows_to_mat(&model.decode(&t)?)?)
}

/// One reconstruction set of a letter.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// Single reconstruction in measurement space, `n x N` (column 0 = the true `x_1`, then
    /// `h(Psi(K^m Phi(x^(d)_1)))`), scaled units.
    pub single: Mat<f64>,
    /// Noisy reconstructions in measurement space, `n x N` each (column 0 = the perturbed
    /// initial condition's first `n` rows), scaled units, in the sampler's order.
    pub noisy: Vec<Mat<f64>>,
    /// The letter's fitted (unfiltered) Koopman matrix (the stable fit's, if one was asked for).
    pub k: Mat<f64>,
    /// The plain pseudo-inverse fit `Y2 pinv(Y1)` when [`Reconstruction::k`] is the stable fit's
    /// (`None` otherwise).
    pub unconstrained_k: Option<Mat<f64>>,
    /// Eigenvalues removed or stabilised by the filter, plus those clipped by the stable fit.
    pub n_filtered: usize,
    /// Spectral radius of the fitted (unfiltered) `K` (after the stable fit, if one was asked for).
    pub spectral_radius: f64,
    /// Kept rank of the fit.
    pub rank: usize,
}

/// Evaluates one letter (see the module docs); also returns the single reconstruction.
///
/// # Errors
/// [`Error::Eval`] naming the letter for fit, filter or sampling failures.
pub fn evaluate_letter(
    model: &Autoencoder,
    protocol: &Protocol,
    letter: &Letter,
    settings: &EvalSettings,
) -> Result<(LetterResult, Reconstruction)> {
    let ev = |e: Error| Error::Eval {
        name: letter.name.clone(),
        what: e.to_string(),
    };
    let delays = protocol.params().delays;
    let x = letter.traj.as_ref();
    let n = x.nrows();
    let xd = delay_coordinates::embed(x, delays).map_err(|e| ev(e.into()))?;
    let nd_states = xd.ncols();
    let steps = nd_states - 1;
    let stream = metrics::stream_for_name(&letter.name);
    // `k_fit`: the operator the rollouts use before any filter.
    let (fit, k_fit, spectral_radius, clipped, unconstrained_k) = match settings.stable_rho_max {
        None => {
            let fit = fit_new_demo_with(
                model,
                xd.as_ref(),
                settings.kfit,
                settings.truncation,
                &settings.noisy,
                stream,
            )
            .map_err(ev)?;
            let rho =
                koopman_linalg::spectral_radius(fit.fit.k.as_ref()).map_err(|e| ev(e.into()))?;
            let k = fit.fit.k.clone();
            (fit, k, rho, 0, None)
        }
        Some(rho_max) => {
            let (fit, stable) = fit_new_demo_stable(
                model,
                xd.as_ref(),
                settings.kfit,
                settings.truncation,
                &settings.noisy,
                stream,
                rho_max,
            )
            .map_err(ev)?;
            let plain = fit.fit.k.clone();
            (
                fit,
                stable.k,
                stable.spectral_radius,
                stable.n_clipped,
                Some(plain),
            )
        }
    };
    let (k, n_filtered) = match settings.policy {
        FilterPolicy::None => (k_fit.clone(), clipped),
        p => {
            let (k, n) =
                koopman_linalg::filtered_operator(k_fit.as_ref(), p).map_err(|e| ev(e.into()))?;
            (k, n + clipped)
        }
    };
    // Initial conditions: column 0 the true x^(d)_1, then the protocol's noisy ones.
    let noisy_ics = protocol
        .sampler()
        .sample_column(xd.as_ref(), 0, stream)
        .map_err(|e| ev(e.into()))?;
    let count = noisy_ics.ncols();
    let nd = xd.nrows();
    let ics = Mat::from_fn(nd, count + 1, |i, j| {
        if j == 0 {
            xd[(i, 0)]
        } else {
            noisy_ics[(i, j - 1)]
        }
    });
    let z0 = model.encode_mat(ics.as_ref()).map_err(|e| ev(e.into()))?;
    let m = z0.nrows();
    let b = count + 1;
    // Rollout of every initial condition: z_s = K^s z_0, stored step-major (column s * b + ic).
    let mut z_all = Mat::<f64>::zeros(m, steps * b);
    let mut cur = z0.clone();
    for s in 0..steps {
        cur = &k * &cur;
        z_all.subcols_mut(s * b, b).copy_from(&cur);
    }
    koopman_linalg::clear_upper_avx_state();
    let decoded = decode_cols(model, z_all.as_ref()).map_err(ev)?;
    // The per-demo linear readout (or residual correction), fitted on the clean codes.
    let readout = match settings.readout {
        Readout::Decoder => None,
        r => {
            let codes = fit.codes.as_ref();
            let cols = codes.ncols();
            let yaug = Mat::from_fn(m + 1, cols, |i, j| if i < m { codes[(i, j)] } else { 1.0 });
            let target = if r == Readout::Linear {
                Mat::from_fn(n, cols, |i, j| x[(i, j)])
            } else {
                let own = decode_cols(model, codes).map_err(ev)?;
                Mat::from_fn(n, cols, |i, j| x[(i, j)] - own[(i, j)])
            };
            let c = koopman_linalg::fit_dmd(yaug.as_ref(), target.as_ref(), settings.truncation)
                .map_err(|e| ev(e.into()))?
                .k;
            Some((c, r == Readout::DecoderPlusLinear))
        }
    };
    let read = |col: usize| -> Vec<f64> {
        match &readout {
            None => (0..n).map(|i| decoded[(i, col)]).collect(),
            Some((c, plus_decoder)) => (0..n)
                .map(|i| {
                    let mut v = c[(i, m)];
                    for r in 0..m {
                        v += c[(i, r)] * z_all[(r, col)];
                    }
                    if *plus_decoder {
                        v += decoded[(i, col)];
                    }
                    v
                })
                .collect(),
        }
    };
    let mut lin = vec![ErrorAccumulator::new(); b];
    let mut pred = vec![ErrorAccumulator::new(); b];
    let mut single = Mat::<f64>::zeros(n, nd_states);
    for i in 0..n {
        single[(i, 0)] = x[(i, 0)];
    }
    let mut noisy_recs: Vec<Mat<f64>> = (0..count)
        .map(|c| {
            Mat::from_fn(
                n,
                nd_states,
                |i, j| if j == 0 { ics[(i, c + 1)] } else { 0.0 },
            )
        })
        .collect();
    for s in 0..steps {
        let truth_code = fit.codes.col(s + 1);
        let truth_x: Vec<f64> = (0..n).map(|i| x[(i, s + 1)]).collect();
        let tc: Vec<f64> = (0..m).map(|i| truth_code[i]).collect();
        for ic in 0..b {
            let c = s * b + ic;
            let zc: Vec<f64> = (0..m).map(|i| z_all[(i, c)]).collect();
            let hc = read(c);
            lin[ic].push(&zc, &tc);
            pred[ic].push(&hc, &truth_x);
            let target = if ic == 0 {
                &mut single
            } else {
                &mut noisy_recs[ic - 1]
            };
            for (i, &v) in hc.iter().enumerate() {
                target[(i, s + 1)] = v;
            }
        }
    }
    let finish = |acc: &[ErrorAccumulator]| -> Vec<Measured> {
        acc.iter().map(ErrorAccumulator::finish).collect()
    };
    let (lin, pred) = (finish(&lin), finish(&pred));
    let single_errors = Errors {
        pred: pred[0],
        lin: lin[0],
    };
    let noisy = Errors {
        pred: metrics::aggregate_mean(&pred[1..]),
        lin: metrics::aggregate_mean(&lin[1..]),
    };
    // Literature metrics against the first N_d samples (the reconstruction's span), dataset units.
    let literature = if single_errors.pred.is_diverged() {
        None
    } else {
        let a = letter.scaling.invert(single.as_ref());
        let full = letter.traj_dataset_units();
        let b_ref = full.as_ref().subcols(0, nd_states);
        metrics::LiteratureMetrics::compute(a.as_ref(), b_ref, letter.dt).ok()
    };
    let result = LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: single_errors,
        noisy,
        literature,
        rank: fit.fit.rank,
        observables: m,
        n_filtered,
    };
    Ok((
        result,
        Reconstruction {
            single,
            noisy: noisy_recs,
            k: k_fit,
            unconstrained_k,
            n_filtered,
            spectral_radius,
            rank: fit.fit.rank,
        },
    ))
}

/// [`evaluate_letter`] for every letter, in parallel across letters (rayon's current pool); results
/// in the letters' order.
///
/// # Errors
/// The first letter's error, as [`evaluate_letter`].
pub fn evaluate_letters(
    model: &Autoencoder,
    protocol: &Protocol,
    letters: &[Letter],
    settings: &EvalSettings,
) -> Result<Vec<(LetterResult, Reconstruction)>> {
    letters
        .par_iter()
        .map(|l| evaluate_letter(model, protocol, l, settings))
        .collect()
}
