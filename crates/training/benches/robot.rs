//! Criterion benchmarks at robot scale: one training epoch ([`Trainer::step`]) and the
//! time to a converged model, for two shapes beyond the paper's 2-D letters.
//!
//! - `humanoid`: the DeepMimic humanoid's 28 joint coordinates (`mocap::Clip::to_joint_space`
//!   with `ConvertOptions::joints_only()`: 8 spherical joints as unwrapped rotation vectors and 4
//!   hinges, no root), d = 8 delays, three walking clips of 38 frames each
//!   (`walker/0walk_forward`, `walker/turn_left0`, `walker/turn_right0`; 30 delay states each),
//!   one scale factor over the three (`delay_coordinates::scale_by_max_abs`, as
//!   `cargo xtask mocap`). Read from `mocap::Mocap::open_default()` (`datasets/mocap/`;
//!   `cargo xtask mocap` fetches it). `cargo xtask mocap` trains on the same kind of data with
//!   its clips tiled twice and `humanoid3d_walk` (39 frames) in place of `turn_right0`.
//! - `arm`: a 7-joint arm at T = 1000 samples, d = 20 (980 delay states), no dataset: three
//!   seeded synthetic demos (ChaCha8, seed [`ARM_SEED`]). Each demo starts at a random
//!   configuration and passes through [`ARM_VIA_POINTS`] random via-points, every joint drawn
//!   uniformly in [-1, 1] rad, by minimum-jerk segments of equal duration
//!   (`q(tau) = a + (b - a) (10 tau^3 - 15 tau^4 + 6 tau^5)`: rest to rest, zero velocity and
//!   acceleration at every via-point, so the trajectory is C^2), sampled at 1000 uniform
//!   instants; the last via-point is the goal. Scaled like the humanoid.
//!
//! Model: the default `RunConfig` (the paper's m = 20, hidden [20, 20], ELU, alpha 100, Adam
//! 1e-3, sigma 0.05, 2 threads) with `input_dim = n (d + 1)` (252 and 147), the choice of
//! `cargo xtask mocap`; the first layer is then a 13x (7x) bottleneck, kept so the figures are
//! those of the project's defaults (the cost model gives other widths).
//!
//! Time to converge: one run of [`HUMANOID_EPOCHS`] / [`ARM_EPOCHS`] epochs (override with
//! `KDMP_CONVERGE_EPOCHS_HUMANOID` / `KDMP_CONVERGE_EPOCHS_ARM`, 0 skips) outside criterion, printing the JAX reference's plateau epoch (the
//! first epoch whose running-minimum noisy-batch loss is within 2 % of the run's final running
//! minimum) times the median epoch time. The throughput criterion prints is flop per second from
//! `training::cost` (its "elem/s" are flop/s).

mod common;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use faer::Mat;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use training::{RunConfig, Trainer, TrainingData};

/// Delays of the humanoid case.
const HUMANOID_DELAYS: usize = 8;
/// The humanoid's clips (38 frames each).
const HUMANOID_CLIPS: [&str; 3] = [
    "walker/0walk_forward",
    "walker/turn_left0",
    "walker/turn_right0",
];
/// Arm: joints, samples per demo, delays, demos, via-points after the start, seed.
const ARM_JOINTS: usize = 7;
const ARM_SAMPLES: usize = 1000;
const ARM_DELAYS: usize = 20;
const ARM_DEMOS: usize = 3;
const ARM_VIA_POINTS: usize = 4;
const ARM_SEED: u64 = 17;
/// Epochs of the time-to-converge runs.
const HUMANOID_EPOCHS: usize = 6000;
const ARM_EPOCHS: usize = 1500;

/// Scales `trajs` by one factor (max |entry|) and delay-embeds them.
fn data(names: &[String], trajs: &[Mat<f64>], delays: usize) -> TrainingData {
    let views: Vec<_> = trajs.iter().map(|t| t.as_ref()).collect();
    let scaling = delay_coordinates::scale_by_max_abs(&views).expect("scaling");
    let scaled: Vec<Mat<f64>> = views.iter().map(|t| scaling.apply(*t)).collect();
    let pairs: Vec<_> = names
        .iter()
        .cloned()
        .zip(scaled.iter().map(|t| t.as_ref()))
        .collect();
    TrainingData::from_trajectories(&pairs, delays).expect("training data")
}

fn humanoid() -> (TrainingData, RunConfig) {
    let mocap = mocap::Mocap::open_default().expect("mocap clips (run `cargo xtask mocap`)");
    let trajs: Vec<Mat<f64>> = HUMANOID_CLIPS
        .iter()
        .map(|name| {
            let js = mocap
                .clip(name)
                .expect("clip")
                .to_joint_space(&mocap::ConvertOptions::joints_only())
                .expect("joint space");
            assert_eq!(js.data.shape(), (28, 38), "{name}");
            js.data
        })
        .collect();
    let names: Vec<String> = HUMANOID_CLIPS.iter().map(|s| s.to_string()).collect();
    let mut config = RunConfig::default();
    config.model.input_dim = 28 * (HUMANOID_DELAYS + 1);
    (data(&names, &trajs, HUMANOID_DELAYS), config)
}

/// One synthetic arm demo (see the module docs).
fn arm_demo(rng: &mut ChaCha8Rng) -> Mat<f64> {
    let points: Vec<[f64; ARM_JOINTS]> = (0..=ARM_VIA_POINTS)
        .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..=1.0)))
        .collect();
    Mat::from_fn(ARM_JOINTS, ARM_SAMPLES, |i, j| {
        let u = j as f64 / (ARM_SAMPLES - 1) as f64 * ARM_VIA_POINTS as f64;
        let k = (u.floor() as usize).min(ARM_VIA_POINTS - 1);
        let tau = u - k as f64;
        let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        points[k][i] + (points[k + 1][i] - points[k][i]) * s
    })
}

fn arm() -> (TrainingData, RunConfig) {
    let mut rng = ChaCha8Rng::seed_from_u64(ARM_SEED);
    let trajs: Vec<Mat<f64>> = (0..ARM_DEMOS).map(|_| arm_demo(&mut rng)).collect();
    let names: Vec<String> = (0..ARM_DEMOS).map(|k| format!("arm{k}")).collect();
    let mut config = RunConfig::default();
    config.model.input_dim = ARM_JOINTS * (ARM_DELAYS + 1);
    (data(&names, &trajs, ARM_DELAYS), config)
}

fn bench(c: &mut Criterion) {
    training::init_global_pool();
    common::report_fma_peak();
    println!("load average: {}", load_average());
    let cases = [
        ("humanoid", humanoid(), HUMANOID_EPOCHS),
        ("arm", arm(), ARM_EPOCHS),
    ];
    let mut g = c.benchmark_group("robot_epoch");
    g.sample_size(10);
    for (name, (data, config), _) in &cases {
        let mut trainer =
            Trainer::new(&config.check().expect("config"), data.clone()).expect("trainer");
        let cost = common::report_cost(name, &common::shape_of(&trainer));
        g.throughput(Throughput::Elements(cost.total().flop));
        g.bench_function(*name, |b| b.iter(|| trainer.step().expect("epoch")));
    }
    g.finish();
    for (name, (data, config), epochs) in cases {
        common::time_to_converge(name, &config, data, common::converge_epochs(name, epochs));
    }
    println!("load average: {}", load_average());
}

/// `/proc/loadavg`'s first three fields (the load averages), or `?`.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

criterion_group!(benches, bench);
criterion_main!(benches);
