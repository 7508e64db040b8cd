//! The movement primitive (`primitive` crate) on real LASA letters: for every one of the 26
//! single-stroke letters (demo 1, every 10th sample, scaled as in `docs/protocol.md`) and an
//! untrained, seeded encoder of the protocol's shape (42 -> 20), the convergence guarantee holds
//! (the guarantee does not depend on the encoder): the fit contracts, the reconstruction starts
//! at the demo's start and is at the goal after 10 durations, random starts and a pushed robot
//! arrive (exactly, from the demo's end on), a pushed robot is back near its motion within 25
//! steps, a new goal is reached with the shape similarity-transformed, and tau = 2 samples the
//! tau = 1 motion at half steps.

use autoencoder::{Autoencoder, AutoencoderConfig};
use faer::Mat;
use primitive::{GenerateOptions, Primitive, PrimitiveParams};

fn letter(shape: &lasa::Shape) -> Mat<f64> {
    let all: Vec<_> = shape.demos.iter().map(|d| d.pos.as_ref()).collect();
    let scaling = delay_coordinates::scale_by_max_abs(&all).expect("scaling");
    let sub = delay_coordinates::subsample(shape.demos[0].pos.as_ref(), 10).expect("subsample");
    scaling.apply(sub.as_ref())
}

fn dist(x: &Mat<f64>, j: usize, p: &[f64]) -> f64 {
    (x[(0, j)] - p[0]).hypot(x[(1, j)] - p[1])
}

#[test]
fn every_letter_arrives_from_its_start_new_starts_goals_and_pushes() {
    let shapes = lasa::Lasa::open_default()
        .expect("LASA data")
        .single_stroke()
        .expect("26 shapes");
    assert_eq!(shapes.len(), 26);
    let config = AutoencoderConfig::default().check().expect("config");
    let model = Autoencoder::new(&config, 5).expect("model");
    for shape in &shapes {
        let x = letter(shape);
        let t = x.ncols();
        let params = PrimitiveParams {
            noisy_fit_stream: metrics::stream_for_name(&shape.name),
            ..Default::default()
        }
        .check()
        .expect("params");
        let p = Primitive::fit(&model, x.as_ref(), 0.03, &params)
            .unwrap_or_else(|e| panic!("{}: {e}", shape.name));
        let name = &shape.name;
        assert!(p.spectral_radius() < 1.0, "{name}");
        let x0 = [x[(0, 0)], x[(1, 0)]];
        let g = [x[(0, t - 1)], x[(1, t - 1)]];
        let unit = (x0[0] - g[0]).hypot(x0[1] - g[1]);
        let horizon = 10 * (t - 1) + 1;
        let rec = p
            .generate(&GenerateOptions::new(horizon))
            .expect("generate");
        assert_eq!([rec[(0, 0)], rec[(1, 0)]], x0, "{name}");
        // Arrival: exactly at the goal from the demo's end on (the arrival blend).
        for j in t - 1..horizon {
            assert!(dist(&rec, j, &g) <= 1e-12 * unit, "{name}: sample {j}");
        }
        // The same primitive without the blend: the rollout's own convergence (rho(K) < 1),
        // which the blend above would hide.
        let unblended_params = PrimitiveParams {
            arrival_window: 0.0,
            ..params.get().clone()
        }
        .check()
        .expect("params");
        let q = Primitive::fit(&model, x.as_ref(), 0.03, &unblended_params)
            .unwrap_or_else(|e| panic!("{name} unblended: {e}"));
        let free = q
            .generate(&GenerateOptions::new(horizon))
            .expect("generate");
        let end = dist(&free, horizon - 1, &g) / unit;
        assert!(
            end <= 1e-3,
            "{name}: the rollout is {end} from the goal after 10 durations"
        );
        // New goal (unblended: the transformed rollout's own arrival).
        let g2 = vec![g[0] + 0.3 * unit, g[1] - 0.2 * unit];
        let moved = q
            .generate(&GenerateOptions {
                goal: Some(g2.clone()),
                ..GenerateOptions::new(horizon)
            })
            .expect("goal");
        assert!(dist(&moved, horizon - 1, &g2) <= 2e-3 * unit, "{name}");
        // tau = 2: every other sample is the tau = 1 motion.
        let slow = p
            .generate(&GenerateOptions {
                tau: 2.0,
                ..GenerateOptions::new(2 * t - 1)
            })
            .expect("tau");
        for j in 0..t {
            let r = [rec[(0, j)], rec[(1, j)]];
            assert!(
                dist(&slow, 2 * j, &r) <= 1e-8 * unit,
                "{name} tau sample {j}"
            );
        }
        // Closed loop following its commands, pushed by 10 % of the start distance at
        // mid-motion: back within 2 % of the unpushed motion within 25 steps.
        let mut s = p.stepper(&GenerateOptions::new(0)).expect("stepper");
        let mut cur = x0.to_vec();
        let mut back = None;
        for j in 0..t - 1 {
            cur = s.step(&cur).expect("step");
            if j == t / 2 {
                cur[1] += 0.1 * unit;
            } else if j > t / 2 && back.is_none() && dist(&rec, j + 1, &cur) <= 0.02 * unit {
                back = Some(j - t / 2);
            }
        }
        let back = back.unwrap_or(usize::MAX);
        // This untrained encoder needs 1 to 21 steps (the trained one's figure is
        // `cargo xtask primitives`' push task: docs/primitives.md).
        assert!(back <= 25, "{name}: {back} steps to return after the push");
        // Closed loop from far starts and with a push, without the blend: the rollout arrives.
        for start in [[x0[0] + unit, x0[1] - unit], [g[0] - 0.5, g[1] + 0.5]] {
            let mut s = q.stepper(&GenerateOptions::new(0)).expect("stepper");
            let mut cur = start.to_vec();
            for j in 0..horizon {
                cur = s.step(&cur).expect("step");
                if j == t / 2 {
                    cur[0] += 0.1 * unit;
                }
            }
            assert!(
                (cur[0] - g[0]).hypot(cur[1] - g[1]) <= 1e-3 * unit,
                "{name} from {start:?}: {cur:?}"
            );
            assert!(s.relifts() >= 2, "{name}: the push re-lifts");
        }
    }
}
