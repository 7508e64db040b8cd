//! Criterion benchmarks: one training epoch (forward + backward + Adam step) on the protocol's 7
//! training letters at T = 100 (80 delay states each) and T = 1000 (980 each), and the "new demo"
//! fit (encode + one pseudo-inverse) of one letter at T = 100. Real LASA letters
//! (`lasa::Lasa::open_default()`, default protocol; subsample 1 for T = 1000).

use criterion::{criterion_group, criterion_main, Criterion};
use training::{RunConfig, Trainer, TrainingData};

fn letters(subsample: usize) -> (protocol::Protocol, Vec<protocol::Letter>) {
    let lasa = lasa::Lasa::open_default().expect("LASA dataset (run `cargo xtask fetch-data`)");
    let shapes = lasa.single_stroke().expect("LASA files");
    let protocol = protocol::ProtocolParams {
        subsample,
        ..Default::default()
    }
    .check()
    .expect("protocol");
    let letters = protocol.prepare(&shapes).expect("letters");
    (protocol, letters)
}

fn trainer(subsample: usize) -> Trainer {
    let (protocol, letters) = letters(subsample);
    let data = TrainingData::from_trajectories(
        &letters
            .iter()
            .filter(|l| l.train)
            .map(|l| (l.name.clone(), l.traj.as_ref()))
            .collect::<Vec<_>>(),
        protocol.params().delays,
    )
    .expect("data");
    let config = RunConfig::default().check().expect("config");
    Trainer::new(&config, data).expect("trainer")
}

fn bench(c: &mut Criterion) {
    prefer_single_threaded_candle();
    let mut g = c.benchmark_group("train_epoch");
    let mut t100 = trainer(10);
    g.bench_function("t100", |b| b.iter(|| t100.step().expect("epoch")));
    let mut t1000 = trainer(1);
    g.sample_size(10);
    g.bench_function("t1000", |b| b.iter(|| t1000.step().expect("epoch")));
    g.finish();

    let (protocol, letters) = letters(10);
    let model = t100.model();
    let xd = delay_coordinates::embed(letters[1].traj.as_ref(), protocol.params().delays)
        .expect("embed");
    let params = training::DemoFitParams {
        truncation: protocol.params().truncation,
        ..Default::default()
    }
    .check()
    .expect("params");
    let mut g = c.benchmark_group("fit_new_demo");
    g.bench_function("t100", |b| {
        b.iter(|| params.fit(model, xd.as_ref()).expect("fit"))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

/// Sets `RAYON_NUM_THREADS=1` unless the variable is already set: candle's CPU matmul splits its
/// work over that many threads, and at this workspace's sizes one thread is the fastest (the
/// `training` crate docs). Called at program start, before any rayon pool exists.
fn prefer_single_threaded_candle() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
}
