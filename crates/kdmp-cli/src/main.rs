//! The `kdmp` binary: installs the Ctrl-C / SIGTERM handler and runs
//! [`kdmp_cli::run_from_args`].

use std::sync::atomic::Ordering;

fn main() {
    training::init_global_pool();
    // Ctrl-C (SIGINT) and SIGTERM (the `termination` feature of ctrlc: SIGINT, SIGTERM and
    // SIGHUP) set the stop flag; `kdmp train` then writes its checkpoint and exits with 130.
    // A second signal while the flag is already set exits at once (the checkpoint on disk is
    // then the last complete one: files are renamed into place whole).
    let handler = ctrlc::set_handler(|| {
        if kdmp_cli::stop_flag().swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
    });
    if let Err(e) = handler {
        eprintln!("warning: cannot install the Ctrl-C / SIGTERM handler: {e}");
    }
    std::process::exit(kdmp_cli::run_from_args(std::env::args_os()));
}
