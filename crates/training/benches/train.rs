//! Criterion benchmarks: one training epoch (forward + backward + Adam step) on the protocol's 7
//! training letters at T = 100 (80 delay states each) and T = 1000 (980 each), and the "new demo"
//! fit (encode + one pseudo-inverse) of one letter at T = 100. Real LASA letters
//! (`lasa::Lasa::open_default()`, default protocol; subsample 1 for T = 1000). The epochs'
//! throughput is flop per second from `training::cost` (criterion's "elem/s" are flop/s); the
//! predicted cost of each epoch is printed first. After criterion, the same trainers run 1000
//! (t100) and 100 (t1000) more epochs once, printing the median step time and the process CPU
//! time per epoch (the figure other programs on the machine disturb least; docs/performance.md).
//! `KDMP_BENCH_THREADS=1` runs the engine on one thread (default: `RunConfig`'s 2), to compare
//! the work of two builds without the second thread's scheduling.

mod common;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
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

/// The protocol's 7 training letters at every `subsample`-th sample, embedded.
fn train_data(subsample: usize) -> TrainingData {
    let (protocol, letters) = letters(subsample);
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

fn trainer(subsample: usize) -> Trainer {
    let config = RunConfig {
        threads: common::engine_threads(),
        ..RunConfig::default()
    }
    .check()
    .expect("config");
    Trainer::new(&config, train_data(subsample)).expect("trainer")
}

fn flop(name: &str, trainer: &Trainer) -> Throughput {
    Throughput::Elements(
        common::report_cost(name, &common::shape_of(trainer))
            .total()
            .flop,
    )
}

fn bench(c: &mut Criterion) {
    training::init_global_pool();
    common::report_fma_peak();
    let mut g = c.benchmark_group("train_epoch");
    let mut t100 = trainer(10);
    g.throughput(flop("t100", &t100));
    g.bench_function("t100", |b| b.iter(|| t100.step().expect("epoch")));
    let mut t1000 = trainer(1);
    g.throughput(flop("t1000", &t1000));
    g.sample_size(10);
    g.bench_function("t1000", |b| b.iter(|| t1000.step().expect("epoch")));
    g.finish();
    let few = |n: usize| if common::test_mode() { 2 } else { n };
    common::cpu_time_per_epoch("t100", &mut t100, few(1000));
    common::cpu_time_per_epoch("t1000", &mut t1000, few(100));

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

/// The t100 epoch's training noise: [`training::EpochNoise::add`] on the 7 training letters' states
/// (80 delay states x 42 components each, 23 520 draws); criterion's "elem/s" are draws per second.
fn bench_noise(c: &mut Criterion) {
    let data = train_data(10);
    let nd = data.state_dim();
    let lengths = data.lengths().to_vec();
    let mut rows = data.clean_rows().to_vec();
    let noise = training::EpochNoise {
        sigma: 0.05,
        seed: 1,
        epoch: 7,
    };
    let mut g = c.benchmark_group("noise");
    g.throughput(Throughput::Elements(rows.len() as u64));
    g.bench_function("t100", |b| {
        b.iter(|| {
            let mut off = 0;
            for (i, &n) in lengths.iter().enumerate() {
                noise.add(i, 0, &mut rows[off..off + n * nd]);
                off += n * nd;
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench_noise, bench);
criterion_main!(benches);
