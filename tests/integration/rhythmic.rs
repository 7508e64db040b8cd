//! The rhythmic kind of the movement primitive (`primitive::Kind::Rhythmic`) on the six
//! DeepMimic walking clips (28 joint coordinates, one period = all frames; docs/mocap.md), with an
//! untrained, seeded encoder (the attraction onto the cycle does not depend on the encoder) and
//! the Hankel-DMD variant (identity encoder): 10 generated cycles keep the demo's amplitude and
//! error, 100 random starts 5 % of the amplitude off the cycle are back on it within one period,
//! and tau, amplitude, phase and a new centre do what they say.

use autoencoder::{Autoencoder, AutoencoderConfig};
use faer::Mat;
use mocap::{ConvertOptions, Mocap, WALKING_CLIPS};
use primitive::{
    mean_amplitude, per_cycle_stats, FrozenEncoder, GenerateOptions, Kind, PrimitiveParams, Rhythm,
    RhythmicPrimitive,
};

const DELAYS: usize = 8;

fn clip(mocap: &Mocap, name: &str) -> (Mat<f64>, f64) {
    let js = mocap
        .clip(name)
        .unwrap()
        .to_joint_space(&ConvertOptions::joints_only())
        .unwrap();
    (js.data, js.dt)
}

/// splitmix64 -> standard normals (Box-Muller), so the test needs no RNG crate.
struct Normals(u64);
impl Normals {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

fn fits(x: &Mat<f64>, dt: f64) -> Vec<(&'static str, RhythmicPrimitive)> {
    let n = x.nrows();
    let config = AutoencoderConfig {
        input_dim: n * (DELAYS + 1),
        ..Default::default()
    }
    .check()
    .unwrap();
    let model = Autoencoder::new(&config, 5).unwrap();
    let params = PrimitiveParams {
        kind: Kind::Rhythmic,
        ..Default::default()
    }
    .check()
    .unwrap();
    vec![
        (
            "aDMD",
            RhythmicPrimitive::fit(&model, x.as_ref(), dt, &params).unwrap(),
        ),
        (
            "Hankel DMD",
            RhythmicPrimitive::fit_frozen(
                FrozenEncoder::identity(n * (DELAYS + 1)).unwrap(),
                x.as_ref(),
                dt,
                &params,
            )
            .unwrap(),
        ),
    ]
}

#[test]
fn every_walking_clip_keeps_walking_and_attracts_its_starts() {
    let mocap = Mocap::open_default().expect("the DeepMimic clips must be available");
    for name in WALKING_CLIPS {
        let (x, dt) = clip(&mocap, name);
        let p_len = x.ncols();
        for (method, p) in fits(&x, dt) {
            let tag = format!("{name} {method}");
            assert_eq!(primitive::Primitive::from(p.clone()).kind(), Kind::Rhythmic);
            let cy = p.cycle();
            assert_eq!(cy.period(), p_len, "{tag}");
            assert!(cy.rho() < 1.0);
            assert!(cy.energy_kept() >= 0.9995, "{tag}");
            // 10 cycles: amplitude within 5 %, per-cycle error at most 2x the first's.
            let samples = p.cycle_samples(10.0, 1.0, None).unwrap();
            assert_eq!(samples, 10 * p_len + 1);
            let out = p.generate(&GenerateOptions::new(samples)).unwrap();
            let stats = per_cycle_stats(out.as_ref(), x.as_ref(), p_len);
            assert_eq!(stats.len(), 10);
            let demo_amp = mean_amplitude(x.as_ref(), 0, p_len);
            let drift = stats
                .iter()
                .map(|s| (s.amplitude / demo_amp - 1.0).abs())
                .fold(0.0, f64::max);
            // Errors below 1e-9 of the amplitude are rounding (the default keeps every
            // harmonic, so the cycle passes through the demo's samples): they count as 1e-9.
            let floor = 1e-9 * demo_amp;
            let ratio = stats
                .iter()
                .map(|s| s.error.max(floor) / stats[0].error.max(floor))
                .fold(0.0, f64::max);
            let err0 = stats[0].error;
            eprintln!(
                "{tag}: harmonics {} energy {:.6} ls-gap {:.2e}; drift {drift:.2e} ratio {ratio:.4} \
                 err0 {err0:.4} rad amp {demo_amp:.4}",
                cy.harmonics().len(),
                cy.energy_kept(),
                cy.ls_harmonic_gap()
            );
            assert!(drift <= 0.05, "{tag}: amplitude drift {drift}");
            assert!(ratio <= 2.0, "{tag}: per-cycle error ratio {ratio}");
            assert!(err0 < 0.1 * demo_amp, "{tag}: first-cycle error {err0}");
            // 100 random starts 5 % of the amplitude off the cycle: on it within one period.
            let amp = cy.joint_amplitude().to_vec();
            let amp_norm = amp.iter().map(|a| a * a).sum::<f64>().sqrt();
            let mut rng = Normals(0x5eed ^ name.len() as u64);
            let mut worst: f64 = 0.0;
            for _ in 0..100 {
                let theta = rng.uniform() * p_len as f64;
                let on = p.cycle_point(theta, 1.0, None).unwrap();
                let start: Vec<f64> = on
                    .iter()
                    .zip(&amp)
                    .map(|(v, a)| v + 0.05 * a * rng.normal())
                    .collect();
                let (d0, _) = p.distance_to_cycle(&start, 1.0, None).unwrap();
                let o = p
                    .generate(&GenerateOptions {
                        start: Some(start.clone()),
                        ..GenerateOptions::new(p_len + 1)
                    })
                    .unwrap();
                assert_eq!(o.col(0).iter().copied().collect::<Vec<_>>(), start);
                let last: Vec<f64> = o.col(p_len).iter().copied().collect();
                let (d1, _) = p.distance_to_cycle(&last, 1.0, None).unwrap();
                assert!(d0 > 0.0);
                worst = worst.max(d1 / amp_norm);
            }
            assert!(
                worst <= 0.01,
                "{tag}: a start is {worst} off the cycle after one period"
            );
            // tau 2: twice the samples per cycle, the same cycle.
            let slow = p
                .generate(&GenerateOptions {
                    tau: 2.0,
                    ..GenerateOptions::new(2 * p_len + 1)
                })
                .unwrap();
            for k in 0..p_len {
                for i in 0..x.nrows() {
                    assert!((slow[(i, 2 * k)] - out[(i, k)]).abs() < 1e-9, "{tag} tau");
                }
            }
            // Amplitude 1.5 about a new centre, half a period later.
            let centre: Vec<f64> = p.goal().iter().map(|g| g + 0.1).collect();
            let big = p
                .generate_with(
                    &GenerateOptions {
                        goal: Some(centre.clone()),
                        ..GenerateOptions::new(p_len)
                    },
                    &Rhythm {
                        amplitude: 1.5,
                        phase: Some(std::f64::consts::PI),
                    },
                )
                .unwrap();
            let same = p
                .generate_with(
                    &GenerateOptions::new(p_len),
                    &Rhythm {
                        amplitude: 1.0,
                        phase: Some(std::f64::consts::PI),
                    },
                )
                .unwrap();
            let a = mean_amplitude(big.as_ref(), 0, p_len);
            let a1 = mean_amplitude(same.as_ref(), 0, p_len);
            assert!((a / a1 - 1.5).abs() < 1e-9, "{tag}: amplitude {a} vs {a1}");
            let want = p
                .cycle_point(p_len as f64 / 2.0, 1.5, Some(&centre))
                .unwrap();
            for i in 0..x.nrows() {
                assert!((big[(i, 0)] - want[i]).abs() < 1e-12, "{tag} phase");
            }
        }
    }
}
