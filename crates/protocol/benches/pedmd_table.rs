//! Benchmark of the pEDMD table: for all 26 letters, polynomial eDMD of degree 3 and 4, each with
//! fit + single + 100 noisy reconstructions and their errors (`E_pred`, `E_lin`, literature
//! metrics of the single reconstruction). `t100`: every 10th sample (T = 100, the protocol);
//! `t1000`: every sample (T = 1000). Data are loaded and prepared outside the timed loop; the two
//! degrees run concurrently (`rayon::join`).
use criterion::{criterion_group, criterion_main, Criterion};
use koopman_linalg::FilterPolicy;
use protocol::{evaluate_pedmd, ProtocolParams};

fn bench(c: &mut Criterion) {
    let lasa = lasa::Lasa::open_default().expect("LASA data (fetched on first use)");
    let shapes = lasa.single_stroke().expect("26 single-stroke shapes");
    let mut group = c.benchmark_group("pedmd_table");
    group.sample_size(10);
    for (id, subsample) in [("t100", 10), ("t1000", 1)] {
        let protocol = ProtocolParams {
            subsample,
            ..ProtocolParams::default()
        }
        .check()
        .expect("valid protocol");
        let letters = protocol.prepare(&shapes).expect("letters");
        group.bench_function(id, |b| {
            b.iter(|| {
                // Both degrees at once: rayon balances letters x degrees over the pool (the same
                // work as two sequential calls, without each call's tail of idle threads).
                let (r3, r4) = rayon::join(
                    || evaluate_pedmd(&protocol, &letters, 3, FilterPolicy::None).expect("n=3"),
                    || evaluate_pedmd(&protocol, &letters, 4, FilterPolicy::None).expect("n=4"),
                );
                std::hint::black_box((r3, r4))
            });
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
