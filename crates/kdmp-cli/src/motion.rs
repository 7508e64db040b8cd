//! The library side of `fit`, `generate` and `eval`: a demonstration's own Koopman matrix from the
//! frozen encoder ([`fit_demo`]), the K file ([`KFile`]), motion generation ([`generate`]) and the
//! protocol's error metrics ([`evaluate_demo`]).

use std::path::Path;

use candle_core::Tensor;
use faer::{Mat, MatRef};
use koopman_linalg::FilterPolicy;
use serde::{Deserialize, Serialize};
use training::{EvalSettings, KFit, TruncationConfig};

use crate::input::Trajectory;
use crate::model::Model;
use crate::{Error, Result};

/// Format tag of [`KFile`].
pub const KFILE_FORMAT: &str = "kdmp-koopman-v1";

/// Eigenmode filter applied to a fitted `K` (`--filter`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "snake_case")]
pub enum FilterName {
    /// No filtering.
    None,
    /// Remove the modes with `|lambda| > 1 + tol` (the paper's filter).
    Drop,
    /// Project the eigenvalues with `|lambda| > 1 + tol` onto the unit circle.
    Stabilize,
    /// No filter, but `K` from the stable fit (`koopman_linalg::fit_dmd_stable` with radius 1):
    /// spectral radius at most 1 by construction, an already stable fit unchanged (the
    /// protocol's aDMD default, `docs/protocol.md`).
    #[default]
    StableFit,
}

impl FilterName {
    /// As koopman-linalg's policy with tolerance `tol`.
    #[must_use]
    pub fn policy(self, tol: f64) -> FilterPolicy {
        match self {
            FilterName::None | FilterName::StableFit => FilterPolicy::None,
            FilterName::Drop => FilterPolicy::Drop { tol },
            FilterName::Stabilize => FilterPolicy::Stabilize { tol },
        }
    }
}

/// Which codes `K` is fitted from (`--kfit`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum KFitName {
    /// The demo's clean codes only.
    Clean,
    /// Clean codes plus `eval.noisy_fit_draws` noise-augmented copies (the training crate's
    /// evaluation default).
    #[default]
    Noisy,
}

impl KFitName {
    /// As the training crate's type.
    #[must_use]
    pub fn kfit(self) -> KFit {
        match self {
            KFitName::Clean => KFit::Clean,
            KFitName::Noisy => KFit::NoisyCodes,
        }
    }
}

/// Noisy-fit sigma of [`ReadoutName::StateInclusive`] when `--noisy-sigma` is not given
/// (scaled units, every delay-state component). Measured by the lead on LASA's 19 unseen letters
/// (protocol T = 100): the state-inclusive observables are best at this smaller sigma, while the
/// decoder readout is best at the training sigma 0.05.
pub const STATE_INCLUSIVE_NOISY_SIGMA: f64 = 0.015;

/// How a rolled-out `K` is read back as a state (`--readout`; recorded in the [`KFile`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "snake_case")]
pub enum ReadoutName {
    /// State-inclusive observables `z = [Phi(x^(d)); x]` (the codes with the current state `x`,
    /// the delay state's first `n` rows, appended): `K` is `(m + n)` square and the state is read
    /// from the last `n` rows of `K^s z_0`, no decoder (`training::Readout::StateInclusive`).
    /// Generalises to demos unlike the training ones (LASA, 19 unseen letters: mean single
    /// `E_pred` 0.0246 against 0.124 with the decoder, stable fit).
    #[default]
    StateInclusive,
    /// The paper's readout: `K` (`m` square) rolls out the codes and the decoder maps them back,
    /// the first `n` rows of `Psi(z_s)`. K files written before this option existed are of this
    /// kind.
    Decoder,
}

impl ReadoutName {
    /// As the training crate's type.
    #[must_use]
    pub fn readout(self) -> training::Readout {
        match self {
            ReadoutName::StateInclusive => training::Readout::StateInclusive,
            ReadoutName::Decoder => training::Readout::Decoder,
        }
    }

    /// The name on the command line (`state-inclusive`, `decoder`).
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            ReadoutName::StateInclusive => "state-inclusive",
            ReadoutName::Decoder => "decoder",
        }
    }

    /// Observables besides the `m` codes: the state dimension `n` for state-inclusive, else 0.
    #[must_use]
    pub fn state_rows(self, n: usize) -> usize {
        self.readout().state_rows(n)
    }

    /// The noisy-fit sigma when none is given: [`STATE_INCLUSIVE_NOISY_SIGMA`] for
    /// state-inclusive, the model's `eval.noisy_fit_sigma` (default 0.05, the training sigma) for
    /// the decoder.
    #[must_use]
    pub fn default_noisy_sigma(self, model: &Model) -> f64 {
        match self {
            ReadoutName::StateInclusive => STATE_INCLUSIVE_NOISY_SIGMA,
            ReadoutName::Decoder => model.config.eval.noisy_fit_sigma,
        }
    }
}

/// How a demonstration's `K` is fitted and filtered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Observables and readout.
    pub readout: ReadoutName,
    /// Standard deviation of the noise-augmented copies (`--noisy-sigma`, scaled units; `None`:
    /// [`ReadoutName::default_noisy_sigma`]).
    pub noisy_sigma: Option<f64>,
    /// Codes used for the fit.
    pub kfit: KFitName,
    /// Eigenmode filter.
    pub filter: FilterName,
    /// Filter tolerance (`None`: the model's `eval.filter_tol`).
    pub filter_tol: Option<f64>,
    /// Noisy-codes column budget (`--noisy-columns`, `EvalConfig::noisy_fit_column_budget`): a
    /// demo of `N` delay states draws `k = training::eval::noisy_copies(N, D, noisy_columns)` =
    /// `ceil(budget / N)` noisy copies (clamped to `1..=D`, `D = eval.noisy_fit_draws`), each
    /// weighted `D / k`; `None`: always `D` copies of weight 1 (the model's own
    /// `eval.noisy_fit_column_budget` is ignored). Default
    /// [`training::eval::DEFAULT_NOISY_COLUMN_BUDGET`] (800, the protocol's 10 copies x 80
    /// states: exactly the protocol's fit at LASA's T = 100, one copy of weight 10 at T = 1000).
    pub noisy_columns: Option<usize>,
}

impl Default for FitOptions {
    /// State-inclusive observables, noisy codes with the readout's sigma and the default column
    /// budget, the stable fit, the model's tolerance.
    fn default() -> Self {
        Self {
            readout: ReadoutName::StateInclusive,
            noisy_sigma: None,
            kfit: KFitName::Noisy,
            filter: FilterName::StableFit,
            filter_tol: None,
            noisy_columns: Some(training::eval::DEFAULT_NOISY_COLUMN_BUDGET),
        }
    }
}

impl FitOptions {
    /// The evaluation settings for `model` (the model's `eval` config with this column budget).
    ///
    /// # Errors
    /// [`Error::Usage`] for a negative or non-finite tolerance or sigma, or a zero column budget.
    pub fn settings(&self, model: &Model) -> Result<EvalSettings> {
        let tol = self.filter_tol.unwrap_or(model.config.eval.filter_tol);
        let policy =
            self.filter.policy(tol).check().map_err(|_| {
                Error::usage(format!("--filter-tol {tol}: must be finite and >= 0"))
            })?;
        if self.noisy_columns == Some(0) {
            return Err(Error::usage(
                "noisy-columns budget 0: must be >= 1 (`--noisy-columns 0` means no budget)",
            ));
        }
        let sigma = self.noisy_sigma(model);
        if !(sigma.is_finite() && sigma >= 0.0) {
            return Err(Error::usage(format!(
                "--noisy-sigma {sigma}: must be finite and >= 0"
            )));
        }
        let noisy = training::EvalConfig {
            noisy_fit_column_budget: self.noisy_columns,
            noisy_fit_sigma: sigma,
            ..model.config.eval
        };
        Ok(EvalSettings {
            kfit: self.kfit.kfit(),
            policy,
            truncation: model.config.truncation.linalg(),
            noisy,
            stable_rho_max: (self.filter == FilterName::StableFit).then_some(1.0),
            readout: self.readout.readout(),
        })
    }

    /// The noisy-fit sigma used: `--noisy-sigma`, else the readout's default.
    #[must_use]
    pub fn noisy_sigma(&self, model: &Model) -> f64 {
        self.noisy_sigma
            .unwrap_or_else(|| self.readout.default_noisy_sigma(model))
    }
}

/// An eigenvalue.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Eigenvalue {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
    /// Modulus.
    pub abs: f64,
}

fn eigenvalues(k: MatRef<'_, f64>) -> Result<Vec<Eigenvalue>> {
    Ok(to_eigenvalues(&koopman_linalg::eigenvalues(k)?))
}

fn to_eigenvalues(l: &[koopman_linalg::c64]) -> Vec<Eigenvalue> {
    l.iter()
        .map(|l| Eigenvalue {
            re: l.re,
            im: l.im,
            abs: l.norm(),
        })
        .collect()
}

/// The delay embedding of the column-major `n x T` samples `x` as a zero-copy view: state `j`
/// (`n (d + 1)` values, oldest first, as `delay_coordinates::embed`) is the contiguous run
/// `x[j n .. (j + d + 1) n]`, so the states are columns of stride `n`.
fn delay_view(x: &[f64], n: usize, d: usize) -> MatRef<'_, f64> {
    let states = x.len() / n - d;
    MatRef::from_column_major_slice_with_stride(
        &x[..(states - 1) * n + n * (d + 1)],
        n * (d + 1),
        states,
        n,
    )
}

/// The filter applied by `fit`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FilterRecord {
    /// Policy.
    pub policy: FilterName,
    /// Tolerance above 1.
    pub tol: f64,
    /// Eigenvalues removed or stabilised (a pair counts 2).
    pub n_filtered: usize,
    /// Eigenvalues of the filtered operator `k_used`.
    pub eigenvalues_after: Vec<Eigenvalue>,
    /// Spectral radius of `k_used`.
    pub spectral_radius_after: f64,
}

/// The K file: a demonstration's Koopman matrix and everything `generate` needs besides the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KFile {
    /// [`KFILE_FORMAT`].
    pub format: String,
    /// The demonstration's name.
    pub demo: String,
    /// The model's state dimension `n`.
    pub state_dim: usize,
    /// The model's delays `d`.
    pub delays: usize,
    /// The model's latent dimension `m` (`k` is `p x p`, `p` = [`KFile::observables`]).
    pub latent_dim: usize,
    /// The observables and readout `k` was fitted for: `state_inclusive` (`p = m + n`: the codes,
    /// then the state) or `decoder` (`p = m`: the codes). Absent in files written before this
    /// field existed: read as `decoder`, which is what they are.
    #[serde(default = "decoder_readout")]
    pub readout: ReadoutName,
    /// The model's scale divisor.
    pub scale_factor: f64,
    /// Sampling step of the demo after subsampling.
    pub dt: f64,
    /// Time of the demo's first sample.
    pub t0: f64,
    /// Subsampling step used.
    pub subsample: usize,
    /// Samples of the demo after subsampling (`T`).
    pub samples: usize,
    /// State column names.
    pub columns: Vec<String>,
    /// The demo's first delay window, `d + 1` samples of `n` values, user units, oldest first.
    pub window: Vec<Vec<f64>>,
    /// The fitted `K = Y2 pinv(Y1)` on the observables, `p x p`, row-major.
    pub k: Vec<f64>,
    /// The operator `generate` uses (`k` after the filter), `p x p`, row-major.
    pub k_used: Vec<f64>,
    /// Kept rank of the pseudo-inverse.
    pub rank: usize,
    /// All singular values of `Y1`, descending.
    pub singular_values: Vec<f64>,
    /// Eigenvalues of `k`, by descending modulus.
    pub eigenvalues: Vec<Eigenvalue>,
    /// Spectral radius of `k`.
    pub spectral_radius: f64,
    /// The filter applied.
    pub filter: FilterRecord,
    /// `clean` or `noisy_codes`.
    pub kfit: String,
    /// Noise-augmented copies fitted besides the clean codes, each weighted
    /// `eval.noisy_fit_draws / noisy_copies` (0 for `clean`; absent in files written before this
    /// field existed: read as 0).
    #[serde(default)]
    pub noisy_copies: usize,
    /// Standard deviation of those copies (scaled units; `None` for `clean`, and in files written
    /// before this field existed).
    #[serde(default)]
    pub noisy_sigma: Option<f64>,
    /// The pseudo-inverse truncation (the model's `truncation`).
    pub truncation: TruncationConfig,
}

fn decoder_readout() -> ReadoutName {
    ReadoutName::Decoder
}

fn row_major(m: MatRef<'_, f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect()
}

impl KFile {
    /// The number of observables `p`, the size of `k`: `latent_dim + state_dim` for
    /// state-inclusive, `latent_dim` for the decoder readout.
    #[must_use]
    pub fn observables(&self) -> usize {
        self.latent_dim + self.readout.state_rows(self.state_dim)
    }

    /// `k_used` as a matrix.
    #[must_use]
    pub fn k_used_mat(&self) -> Mat<f64> {
        let p = self.observables();
        Mat::from_fn(p, p, |i, j| self.k_used[i * p + j])
    }

    /// `k` as a matrix.
    #[must_use]
    pub fn k_mat(&self) -> Mat<f64> {
        let p = self.observables();
        Mat::from_fn(p, p, |i, j| self.k[i * p + j])
    }

    /// Parses a K file and checks its internal consistency.
    ///
    /// # Errors
    /// [`Error::KFile`] naming the field.
    pub fn from_json(text: &str, file: &Path) -> Result<Self> {
        let bad = |what: String| Error::KFile {
            file: file.to_path_buf(),
            what,
        };
        let raw: serde_json::Value =
            serde_json::from_str(text).map_err(|e| bad(format!("invalid JSON: {e}")))?;
        let format = raw.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if format != KFILE_FORMAT {
            return Err(bad(format!(
                "field `format` is `{format}`, this kdmp reads `{KFILE_FORMAT}` (a file from `kdmp fit`)"
            )));
        }
        let k: KFile =
            serde_json::from_value(raw).map_err(|e| bad(format!("invalid field: {e}")))?;
        let (m, p) = (k.latent_dim, k.observables());
        if k.k.len() != p * p || k.k_used.len() != p * p {
            let why = match k.readout {
                ReadoutName::StateInclusive => format!(
                    "readout `state_inclusive` with latent_dim {m} and state_dim {} needs \
                     (m + n)^2 = {}",
                    k.state_dim,
                    p * p
                ),
                ReadoutName::Decoder => {
                    format!(
                        "readout `decoder` with latent_dim {m} needs m^2 = {}",
                        p * p
                    )
                }
            };
            return Err(bad(format!(
                "fields `k`/`k_used` have {}/{} entries, but {why}: the file's size does not \
                 match its readout",
                k.k.len(),
                k.k_used.len(),
            )));
        }
        if k.window.len() != k.delays + 1 || k.window.iter().any(|w| w.len() != k.state_dim) {
            return Err(bad(format!(
                "field `window` must hold d + 1 = {} samples of {} values",
                k.delays + 1,
                k.state_dim
            )));
        }
        let finite = k
            .k_used
            .iter()
            .chain(k.window.iter().flatten())
            .all(|v| v.is_finite());
        if !(finite && k.dt.is_finite() && k.dt > 0.0) {
            return Err(bad("non-finite `k_used`, `window` or `dt`".into()));
        }
        Ok(k)
    }

    /// Reads a K file.
    ///
    /// # Errors
    /// [`Error::Read`], then as [`KFile::from_json`].
    pub fn read(file: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(file).map_err(|source| Error::Read {
            file: file.to_path_buf(),
            source,
        })?;
        Self::from_json(&text, file)
    }

    /// The file as JSON text.
    #[must_use]
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("K file serialises")
    }

    /// Checks that this K file was fitted with `model` (dimensions and scaling).
    ///
    /// # Errors
    /// [`Error::KFile`] naming the mismatching field and both values.
    pub fn check_model(&self, model: &Model, file: &Path) -> Result<()> {
        let meta = &model.meta;
        let checks = [
            ("state_dim", self.state_dim as f64, meta.state_dim as f64),
            ("delays", self.delays as f64, meta.delays as f64),
            (
                "latent_dim",
                self.latent_dim as f64,
                model.config.model.latent_dim as f64,
            ),
            ("scale_factor", self.scale_factor, meta.scale_factor),
        ];
        for (field, mine, theirs) in checks {
            // A JSON number may come back one ulp off: relative tolerance 1e-12.
            if !crate::model::rel_close(mine, theirs) {
                return Err(Error::KFile {
                    file: file.to_path_buf(),
                    what: format!(
                        "field `{field}` = {mine}, the model {} has {theirs}: fitted with another model",
                        model.dir.display()
                    ),
                });
            }
        }
        Ok(())
    }
}

/// Fits `demo`'s own Koopman matrix with the frozen encoder (one pseudo-inverse, then the
/// filter). `demo` is in user units and already subsampled by `subsample` (recorded only).
///
/// # Errors
/// [`Error::DimMismatch`], [`Error::TooShort`], [`Error::Usage`] (filter tolerance), fit errors.
pub fn fit_demo(
    model: &Model,
    demo: &Trajectory,
    file: &Path,
    subsample: usize,
    options: &FitOptions,
) -> Result<KFile> {
    model.check_demo(file, demo, subsample)?;
    let settings = options.settings(model)?;
    let d = model.meta.delays;
    let n = model.meta.state_dim;
    let scaling = model.meta.scaling()?;
    let scaled = scaling.apply(demo.x.as_ref());
    // The scaled samples, column-major and contiguous, viewed as delay states.
    let mut samples = Vec::with_capacity(n * demo.len());
    for j in 0..demo.len() {
        samples.extend(scaled.col(j).iter().copied());
    }
    let xd = delay_view(&samples, n, d);
    let stream = metrics::stream_for_name(&demo.name);
    let state_rows = options.readout.state_rows(n);
    let (fit, stable, eigs) = match settings.stable_rho_max {
        Some(rho_max) => {
            let f = training::fit_new_demo_stable_observables(
                &model.autoencoder,
                xd,
                state_rows,
                settings.kfit,
                settings.truncation,
                &settings.noisy,
                stream,
                rho_max,
                training::eval::FitRoute::Gram,
            )?;
            (f.demo, Some(f.stable), to_eigenvalues(&f.eigenvalues))
        }
        None => {
            let fit = training::fit_new_demo_observables(
                &model.autoencoder,
                xd,
                state_rows,
                settings.kfit,
                settings.truncation,
                &settings.noisy,
                stream,
            )?;
            let eigs = eigenvalues(fit.fit.k.as_ref())?;
            (fit, None, eigs)
        }
    };
    let k = fit.fit.k;
    let spectral_radius = eigs.iter().map(|e| e.abs).fold(0.0, f64::max);
    let (k_used, n_filtered) = match (stable, settings.policy) {
        (Some(stable), _) => (stable.k, stable.n_clipped),
        (None, FilterPolicy::None) => (k.clone(), 0),
        (None, p) => koopman_linalg::filtered_operator(k.as_ref(), p)?,
    };
    let eigenvalues_after = if n_filtered == 0 {
        eigs.clone()
    } else {
        eigenvalues(k_used.as_ref())?
    };
    let spectral_radius_after = eigenvalues_after.iter().map(|e| e.abs).fold(0.0, f64::max);
    let tol = match settings.policy {
        FilterPolicy::Drop { tol } | FilterPolicy::Stabilize { tol } => tol,
        FilterPolicy::None => options.filter_tol.unwrap_or(model.config.eval.filter_tol),
    };
    Ok(KFile {
        format: KFILE_FORMAT.into(),
        demo: demo.name.clone(),
        state_dim: n,
        delays: d,
        latent_dim: k.nrows() - state_rows,
        readout: options.readout,
        scale_factor: model.meta.scale_factor,
        dt: demo.dt,
        t0: demo.t[0],
        subsample,
        samples: demo.len(),
        columns: demo.columns.clone(),
        window: (0..=d)
            .map(|j| (0..n).map(|i| demo.x[(i, j)]).collect())
            .collect(),
        k: row_major(k.as_ref()),
        k_used: row_major(k_used.as_ref()),
        rank: fit.fit.rank,
        singular_values: fit.fit.singular_values,
        eigenvalues: eigs,
        spectral_radius,
        filter: FilterRecord {
            policy: options.filter,
            tol,
            n_filtered,
            eigenvalues_after,
            spectral_radius_after,
        },
        kfit: match settings.kfit {
            KFit::Clean => "clean".into(),
            KFit::NoisyCodes => "noisy_codes".into(),
        },
        noisy_copies: match settings.kfit {
            KFit::Clean => 0,
            KFit::NoisyCodes => training::eval::noisy_copies(
                xd.ncols(),
                settings.noisy.noisy_fit_draws,
                settings.noisy.noisy_fit_column_budget,
            ),
        },
        noisy_sigma: match settings.kfit {
            KFit::Clean => None,
            KFit::NoisyCodes => Some(settings.noisy.noisy_fit_sigma),
        },
        truncation: model.config.truncation,
    })
}

/// Generates `samples` samples (sample 0 = the start) from `kfile`'s operator.
///
/// The initial delay state is `kfile.window` (the demo's first `d + 1` samples); with `start`,
/// that window translated so its first sample is `start` (every sample shifted by
/// `start - window[0]`). Then `z_0` = the observables of `window / c` (`training::observables`:
/// `Phi(window / c)`, with the window's first sample appended for
/// [`ReadoutName::StateInclusive`]), `z_s = K_used^s z_0`, and sample `s` is `c` times the state
/// read from `z_s`: its last `n` entries (state-inclusive), or the first `n` entries of
/// `Psi(z_s)` (decoder); `c` = the model's scale factor.
///
/// # Errors
/// [`Error::KFile`] if the K file belongs to another model, [`Error::Usage`] for a `start` of the
/// wrong length or non-finite, or `samples == 0`, [`Error::Diverged`] for a non-finite result.
pub fn generate(
    model: &Model,
    kfile: &KFile,
    kfile_path: &Path,
    start: Option<&[f64]>,
    samples: usize,
) -> Result<Trajectory> {
    kfile.check_model(model, kfile_path)?;
    let (n, d) = (kfile.state_dim, kfile.delays);
    if samples == 0 {
        return Err(Error::usage("--steps must be >= 1"));
    }
    let offset: Vec<f64> = match start {
        None => vec![0.0; n],
        Some(s) => {
            if s.len() != n {
                return Err(Error::usage(format!(
                    "--start has {} values, the model's state dimension is {n}",
                    s.len()
                )));
            }
            if let Some(i) = s.iter().position(|v| !v.is_finite()) {
                return Err(Error::usage(format!(
                    "--start value {} is not finite",
                    i + 1
                )));
            }
            (0..n).map(|i| s[i] - kfile.window[0][i]).collect()
        }
    };
    let c = model.meta.scale_factor;
    let state = Mat::from_fn(n * (d + 1), 1, |r, _| {
        let (j, i) = (r / n, r % n);
        (kfile.window[j][i] + offset[i]) / c
    });
    let state_rows = kfile.readout.state_rows(n);
    let z0 = training::observables(&model.autoencoder, state.as_ref(), state_rows)?;
    let z0: Vec<f64> = (0..z0.nrows()).map(|i| z0[(i, 0)]).collect();
    let k = kfile.k_used_mat();
    let steps = samples - 1;
    let z = koopman_linalg::rollout(k.as_ref(), &z0, steps);
    koopman_linalg::clear_upper_avx_state();
    let mut x = Mat::<f64>::zeros(n, samples);
    for i in 0..n {
        // Exactly the start when given (w_0 + (s - w_0) can differ from s by an ulp).
        x[(i, 0)] = start.map_or(kfile.window[0][i], |s| s[i]);
    }
    if steps > 0 && state_rows > 0 {
        // State-inclusive: the state rows of z_s, no decoder.
        let m = kfile.latent_dim;
        for s in 0..steps {
            for i in 0..n {
                x[(i, s + 1)] = c * z[(m + i, s)];
            }
        }
    } else if steps > 0 {
        let m = z.nrows();
        let mut v = Vec::with_capacity(m * steps);
        for s in 0..steps {
            for i in 0..m {
                let val = z[(i, s)];
                if !val.is_finite() {
                    return Err(Error::Diverged {
                        step: s + 1,
                        spectral_radius: kfile.filter.spectral_radius_after,
                    });
                }
                v.push(val);
            }
        }
        let t = Tensor::from_vec(v, (steps, m), model.autoencoder.device())?;
        let decoded = model.autoencoder.decode(&t)?.to_vec2::<f64>()?;
        for (s, row) in decoded.iter().enumerate() {
            for i in 0..n {
                x[(i, s + 1)] = c * row[i];
            }
        }
    }
    for j in 0..samples {
        if (0..n).any(|i| !x[(i, j)].is_finite()) {
            return Err(Error::Diverged {
                step: j,
                spectral_radius: kfile.filter.spectral_radius_after,
            });
        }
    }
    Ok(Trajectory {
        name: format!("{}-generated", kfile.demo),
        columns: kfile.columns.clone(),
        t: (0..samples)
            .map(|j| kfile.t0 + j as f64 * kfile.dt)
            .collect(),
        dt: kfile.dt,
        x,
    })
}

/// One demonstration's evaluation (`kdmp eval`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoEval {
    /// Demo name.
    pub name: String,
    /// The file.
    pub file: String,
    /// Samples after subsampling.
    pub samples: usize,
    /// Whether it was a training demonstration (same name as one in `kdmp.json`).
    pub train: bool,
    /// Kept rank of its `K`.
    pub rank: usize,
    /// Spectral radius of its fitted `K`.
    pub spectral_radius: f64,
    /// Eigenvalues filtered.
    pub n_filtered: usize,
    /// `E_pred` of the single reconstruction (scaled units; `None`: diverged).
    pub single_pred: Option<f64>,
    /// `E_lin` of the single reconstruction (`None`: diverged).
    pub single_lin: Option<f64>,
    /// Mean `E_pred` over the protocol's noisy initial conditions (`None`: one diverged).
    pub noisy_pred: Option<f64>,
    /// Mean `E_lin` over the noisy initial conditions.
    pub noisy_lin: Option<f64>,
    /// DTW distance of the single reconstruction to the demo (user units).
    pub dtw: Option<f64>,
    /// Swept error area (planar demos only).
    pub swept_error_area: Option<f64>,
    /// Velocity RMSE (user units per time unit).
    pub velocity_rmse: Option<f64>,
    /// Distance between the final points (user units).
    pub final_point_error: Option<f64>,
}

/// The protocol's metrics for one demonstration (already subsampled): its own `K` from the frozen
/// encoder, the single reconstruction from its first delay state and the noisy ones from the
/// protocol's perturbed initial conditions (`protocol::ProtocolParams::default()` with the model's
/// delays), then `E_pred`, `E_lin` and the literature metrics against the demo's first `T - d`
/// samples.
///
/// # Errors
/// As [`fit_demo`]; evaluation errors.
pub fn evaluate_demo(
    model: &Model,
    demo: &Trajectory,
    file: &Path,
    subsample: usize,
    options: &FitOptions,
) -> Result<DemoEval> {
    model.check_demo(file, demo, subsample)?;
    let settings = options.settings(model)?;
    let protocol = protocol::ProtocolParams {
        delays: model.meta.delays,
        ..protocol::ProtocolParams::default()
    }
    .check()
    .map_err(|e| Error::usage(format!("protocol: {e}")))?;
    let scaling = model.meta.scaling()?;
    let train = model.meta.demos.iter().any(|r| r.name == demo.name);
    let letter = protocol::Letter {
        name: demo.name.clone(),
        index: 0,
        train,
        traj: scaling.apply(demo.x.as_ref()),
        scaling,
        dt: demo.dt,
    };
    let (result, rec) =
        training::evaluate_letter(&model.autoencoder, &protocol, &letter, &settings)?;
    let span = rec.single.ncols();
    let a = scaling.invert(rec.single.as_ref());
    let b = demo.x.as_ref().subcols(0, span);
    let finite = !result.single.pred.is_diverged();
    let lit = |f: &dyn Fn() -> std::result::Result<f64, metrics::Error>| {
        if finite {
            f().ok()
        } else {
            None
        }
    };
    Ok(DemoEval {
        name: demo.name.clone(),
        file: file.display().to_string(),
        samples: demo.len(),
        train,
        rank: result.rank,
        spectral_radius: rec.spectral_radius,
        n_filtered: result.n_filtered,
        single_pred: result.single.pred.sum(),
        single_lin: result.single.lin.sum(),
        noisy_pred: result.noisy.pred.sum(),
        noisy_lin: result.noisy.lin.sum(),
        dtw: lit(&|| metrics::dtw_distance(a.as_ref(), b)),
        swept_error_area: lit(&|| metrics::swept_error_area(a.as_ref(), b)),
        velocity_rmse: lit(&|| metrics::velocity_rmse(a.as_ref(), b, demo.dt)),
        final_point_error: lit(&|| metrics::final_point_error(a.as_ref(), b)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_view_is_the_delay_embedding() {
        let x = Mat::from_fn(3, 12, |i, j| (10 * j + i) as f64 + 0.5);
        let flat: Vec<f64> = (0..12)
            .flat_map(|j| (0..3).map(move |i| (10 * j + i) as f64 + 0.5))
            .collect();
        for d in [0, 1, 4, 10] {
            let want = delay_coordinates::embed(x.as_ref(), d).expect("embeds");
            let got = delay_view(&flat, 3, d);
            assert_eq!(got.to_owned(), want, "d = {d}");
        }
    }
}
