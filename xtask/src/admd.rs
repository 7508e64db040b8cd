//! aDMD on the protocol's LASA letters: the letter loops of the tables around the training
//! crate's per-demo evaluation (`training::evaluate_demo`, which knows nothing of LASA).
//!
//! A `protocol::Letter` becomes a `training::Demo` (its scaled trajectory, the protocol's delays,
//! its scaling and `dt`, the protocol's noisy-initial-condition sampler), and the
//! `training::DemoResult` becomes the `protocol::LetterResult` every table reads (name and
//! train/unseen split added, every number moved unchanged).

use autoencoder::Autoencoder;
use protocol::{Errors, Letter, LetterResult, Protocol};
use rayon::prelude::*;
use training::{DemoResult, EvalSettings, Horizon, Reconstruction, TrainingData};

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
        single: Errors {
            pred: r.single.pred,
            lin: r.single.lin,
        },
        noisy: Errors {
            pred: r.noisy.pred,
            lin: r.noisy.lin,
        },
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
/// `training::Error::Eval` naming the letter.
pub fn evaluate_letter(
    model: &Autoencoder,
    protocol: &Protocol,
    letter: &Letter,
    settings: &EvalSettings,
    horizon: Horizon,
) -> training::Result<(LetterResult, Reconstruction)> {
    let (r, rec) = training::evaluate_demo(model, &demo_of(protocol, letter), settings, horizon)?;
    Ok((letter_result(letter, r), rec))
}

/// [`evaluate_letter`] for every letter, in parallel across letters on a pool of
/// `training::eval::FIT_THREADS` (2) threads built for the call (each fit forks its two encoder
/// calls on it too: `training` owns no threads, and xtask's global pool has one,
/// `training::init_global_pool`); results
/// in the letters' order, bit-identical for any thread count.
///
/// # Errors
/// The first letter's error, as [`evaluate_letter`]; `training::Error::Data` if the pool
/// cannot be started.
pub fn evaluate_letters(
    model: &Autoencoder,
    protocol: &Protocol,
    letters: &[Letter],
    settings: &EvalSettings,
    horizon: Horizon,
) -> training::Result<Vec<(LetterResult, Reconstruction)>> {
    let threads = training::eval::FIT_THREADS;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("xtask-eval-{i}"))
        .build()
        .map_err(|e| training::Error::Data {
            what: format!("cannot start {threads} evaluation threads: {e}"),
        })?;
    // Every letter's result, then the first error in the letters' order (whatever the threads).
    let results: Vec<training::Result<(LetterResult, Reconstruction)>> = pool.install(|| {
        letters
            .par_iter()
            .map(|l| evaluate_letter(model, protocol, l, settings, horizon))
            .collect()
    });
    results.into_iter().collect()
}

/// The protocol's training letters (`letter.train`), embedded with `delays` delay coordinates.
///
/// # Errors
/// As `training::TrainingData::from_trajectories` (no training letter, embedding errors).
pub fn training_data(letters: &[Letter], delays: usize) -> training::Result<TrainingData> {
    let trajs: Vec<(String, faer::MatRef<'_, f64>)> = letters
        .iter()
        .filter(|l| l.train)
        .map(|l| (l.name.clone(), l.traj.as_ref()))
        .collect();
    TrainingData::from_trajectories(&trajs, delays)
}

#[cfg(test)]
mod tests {
    use super::*;
    use autoencoder::AutoencoderConfig;
    use faer::Mat;
    use koopman_linalg::{FilterPolicy, Truncation};
    use training::{EvalConfig, KFit, Readout};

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
        let protocol = protocol::ProtocolParams {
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
                noisy_fit_sigma: 0.015,
                ..EvalConfig::default()
            },
            stable_rho_max: Some(1.0),
            readout: Readout::StateInclusive,
        };
        for (horizon, samples) in [(Horizon::Demo, t), (Horizon::Windows, t - d)] {
            let (r, rec) =
                evaluate_letter(&model, &protocol, &letter, &settings, horizon).expect("evaluates");
            let (want, want_rec) =
                training::evaluate_demo(&model, &demo_of(&protocol, &letter), &settings, horizon)
                    .expect("evaluates");
            assert_eq!(r, letter_result(&letter, want.clone()));
            assert_eq!((r.name.as_str(), r.train), ("Angle", letter.train));
            assert_eq!(r.samples, samples);
            assert_eq!(r.single.pred, want.single.pred);
            assert_eq!(rec.single, want_rec.single);
            let all = evaluate_letters(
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
