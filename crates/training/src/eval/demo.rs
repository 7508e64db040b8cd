//! One demo's evaluation: its own `K`, the single and noisy reconstructions and the errors.

use autoencoder::Autoencoder;
use candle_core::Tensor;
use faer::{Mat, MatRef};
use koopman_linalg::FilterPolicy;
use metrics::{ErrorAccumulator, LiteratureMetrics, Measured, ReconstructionErrors};

use metrics::Observables;

use super::codes::EncoderObservables;
use super::fit::DemoFitParams;
use super::settings::{EvalSettings, Horizon, Readout, StateRows};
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
    /// (the first `lag + 1` columns = the initial window's samples, see [`Horizon`](crate::Horizon); then the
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

/// One demonstration's evaluation ([`evaluate_demo`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DemoResult {
    /// Errors of the reconstruction from the true initial condition.
    pub single: ReconstructionErrors,
    /// Mean errors over the noisy initial conditions (diverged if any of them diverged).
    pub noisy: ReconstructionErrors,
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
    /// [`Horizon::Demo`], `T - d` for [`Horizon::Windows`](crate::Horizon::Windows)).
    pub samples: usize,
}

/// Evaluates one demonstration over the given [`Horizon`](crate::Horizon) (see the module docs): its own `K`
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
    let xd = delay_coordinates::embed(demo.traj, demo.delays).map_err(|e| ev(e.into()))?;
    let stream = metrics::stream_for_name(demo.name);
    let layout = Layout::new(demo, settings.readout, horizon, xd.ncols());
    let op = fit_operator(model, xd.as_ref(), settings, layout.state, stream).map_err(ev)?;
    let ics = initial_conditions(demo, xd.as_ref(), stream).map_err(ev)?;
    // The observables of every initial condition: its code, then (state-inclusive) its state.
    let g = EncoderObservables {
        model,
        state: layout.state,
    };
    let z0 = g.lift(ics.as_ref()).map_err(ev)?;
    let z_all = roll_out(op.k.as_ref(), z0, layout.steps);
    let reader = read_out(
        model,
        demo,
        settings,
        &layout,
        op.fit.codes.as_ref(),
        z_all.as_ref(),
    )
    .map_err(ev)?;
    let scored = score(
        demo,
        &layout,
        &op.fit.codes,
        ics.as_ref(),
        z_all.as_ref(),
        &reader,
    );
    let literature = literature(demo, &layout, &scored);
    let result = DemoResult {
        single: scored.single_errors,
        noisy: scored.noisy_errors,
        literature,
        rank: op.fit.fit.rank,
        observables: z_all.nrows(),
        n_filtered: op.n_filtered,
        samples: layout.samples,
    };
    Ok((
        result,
        Reconstruction {
            single: scored.single,
            noisy: scored.noisy,
            k: op.k_fit,
            unconstrained_k: op.unconstrained_k,
            n_filtered: op.n_filtered,
            spectral_radius: op.spectral_radius,
            rank: op.fit.fit.rank,
        },
    ))
}

/// The shape of one demo's evaluation: state dimension, the state's offset in its window, the
/// rollout's steps, the samples the reconstruction covers and the appended state rows.
struct Layout {
    /// State dimension `n`.
    n: usize,
    /// Offset of the state sample in its window ([`Horizon::lag`]).
    lag: usize,
    /// Rollout steps, `N_d - 1`.
    steps: usize,
    /// Samples covered by the reconstruction: the first window's `lag + 1`, then the predictions.
    samples: usize,
    /// The state rows appended to the codes.
    state: StateRows,
}

impl Layout {
    fn new(demo: &Demo<'_>, readout: Readout, horizon: Horizon, nd_states: usize) -> Self {
        let n = demo.traj.nrows();
        let lag = horizon.lag(demo.delays);
        Self {
            n,
            lag,
            steps: nd_states - 1,
            samples: nd_states + lag,
            state: StateRows::of(readout, horizon, n, demo.delays),
        }
    }
}

/// The demo's fitted operator: the fit, the operator before any filter (`k_fit`: the stable
/// fit's if one was asked for) and after it (`k`, the one rolled out).
struct Operator {
    fit: super::fit::DemoFit,
    k_fit: Mat<f64>,
    k: Mat<f64>,
    spectral_radius: f64,
    /// Eigenvalues removed or stabilised by the filter, plus those clipped by the stable fit.
    n_filtered: usize,
    unconstrained_k: Option<Mat<f64>>,
}

/// Fit: the demo's own `K` ([`DemoFitParams`] with `settings`, the noise on `stream`), the
/// stable fit's if asked for, then the eigenmode filter once.
fn fit_operator(
    model: &Autoencoder,
    xd: MatRef<'_, f64>,
    settings: &EvalSettings,
    state: StateRows,
    stream: u64,
) -> Result<Operator> {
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
    .and_then(|p| p.fit(model, xd))?;
    let (k_fit, spectral_radius, clipped, unconstrained_k) = match &fit.stable {
        None => {
            let rho = koopman_linalg::spectral_radius(fit.fit.k.as_ref())?;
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
            let (k, n) = koopman_linalg::filtered_operator(k_fit.as_ref(), p)?;
            (k, n + clipped)
        }
    };
    Ok(Operator {
        fit,
        k_fit,
        k,
        spectral_radius,
        n_filtered,
        unconstrained_k,
    })
}

/// Initial conditions: column 0 the true `x^(d)_1`, then the protocol's noisy ones.
fn initial_conditions(demo: &Demo<'_>, xd: MatRef<'_, f64>, stream: u64) -> Result<Mat<f64>> {
    let noisy_ics = demo.sampler.sample_column(xd, 0, stream)?;
    let count = noisy_ics.ncols();
    Ok(Mat::from_fn(xd.nrows(), count + 1, |i, j| {
        if j == 0 {
            xd[(i, 0)]
        } else {
            noisy_ics[(i, j - 1)]
        }
    }))
}

/// Roll out: `z_s = K^s z_0` of every initial condition (the columns of `z0`), stored
/// step-major (column `s * b + ic`, `b` initial conditions).
///
/// `Par::Seq`, as every faer kernel of the workspace: faer's default parallelism is the
/// caller's rayon pool, whose threads belong to the caller's loop over demos (in a pool of
/// two threads, splitting these small products made the evaluation slower).
fn roll_out(k: MatRef<'_, f64>, z0: Mat<f64>, steps: usize) -> Mat<f64> {
    let (m, b) = (z0.nrows(), z0.ncols());
    let mut z_all = Mat::<f64>::zeros(m, steps * b);
    let mut cur = z0;
    let mut next = Mat::<f64>::zeros(m, b);
    for s in 0..steps {
        faer::linalg::matmul::matmul(
            next.as_mut(),
            faer::Accum::Replace,
            k,
            cur.as_ref(),
            1.0,
            faer::Par::Seq,
        );
        std::mem::swap(&mut cur, &mut next);
        z_all.subcols_mut(s * b, b).copy_from(&cur);
    }
    koopman_linalg::clear_upper_avx_state();
    z_all
}

/// The map from rolled-out observables back to the measurement space ([`Readout`](crate::Readout)).
struct Reader {
    /// The decoded rollout (`Psi(z)` of every column; empty for the state-inclusive readout).
    decoded: Mat<f64>,
    /// The per-demo linear readout `C` (fitted on the clean codes) and whether the decoder's
    /// value is added to it.
    linear: Option<(Mat<f64>, bool)>,
    /// Rows of the codes (the observables without the state rows).
    m_codes: usize,
    /// Appended state rows.
    state_rows: usize,
    n: usize,
    lag: usize,
}

/// Read out: decodes the rollout (readouts that decode) and fits the per-demo linear readout
/// (or residual correction) on the clean `codes`.
fn read_out(
    model: &Autoencoder,
    demo: &Demo<'_>,
    settings: &EvalSettings,
    layout: &Layout,
    codes: MatRef<'_, f64>,
    z_all: MatRef<'_, f64>,
) -> Result<Reader> {
    let (n, lag, x) = (layout.n, layout.lag, demo.traj);
    let m = z_all.nrows();
    let decoded = match settings.readout {
        Readout::StateInclusive => Mat::zeros(0, 0),
        _ => decode_cols(model, z_all)?,
    };
    let linear = match settings.readout {
        Readout::Decoder | Readout::StateInclusive => None,
        r => {
            let cols = codes.ncols();
            let yaug = Mat::from_fn(m + 1, cols, |i, j| if i < m { codes[(i, j)] } else { 1.0 });
            let target = if r == Readout::Linear {
                Mat::from_fn(n, cols, |i, j| x[(i, j + lag)])
            } else {
                let own = decode_cols(model, codes)?;
                Mat::from_fn(n, cols, |i, j| x[(i, j + lag)] - own[(lag * n + i, j)])
            };
            let c = koopman_linalg::fit_dmd(yaug.as_ref(), target.as_ref(), settings.truncation)?.k;
            Some((c, r == Readout::DecoderPlusLinear))
        }
    };
    Ok(Reader {
        decoded,
        linear,
        m_codes: m - layout.state.count,
        state_rows: layout.state.count,
        n,
        lag,
    })
}

impl Reader {
    /// The measurement-space prediction of column `col` of the rollout `z_all`.
    fn read(&self, z_all: MatRef<'_, f64>, col: usize) -> Vec<f64> {
        let (n, lag, m) = (self.n, self.lag, z_all.nrows());
        match &self.linear {
            None if self.state_rows > 0 => (0..n).map(|i| z_all[(self.m_codes + i, col)]).collect(),
            None => (0..n).map(|i| self.decoded[(lag * n + i, col)]).collect(),
            Some((c, plus_decoder)) => (0..n)
                .map(|i| {
                    let mut v = c[(i, m)];
                    for r in 0..m {
                        v += c[(i, r)] * z_all[(r, col)];
                    }
                    if *plus_decoder {
                        v += self.decoded[(lag * n + i, col)];
                    }
                    v
                })
                .collect(),
        }
    }
}

/// The scored reconstructions of one demo.
struct Scored {
    single_errors: ReconstructionErrors,
    noisy_errors: ReconstructionErrors,
    single: Mat<f64>,
    noisy: Vec<Mat<f64>>,
}

/// Score: `E_lin` against the clean `codes` and `E_pred` against the demo of every
/// reconstruction, step by step, and the reconstructions themselves (columns `0..=lag`: the
/// initial window's samples, inputs; then the predictions); the noisy errors averaged.
fn score(
    demo: &Demo<'_>,
    layout: &Layout,
    codes: &Mat<f64>,
    ics: MatRef<'_, f64>,
    z_all: MatRef<'_, f64>,
    reader: &Reader,
) -> Scored {
    let (n, lag, x) = (layout.n, layout.lag, demo.traj);
    let (m, b) = (z_all.nrows(), ics.ncols());
    let mut lin = vec![ErrorAccumulator::new(); b];
    let mut pred = vec![ErrorAccumulator::new(); b];
    let start = |c: usize| {
        Mat::from_fn(n, layout.samples, |i, j| {
            if j <= lag {
                ics[(j * n + i, c)]
            } else {
                0.0
            }
        })
    };
    let mut single = start(0);
    let mut noisy_recs: Vec<Mat<f64>> = (1..b).map(start).collect();
    for s in 0..layout.steps {
        let truth_code = codes.col(s + 1);
        let truth_x: Vec<f64> = (0..n).map(|i| x[(i, s + 1 + lag)]).collect();
        let tc: Vec<f64> = (0..m).map(|i| truth_code[i]).collect();
        for ic in 0..b {
            let c = s * b + ic;
            let zc: Vec<f64> = (0..m).map(|i| z_all[(i, c)]).collect();
            let hc = reader.read(z_all, c);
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
    Scored {
        single_errors: ReconstructionErrors {
            pred: pred[0],
            lin: lin[0],
        },
        noisy_errors: ReconstructionErrors {
            pred: metrics::aggregate_mean(&pred[1..]),
            lin: metrics::aggregate_mean(&lin[1..]),
        },
        single,
        noisy: noisy_recs,
    }
}

/// Literature metrics of the single reconstruction against the reconstruction's span (all `T`
/// samples for [`Horizon::Demo`], the first `N_d` for the paper's), in the demo's own units;
/// `None` if it diverged.
fn literature(demo: &Demo<'_>, layout: &Layout, scored: &Scored) -> Option<LiteratureMetrics> {
    if scored.single_errors.pred.is_diverged() {
        return None;
    }
    let a = demo.scaling.invert(scored.single.as_ref());
    let full = demo.scaling.invert(demo.traj);
    let b_ref = full.as_ref().subcols(0, layout.samples);
    metrics::LiteratureMetrics::compute(a.as_ref(), b_ref, demo.dt).ok()
}
