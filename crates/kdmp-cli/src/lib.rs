//! `kdmp`, the command-line tool: train the observables once on your own demonstrations, give any
//! new demonstration its own Koopman matrix with one pseudo-inverse, and generate motions from it,
//! for any state dimension.
//!
//! ```text
//! kdmp train    --demos PATH... [--config FILE.toml] [--delays 20] [--subsample 1] --out MODEL_DIR
//! kdmp fit      --model MODEL_DIR --demo PATH --out K_FILE [--kfit noisy|clean] [--filter stable-fit|none|drop|stabilize]
//! kdmp generate --model MODEL_DIR --koopman K_FILE [--start X,Y,...] [--steps N] --out PATH
//! kdmp eval     --model MODEL_DIR --demos PATH... [--json FILE]
//! ```
//!
//! # Maths
//! A demo `x_0..x_{T-1}` (`n`-dimensional) is divided by the model's scale factor `c` and
//! delay-embedded with `d` delays (`x^(d)_i = [x_i; ...; x_{i+d}]`, `n (d + 1)` values, `T - d`
//! states). `train` fits the autoencoder (training crate: `Phi`, `Psi`, the loss with
//! `K = Y2 pinv(Y1)` inside). `fit` encodes the demo, `Y = Phi(X^(d))`, and fits its own
//! `K = Y2 pinv(Y1)` (`training::fit_new_demo_with`; default: the clean codes plus the
//! noise-augmented copies of the evaluation config, `--kfit noisy`), optionally eigenmode-filtered
//! (`koopman_linalg::filtered_operator`; default none, the protocol's aDMD default). `generate`
//! rolls out `z_s = K^s Phi(x^(d)_0)` and outputs `c` times the first `n` entries of `Psi(z_s)`.
//! `eval` reports the protocol's `E_pred`, `E_lin` (single and noisy starts, `training::evaluate_letter`)
//! and the literature metrics.
//!
//! # Model directory
//! ```text
//! MODEL_DIR/
//!   model.safetensors       final weights + autoencoder config   (training::MODEL_FILE)
//!   checkpoint.safetensors  weights, Adam state, epoch, config   (training::CHECKPOINT_FILE; --resume)
//!   config.toml             the exact training::RunConfig used
//!   kdmp.json               format "kdmp-model-v1", state_dim n, delays d, scale_factor c,
//!                           subsample, dt, columns, the training demos
//! ```
//! `model.input_dim` is not asked from the user: `train` sets it to `n (d + 1)` from the data and
//! `--delays` (default 20), replacing the config file's value (with a note). The scale factor
//! `c` = max |x| over the training demos after subsampling (`delay_coordinates::scale_by_max_abs`)
//! is applied to every later demo; every output is in the user's units. `fit` and `eval` default
//! to the training subsampling. Loading checks that the three files agree (format version,
//! `model.input_dim = n (d + 1)`, the weights' architecture = `config.toml`'s); a mismatch is a
//! one-line error naming the file and field. Ctrl-C during `train` writes a complete checkpoint
//! and exits with code 130; `--resume` continues it (bit-identical to an uninterrupted run).
//!
//! # Input formats (by extension)
//! - `.csv`: a header line, then one sample per line. `t,x1,...,xn` (first column `t` or `time`,
//!   strictly increasing, uniform within [`input::UNIFORM_DT_TOL`]) or `x1,...,xn` with `--dt`.
//!   `#` lines and blank lines are skipped. Ragged rows, non-numeric and non-finite cells are
//!   errors naming the line and column.
//! - `.mat`: a LASA-layout MAT v5 file (`lasa::parse_mat`), demo `--demo-index` (1-based, default
//!   1), its `pos` (2-D) and `dt`.
//! - `.mcap`: channel `--channel NAME` of JSON messages; `--field x` (dotted path) an array of
//!   numbers, `--time-field t` the time in seconds (a number or `{sec, nsec}`; `log_time` uses
//!   the MCAP log time).
//!
//! Every demo needs at least `d + 2` samples after subsampling (two delay states).
//!
//! # Outputs
//! `.csv` (`t,<columns>`), `.json` (`{name, dt, columns, t, x: [[..] per sample]}`) or `.mcap`
//! (channel `/kdmp/trajectory`, JSON schema, one message `{t, x: [..]}` per sample, log time = t;
//! plot `/kdmp/trajectory.x[0]` in Foxglove). The K file is JSON ([`KFile`]): `k` (row-major),
//! `k_used` (after the filter), rank, singular values, eigenvalues, spectral radius, filter,
//! kfit, the demo's first delay window and `dt`, so `generate` needs only the model and the K
//! file. Every file is written to a temporary name and renamed ([`output::write_atomic`]).
//!
//! # Start translation rule
//! `generate --start s` uses the demo's first delay window `w_0..w_d` shifted by `s - w_0`: the
//! window keeps its shape (hence its velocity) and its first sample becomes `s`. Without
//! `--start` the window is the demo's own. Sample 0 of the output is the window's first sample;
//! `--steps N` gives `N` samples (default `T - d`, the span the demo's `K` was fitted on).
//!
//! # Exit codes
//! 0 success; 2 input the user can fix (file, row, field, flag, model directory, config; also
//! clap's usage errors); 130 interrupted training; 1 anything else ([`Error::exit_code`]).
//!
//! # Example
//! ```
//! use std::path::Path;
//! let demo = kdmp_cli::input::parse_csv("t,q1,q2\n0.0,1.0,2.0\n0.1,1.5,2.5\n0.2,2.0,3.0\n",
//!     Path::new("reach.csv"), None)?;
//! assert_eq!((demo.dim(), demo.len()), (2, 3));
//! assert!((demo.dt - 0.1).abs() < 1e-12);
//! let bad = kdmp_cli::input::parse_csv("t,q1\n0,1\n0.1,oops\n", Path::new("reach.csv"), None);
//! let e = bad.unwrap_err();
//! assert_eq!(e.to_string(), "reach.csv: line 3, column `q1`: `oops` is not a number");
//! assert_eq!(e.exit_code(), 2);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod cli;
mod error;
pub mod input;
pub mod model;
pub mod motion;
pub mod output;

use std::ffi::OsString;
use std::sync::atomic::AtomicBool;

use clap::Parser;

pub use error::{Error, Result};
pub use input::{read_trajectory, InputOptions, Trajectory};
pub use model::{Model, ModelMeta};
pub use motion::{evaluate_demo, fit_demo, generate, FilterName, FitOptions, KFile, KFitName};

static STOP: AtomicBool = AtomicBool::new(false);

/// The process-wide stop flag polled by `train` once per epoch; the binary's Ctrl-C handler sets
/// it.
#[must_use]
pub fn stop_flag() -> &'static AtomicBool {
    &STOP
}

/// Parses `args` (the first is the program name) and runs the command; prints the result or a
/// one-line error on stderr and returns the exit code (see the crate docs).
pub fn run_from_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match cli::Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return e.exit_code();
        }
    };
    match cli::execute(cli, stop_flag()) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            e.exit_code()
        }
    }
}

#[cfg(test)]
mod tests;
