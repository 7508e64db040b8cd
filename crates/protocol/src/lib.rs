//! The evaluation protocol as code: letter preparation, train/test split, per-letter evaluation
//! and table aggregation. The prose version, with the reason for every choice, is
//! `docs/protocol.md`.
//!
//! # What is pinned
//! The paper states none of these, so each is a [`ProtocolParams`] field with a documented
//! default: the 26 single-stroke LASA shapes in file-name order; demonstration 1 of each; every
//! 10th sample (T = 100); each shape divided by the max |pos| over its 7 demonstrations (origin
//! kept); d = 20 delays (aDMD), oldest first; pseudo-inverse truncation `RelTol(1e-10)`; 100 noisy
//! initial conditions, sigma 0.05 per component, normal truncated at 2 sigma by rejection,
//! ChaCha8 seeded; training letters every 4th shape from the first (Angle, GShape, LShape, NShape,
//! Sharpc, Sshape, Zshape), the other 19 unseen.
//!
//! # Errors and tables
//! Per letter the paper's `E_pred`, `E_lin` (sum over steps of the per-step MSE) for the single
//! and the noisy reconstructions ([`LetterResult`]); a reconstruction with non-finite values is
//! [`metrics::Measured::Diverged`], counted per letter and never averaged. [`Summary`] gives the
//! mean and median over the finite letters of a [`Group`], their number `n` and the diverged count.
//! `E_lin` of different methods lives in different spaces (pEDMD: monomials; aDMD: the learned
//! latent space) and is not comparable across methods.
//!
//! # Example
//! ```
//! use protocol::{Group, ProtocolParams, Quantity, Stat, Summary};
//!
//! let protocol = ProtocolParams::default().check()?;
//! assert_eq!(protocol.params().shapes.len(), 26);
//! # let shapes: Vec<lasa::Shape> = ["Angle", "Sine"].iter().map(|&name| lasa::Shape {
//! #     name: name.into(),
//! #     demos: vec![lasa::Demo {
//! #         pos: faer::Mat::from_fn(2, 1000, |i, j| {
//! #             let s = 1.0 - j as f64 / 999.0;
//! #             if i == 0 { 10.0 * s } else { 5.0 * (3.0 * s).sin() }
//! #         }),
//! #         vel: faer::Mat::zeros(2, 1000), acc: faer::Mat::zeros(2, 1000),
//! #         t: (0..1000).map(|j| j as f64 * 0.01).collect(), dt: 0.01,
//! #     }],
//! # }).collect();
//! let protocol = ProtocolParams { shapes: vec!["Angle".into(), "Sine".into()], ..Default::default() }
//!     .check()?;
//! let letters = protocol.prepare(&shapes)?; // in real use: lasa::Lasa::open_default()?.single_stroke()?
//! let results = protocol::evaluate_pedmd(&protocol, &letters, 3, koopman_linalg::FilterPolicy::None)?;
//! let s = Summary::of(&results, Group::All, Quantity::SinglePred, Stat::Sum);
//! assert_eq!(s.n + s.diverged, 2);
//! Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod admd;
pub mod dmp_baseline;
pub mod error;
pub mod evaluate;
pub mod hankel;
pub mod method;
pub mod paper;
pub mod params;
pub mod result;
pub mod summary;

pub use admd::{demo_of, evaluate_admd, evaluate_admd_letter, letter_result, training_data};
pub use dmp_baseline::evaluate_dmp;
pub use error::{Error, Result};
pub use evaluate::{
    evaluate_pedmd, evaluate_pedmd_fit, evaluate_pedmd_with_reconstructions,
    evaluate_pedmd_with_reconstructions_fit, fit_pedmd_letter, PedmdFit,
};
pub use hankel::{evaluate_hankel_dmd, HankelDmd};
pub use method::{evaluate, AdmdLabel, Evaluation, Method};
pub use paper::{paper_table1, PaperMethod};
pub use params::{
    Letter, Protocol, ProtocolParams, CENTRED_MAX_COND, CERTIFIED_MAX_STEP_SUM, DEFAULT_SEED,
    DEFAULT_TRUNCATION,
};
pub use result::{literature_metrics, Evaluated, LetterResult, Reconstructions};
pub use summary::{diverged_letters, Group, Quantity, Stat, Summary};
