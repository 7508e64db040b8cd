//! `kdmp`, the command-line tool: train the observables once on your own demonstrations, give any
//! new demonstration its own Koopman matrix with one pseudo-inverse, and generate motions from it,
//! for any state dimension.
//!
//! ```text
//! kdmp train    --demos PATH... [--config FILE.toml] [--delays 20] [--subsample 1] --out MODEL_DIR
//! kdmp fit      --model MODEL_DIR --demo PATH --out K_FILE [--readout state-inclusive|decoder] [--kfit noisy|clean] [--noisy-sigma S] [--filter stable-fit|none|drop|stabilize] [--noisy-columns 800]
//! kdmp generate --model MODEL_DIR --koopman K_FILE [--start X,Y,...] [--steps N] --out PATH
//! kdmp eval     --model MODEL_DIR --demos PATH... [--readout ...] [the other fit flags] [--json FILE]
//! kdmp fit      --model MODEL_DIR --demo PATH --out K_FILE --kind rhythmic [--period P]
//! kdmp generate --model MODEL_DIR --koopman K_FILE --cycles N [--tau T] [--amplitude A] [--phase RAD] [--start X,Y,...] --out PATH
//! kdmp eval     --model MODEL_DIR --demos PATH... --kind rhythmic [--period P] [--json FILE]
//! ```
//!
//! # Rhythmic kind (`--kind rhythmic`, issue 14)
//! The demo is one cycle (or its first `--period` samples): `fit` builds the rhythmic
//! `primitive::Primitive` (periodic Koopman modes on the unit circle at the harmonics of the
//! base frequency, every other mode decaying onto the cycle; the maths is in the crate doc of
//! `primitive`) with the model's frozen encoder and writes it, self-contained, as a rhythmic K
//! file ([`rhythmic::RHYTHMIC_FORMAT`]); `generate` recognises it by its `format` field and
//! repeats the cycle (`--cycles` or `--steps`), scaled by `--amplitude`, `--tau` times slower,
//! from `--phase` or from a `--start` it draws onto the cycle. `eval --kind rhythmic` fits each
//! demo and reports, over [`rhythmic::EVAL_CYCLES`] generated cycles from its first sample, the
//! first cycle's `E_pred`, the per-cycle RMS error against the demo's cycle (aligned by phase)
//! and the per-cycle amplitude drift (mean amplitude over the demo's, minus 1).
//!
//! # Maths
//! A demo `x_0..x_{T-1}` (`n`-dimensional) is divided by the model's scale factor `c` and
//! delay-embedded with `d` delays (`x^(d)_i = [x_i; ...; x_{i+d}]`, `n (d + 1)` values, `T - d`
//! states). `train` fits the autoencoder (training crate: `Phi`, `Psi`, the loss with
//! `K = Y2 pinv(Y1)` inside). `fit` computes the demo's observables `Y` (see Readouts) and fits
//! its own `K = Y2 pinv(Y1)` (`training::fit_new_demo_observables`; default: the clean
//! observables plus those of noise-augmented copies, `--kfit noisy`), by default through the
//! stable fit (`--filter stable-fit`, spectral radius <= 1, the protocol's aDMD default), or
//! eigenmode-filtered (`koopman_linalg::filtered_operator`). `generate` rolls out
//! `z_s = K^s z_0` from the observables `z_0` of the start window and outputs `c` times the state
//! read from `z_s`. `eval` reports the protocol's `E_pred`, `E_lin` (single and noisy starts,
//! `training::evaluate_letter` with the same readout) and the literature metrics.
//!
//! # Readouts (`--readout`, recorded in the K file)
//! - `state-inclusive` (default): the observables are the codes with the current state
//!   appended, `z = [Phi(x^(d)); x]` (`x` = the delay state's first `n` rows; `m + n`
//!   observables, `training::observables`), `K` is `(m + n)` square and the state is the last
//!   `n` rows of `z_s`, no decoder. As in polynomial eDMD, whose dictionary contains the state
//!   itself, the state is a linear function of the observables, so the readout does not depend
//!   on how well the decoder knows the demo. Measured by the lead on LASA's 19 letters unseen in
//!   training (protocol `T = 100`, stable fit): mean single `E_pred` 0.0246 (noisy 0.038),
//!   against 0.124 (noisy 0.133) with the decoder.
//! - `decoder`: the paper's readout, `K` on the `m` codes, the state = the first `n` rows of
//!   `Psi(z_s)`. K files written before this option existed read as `decoder`.
//!
//! `--noisy-sigma` (the standard deviation of the noise-augmented copies, scaled units) defaults
//! per readout to the value each was measured best at on those unseen letters: 0.015 for
//! state-inclusive ([`STATE_INCLUSIVE_NOISY_SIGMA`]), the model's `eval.noisy_fit_sigma`
//! (default 0.05, the training sigma) for the decoder. These were tuned at LASA's `T = 100`
//! (80 delay states, 10 noisy copies). Measured with this tool on five LASA shapes (a model
//! trained on demo 1 of each, demos 1-3 evaluated, stable fit, mean single `E_pred` over the 15):
//! at `T = 100` (subsample 10) state-inclusive 0.0147 at sigma 0.015 (0.0435 at 0.005, 0.079 at
//! 0.05) against the decoder's 0.072; at full rate `T = 1000` state-inclusive 3.60 at 0.015 but
//! 1.01 at 0.005 (every demo better than the decoder, 0.03x .. 0.70x) against the decoder's 4.82
//! at 0.05 (28.5 at 0.005). For long, finely sampled demos try `--noisy-sigma 0.005`.
//! The stable fit is the default for both:
//! `--steps` may run past the demo's length, and a spectral radius <= 1 keeps any horizon
//! bounded.
//!
//! A K file's size must match its readout (`p^2` entries, `p = m + n` or `m`) and its model
//! (`state_dim`, `delays`, `latent_dim`, `scale_factor`); otherwise `generate` stops with a
//! one-line error naming the field (exit code 2).
//!
//! # Noisy copies on long demos (`--noisy-columns`, default 800)
//! The model's `eval.noisy_fit_draws = D` (default 10) copies are meant for the protocol's
//! `T = 100` demos (80 delay states, 800 noisy columns). A demo of `N` delay states draws
//! `k = ceil(800 / N)` copies, clamped to `1..=D` (`training::eval::noisy_copies`), and each
//! copy's snapshot pairs get weight `D / k`, so the noisy pairs weigh as much as `D` copies (the
//! same expected Gram matrices; only the Monte-Carlo average uses fewer draws). At `T = 100` this
//! is exactly the protocol's fit; a 1000-sample demo (d = 20) gets one copy of weight 10 and fits
//! in about a millisecond instead of ~8 ms. Measured on five LASA shapes at full rate (T = 1000,
//! a model trained on demo 1 of each, demos 1-3 evaluated, decoder readout), `E_pred` of the single
//! reconstruction with the rule is 0.89x .. 1.27x that of the 10-copy fit (mean 1.08x; the
//! training demos 0.89x .. 1.15x, held-out demos up to 1.27x), while unweighted single copies
//! gave 0.87x .. 3.7x (mean 2.0x). `--noisy-columns 0` always fits `D` copies.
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
//! plot `/kdmp/trajectory.x[0]` in Foxglove). The K file is JSON ([`KFile`]): `readout`, `k`
//! (row-major), `k_used` (after the filter), rank, singular values, eigenvalues, spectral radius,
//! filter, kfit, noisy copies and sigma, the demo's first delay window and `dt`, so `generate`
//! needs only the model and the K file. Every file is written to a temporary name and renamed ([`output::write_atomic`]).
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
pub mod rhythmic;

use std::ffi::OsString;
use std::sync::atomic::AtomicBool;

use clap::Parser;

pub use error::{Error, Result};
pub use input::{read_trajectory, InputOptions, Trajectory};
pub use model::{Model, ModelMeta};
pub use motion::{
    evaluate_demo, fit_demo, generate, FilterName, FitOptions, KFile, KFitName, ReadoutName,
    STATE_INCLUSIVE_NOISY_SIGMA,
};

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
