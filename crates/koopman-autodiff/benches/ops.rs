//! Criterion benches of the differentiable eDMD ops (fwd+bwd) and the AVX-state guard.

use candle_core::{Device, Tensor, Var};
use criterion::{criterion_group, criterion_main, Criterion};
use koopman_autodiff::{koopman_fit, koopman_fit_shifted, rollout, Truncation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn rand_tensor(r: &mut ChaCha8Rng, m: usize, n: usize) -> Tensor {
    let v: Vec<f64> = (0..m * n).map(|_| r.random_range(-1.0..1.0)).collect();
    Tensor::from_vec(v, (m, n), &Device::Cpu).expect("tensor")
}

fn fit_fwd_bwd(c: &mut Criterion, id: &str, n: usize) {
    let mut r = ChaCha8Rng::seed_from_u64(1);
    let y = Var::from_tensor(&rand_tensor(&mut r, 20, n + 1)).expect("var");
    let w = rand_tensor(&mut r, 20, 20);
    c.bench_function(id, |b| {
        b.iter(|| {
            let k = koopman_fit_shifted(y.as_tensor(), Truncation::RelTol(1e-10)).expect("fit");
            let l = (k * &w).expect("mul").sum_all().expect("sum");
            black_box(l.backward().expect("backward"))
        })
    });
}

fn benches(c: &mut Criterion) {
    fit_fwd_bwd(c, "koopman_fit/fwd_bwd_20x80", 80);
    fit_fwd_bwd(c, "koopman_fit/fwd_bwd_20x980", 980);

    let mut r = ChaCha8Rng::seed_from_u64(2);
    let k = Var::from_tensor(&(rand_tensor(&mut r, 20, 20) * 0.2).expect("scale")).expect("var");
    let z0 = Var::from_tensor(&rand_tensor(&mut r, 20, 1)).expect("var");
    let w = rand_tensor(&mut r, 20, 80);
    c.bench_function("rollout/fwd_bwd_20x80", |b| {
        b.iter(|| {
            let z = rollout(k.as_tensor(), z0.as_tensor(), 80).expect("rollout");
            let l = (z * &w).expect("mul").sum_all().expect("sum");
            black_box(l.backward().expect("backward"))
        })
    });

    // candle f64 ELU on 980 x 20 right after a fit on the same thread (guards the vzeroupper fix:
    // without it this is ~15x slower).
    let y1 = rand_tensor(&mut r, 20, 980);
    let y2 = rand_tensor(&mut r, 20, 980);
    let x = rand_tensor(&mut r, 980, 20);
    c.bench_function("avx_trap/elu_after_fit", |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                black_box(koopman_fit(&y1, &y2, Truncation::RelTol(1e-10)).expect("fit"));
                let t0 = std::time::Instant::now();
                black_box(x.elu(1.0).expect("elu"));
                total += t0.elapsed();
            }
            total
        })
    });
}

criterion_group!(ops, benches);
criterion_main!(ops);
