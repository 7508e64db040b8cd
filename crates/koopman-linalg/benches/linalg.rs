//! Criterion benchmarks of the Koopman linear algebra at the paper's sizes (m = 20 latent
//! dimensions, 980 snapshots). Run short: `cargo bench -p koopman-linalg -- --warm-up-time 1
//! --measurement-time 3`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use faer::Mat;
use koopman_linalg::{
    eigen, filtered_rollout, fit_dmd_with, thin_svd, FilterPolicy, FitMethod, Truncation,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random(m: usize, n: usize, seed: u64) -> Mat<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mat::from_fn(m, n, |_, _| rng.random_range(-1.0..1.0))
}

fn benches(c: &mut Criterion) {
    let y = random(20, 981, 1);
    let (y1, y2) = (y.subcols(0, 980), y.subcols(1, 980));
    let mut g = c.benchmark_group("fit_dmd");
    g.bench_function(BenchmarkId::from_parameter("svd_20x980"), |b| {
        b.iter(|| fit_dmd_with(y1, y2, FitMethod::Svd(Truncation::default_rel())).unwrap())
    });
    g.bench_function(BenchmarkId::from_parameter("normal_20x980"), |b| {
        b.iter(|| {
            fit_dmd_with(
                y1,
                y2,
                FitMethod::NormalEquations {
                    min_pivot_ratio_sq: 1e-10,
                },
            )
            .unwrap()
        })
    });
    g.finish();

    let mut g = c.benchmark_group("thin_svd");
    g.bench_function(BenchmarkId::from_parameter("20x980"), |b| {
        b.iter(|| thin_svd(y1).unwrap())
    });
    g.finish();

    // A stable-ish 20 x 20 operator: random scaled to spectral radius < 1.
    let k = random(20, 20, 2) * faer::Scale(0.2);
    let z0: Vec<f64> = (0..20).map(|i| (i as f64).sin()).collect();
    let mut g = c.benchmark_group("eigen");
    g.bench_function(BenchmarkId::from_parameter(20), |b| {
        b.iter(|| eigen(k.as_ref()).unwrap())
    });
    g.finish();

    let mut g = c.benchmark_group("filtered_rollout");
    g.bench_function(BenchmarkId::from_parameter("drop_20x80"), |b| {
        b.iter(|| filtered_rollout(k.as_ref(), &z0, 80, FilterPolicy::Drop { tol: 1e-6 }).unwrap())
    });
    g.finish();
}

criterion_group!(linalg, benches);
criterion_main!(linalg);
