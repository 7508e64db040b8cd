//! The evaluation's settings: which pairs `K` is fitted from, the readout, the horizon, the
//! state rows appended to the codes, and the noisy fit's options as the shared
//! `metrics::NoisyFit`.

use serde::{Deserialize, Serialize};

use crate::config::EvalConfig;
use crate::{Error, Result};
use koopman_linalg::{FilterPolicy, Truncation};

/// The user's choice of eigenmode filter for a fitted `K`: the one name of the front ends
/// (`kdmp eval --filter`, `kdmp.eval(filter=)`) and of the reproduce configuration
/// (`admd_filter`, `pedmd_filter`). The stable fit is not a filter but a fit option
/// (`stable_fit` in the front ends and configurations, [`EvalSettings::stable_rho_max`] here);
/// [`fit_label`] names the two together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FilterName {
    /// No filtering.
    #[default]
    None,
    /// Remove the modes with `|lambda| > 1 + tol` (the paper's filter).
    Drop,
    /// Project the eigenvalues with `|lambda| > 1 + tol` onto the unit circle.
    Stabilize,
}

impl FilterName {
    /// Every value with its option name (`kdmp eval --filter`, `kdmp.eval(filter=)`), in the
    /// order the front ends list them.
    pub const NAMES: [(&'static str, Self); 3] = [
        ("none", Self::None),
        ("drop", Self::Drop),
        ("stabilize", Self::Stabilize),
    ];

    /// The name as the configuration (TOML, JSON) and the method names write it.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            FilterName::None => "none",
            FilterName::Drop => "drop",
            FilterName::Stabilize => "stabilize",
        }
    }

    /// As koopman-linalg's policy with tolerance `tol`.
    #[must_use]
    pub fn policy(self, tol: f64) -> FilterPolicy {
        match self {
            FilterName::None => FilterPolicy::None,
            FilterName::Drop => FilterPolicy::Drop { tol },
            FilterName::Stabilize => FilterPolicy::Stabilize { tol },
        }
    }
}

/// The name of how `K` is fitted and filtered, as the method names of the tables and
/// `kdmp eval`'s report write it: `stable_fit` for the stable fit with no filter, the filter's
/// name ([`FilterName::as_str`]) for the plain least-squares fit, `stable_fit+<filter>` for both.
#[must_use]
pub fn fit_label(stable_fit: bool, filter: FilterName) -> String {
    match (stable_fit, filter) {
        (true, FilterName::None) => "stable_fit".into(),
        (true, f) => format!("stable_fit+{}", f.as_str()),
        (false, f) => f.as_str().into(),
    }
}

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
    /// State-inclusive observables: `K` is fitted on and rolls out `z = [Phi(x^(d)); x]`, the
    /// codes with the current state `x` (the delay state's first `n` rows, its oldest sample;
    /// over [`Horizon::Demo`] its last `n` rows, the newest) appended, and `x` is
    /// read from those rows of `K^m z` (no decoder, no extra fit). The dictionary of polynomial
    /// eDMD likewise contains the state itself (Williams et al. 2015, whose reconstruction reads
    /// the linear monomials); here the learnt codes supply the nonlinear observables.
    StateInclusive,
}

impl KFit {
    /// Every value with its option name (`kdmp eval --kfit`, `kdmp.eval(kfit=)`), in the order
    /// the front ends list them.
    pub const NAMES: [(&'static str, Self); 2] =
        [("clean", Self::Clean), ("noisy", Self::NoisyCodes)];

    /// The option name (`clean`, `noisy`).
    #[must_use]
    pub fn option_name(self) -> &'static str {
        match self {
            KFit::Clean => "clean",
            KFit::NoisyCodes => "noisy",
        }
    }
}

impl Readout {
    /// Every value with its option name (`kdmp eval --readout`, `kdmp.eval(readout=)`: the
    /// configuration's name, [`Readout::as_str`], with `-` for `_`), in the order the front ends
    /// list them.
    pub const NAMES: [(&'static str, Self); 4] = [
        ("state-inclusive", Self::StateInclusive),
        ("decoder", Self::Decoder),
        ("linear", Self::Linear),
        ("decoder-plus-linear", Self::DecoderPlusLinear),
    ];

    /// The option name on the command line (`state-inclusive`, `decoder`, ...).
    #[must_use]
    pub fn option_name(self) -> &'static str {
        match self {
            Readout::StateInclusive => "state-inclusive",
            Readout::Decoder => "decoder",
            Readout::Linear => "linear",
            Readout::DecoderPlusLinear => "decoder-plus-linear",
        }
    }

    /// The name as written in configurations (`snake_case`).
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Readout::Decoder => "decoder",
            Readout::Linear => "linear",
            Readout::DecoderPlusLinear => "decoder_plus_linear",
            Readout::StateInclusive => "state_inclusive",
        }
    }

    /// Rows of the delay state appended to the codes as observables: the state dimension `n`
    /// for [`Readout::StateInclusive`], else 0.
    #[must_use]
    pub fn state_rows(self, n: usize) -> usize {
        if self == Readout::StateInclusive {
            n
        } else {
            0
        }
    }
}

/// Everything the evaluation of one demo ([`evaluate_demo`](crate::evaluate_demo)) needs besides the model and the demo.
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

/// Where the appended state rows of the observables come from: `count` rows of each delay state
/// starting at row `first` (`first = 0`: the window's oldest sample; `n d`: its newest).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateRows {
    /// Rows appended (0: the codes alone).
    pub count: usize,
    /// First row of the delay state appended.
    pub first: usize,
}

impl StateRows {
    /// No state rows: the codes alone.
    #[must_use]
    pub fn none() -> Self {
        Self { count: 0, first: 0 }
    }

    /// `count` rows from the window's oldest sample (row 0).
    #[must_use]
    pub fn oldest(count: usize) -> Self {
        Self { count, first: 0 }
    }

    /// The state rows a readout and horizon use for an `n`-dimensional state with `delays`
    /// delays: [`Readout::state_rows`]`(n)` rows, from the sample [`Horizon::lag`] of each
    /// window (none for the readouts that decode).
    #[must_use]
    pub fn of(readout: Readout, horizon: Horizon, n: usize, delays: usize) -> Self {
        let count = readout.state_rows(n);
        Self {
            count,
            first: if count > 0 {
                horizon.lag(delays) * n
            } else {
                0
            },
        }
    }
}

/// Default column budget of [`noisy_copies`](metrics::noisy_copies) used by the `kdmp` tool (`--noisy-fit-column-budget`;
/// `EvalConfig::noisy_fit_column_budget`): the protocol's 10 noisy copies of 80 delay states
/// (LASA at T = 100, d = 20).
pub const DEFAULT_NOISY_COLUMN_BUDGET: usize = 800;

/// The noisy-fit options of an evaluation configuration as the shared [`metrics::NoisyFit`]
/// (`noisy_fit_copies` copies of sigma `noisy_fit_sigma`, seed `noisy_fit_seed`, budget
/// `noisy_fit_column_budget`): the one owner of the noise-augmented copies, which pEDMD's and
/// the Hankel DMD baseline's noisy fits draw from the same options.
///
/// # Errors
/// [`Error::InvalidConfig`] for a non-finite or negative `noisy_fit_sigma`.
pub fn noisy_fit(noisy: &EvalConfig) -> Result<metrics::NoisyFit> {
    metrics::NoisyFitParams {
        copies: noisy.noisy_fit_copies,
        sigma: noisy.noisy_fit_sigma,
        seed: noisy.noisy_fit_seed,
        column_budget: noisy.noisy_fit_column_budget,
    }
    .check()
    .map_err(|_| Error::InvalidConfig {
        field: "eval.noisy_fit_sigma",
        value: noisy.noisy_fit_sigma.to_string(),
        reason: "must be finite and >= 0",
    })
}

/// Width of the fit's fork: the encoding of a demo's clean states and that of its noisy copies
/// are two tasks forked with `rayon::join` on the caller's current rayon pool
/// ([`ValidDemoFitParams::fit`](crate::ValidDemoFitParams::fit)), so a pool of more threads gives
/// one fit no more speed (it can still run several fits at once). The library owns no threads:
/// on a one-thread pool (the programs' global pool, [`crate::init_global_pool`]) the two
/// calls run one after the other; the programs that want them concurrent build a pool of this
/// many threads and run their fits inside it (`rayon::ThreadPool::install`: `kdmp eval`, Python's
/// `Model.eval`, xtask's letter loops). The codes do not depend on the threads.
pub const FIT_THREADS: usize = 2;

/// Noise sigma of the noise-augmented fit with [`Readout::StateInclusive`] (scaled units, every
/// delay-state component): Table 1's `aDMD[state_inclusive, stable_fit, sigma 0.015]`
/// (`reproduce-table`'s `admd_noisy_fit_sigma`) and `kdmp`'s default for that readout. Measured
/// by the lead on LASA's 19 unseen letters (protocol T = 100): the state-inclusive observables
/// are best at this smaller sigma, while the decoder readout is best at the training sigma 0.05
/// (`EvalConfig::noisy_fit_sigma`'s default).
pub const STATE_INCLUSIVE_NOISY_SIGMA: f64 = 0.015;
