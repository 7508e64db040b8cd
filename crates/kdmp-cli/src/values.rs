//! The command line's names of the library's choices (`--readout`, `--kfit`, `--filter`,
//! `--kind`), each mapped onto the library's type.

use kdmp_model::{FilterName, KFit, Readout};

/// `--readout`: how a rolled-out `K` is read back as a state ([`Readout`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReadoutArg {
    /// State-inclusive observables `z = [Phi(x^(d)); x]`: the state is read from the last `n`
    /// rows of `K^s z_0`, no decoder.
    StateInclusive,
    /// The paper's readout: `K` rolls out the codes and the decoder maps them back.
    Decoder,
    /// A per-demo linear readout `x ~= C [z; 1]` of the demo's own codes (no decoder).
    Linear,
    /// The decoder plus a per-demo linear correction of its residual.
    DecoderPlusLinear,
}

impl From<ReadoutArg> for Readout {
    fn from(a: ReadoutArg) -> Self {
        match a {
            ReadoutArg::StateInclusive => Readout::StateInclusive,
            ReadoutArg::Decoder => Readout::Decoder,
            ReadoutArg::Linear => Readout::Linear,
            ReadoutArg::DecoderPlusLinear => Readout::DecoderPlusLinear,
        }
    }
}

/// `--kfit`: which codes `K` is fitted from ([`KFit`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum KFitArg {
    /// The demo's clean codes only.
    Clean,
    /// Clean codes plus noise-augmented copies.
    Noisy,
}

impl From<KFitArg> for KFit {
    fn from(a: KFitArg) -> Self {
        match a {
            KFitArg::Clean => KFit::Clean,
            KFitArg::Noisy => KFit::NoisyCodes,
        }
    }
}

/// `--filter`: the eigenmode filter applied to a fitted `K` ([`FilterName`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FilterArg {
    /// No filtering.
    None,
    /// Remove the modes with `|lambda| > 1 + tol` (the paper's filter).
    Drop,
    /// Project the eigenvalues with `|lambda| > 1 + tol` onto the unit circle.
    Stabilize,
}

impl From<FilterArg> for FilterName {
    fn from(a: FilterArg) -> Self {
        match a {
            FilterArg::None => FilterName::None,
            FilterArg::Drop => FilterName::Drop,
            FilterArg::Stabilize => FilterName::Stabilize,
        }
    }
}

/// `--kind`: which primitive `kdmp fit` / `kdmp eval` build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum KindName {
    /// The discrete K of a demo (the K file of `kdmp fit`).
    #[default]
    Discrete,
    /// A periodic primitive: the demo is one cycle (or `--period` samples of it).
    Rhythmic,
}
