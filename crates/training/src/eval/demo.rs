//! One demo's evaluation: its own `K`, the single and noisy reconstructions and the errors.

use autoencoder::Autoencoder;
use candle_core::Tensor;
use faer::{Mat, MatRef};
use koopman_linalg::FilterPolicy;
use metrics::{ErrorAccumulator, LiteratureMetrics, Measured};
use serde::{Deserialize, Serialize};

use crate::eval::{observables_of, DemoFitParams, EvalSettings, Readout, StateRows};
use crate::{Error, Result};

/// Decodes columns (any values, divergent ones included) without the finiteness check of
/// `Autoencoder::decode_mat`.
pub(super) fn decode_cols(model: &Autoencoder, z: MatRef<'_, f64>) -> Result<Mat<f64>> {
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

/// One reconstruction set of a demo.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// Single reconstruction in measurement space, `n x S` with `S` = [`DemoResult::samples`]
    /// (the first `lag + 1` columns = the initial window's samples, see [`Horizon`]; then the
    /// state read from `K^m z_0`), scaled units.
    pub single: Mat<f64>,
    /// Noisy reconstructions in measurement space, `n x S` each (the first columns = the
    /// perturbed initial window's samples), scaled units, in the sampler's order.
    pub noisy: Vec<Mat<f64>>,
    /// The demo's fitted (unfiltered) Koopman matrix (the stable fit's, if one was asked for).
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

/// Which samples of a demonstration `x_0 .. x_{T-1}` an aDMD reconstruction covers and is scored
/// on. The rollout from the first delay window `w_0 = [x_0; ..; x_d]` predicts the windows
/// `w_1 .. w_{N_d - 1}` (`N_d = T - d`); the horizon says which sample of each window is the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Horizon {
    /// The whole demonstration, like pEDMD and the DMP (Table 1's headline rows): the state is
    /// each window's **newest** sample (`x_{s+d}` of `w_s`; for [`Readout::StateInclusive`] the
    /// observables are `[Phi(w); x_newest]`, for the decoder the last `n` rows of `Psi(z)`). The
    /// first window's `d + 1` samples are the initial condition (inputs, like pEDMD's `x_1`;
    /// perturbed with it in the noisy reconstructions), the `N_d - 1` predictions are samples
    /// `d + 1 .. T - 1`, so the reconstruction is `n x T`, `E` sums the `N_d - 1` predicted
    /// samples (the inputs are not scored, as pEDMD's `x_1` is not), and the literature metrics
    /// compare all `T` samples (final point = the demo's last, the goal).
    Demo,
    /// The paper's `N_d`-step horizon: the state is each window's **oldest** sample, the
    /// reconstruction covers samples `0 .. N_d - 1` only (`n x N_d`), `E` sums the `N_d - 1`
    /// predicted samples `1 .. N_d - 1`, and the literature metrics compare the demo's first
    /// `N_d` samples (final point = sample `N_d - 1`, not the goal): the final `d` samples of the
    /// approach to the goal are never scored.
    Windows,
}

impl Horizon {
    /// The name used in tables (`demo`, `windows`).
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Horizon::Demo => "demo",
            Horizon::Windows => "windows",
        }
    }

    /// Offset of the state sample in its window: `delays` (newest) or 0 (oldest).
    #[must_use]
    pub fn lag(self, delays: usize) -> usize {
        match self {
            Horizon::Demo => delays,
            Horizon::Windows => 0,
        }
    }
}

/// One demonstration to evaluate ([`evaluate_demo`]): what the paper's per-demo evaluation needs
/// and nothing of LASA (the LASA runner builds it from a `protocol::Letter`).
#[derive(Debug, Clone, Copy)]
pub struct Demo<'a> {
    /// The demo's name: error messages, and the noise streams of the noisy fit and the noisy
    /// initial conditions (`metrics::stream_for_name`).
    pub name: &'a str,
    /// Positions in the encoder's (scaled) units, `n x T`.
    pub traj: MatRef<'a, f64>,
    /// Delay coordinates `d` (the encoder reads `n (d + 1)` values).
    pub delays: usize,
    /// The scaling from the demo's own units to the encoder's (the literature metrics are in
    /// the demo's own units: `scaling.invert`).
    pub scaling: &'a delay_coordinates::Scaling,
    /// Time between samples, the demo's own time units (velocity RMSE).
    pub dt: f64,
    /// The noisy initial conditions (`sample_column` of the first delay state on the demo's
    /// stream).
    pub sampler: &'a metrics::NoisyIcSampler,
}

/// The paper's two errors of one (single or aggregated noisy) reconstruction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoErrors {
    /// `E_pred`, measurement space (scaled units).
    pub pred: Measured,
    /// `E_lin`, the observable space: not comparable across methods.
    pub lin: Measured,
}

/// One demonstration's evaluation ([`evaluate_demo`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DemoResult {
    /// Errors of the reconstruction from the true initial condition.
    pub single: DemoErrors,
    /// Mean errors over the noisy initial conditions (diverged if any of them diverged).
    pub noisy: DemoErrors,
    /// Literature metrics of the single reconstruction against the demonstration over its span,
    /// in the demo's own units; `None` if the single reconstruction diverged.
    pub literature: Option<LiteratureMetrics>,
    /// Rank kept by the pseudo-inverse of the fit.
    pub rank: usize,
    /// Observables (`m` codes plus the state rows).
    pub observables: usize,
    /// Eigenvalues removed or stabilised by the filter, plus those clipped by the stable fit.
    pub n_filtered: usize,
    /// Demonstration samples the reconstruction covers, from the first (`T` for
    /// [`Horizon::Demo`], `T - d` for [`Horizon::Windows`]).
    pub samples: usize,
}

/// Evaluates one demonstration over the given [`Horizon`] (see the module docs): its own `K`
/// ([`ValidDemoFitParams::fit`](crate::ValidDemoFitParams::fit) with `settings`, the noise on the stream of its name), the
/// optional filter, the single reconstruction from its first delay window and the noisy ones
/// from `demo.sampler`'s perturbed windows, `E_pred`, `E_lin` and the literature metrics. Also
/// returns the reconstructions.
///
/// # Errors
/// [`Error::Eval`] naming the demo for embedding, fit, filter or sampling failures.
pub fn evaluate_demo(
    model: &Autoencoder,
    demo: &Demo<'_>,
    settings: &EvalSettings,
    horizon: Horizon,
) -> Result<(DemoResult, Reconstruction)> {
    let ev = |e: Error| Error::Eval {
        name: demo.name.to_string(),
        what: e.to_string(),
    };
    let delays = demo.delays;
    let x = demo.traj;
    let n = x.nrows();
    let xd = delay_coordinates::embed(x, delays).map_err(|e| ev(e.into()))?;
    let nd_states = xd.ncols();
    let steps = nd_states - 1;
    let stream = metrics::stream_for_name(demo.name);
    let state = StateRows::of(settings.readout, horizon, n, delays);
    let state_rows = state.count;
    let lag = horizon.lag(delays);
    // Samples covered by the reconstruction: the first window's `lag + 1`, then the predictions.
    let samples = nd_states + lag;
    let fit = DemoFitParams {
        kfit: settings.kfit,
        truncation: settings.truncation,
        noisy: settings.noisy,
        stream,
        state,
        stable_rho_max: settings.stable_rho_max,
        ..DemoFitParams::default()
    }
    .check()
    .and_then(|p| p.fit(model, xd.as_ref()))
    .map_err(ev)?;
    // `k_fit`: the operator the rollouts use before any filter.
    let (k_fit, spectral_radius, clipped, unconstrained_k) = match &fit.stable {
        None => {
            let rho =
                koopman_linalg::spectral_radius(fit.fit.k.as_ref()).map_err(|e| ev(e.into()))?;
            (fit.fit.k.clone(), rho, 0, None)
        }
        Some(s) => (
            s.stable.k.clone(),
            s.stable.spectral_radius,
            s.stable.n_clipped,
            Some(fit.fit.k.clone()),
        ),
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
    let noisy_ics = demo
        .sampler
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
    // The observables of every initial condition: its code, then (state-inclusive) its state.
    let z0 = observables_of(model, ics.as_ref(), state).map_err(ev)?;
    let m = z0.nrows();
    let m_codes = m - state_rows;
    let b = count + 1;
    // Rollout of every initial condition: z_s = K^s z_0, stored step-major (column s * b + ic).
    // `Par::Seq`, as every faer kernel of the workspace: faer's default parallelism is the
    // caller's rayon pool, whose threads belong to the caller's loop over demos (in a pool of
    // two threads, splitting these small products made the evaluation slower).
    let mut z_all = Mat::<f64>::zeros(m, steps * b);
    let mut cur = z0.clone();
    let mut next = Mat::<f64>::zeros(m, b);
    for s in 0..steps {
        faer::linalg::matmul::matmul(
            next.as_mut(),
            faer::Accum::Replace,
            k.as_ref(),
            cur.as_ref(),
            1.0,
            faer::Par::Seq,
        );
        std::mem::swap(&mut cur, &mut next);
        z_all.subcols_mut(s * b, b).copy_from(&cur);
    }
    koopman_linalg::clear_upper_avx_state();
    let decoded = match settings.readout {
        Readout::StateInclusive => Mat::zeros(0, 0),
        _ => decode_cols(model, z_all.as_ref()).map_err(ev)?,
    };
    // The per-demo linear readout (or residual correction), fitted on the clean codes.
    let readout = match settings.readout {
        Readout::Decoder | Readout::StateInclusive => None,
        r => {
            let codes = fit.codes.as_ref();
            let cols = codes.ncols();
            let yaug = Mat::from_fn(m + 1, cols, |i, j| if i < m { codes[(i, j)] } else { 1.0 });
            let target = if r == Readout::Linear {
                Mat::from_fn(n, cols, |i, j| x[(i, j + lag)])
            } else {
                let own = decode_cols(model, codes).map_err(ev)?;
                Mat::from_fn(n, cols, |i, j| x[(i, j + lag)] - own[(lag * n + i, j)])
            };
            let c = koopman_linalg::fit_dmd(yaug.as_ref(), target.as_ref(), settings.truncation)
                .map_err(|e| ev(e.into()))?
                .k;
            Some((c, r == Readout::DecoderPlusLinear))
        }
    };
    let read = |col: usize| -> Vec<f64> {
        match &readout {
            None if state_rows > 0 => (0..n).map(|i| z_all[(m_codes + i, col)]).collect(),
            None => (0..n).map(|i| decoded[(lag * n + i, col)]).collect(),
            Some((c, plus_decoder)) => (0..n)
                .map(|i| {
                    let mut v = c[(i, m)];
                    for r in 0..m {
                        v += c[(i, r)] * z_all[(r, col)];
                    }
                    if *plus_decoder {
                        v += decoded[(lag * n + i, col)];
                    }
                    v
                })
                .collect(),
        }
    };
    let mut lin = vec![ErrorAccumulator::new(); b];
    let mut pred = vec![ErrorAccumulator::new(); b];
    // Columns 0..=lag: the initial window's samples (inputs), then the predictions.
    let start = |c: usize| {
        Mat::from_fn(
            n,
            samples,
            |i, j| {
                if j <= lag {
                    ics[(j * n + i, c)]
                } else {
                    0.0
                }
            },
        )
    };
    let mut single = start(0);
    let mut noisy_recs: Vec<Mat<f64>> = (0..count).map(|c| start(c + 1)).collect();
    for s in 0..steps {
        let truth_code = fit.codes.col(s + 1);
        let truth_x: Vec<f64> = (0..n).map(|i| x[(i, s + 1 + lag)]).collect();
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
                target[(i, s + 1 + lag)] = v;
            }
        }
    }
    let finish = |acc: &[ErrorAccumulator]| -> Vec<Measured> {
        acc.iter().map(ErrorAccumulator::finish).collect()
    };
    let (lin, pred) = (finish(&lin), finish(&pred));
    let single_errors = DemoErrors {
        pred: pred[0],
        lin: lin[0],
    };
    let noisy = DemoErrors {
        pred: metrics::aggregate_mean(&pred[1..]),
        lin: metrics::aggregate_mean(&lin[1..]),
    };
    // Literature metrics against the reconstruction's span (all T samples for `Horizon::Demo`, the
    // first N_d for the paper's), dataset units.
    let literature = if single_errors.pred.is_diverged() {
        None
    } else {
        let a = demo.scaling.invert(single.as_ref());
        let full = demo.scaling.invert(x);
        let b_ref = full.as_ref().subcols(0, samples);
        metrics::LiteratureMetrics::compute(a.as_ref(), b_ref, demo.dt).ok()
    };
    let result = DemoResult {
        single: single_errors,
        noisy,
        literature,
        rank: fit.fit.rank,
        observables: m,
        n_filtered,
        samples,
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
