//! Delay (Hankel) embedding of trajectories, its inverses, subsampling and scaling.
//!
//! # Maths
//!
//! A trajectory is an `n x N` matrix `X = [x_0, ..., x_{N-1}]` (rows = state dimensions, columns = time
//! samples). Augmenting it with `d` delay coordinates (paper, section "Delay Coordinates") gives the
//! Hankel matrix
//!
//! ```text
//!          [ x_0      x_1      ...  x_{N-d-1} ]
//! X^(d) =  [ x_1      x_2      ...  x_{N-d}   ]      column i = x^(d)_i = [x_i; x_{i+1}; ...; x_{i+d}]
//!          [ ...                              ]
//!          [ x_d      x_{d+1}  ...  x_{N-1}   ]
//! ```
//!
//! of size `n_d x N_d` with `n_d = n(d+1)` and `N_d = N - d` (oldest sample first, 0-based here, 1-based
//! in the paper). Three inverses are provided:
//!
//! * [`unembed_first`]: the paper's map back to measurement space, the first `n` rows of every column
//!   (`N - d` samples; the last `d` samples are lost);
//! * [`unembed_full`]: the full `N` samples, from the `d + 1` blocks of the first column followed by the
//!   last block of every later column (exact inverse of [`embed`]);
//! * [`unembed_average`]: the full `N` samples, each the mean of all its (up to `d + 1`) copies; for a
//!   *predicted* embedding whose copies disagree this is the nearest Hankel matrix (Frobenius norm).
//!
//! [`subsample`] keeps every `k`-th sample ([`subsample_indices`] and [`upsample_linear`] map back) and
//! [`Scaling`] / [`scale_by_max_abs`] apply a uniform, origin-preserving scale `x -> x / factor` and
//! return the factor so results can be mapped back with [`Scaling::invert`].
//!
//! # Design
//!
//! Pure functions on `faer` matrices, no I/O, no hidden defaults: the number of delays, the subsampling
//! step and the scale factor are always explicit arguments or return values. User-input problems
//! (empty data, `d >= N`, NaN, `k = 0`) are [`Error`]s; only caller shape bugs in infallible functions
//! panic, with a message.
//!
//! # Example
//!
//! ```
//! use delay_coordinates::{embed, scale_by_max_abs, subsample, unembed_average, unembed_first, unembed_full};
//! use faer::Mat;
//!
//! // A 2-D trajectory with N = 100 samples.
//! let x = Mat::from_fn(2, 100, |i, t| if i == 0 { (t as f64 * 0.1).cos() } else { 3.0 * (t as f64 * 0.1).sin() });
//! let scaling = scale_by_max_abs(&[x.as_ref()])?;
//! let xs = subsample(scaling.apply(x.as_ref()).as_ref(), 10)?; // 2 x 10
//! let xd = embed(xs.as_ref(), 3)?; // n_d = 2 * 4 = 8 rows, N_d = 10 - 3 = 7 columns
//! assert_eq!((xd.nrows(), xd.ncols()), (8, 7));
//! assert_eq!(unembed_first(xd.as_ref(), 2).ncols(), 7);
//! assert_eq!(unembed_full(xd.as_ref(), 2)?, xs);
//! let back = scaling.invert(unembed_average(xd.as_ref(), 2)?.as_ref());
//! assert!((back[(1, 1)] - x[(1, 10)]).abs() < 1e-12);
//! Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod embed;
pub mod error;
mod scaling;
mod subsample;

pub use embed::{embed, unembed_average, unembed_first, unembed_full};
pub use error::{Error, Result};
pub use scaling::{scale_by_max_abs, Scaling};
pub use subsample::{subsample, subsample_indices, upsample_linear};
