//! Helpers shared by the `train` and `robot` benchmarks: the cost model's shape of a trainer's
//! epoch (with the fit methods its trajectories actually take), the plateau metric of the JAX
//! reference, and the one-off time-to-converge run.

// Each bench uses a subset of these.
#![allow(dead_code)]

use std::time::Instant;

use koopman_autodiff::FitMethod;
use training::cost::{epoch_cost, EpochCost, EpochShape};
use training::{RunConfig, Trainer, TrainingData};

/// The engine threads of the benchmarks' trainers: `KDMP_BENCH_THREADS` (1 or 2) if set, else
/// `RunConfig`'s default.
///
/// # Panics
/// If the variable is set to anything else.
pub fn engine_threads() -> usize {
    match std::env::var("KDMP_BENCH_THREADS") {
        Ok(v) => match v.trim().parse() {
            Ok(t @ (1 | 2)) => t,
            _ => panic!("KDMP_BENCH_THREADS must be 1 or 2, got {v:?}"),
        },
        Err(_) => RunConfig::default().threads,
    }
}

/// The fit method of each trajectory at the model's current weights on the clean data (one
/// forward of a separate engine; the trainer is not touched).
pub fn fit_methods(trainer: &Trainer) -> Vec<FitMethod> {
    let cfg = trainer.config();
    let data = trainer.data();
    let mut engine =
        training::NativeEngine::new(trainer.model(), data.lengths(), cfg.loss, cfg.truncation)
            .expect("engine");
    let mut theta = Vec::new();
    training::engine::read_theta(trainer.model(), &mut theta).expect("theta");
    let x = faer::MatRef::from_row_major_slice(
        data.clean_rows(),
        data.total_states(),
        data.state_dim(),
    );
    engine.forward(&theta, x).expect("forward");
    engine
        .fits()
        .into_iter()
        .map(|f| f.expect("fit after forward").1)
        .collect()
}

/// The cost model's shape of one epoch of `trainer` (fit methods at its current weights).
pub fn shape_of(trainer: &Trainer) -> EpochShape {
    let mut shape = EpochShape::from_config(
        trainer.config().get(),
        trainer.data().lengths(),
        FitMethod::Qr,
    );
    shape.methods = fit_methods(trainer);
    shape
}

/// Prints the predicted cost of one epoch of `name` and returns it.
pub fn report_cost(name: &str, shape: &EpochShape) -> EpochCost {
    let c = epoch_cost(shape);
    let t = c.total();
    let methods = method_counts(&shape.methods);
    println!(
        "{name}: L = {}, states {:?}, n_d = {}, m = {}, hidden {:?}, noise {}, P = {}, fits {methods}",
        shape.lengths.len(),
        shape.lengths,
        shape.input_dim,
        shape.latent_dim,
        shape.hidden,
        shape.noise,
        shape.n_params()
    );
    println!(
        "{name}: predicted {:.3} MFLOP, {:.3} MB kernel traffic ({:.2} flop/byte), working set {:.2} MB, {} normal draws per epoch",
        t.flop as f64 * 1e-6,
        t.bytes as f64 * 1e-6,
        t.intensity(),
        c.working_set_bytes as f64 * 1e-6,
        c.normal_draws
    );
    let parts: Vec<String> = c
        .parts()
        .iter()
        .map(|(n, p)| {
            format!(
                "{n} {:.1}% ({:.2} MB)",
                100.0 * p.flop as f64 / t.flop as f64,
                p.bytes as f64 * 1e-6
            )
        })
        .collect();
    println!("{name}: flop (traffic) by part: {}", parts.join(", "));
    c
}

/// `"7 x Qr"`-style summary of the fit methods.
pub fn method_counts(methods: &[FitMethod]) -> String {
    let mut out: Vec<(FitMethod, usize)> = Vec::new();
    for &m in methods {
        match out.iter_mut().find(|(k, _)| *k == m) {
            Some((_, n)) => *n += 1,
            None => out.push((m, 1)),
        }
    }
    out.iter()
        .map(|(m, n)| format!("{n} x {m:?}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The JAX reference's plateau epoch (`admd_jax.py`, `plateau_epoch`): the first (1-based) epoch
/// whose running-minimum loss is within `frac` (relative) of the final running minimum.
pub fn plateau_epoch(losses: &[f64], frac: f64) -> usize {
    let mut run = f64::INFINITY;
    let mins: Vec<f64> = losses
        .iter()
        .map(|&l| {
            run = run.min(l);
            run
        })
        .collect();
    let last = *mins.last().expect("at least one epoch");
    mins.iter()
        .position(|&v| v <= last * (1.0 + frac))
        .map_or(losses.len(), |i| i + 1)
}

/// The median of `v` (upper median for an even count).
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

/// CPU seconds (user + system, every thread) this process has used so far, from
/// `/proc/self/stat` (clock ticks of 10 ms; `None` off Linux). Over many epochs this gives the
/// CPU time per epoch, which other programs on the machine disturb far less than the wall time.
pub fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Runs `epochs` more epochs of `trainer` once and prints the median wall time per epoch and
/// the process CPU time per epoch (both engine threads together), with the GFLOP/s of each.
pub fn cpu_time_per_epoch(name: &str, trainer: &mut Trainer, epochs: usize) {
    let flop = epoch_cost(&shape_of(trainer)).total().flop as f64;
    let cpu0 = process_cpu_seconds();
    let mut times = Vec::with_capacity(epochs);
    for _ in 0..epochs {
        let t = Instant::now();
        trainer.step().expect("epoch");
        times.push(t.elapsed().as_secs_f64());
    }
    let med = median(&times);
    let cpu = match (cpu0, process_cpu_seconds()) {
        (Some(a), Some(b)) => (b - a) / epochs as f64,
        _ => f64::NAN,
    };
    println!(
        "{name}: {epochs} more epochs: median wall {:.3} ms ({:.2} GFLOP/s), CPU {:.3} ms per epoch on all threads ({:.2} GFLOP/s per CPU-second)",
        med * 1e3,
        flop / med * 1e-9,
        cpu * 1e3,
        flop / cpu * 1e-9
    );
}

/// True when the bench binary runs in criterion's `--test` mode (`cargo bench -- --test`).
pub fn test_mode() -> bool {
    std::env::args().any(|a| a == "--test")
}

/// Trains a fresh model on `data` with `config` for `epochs` epochs once (not a criterion
/// loop), timing every [`Trainer::step`], and prints the JAX reference's plateau epochs
/// (50 %, 10 %, 2 %) of the noisy-batch loss, the median epoch time, the time to the 2 %
/// plateau as `plateau epoch x median epoch time` and as the measured wall time of its epochs,
/// and the achieved GFLOP/s.
pub fn time_to_converge(name: &str, config: &RunConfig, data: TrainingData, epochs: usize) {
    if epochs == 0 {
        return;
    }
    let mut config = config.clone();
    config.epochs = epochs;
    let config = config.check().expect("config");
    let mut trainer = Trainer::new(&config, data).expect("trainer");
    let flop = epoch_cost(&shape_of(&trainer)).total().flop;
    let mut times = Vec::with_capacity(epochs);
    let mut losses = Vec::with_capacity(epochs);
    let cpu0 = process_cpu_seconds();
    let start = Instant::now();
    for _ in 0..epochs {
        let t = Instant::now();
        let report = trainer.step().expect("epoch");
        times.push(t.elapsed().as_secs_f64());
        losses.push(report.terms.total);
    }
    let wall = start.elapsed().as_secs_f64();
    let cpu = match (cpu0, process_cpu_seconds()) {
        (Some(a), Some(b)) => (b - a) / epochs as f64,
        _ => f64::NAN,
    };
    let med = median(&times[1.min(times.len() - 1)..]);
    let [p50, p10, p2] = [0.5, 0.1, 0.02].map(|f| plateau_epoch(&losses, f));
    let to_plateau: f64 = times[..p2].iter().sum();
    let end_methods = method_counts(&fit_methods(&trainer));
    let curve: Vec<String> = std::iter::successors(Some(1usize), |e| Some(e * 10))
        .take_while(|&e| e < epochs)
        .chain([epochs])
        .map(|e| format!("{e}: {:.4e}", losses[e - 1]))
        .collect();
    println!("{name}: noisy-batch loss at epoch {}", curve.join(", "));
    // The run's end level (median of its last 1 %, at least 10 epochs) against its minimum: well
    // above 1 means the loss rose after its minimum, and the running-minimum plateau is a time
    // to that minimum rather than to a model that stays there.
    let (argmin, min) =
        losses.iter().enumerate().fold(
            (0, f64::INFINITY),
            |b, (i, &l)| if l < b.1 { (i, l) } else { b },
        );
    let tail = median(&losses[epochs - (epochs / 100).max(10).min(epochs)..]);
    println!(
        "{name}: minimum {min:.4e} at epoch {}; end level (median of the last 1 %) {tail:.4e} = {:.2} x the minimum{}",
        argmin + 1,
        tail / min,
        if tail > 1.5 * min {
            " (the loss rose after its minimum)"
        } else {
            ""
        }
    );
    println!(
        "{name}: converge run of {epochs} epochs in {wall:.2} s: median epoch {:.3} ms ({:.2} GFLOP/s); \
         loss {:.4e} -> {:.4e}; plateau epochs 50% {p50}, 10% {p10}, 2% {p2}; \
         time to the 2% plateau {:.2} s (= {p2} x median), {:.2} s measured; CPU {:.3} ms per epoch on all threads \
         ({:.2} GFLOP/s per CPU-second); fits at the end {end_methods}{}",
        med * 1e3,
        flop as f64 / med * 1e-9,
        losses[0],
        losses[epochs - 1],
        p2 as f64 * med,
        to_plateau,
        cpu * 1e3,
        flop as f64 / cpu * 1e-9,
        if p2 * 5 > epochs * 4 {
            " (the 2% plateau is in the last fifth of the run: not converged within this budget)"
        } else {
            ""
        }
    );
}

/// The epochs of `name`'s time-to-converge run: `KDMP_CONVERGE_EPOCHS_<NAME>` (upper case; 0
/// skips the run) if set, 3 in criterion's `--test` mode, else `default`.
pub fn converge_epochs(name: &str, default: usize) -> usize {
    if test_mode() {
        return 3;
    }
    std::env::var(format!("KDMP_CONVERGE_EPOCHS_{}", name.to_uppercase()))
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The machine's measured f64 fused-multiply-add throughput in GFLOP/s with `threads` threads
/// running at once (an FMA counts 2 flop): each thread runs 12 independent chains of 256-bit
/// FMAs (more than the latency x throughput product of current x86 cores, so the FMA pipes are
/// the limit) for 10^8 steps, about 0.2 s. This is the ceiling the epoch's GFLOP/s are read
/// against in docs/performance.md; a nominal clock-times-width figure misses turbo and VM
/// throttling. `None` without AVX2 and FMA.
pub fn fma_peak_gflops(threads: usize) -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            return None;
        }
        const STEPS: u64 = 100_000_000;
        let start = Instant::now();
        let sums: Vec<f64> = std::thread::scope(|s| {
            let hs: Vec<_> = (0..threads)
                // SAFETY: AVX2 and FMA were detected above.
                .map(|_| s.spawn(|| unsafe { fma_chains(STEPS) }))
                .collect();
            hs.into_iter()
                .map(|h| h.join().expect("peak thread"))
                .collect()
        });
        let secs = start.elapsed().as_secs_f64();
        // Keep the result observable so the loop is not removed.
        assert!(sums.iter().all(|v| v.is_finite()));
        Some((STEPS * 12 * 4 * 2 * threads as u64) as f64 / secs / 1e9)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = threads;
        None
    }
}

/// 12 independent chains `a_i = a_i * b + c` of 4-lane FMAs, `steps` times; returns a lane sum.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_chains(steps: u64) -> f64 {
    use std::arch::x86_64::*;
    let b = _mm256_set1_pd(0.999_999);
    let c = _mm256_set1_pd(1e-9);
    let mut a: [__m256d; 12] = std::array::from_fn(|i| _mm256_set1_pd(i as f64));
    for _ in 0..steps {
        for v in &mut a {
            *v = _mm256_fmadd_pd(*v, b, c);
        }
    }
    let mut out = [0.0; 4];
    let mut s = _mm256_setzero_pd();
    for v in a {
        s = _mm256_add_pd(s, v);
    }
    // SAFETY: `out` holds 4 f64.
    unsafe { _mm256_storeu_pd(out.as_mut_ptr(), s) };
    out.iter().sum()
}

/// Prints the measured FMA peak of 1 and 2 threads ([`fma_peak_gflops`]); skipped in test mode.
pub fn report_fma_peak() {
    if test_mode() {
        return;
    }
    match (fma_peak_gflops(1), fma_peak_gflops(2)) {
        (Some(p1), Some(p2)) => println!(
            "machine: measured f64 FMA peak {p1:.1} GFLOP/s on 1 thread, {p2:.1} GFLOP/s on 2 \
             (12 chains of 256-bit FMAs per thread)"
        ),
        _ => println!("machine: no AVX2 + FMA, no measured peak"),
    }
}
