//! Fetches (if needed) and verifies the 20 clips, then prints per clip what docs/mocap.md
//! reports: frames, loop mode, frame durations, quaternion norm deviations and the largest
//! frame-to-frame jump in joint space.
//!
//! `cargo run -p mocap --example stats` (default cache), or
//! `cargo run -p mocap --example stats -- --archive PATH` to fill a temporary cache from a
//! wheel or sdist on disk (checks that route).

use std::time::Instant;

use mocap::quat::angle_between;
use mocap::{ConvertOptions, JointValue, Mocap, OpenOptions, Route, DEFAULT_DT_REL_TOLERANCE};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let started = Instant::now();
    let _tmp;
    let mocap = if let Some(i) = args.iter().position(|a| a == "--archive") {
        let path = args.get(i + 1).ok_or("--archive needs a path")?;
        _tmp = tempfile::tempdir()?;
        Mocap::open_with(
            _tmp.path(),
            &OpenOptions {
                routes: vec![Route::LocalArchive { path: path.into() }],
                ..OpenOptions::default()
            },
        )?
    } else {
        Mocap::open_default()?
    };
    println!("{} ({})", mocap.fetch_report(), mocap.dir().display());
    println!("opened in {:.2} s", started.elapsed().as_secs_f64());
    println!(
        "| clip | loop | frames | dt (s) | duration (s) | max abs(norm-1) (frame, joint) | > 1e-6 | > 1e-3 | > 1e-2 | > 0.1 | max step joints (rad) | max step root rot (rad) | max rotation per frame (rad) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for name in mocap::CLIP_NAMES {
        let clip = mocap.clip(name)?;
        let (clip_u, dt_note) = match clip.dt(DEFAULT_DT_REL_TOLERANCE) {
            Ok(dt) => (clip.clone(), format!("{dt:.6}")),
            Err(_) => {
                let d0 = clip.frames[0].duration;
                (clip.resampled(d0)?, format!("{d0:.6} (resampled)"))
            }
        };
        let js = clip_u.to_joint_space(&ConvertOptions::with_root())?;
        let (mut step_j, mut step_r) = (0.0f64, 0.0f64);
        for k in 1..js.data.ncols() {
            for i in 3..js.data.nrows() {
                let s = (js.data[(i, k)] - js.data[(i, k - 1)]).abs();
                if i < 6 {
                    step_r = step_r.max(s);
                } else {
                    step_j = step_j.max(s);
                }
            }
        }
        let mut rot = 0.0f64;
        for w in clip_u.frames.windows(2) {
            for (a, b) in w[0].joints.iter().zip(&w[1].joints) {
                if let (JointValue::Spherical(p), JointValue::Spherical(q)) = (a, b) {
                    rot = rot.max(angle_between(p, q));
                }
            }
        }
        let n = &clip.norms;
        println!(
            "| {name} | {:?} | {} | {dt_note} | {:.4} | {:.2e} ({}, {}) | {} | {} | {} | {} | {step_j:.3} | {step_r:.3} | {rot:.3} |",
            clip.loop_mode,
            clip.len(),
            clip.duration(),
            n.max_deviation,
            n.worst_frame,
            n.worst_joint,
            n.count_above(1e-6),
            n.count_above(1e-3),
            n.count_above(1e-2),
            n.count_above(0.1),
        );
    }
    Ok(())
}
