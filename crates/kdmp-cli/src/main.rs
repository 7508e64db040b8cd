//! The `kdmp` binary: installs the Ctrl-C handler and runs [`kdmp_cli::run_from_args`].

use std::sync::atomic::Ordering;

fn main() {
    prefer_single_threaded_candle();
    // Ctrl-C sets the stop flag; `kdmp train` then writes its checkpoint and exits with 130.
    // A second Ctrl-C while the flag is already set exits at once.
    let handler = ctrlc::set_handler(|| {
        if kdmp_cli::stop_flag().swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
    });
    if let Err(e) = handler {
        eprintln!("warning: cannot install the Ctrl-C handler: {e}");
    }
    std::process::exit(kdmp_cli::run_from_args(std::env::args_os()));
}

/// Sets `RAYON_NUM_THREADS=1` unless the variable is already set: candle's CPU matmul splits its
/// work over that many threads, and at this workspace's sizes one thread is the fastest (the
/// `training` crate docs). Called at program start, before any rayon pool exists.
fn prefer_single_threaded_candle() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
}
