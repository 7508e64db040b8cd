//! Timing breakdown of one training epoch at T = 100 (7 LASA training letters): where the time goes.
//! `cargo run -p training --example profile_epoch` (the dev profile is optimised)

use std::time::Instant;

use candle_core::Tensor;
use training::{RunConfig, Trainer, TrainingData};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    training::init_global_pool();
    let lasa = lasa::Lasa::open_default()?;
    let shapes = lasa.single_stroke()?;
    let protocol = protocol::ProtocolParams::default().check()?;
    let letters = protocol.prepare(&shapes)?;
    let data = TrainingData::from_trajectories(
        &letters
            .iter()
            .filter(|l| l.train)
            .map(|l| (l.name.clone(), l.traj.as_ref()))
            .collect::<Vec<_>>(),
        protocol.params().delays,
    )?;
    let config = RunConfig::default().check()?;
    let mut trainer = Trainer::new(&config, data.clone())?;
    for _ in 0..50 {
        trainer.step()?;
    }
    let model = trainer.model();
    let x = data.noisy(0.05, 1, 1, model.device())?;
    let reps = 300;
    let t = config.truncation.autodiff();
    let time = |name: &str, f: &mut dyn FnMut()| {
        let s = Instant::now();
        for _ in 0..reps {
            f();
        }
        println!(
            "{name:<28} {:>9.1} us",
            s.elapsed().as_secs_f64() * 1e6 / reps as f64
        );
    };
    {
        use faer::{Accum, Mat, Par};
        let w = Mat::<f64>::from_fn(20, 42, |i, j| ((i * 42 + j) as f64).sin());
        let a = Mat::<f64>::from_fn(42, 560, |i, j| ((i + j) as f64).cos());
        let mut z = Mat::<f64>::zeros(20, 560);
        time("faer matmul 20x42x560", &mut || {
            faer::linalg::matmul::matmul(
                z.as_mut(),
                Accum::Replace,
                w.as_ref(),
                a.as_ref(),
                1.0,
                Par::Seq,
            );
        });
        time("exp_m1 11200 after matmul", &mut || {
            faer::linalg::matmul::matmul(
                z.as_mut(),
                Accum::Replace,
                w.as_ref(),
                a.as_ref(),
                1.0,
                Par::Seq,
            );
            let s: f64 = z
                .col_iter()
                .map(|c| c.iter().map(|v| (-v.abs()).exp_m1()).sum::<f64>())
                .sum();
            std::hint::black_box(s);
        });
        time("same + vzeroupper", &mut || {
            faer::linalg::matmul::matmul(
                z.as_mut(),
                Accum::Replace,
                w.as_ref(),
                a.as_ref(),
                1.0,
                Par::Seq,
            );
            koopman_linalg::clear_upper_avx_state();
            let s: f64 = z
                .col_iter()
                .map(|c| c.iter().map(|v| (-v.abs()).exp_m1()).sum::<f64>())
                .sum();
            std::hint::black_box(s);
        });
    }
    time("noise draw", &mut || {
        data.noisy(0.05, 1, 3, model.device()).unwrap();
    });
    time("encode (560 rows)", &mut || {
        model.encode(&x).unwrap();
    });
    time("encode, candle layer graph", &mut || {
        model.encoder().forward_layers(&x).unwrap();
    });
    time("encode fwd+bwd fused", &mut || {
        model
            .encode(&x)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
    });
    time("encode fwd+bwd layer graph", &mut || {
        model
            .encoder()
            .forward_layers(&x)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
    });
    let y = model.encode(&x)?;
    time("7 x koopman_fit_shifted", &mut || {
        for l in 0..7 {
            let yl = y.narrow(0, 80 * l, 80).unwrap();
            koopman_autodiff::koopman_fit_shifted(&yl.t().unwrap(), t).unwrap();
        }
    });
    let ks: Vec<Tensor> = (0..7)
        .map(|l| {
            let yl = y.narrow(0, 80 * l, 80).unwrap();
            koopman_autodiff::koopman_fit_shifted(&yl.t().unwrap(), t).unwrap()
        })
        .collect();
    time("7 x rollout (79 steps)", &mut || {
        for (l, k) in ks.iter().enumerate() {
            koopman_autodiff::rollout(k, &y.get(80 * l).unwrap(), 79).unwrap();
        }
    });
    let zz = Tensor::cat(&[&y, &y.narrow(0, 0, 553)?], 0)?;
    time("decode (1113 rows)", &mut || {
        model.decode(&zz).unwrap();
    });
    time("full loss (forward)", &mut || {
        training::batch_loss(model, &x, data.lengths(), config.loss, config.truncation).unwrap();
    });
    time("forward + backward", &mut || {
        let l = training::batch_loss(model, &x, data.lengths(), config.loss, config.truncation)
            .unwrap();
        l.total.backward().unwrap();
    });
    let l = training::batch_loss(model, &x, data.lengths(), config.loss, config.truncation)?;
    let grads = l.total.backward()?;
    let mut adam = training::adam::Adam::new(config.optimizer, model.params());
    time("adam step", &mut || {
        adam.step(model.params(), &grads, 1).unwrap();
    });
    time("full epoch (Trainer::step)", &mut || {
        trainer.step().unwrap();
    });
    Ok(())
}
