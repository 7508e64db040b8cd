//! Library timings of `kdmp fit` and `kdmp generate` on a small trained model.
//!
//! Setup: a 1000-sample planar spiral, a model trained for 50 epochs through `kdmp train`
//! (defaults: d = 20, 42-[20, 20]-20). `kdmp_fit/t1000`: `fit_demo` with the default options
//! (state-inclusive observables, 20 + 2 = 22; noisy codes with the default column budget 800:
//! one noisy copy of weight 10 for the 980 delay states, then the stable fit);
//! `kdmp_fit/t1000_copies10`: every one of the 10 copies (`noisy_columns: None`);
//! `kdmp_fit/t1000_clean`: the clean-codes fit; `kdmp_fit/t1000_decoder`: the defaults with the
//! decoder readout (20 codes); `kdmp_generate/steps1000`: `generate` of 1000 samples from the
//! demo's own window with the default (state-inclusive) K file; `kdmp_generate/steps1000_decoder`:
//! the same from the decoder K file (the rollout then decoded).

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use kdmp_cli::{fit_demo, generate, FitOptions, KFitName, Model, ReadoutName};

fn spiral_csv(samples: usize) -> String {
    let mut s = String::from("t,x,y\n");
    for j in 0..samples {
        let u = j as f64 / (samples - 1) as f64;
        let r = 1.0 - u;
        s.push_str(&format!(
            "{},{},{}\n",
            j as f64 * 0.01,
            r * (6.0 * u).cos(),
            r * (6.0 * u).sin()
        ));
    }
    s
}

fn bench(c: &mut Criterion) {
    training::prefer_single_threaded_candle();
    let dir = tempfile::tempdir().unwrap();
    let demo_path = dir.path().join("spiral.csv");
    std::fs::write(&demo_path, spiral_csv(1000)).unwrap();
    let model_dir = dir.path().join("model");
    let code = kdmp_cli::run_from_args([
        "kdmp",
        "train",
        "--demos",
        demo_path.to_str().unwrap(),
        "--epochs",
        "50",
        "--quiet",
        "--out",
        model_dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "training in the setup failed");
    let model = Model::load(&model_dir).unwrap();
    let demo = kdmp_cli::read_trajectory(&demo_path, &kdmp_cli::InputOptions::default()).unwrap();
    assert_eq!(demo.len(), 1000);
    let options = FitOptions::default();
    let clean = FitOptions {
        kfit: KFitName::Clean,
        ..FitOptions::default()
    };
    let mut g = c.benchmark_group("kdmp_fit");
    g.bench_function("t1000", |b| {
        b.iter(|| fit_demo(&model, &demo, &demo_path, 1, &options).unwrap())
    });
    g.bench_function("t1000_clean", |b| {
        b.iter(|| fit_demo(&model, &demo, &demo_path, 1, &clean).unwrap())
    });
    let all = FitOptions {
        noisy_columns: None,
        ..FitOptions::default()
    };
    g.bench_function("t1000_copies10", |b| {
        b.iter(|| fit_demo(&model, &demo, &demo_path, 1, &all).unwrap())
    });
    let decoder = FitOptions {
        readout: ReadoutName::Decoder,
        ..FitOptions::default()
    };
    g.bench_function("t1000_decoder", |b| {
        b.iter(|| fit_demo(&model, &demo, &demo_path, 1, &decoder).unwrap())
    });
    g.finish();
    let k = fit_demo(&model, &demo, &demo_path, 1, &options).unwrap();
    let kpath = Path::new("spiral.k.json");
    let mut g = c.benchmark_group("kdmp_generate");
    g.bench_function("steps1000", |b| {
        b.iter(|| generate(&model, &k, kpath, None, 1000).unwrap())
    });
    let k_dec = fit_demo(&model, &demo, &demo_path, 1, &decoder).unwrap();
    g.bench_function("steps1000_decoder", |b| {
        b.iter(|| generate(&model, &k_dec, kpath, None, 1000).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
