//! Trainer-level tests: determinism, checkpoint round trip and exact resume, NaN detection.

use std::ops::ControlFlow::{Break, Continue};

use super::*;
use autoencoder::{Activation, AutoencoderConfig};
use candle_core::Tensor;
use faer::Mat;

/// Two small planar curves (spiral-like, ending near the origin like LASA letters).
fn tiny_data(delays: usize) -> TrainingData {
    let curve = |w: f64| {
        Mat::from_fn(2, 24, |i, j| {
            let s = j as f64 / 23.0;
            let r = 1.0 - s;
            if i == 0 {
                r * (w * s).cos()
            } else {
                r * (w * s).sin()
            }
        })
    };
    let (a, b) = (curve(3.0), curve(-2.0));
    TrainingData::from_trajectories(
        &[("a".into(), a.as_ref()), ("b".into(), b.as_ref())],
        delays,
    )
    .expect("data")
}

fn tiny_config(epochs: usize) -> ValidRunConfig {
    let mut c = RunConfig {
        model: AutoencoderConfig {
            input_dim: 2 * 4,
            latent_dim: 5,
            hidden: vec![8, 8],
            activation: Activation::Elu { alpha: 1.0 },
        },
        epochs,
        ..Default::default()
    };
    c.checkpoint_every = 3;
    c.optimizer.lr = 5e-3;
    c.check().expect("valid")
}

fn weights(t: &Trainer) -> Vec<Vec<f64>> {
    t.model()
        .params()
        .iter()
        .map(|p| p.var.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
        .collect()
}

#[test]
fn same_seed_same_bits_and_loss_decreases() -> Result<()> {
    let cfg = tiny_config(30);
    let mut a = Trainer::new(&cfg, tiny_data(3))?;
    let mut b = Trainer::new(&cfg, tiny_data(3))?;
    let mut la = Vec::new();
    let mut lb = Vec::new();
    a.run(None, &mut |r| {
        la.push(r.terms);
        Continue(())
    })?;
    b.run(None, &mut |r| {
        lb.push(r.terms);
        Continue(())
    })?;
    assert_eq!(la, lb);
    assert_eq!(weights(&a), weights(&b));
    assert!(la[29].total < la[0].total, "{:?} -> {:?}", la[0], la[29]);
    // A different seed gives different weights.
    let mut other = tiny_config(30).get().clone();
    other.seed = 2;
    let mut c = Trainer::new(&other.check()?, tiny_data(3))?;
    c.run(None, &mut |_| Continue(()))?;
    assert_ne!(weights(&a), weights(&c));
    Ok(())
}

#[test]
fn resume_equals_uninterrupted_run_bit_for_bit() -> Result<()> {
    let dir = tempfile::tempdir().expect("tempdir");
    let full_cfg = tiny_config(10);
    let mut full = Trainer::new(&full_cfg, tiny_data(3))?;
    let mut full_losses = Vec::new();
    full.run(None, &mut |r| {
        full_losses.push(r.terms);
        Continue(())
    })?;

    // Stop after 6 of the 10 epochs (the learning-rate schedule is the 10-epoch one), checkpoint,
    // then resume to 10.
    let mut first = Trainer::new(&full_cfg, tiny_data(3))?;
    let mut losses = Vec::new();
    for _ in 0..6 {
        losses.push(first.step()?.terms);
    }
    let path = dir.path().join(CHECKPOINT_FILE);
    first.save_checkpoint(&path)?;
    assert!(path.exists());
    // The atomic write leaves only the checkpoint (no temporary beside it).
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .expect("read_dir")
        .map(|e| e.expect("entry").file_name())
        .collect();
    assert_eq!(names, [CHECKPOINT_FILE]);

    let mut resumed = Trainer::resume(&full_cfg, tiny_data(3), &path)?;
    assert_eq!(resumed.epoch(), 6);
    assert_eq!(resumed.adam(), first.adam());
    assert_eq!(weights(&resumed), weights(&first));
    resumed.run(None, &mut |r| {
        losses.push(r.terms);
        Continue(())
    })?;
    assert_eq!(losses, full_losses);
    assert_eq!(weights(&resumed), weights(&full));
    assert_eq!(resumed.adam(), full.adam());
    Ok(())
}

/// An observer that breaks after epoch 5 of 10 (checkpoint_every = 3, so the last periodic
/// checkpoint is at epoch 3): the run stops there, says so, leaves the checkpoint of epoch 5 and
/// no model file, and resuming it to 10 epochs gives the bits of the uninterrupted run.
#[test]
fn a_break_leaves_the_checkpoint_of_its_epoch_which_resumes_to_the_same_bits() -> Result<()> {
    let cfg = tiny_config(10);
    let full_dir = tempfile::tempdir().expect("tempdir");
    let mut full = Trainer::new(&cfg, tiny_data(3))?;
    let whole = full.run(Some(full_dir.path()), &mut |_| Continue(()))?;
    assert!(!whole.stopped());
    assert_eq!(whole.outcome, RunOutcome::Finished);

    let dir = tempfile::tempdir().expect("tempdir");
    let mut first = Trainer::new(&cfg, tiny_data(3))?;
    let mut seen = Vec::new();
    let stopped = first.run(Some(dir.path()), &mut |r| {
        seen.push(r.epoch);
        if r.epoch == 5 {
            Break(())
        } else {
            Continue(())
        }
    })?;
    assert_eq!(seen, [1, 2, 3, 4, 5]);
    assert_eq!(stopped.outcome, RunOutcome::Stopped);
    assert_eq!((stopped.final_epoch, stopped.epochs_run), (5, 5));
    let path = dir.path().join(CHECKPOINT_FILE);
    assert_eq!(stopped.checkpoint.as_deref(), Some(path.as_path()));
    assert!(!dir.path().join(MODEL_FILE).exists());
    assert_eq!(crate::checkpoint::read(&path)?.epoch, 5);

    let mut resumed = Trainer::resume(&cfg, tiny_data(3), &path)?;
    assert_eq!(resumed.epoch(), 5);
    let rest = resumed.run(Some(dir.path()), &mut |_| Continue(()))?;
    assert_eq!((rest.outcome, rest.epochs_run), (RunOutcome::Finished, 5));
    assert_eq!(weights(&resumed), weights(&full));
    assert_eq!(resumed.adam(), full.adam());
    // The files' bytes are not comparable (safetensors writes its metadata map in hash order):
    // compare what they hold.
    let read = |d: &std::path::Path| crate::checkpoint::read(&d.join(CHECKPOINT_FILE));
    let (a, b) = (read(dir.path())?, read(full_dir.path())?);
    assert_eq!((a.epoch, a.last, &a.adam), (b.epoch, b.last, &b.adam));
    let flat = |m: &autoencoder::Autoencoder| -> Vec<Vec<f64>> {
        m.params()
            .iter()
            .map(|p| p.var.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
            .collect()
    };
    assert_eq!(flat(&a.model), flat(&b.model));
    let load = |d: &std::path::Path| autoencoder::Autoencoder::load(d.join(MODEL_FILE));
    assert_eq!(flat(&load(dir.path())?), flat(&load(full_dir.path())?));
    Ok(())
}

#[test]
fn resume_rejects_a_different_run() -> Result<()> {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = tiny_config(2);
    Trainer::new(&cfg, tiny_data(3))?.run(Some(dir.path()), &mut |_| Continue(()))?;
    let mut other = cfg.get().clone();
    other.loss.alpha = 1.0;
    let e = Trainer::resume(
        &other.check()?,
        tiny_data(3),
        &dir.path().join(CHECKPOINT_FILE),
    )
    .unwrap_err();
    assert!(matches!(e, Error::ResumeMismatch { .. }), "{e}");
    assert!(e.to_string().contains("loss"), "{e}");
    Ok(())
}

#[test]
fn nan_weight_stops_with_epoch_and_term_and_keeps_the_checkpoint() -> Result<()> {
    for engine in [Engine::Native, Engine::Candle] {
        nan_stop(engine)?;
    }
    Ok(())
}

fn nan_stop(engine: Engine) -> Result<()> {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut cfg = tiny_config(3).get().clone();
    cfg.engine = engine;
    let cfg = cfg.check()?;
    let mut t = Trainer::new(&cfg, tiny_data(3))?;
    t.run(Some(dir.path()), &mut |_| Continue(()))?;
    let path = dir.path().join(CHECKPOINT_FILE);
    let before = std::fs::read(&path).expect("checkpoint");
    let mut more = cfg.get().clone();
    more.epochs = 6;
    let mut t = Trainer::resume(&more.check()?, tiny_data(3), &path)?;
    // Poison the decoder's output bias: L_lin stays finite, L_pred is the first non-finite term.
    let p = t.model().params().last().expect("params").var.clone();
    p.set(&Tensor::full(f64::NAN, p.dims(), p.device())?)?;
    match t.run(Some(dir.path()), &mut |_| Continue(())) {
        Err(Error::NonFiniteLoss { epoch, term, .. }) => {
            assert_eq!((epoch, term), (4, "L_pred"), "{engine:?}");
        }
        r => panic!("{engine:?}: expected NonFiniteLoss, got {r:?}"),
    }
    assert_eq!(t.epoch(), 3);
    assert_eq!(std::fs::read(&path).expect("checkpoint"), before);
    Ok(())
}

#[test]
fn data_dimension_must_match_the_model() {
    let cfg = tiny_config(1);
    let e = Trainer::new(&cfg, tiny_data(5)).unwrap_err();
    assert!(e.to_string().contains("input_dim"), "{e}");
}

#[test]
fn noise_depends_only_on_seed_and_epoch() -> Result<()> {
    let d = tiny_data(3);
    let dev = candle_core::Device::Cpu;
    let v = |seed, epoch| -> Vec<f64> {
        d.noisy(0.05, seed, epoch, &dev)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap()
    };
    assert_eq!(v(1, 4), v(1, 4));
    assert_ne!(v(1, 4), v(1, 5));
    assert_ne!(v(1, 4), v(2, 4));
    let clean: Vec<f64> = d.clean(&dev)?.flatten_all()?.to_vec1()?;
    let diff: Vec<f64> = v(1, 4).iter().zip(&clean).map(|(a, b)| a - b).collect();
    let sd = (diff.iter().map(|x| x * x).sum::<f64>() / diff.len() as f64).sqrt();
    // 2 x 21 states x 8 components = 336 draws: the sample sd is within ~10% of 0.05.
    assert!((sd - 0.05).abs() < 0.01, "sd {sd}");
    Ok(())
}

#[test]
fn fit_new_demo_recovers_an_exactly_linear_latent_system() -> Result<()> {
    // Encoder with no hidden layer and identity-like weights: codes are the delay states, so K
    // fitted from a linear system's delay states reproduces it.
    let cfg = AutoencoderConfig {
        input_dim: 2,
        latent_dim: 2,
        hidden: vec![],
        activation: Activation::Tanh,
    }
    .check()?;
    let model = autoencoder::Autoencoder::new(&cfg, 0)?;
    let eye = Tensor::from_vec(vec![1.0f64, 0.0, 0.0, 1.0], (2, 2), model.device())?;
    model.params()[0].var.set(&eye)?;
    let (c, s) = (0.3f64.cos() * 0.95, 0.3f64.sin() * 0.95);
    let mut x = Mat::<f64>::zeros(2, 12);
    x[(0, 0)] = 1.0;
    for j in 1..12 {
        x[(0, j)] = c * x[(0, j - 1)] - s * x[(1, j - 1)];
        x[(1, j)] = s * x[(0, j - 1)] + c * x[(1, j - 1)];
    }
    let fit = DemoFitParams {
        truncation: koopman_linalg::Truncation::RelTol(1e-10),
        ..DemoFitParams::default()
    }
    .check()?
    .fit(&model, x.as_ref())?;
    let want = [[c, -s], [s, c]];
    for (i, row) in want.iter().enumerate() {
        for (j, &w) in row.iter().enumerate() {
            assert!((fit.fit.k[(i, j)] - w).abs() < 1e-12);
        }
    }
    // Noisy-codes setting: more columns, still close (noise 1e-3).
    let ev = EvalConfig {
        noisy_fit_copies: 4,
        noisy_fit_sigma: 1e-3,
        ..EvalConfig::default()
    };
    let noisy = DemoFitParams {
        kfit: KFit::NoisyCodes,
        truncation: koopman_linalg::Truncation::RelTol(1e-10),
        noisy: ev,
        stream: 9,
        ..DemoFitParams::default()
    }
    .check()?
    .fit(&model, x.as_ref())?;
    assert!((noisy.fit.k[(0, 0)] - c).abs() < 1e-2);
    Ok(())
}

#[test]
fn native_and_candle_engines_train_the_same_run() -> Result<()> {
    // The same 20 epochs on both engines: per-epoch losses and final weights agree to rounding
    // (the engines differ only in summation order), and both are deterministic.
    type Run = (Vec<LossTerms<f64>>, Vec<Vec<f64>>);
    let run = |engine: Engine| -> Result<Run> {
        let mut c = tiny_config(20).get().clone();
        c.engine = engine;
        let mut t = Trainer::new(&c.check()?, tiny_data(3))?;
        let mut losses = Vec::new();
        t.run(None, &mut |r| {
            losses.push(r.terms);
            Continue(())
        })?;
        Ok((losses, weights(&t)))
    };
    let (ln, wn) = run(Engine::Native)?;
    let (lc, wc) = run(Engine::Candle)?;
    assert_eq!(run(Engine::Native)?.0, ln);
    assert_eq!(run(Engine::Candle)?.0, lc);
    for (e, (a, b)) in ln.iter().zip(&lc).enumerate() {
        for (x, y) in [
            (a.lin, b.lin),
            (a.pred, b.pred),
            (a.recon, b.recon),
            (a.weight_norm, b.weight_norm),
            (a.total, b.total),
        ] {
            assert!(
                (x - y).abs() <= 1e-9 * y.abs(),
                "epoch {}: {a:?} vs {b:?}",
                e + 1
            );
        }
    }
    for (a, b) in wn.iter().flatten().zip(wc.iter().flatten()) {
        assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-3), "{a} vs {b}");
    }
    Ok(())
}

#[test]
fn engine_defaults_to_native_and_parses() -> Result<()> {
    assert_eq!(RunConfig::default().engine, Engine::Native);
    let text = RunConfig::default().to_toml();
    assert!(text.contains("engine = \"native\""), "{text}");
    let candle = RunConfig::from_toml(&text.replace("engine = \"native\"", "engine = \"candle\""))?;
    assert_eq!(candle.engine, Engine::Candle);
    let omitted = RunConfig::from_toml(&text.replace("engine = \"native\"\n", ""))?;
    assert_eq!(omitted.engine, Engine::Native);
    assert!(
        RunConfig::from_toml(&text.replace("engine = \"native\"", "engine = \"jax\"")).is_err()
    );
    Ok(())
}
