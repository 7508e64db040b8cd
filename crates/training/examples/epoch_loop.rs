//! Runs training epochs on the protocol's 7 letters for profiling (perf / callgrind):
//! `cargo run --profile bench -p training --example epoch_loop -- [subsample] [epochs] [engine]`.

use std::time::Instant;

use training::{Engine, RunConfig, Trainer, TrainingData};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    training::init_global_pool();
    let args: Vec<String> = std::env::args().collect();
    let subsample: usize = args.get(1).map_or(Ok(10), |s| s.parse())?;
    let epochs: usize = args.get(2).map_or(Ok(2000), |s| s.parse())?;
    let engine = match args.get(3).map(String::as_str) {
        Some("candle") => Engine::Candle,
        _ => Engine::Native,
    };
    let lasa = lasa::Lasa::open_default()?;
    let shapes = lasa.single_stroke()?;
    let protocol = protocol::ProtocolParams {
        subsample,
        ..Default::default()
    }
    .check()?;
    let letters = protocol.prepare(&shapes)?;
    let data = TrainingData::from_trajectories(
        &letters
            .iter()
            .filter(|l| l.train)
            .map(|l| (l.name.clone(), l.traj.as_ref()))
            .collect::<Vec<_>>(),
        protocol.params().delays,
    )?;
    let config = RunConfig {
        engine,
        epochs,
        ..Default::default()
    }
    .check()?;
    let mut trainer = Trainer::new(&config, data)?;
    let start = Instant::now();
    let mut last = None;
    for _ in 0..epochs {
        last = Some(trainer.step()?.terms);
    }
    let s = start.elapsed().as_secs_f64();
    println!(
        "{engine:?}: {epochs} epochs in {s:.3} s ({:.1} us/epoch); last {last:?}",
        s * 1e6 / epochs as f64
    );
    Ok(())
}
