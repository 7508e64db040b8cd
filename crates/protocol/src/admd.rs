//! aDMD on the protocol's letters: the letter loop around the training crate's per-demo
//! evaluation (`training::evaluate_demo`, which knows nothing of LASA).
//!
//! A [`Letter`] becomes a `training::Demo` (its scaled trajectory, the protocol's delays, its
//! scaling and `dt`, the protocol's noisy-initial-condition sampler), and the
//! `training::DemoResult` becomes the [`LetterResult`] every table reads (name and train/unseen
//! split added, every number moved unchanged).

use autoencoder::Autoencoder;
use rayon::prelude::*;
use training::{DemoResult, EvalSettings, Horizon, Reconstruction, TrainingData};

use crate::error::{Error, Result};
use crate::params::{Letter, Protocol};
use crate::result::{eigenvalue_pair, Evaluated, LetterResult, Reconstructions};

/// The `training::Demo` of a protocol letter.
#[must_use]
pub fn demo_of<'a>(protocol: &'a Protocol, letter: &'a Letter) -> training::Demo<'a> {
    training::Demo {
        name: &letter.name,
        traj: letter.traj.as_ref(),
        delays: protocol.params().delays,
        scaling: &letter.scaling,
        dt: letter.dt,
        sampler: protocol.sampler(),
    }
}

/// The protocol's result row of a letter's `training::DemoResult`.
#[must_use]
pub fn letter_result(letter: &Letter, r: DemoResult) -> LetterResult {
    LetterResult {
        name: letter.name.clone(),
        train: letter.train,
        single: r.single,
        noisy: r.noisy,
        literature: r.literature,
        rank: r.rank,
        observables: r.observables,
        n_filtered: r.n_filtered,
        samples: r.samples,
    }
}

/// Evaluates one letter over `horizon` (Table 1: `Horizon::Demo`; the paper's `N_d`-step sums:
/// `Horizon::Windows`) with the frozen encoder: `training::evaluate_demo` of [`demo_of`].
///
/// # Errors
/// [`Error::Training`] naming the letter.
pub fn evaluate_admd_letter(
    model: &Autoencoder,
    protocol: &Protocol,
    letter: &Letter,
    settings: &EvalSettings,
    horizon: Horizon,
) -> Result<(LetterResult, Reconstruction)> {
    let (r, rec) = training::evaluate_demo(model, &demo_of(protocol, letter), settings, horizon)
        .map_err(|source| Error::Training {
            name: letter.name.clone(),
            source,
        })?;
    Ok((letter_result(letter, r), rec))
}

/// [`evaluate_admd_letter`] for every letter, in parallel across letters on a pool of
/// `training::eval::FIT_THREADS` (2) threads built for the call (each fit forks its two encoder
/// calls on it too: `training` owns no threads); results in the letters' order, bit-identical
/// for any thread count.
///
/// # Errors
/// The first letter's error in the letters' order, as [`evaluate_admd_letter`];
/// [`Error::Threads`] if the pool cannot be started.
pub fn evaluate_admd(
    model: &Autoencoder,
    protocol: &Protocol,
    letters: &[Letter],
    settings: &EvalSettings,
    horizon: Horizon,
) -> Result<Vec<(LetterResult, Reconstruction)>> {
    let threads = training::eval::FIT_THREADS;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("protocol-eval-{i}"))
        .build()
        .map_err(|e| Error::Threads {
            threads,
            what: e.to_string(),
        })?;
    // Every letter's result, then the first error in the letters' order (whatever the threads).
    let results: Vec<Result<(LetterResult, Reconstruction)>> = pool.install(|| {
        letters
            .par_iter()
            .map(|l| evaluate_admd_letter(model, protocol, l, settings, horizon))
            .collect()
    });
    results.into_iter().collect()
}

/// [`evaluate_admd`] with each letter's reconstructions and eigenvalues as every method reports
/// them ([`Reconstructions`]): a stable fit's before/after pair is the plain pseudo-inverse fit's
/// eigenvalues and the stable operator's; otherwise those of `K` before and after `policy`.
///
/// # Errors
/// As [`evaluate_admd`]; [`Error::Linalg`] naming the letter if an eigen-decomposition fails.
pub(crate) fn evaluate_admd_reconstructions(
    model: &Autoencoder,
    protocol: &Protocol,
    letters: &[Letter],
    settings: &EvalSettings,
    horizon: Horizon,
) -> Result<Vec<Evaluated>> {
    let evaluated = evaluate_admd(model, protocol, letters, settings, horizon)?;
    letters
        .iter()
        .zip(evaluated)
        .map(|(letter, (result, rec))| {
            let le = |source| Error::Linalg {
                name: letter.name.clone(),
                source,
            };
            let (before, after) = match &rec.unconstrained_k {
                // Stable fit: before = the plain pinv fit, after = the stable operator.
                Some(plain) => (
                    koopman_linalg::eigen(plain.as_ref())
                        .map_err(le)?
                        .eigenvalues,
                    koopman_linalg::eigen(rec.k.as_ref())
                        .map_err(le)?
                        .eigenvalues,
                ),
                None => eigenvalue_pair(rec.k.as_ref(), settings.policy).map_err(le)?,
            };
            Ok(Evaluated {
                result,
                reconstructions: Reconstructions {
                    single: rec.single,
                    noisy: rec.noisy,
                    eigenvalues_before: before,
                    eigenvalues_after: after,
                },
            })
        })
        .collect()
}

/// The protocol's training letters (`letter.train`), embedded with `delays` delay coordinates.
///
/// # Errors
/// [`Error::Training`] as `training::TrainingData::from_trajectories` (no training letter,
/// embedding errors; no letter named).
pub fn training_data(letters: &[Letter], delays: usize) -> Result<TrainingData> {
    let trajs: Vec<(String, faer::MatRef<'_, f64>)> = letters
        .iter()
        .filter(|l| l.train)
        .map(|l| (l.name.clone(), l.traj.as_ref()))
        .collect();
    TrainingData::from_trajectories(&trajs, delays).map_err(|source| Error::Training {
        name: String::new(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use autoencoder::AutoencoderConfig;
    use faer::Mat;
    use koopman_linalg::{FilterPolicy, Truncation};
    use training::{EvalConfig, KFit, Readout};

    use crate::params::ProtocolParams;

    /// One synthetic letter through the protocol (T = 100, d = 20): a line in x, a sine in y.
    fn letter() -> (Protocol, Letter) {
        let shape = lasa::Shape {
            name: "Angle".into(),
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
        };
        let protocol = ProtocolParams {
            shapes: vec!["Angle".into()],
            ..Default::default()
        }
        .check()
        .expect("protocol");
        let letter = protocol.prepare(&[shape]).expect("letter").remove(0);
        (protocol, letter)
    }

    #[test]
    fn a_letter_is_its_demo_with_the_protocol_split() {
        // The letter loop adds the name and the split and moves every number unchanged; the
        // horizon is the caller's (Table 1: every sample; the paper's: T - d).
        let config = AutoencoderConfig::default().check().expect("valid");
        let model = Autoencoder::new(&config, 3).expect("model");
        let (protocol, letter) = letter();
        let t = letter.traj.ncols();
        let d = protocol.params().delays;
        let settings = EvalSettings {
            kfit: KFit::NoisyCodes,
            policy: FilterPolicy::None,
            truncation: Truncation::default_rel(),
            noisy: EvalConfig {
                noisy_fit_sigma: training::eval::STATE_INCLUSIVE_NOISY_SIGMA,
                ..EvalConfig::default()
            },
            stable_rho_max: Some(1.0),
            readout: Readout::StateInclusive,
        };
        for (horizon, samples) in [(Horizon::Demo, t), (Horizon::Windows, t - d)] {
            let (r, rec) = evaluate_admd_letter(&model, &protocol, &letter, &settings, horizon)
                .expect("evaluates");
            let (want, want_rec) =
                training::evaluate_demo(&model, &demo_of(&protocol, &letter), &settings, horizon)
                    .expect("evaluates");
            assert_eq!(r, letter_result(&letter, want.clone()));
            assert_eq!((r.name.as_str(), r.train), ("Angle", letter.train));
            assert_eq!(r.samples, samples);
            assert_eq!(r.single.pred, want.single.pred);
            assert_eq!(rec.single, want_rec.single);
            let all = evaluate_admd(
                &model,
                &protocol,
                std::slice::from_ref(&letter),
                &settings,
                horizon,
            )
            .expect("evaluates");
            assert_eq!(all[0].0, r);
        }
        let data = training_data(std::slice::from_ref(&letter), d).expect("data");
        assert_eq!(data.names(), std::slice::from_ref(&letter.name));
        assert_eq!(data.lengths(), [t - d]);
    }
}
