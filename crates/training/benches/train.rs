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
    let data = TrainingData::from_letters(&letters, protocol.params().delays).expect("data");
    let config = RunConfig::default().check().expect("config");
    Trainer::new(&config, data).expect("trainer")
}

fn bench(c: &mut Criterion) {
    training::prefer_single_threaded_candle();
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
    let mut g = c.benchmark_group("fit_new_demo");
    g.bench_function("t100", |b| {
        b.iter(|| {
            training::fit_new_demo(model, xd.as_ref(), protocol.params().truncation).expect("fit")
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
