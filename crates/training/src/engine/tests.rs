//! The native engine against the candle graph, and its results on one and two threads.

use super::*;
use crate::data::TrainingData;
use autoencoder::AutoencoderConfig;
use faer::Mat;
use koopman_autodiff::FitMethod;

/// The protocol's 7 training letters at T = 100 (80 delay states of dimension 42 each), as
/// in the benchmark.
fn letters() -> TrainingData {
    let lasa = lasa::Lasa::open_default().expect("LASA dataset (run `cargo xtask fetch-data`)");
    let shapes = lasa.single_stroke().expect("LASA files");
    let protocol = protocol::ProtocolParams {
        subsample: 10,
        ..Default::default()
    }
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

/// The candle reference: terms and the flat gradient of `total`.
fn candle_reference(
    model: &Autoencoder,
    x: &candle_core::Tensor,
    lengths: &[usize],
    w: LossConfig,
    t: TruncationConfig,
) -> (LossTerms<f64>, Vec<f64>) {
    let l = crate::batch_loss(model, x, lengths, w, t).expect("candle loss");
    let grads = l.total.backward().expect("backward");
    let mut g = Vec::new();
    for p in model.params() {
        let gp: Vec<f64> = grads
            .get(p.var.as_tensor())
            .expect("gradient")
            .flatten_all()
            .expect("flatten")
            .to_vec1()
            .expect("vec");
        g.extend(gp);
    }
    (l.values().expect("values"), g)
}

/// `(max |g - want|, max |want|)`.
fn max_diff(g: &[f64], want: &[f64]) -> (f64, f64) {
    let gmax = want.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let diff = g
        .iter()
        .zip(want)
        .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
    (diff, gmax)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn native_loss_and_gradient_equal_the_candle_graph() -> Result<()> {
    let data = letters();
    assert_eq!(data.lengths(), &[80; 7]);
    let cfg = AutoencoderConfig::default().check()?;
    let model = Autoencoder::new(&cfg, 3)?;
    // Non-zero biases so that every parameter matters.
    for p in model.params().iter().filter(|p| p.kind == ParamKind::Bias) {
        let n = p.var.elem_count();
        let v: Vec<f64> = (0..n).map(|i| 0.05 * (i as f64 * 1.3).sin()).collect();
        p.var
            .set(&candle_core::Tensor::from_vec(v, n, model.device())?)?;
    }
    let w = LossConfig {
        alpha: 100.0,
        beta: 1e-3,
    };
    let mut methods = Vec::new();
    for (t, sigma) in [
        (TruncationConfig::RelTol(1e-10), 0.05),
        (TruncationConfig::RelTol(1e-10), 0.0),
        (TruncationConfig::Rank(12), 0.05),
        (TruncationConfig::RelTol(1e-3), 0.0),
        (TruncationConfig::AbsTol(1e-2), 0.05),
    ] {
        let xt = data.noisy(sigma, 5, 1, model.device())?;
        let (want, gwant) = candle_reference(&model, &xt, data.lengths(), w, t);
        let mut eng = NativeEngine::new(&model, data.lengths(), w, t)?;
        let mut theta = Vec::new();
        read_theta(&model, &mut theta)?;
        let mut xv = Vec::new();
        data.noisy_into(sigma, 5, 1, &mut xv);
        let x = MatRef::from_row_major_slice(&xv, data.total_states(), data.state_dim());
        let mut g = vec![0.0; eng.n_params()];
        let got = eng.loss_and_grad(&theta, x, None, &mut g)?;
        let fits = eng.fits();
        methods.extend(fits.iter().flatten().copied());
        for (name, a, b) in [
            ("lin", got.lin, want.lin),
            ("pred", got.pred, want.pred),
            ("recon", got.recon, want.recon),
            ("weight_norm", got.weight_norm, want.weight_norm),
            ("total", got.total, want.total),
        ] {
            assert!(rel(a, b) < 1e-10, "{t:?}: {name} {a} vs {b}");
        }
        let (diff, gmax) = max_diff(&g, &gwant);
        assert!(
            diff < 1e-10 * gmax,
            "{t:?}: gradient differs by {diff} (max {gmax}), fits {fits:?}"
        );
        // Per parameter too (small parameters must not hide behind the global max).
        for (name, r) in eng.param_ranges() {
            let n: f64 = gwant[r.clone()].iter().map(|v| v * v).sum::<f64>().sqrt();
            let d: f64 = g[r.clone()]
                .iter()
                .zip(&gwant[r.clone()])
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
            assert!(d <= 1e-10 * n, "{t:?}: {name}: |diff| {d} vs |grad| {n}");
        }
    }
    // The cases exercise every factorisation and truncation (measured: Cholesky and full-rank
    // QR at RelTol(1e-10), GramEigen at Rank(12) / RelTol(1e-3), Cholesky and truncated SVD
    // (rank 19) at AbsTol(1e-2)).
    assert!(methods.iter().any(|&(r, _)| r < 20), "{methods:?}");
    for f in [
        FitMethod::Cholesky,
        FitMethod::Qr,
        FitMethod::GramEigen,
        FitMethod::Svd,
    ] {
        assert!(
            methods.iter().any(|&(_, g)| g == f),
            "{f:?} not used: {methods:?}"
        );
    }
    assert!(
        methods.iter().any(|&(r, f)| r < 20 && f == FitMethod::Svd),
        "no truncated SVD fit: {methods:?}"
    );
    Ok(())
}

#[test]
fn one_and_two_threads_give_the_same_bits() -> Result<()> {
    // Also: the fused pass with the noise drawn by each group equals the separate forward and
    // backward on the trainer-side noisy states, to the bit.
    let data = letters();
    let cfg = AutoencoderConfig::default().check()?;
    let model = Autoencoder::new(&cfg, 4)?;
    let mut theta = Vec::new();
    read_theta(&model, &mut theta)?;
    let noise = crate::EpochNoise {
        sigma: 0.05,
        seed: 2,
        epoch: 3,
    };
    let mut xv = Vec::new();
    data.noisy_into(noise.sigma, noise.seed, noise.epoch, &mut xv);
    let x = MatRef::from_row_major_slice(&xv, data.total_states(), data.state_dim());
    let clean =
        MatRef::from_row_major_slice(data.clean_rows(), data.total_states(), data.state_dim());
    let (w, t) = (LossConfig::default(), TruncationConfig::default());
    let mut runs = Vec::new();
    for threads in [1, 2, 2] {
        let mut eng = NativeEngine::new(&model, data.lengths(), w, t)?.with_threads(threads)?;
        assert_eq!(eng.threads(), threads);
        let mut g = vec![0.0; eng.n_params()];
        let terms = eng.loss_and_grad(&theta, clean, Some(&noise), &mut g)?;
        runs.push((terms, g, eng.fits()));
        let mut g = vec![0.0; eng.n_params()];
        let terms = eng.forward(&theta, x)?;
        eng.backward(&theta, &mut g);
        runs.push((terms, g, eng.fits()));
    }
    for r in &runs[1..] {
        assert_eq!(r.0, runs[0].0);
        assert!(r
            .1
            .iter()
            .zip(&runs[0].1)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }
    // The default configuration takes the QR tier on most letters (cond(Y1) ~ 5e3 > 1e3).
    assert!(
        runs[0].2.iter().flatten().any(|&(_, f)| f == FitMethod::Qr),
        "{:?}",
        runs[0].2
    );
    Ok(())
}

#[test]
fn unequal_and_single_trajectories_match_the_candle_graph_on_one_and_two_threads() -> Result<()> {
    // Uneven groups of unequal trajectories, and a single trajectory (one group).
    let data = letters();
    let nd = data.state_dim();
    let rows = data.clean_rows();
    let cfg = AutoencoderConfig::default().check()?;
    let model = Autoencoder::new(&cfg, 7)?;
    let mut theta = Vec::new();
    read_theta(&model, &mut theta)?;
    let (w, t) = (LossConfig::default(), TruncationConfig::default());
    for lengths in [
        vec![80],
        vec![80, 23, 57, 30],
        vec![41, 30, 79],
        vec![26, 80],
    ] {
        // Trajectory k: the first lengths[k] states of letter k (delay matrices are n_d x N).
        let mats: Vec<(String, Mat<f64>)> = lengths
            .iter()
            .enumerate()
            .map(|(k, &n)| {
                let x = MatRef::from_row_major_slice(&rows[80 * k * nd..][..n * nd], n, nd);
                (format!("l{k}"), x.transpose().to_owned())
            })
            .collect();
        let part = TrainingData::from_delay_mats(
            &mats
                .iter()
                .map(|(n, m)| (n.clone(), m.as_ref()))
                .collect::<Vec<_>>(),
        )?;
        let xt = part.noisy(0.05, 9, 2, model.device())?;
        let (want, gwant) = candle_reference(&model, &xt, part.lengths(), w, t);
        let mut xv = Vec::new();
        part.noisy_into(0.05, 9, 2, &mut xv);
        let x = MatRef::from_row_major_slice(&xv, part.total_states(), nd);
        let mut runs = Vec::new();
        for threads in [1, 2] {
            let mut eng = NativeEngine::new(&model, part.lengths(), w, t)?.with_threads(threads)?;
            let mut g = vec![0.0; eng.n_params()];
            let got = eng.loss_and_grad(&theta, x, None, &mut g)?;
            assert!(
                rel(got.total, want.total) < 1e-10,
                "{lengths:?}: {got:?} vs {want:?}"
            );
            let (diff, gmax) = max_diff(&g, &gwant);
            assert!(
                diff < 1e-10 * gmax,
                "{lengths:?}: gradient off by {diff} (max {gmax})"
            );
            runs.push((got, g));
        }
        assert_eq!(runs[0].0, runs[1].0, "{lengths:?}");
        assert!(
            runs[0]
                .1
                .iter()
                .zip(&runs[1].1)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{lengths:?}: 1 and 2 threads differ"
        );
    }
    Ok(())
}
