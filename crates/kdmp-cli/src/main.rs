//! The `kdmp` binary: installs the Ctrl-C handler and runs [`kdmp_cli::run_from_args`].

use std::sync::atomic::Ordering;

fn main() {
    training::init_global_pool();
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
