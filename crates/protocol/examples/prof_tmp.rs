//! Temporary profiling breakdown (to be deleted).
use faer::Mat;
use koopman_linalg::FilterPolicy;
use poly_edmd::PolyEdmdParams;
use protocol::{evaluate_pedmd, ProtocolParams};
use std::time::Instant;

fn main() {
    let lasa = lasa::Lasa::open_default().unwrap();
    let shapes = lasa.single_stroke().unwrap();
    for subsample in [10usize, 1] {
        let protocol = ProtocolParams {
            subsample,
            ..ProtocolParams::default()
        }
        .check()
        .unwrap();
        let letters = protocol.prepare(&shapes).unwrap();
        for _ in 0..2 {
            let t = Instant::now();
            for d in [3, 4] {
                evaluate_pedmd(&protocol, &letters, d, FilterPolicy::None).unwrap();
            }
            println!("T={} total par {:?}", letters[0].traj.ncols(), t.elapsed());
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let t = Instant::now();
        pool.install(|| {
            for d in [3, 4] {
                evaluate_pedmd(&protocol, &letters, d, FilterPolicy::None).unwrap();
            }
        });
        println!("  total 1 thread {:?}", t.elapsed());
        for d in [3usize, 4] {
            let (mut tf, mut tr, mut td, mut tn) = (0.0, 0.0, 0.0, 0.0);
            let method = PolyEdmdParams::new(d).check().unwrap();
            for l in &letters {
                let x = l.traj.as_ref();
                let t0 = Instant::now();
                let model = method.fit(x).unwrap();
                tf += t0.elapsed().as_secs_f64();
                let t0 = Instant::now();
                let ics = protocol
                    .sampler()
                    .sample_column(x, 0, metrics::stream_for_name(&l.name))
                    .unwrap();
                let x0 = Mat::from_fn(
                    2,
                    101,
                    |i, j| if j == 0 { x[(i, 0)] } else { ics[(i, j - 1)] },
                );
                tn += t0.elapsed().as_secs_f64();
                let t0 = Instant::now();
                let mut s = 0.0;
                model
                    .rollout_batch(x0.as_ref(), x.ncols() - 1, |_, z| s += z[(0, 1)])
                    .unwrap();
                tr += t0.elapsed().as_secs_f64();
                std::hint::black_box(s);
                let a = l.traj_dataset_units();
                let b = Mat::from_fn(2, a.ncols(), |i, j| a[(i, j)] + 0.01 * (j as f64).sin());
                let t0 = Instant::now();
                std::hint::black_box(
                    metrics::LiteratureMetrics::compute(a.as_ref(), b.as_ref(), l.dt).unwrap(),
                );
                td += t0.elapsed().as_secs_f64();
            }
            println!("  deg {d}: fit {:.2} ms, noise {:.2} ms, rollout(bare) {:.2} ms, litmetrics {:.2} ms (1 thread sums)", tf*1e3, tn*1e3, tr*1e3, td*1e3);
        }
    }
}
