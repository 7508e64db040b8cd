//! The command line's names of the library's choices (`--readout`, `--kfit`, `--filter`,
//! `--kind`), each mapped onto the library's type.

use kdmp_model::{FilterName, KFitName, ReadoutName};

/// `--readout`: how a rolled-out `K` is read back as a state ([`ReadoutName`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReadoutArg {
    /// State-inclusive observables `z = [Phi(x^(d)); x]`: the state is read from the last `n`
    /// rows of `K^s z_0`, no decoder.
    StateInclusive,
    /// The paper's readout: `K` rolls out the codes and the decoder maps them back.
    Decoder,
}

impl From<ReadoutArg> for ReadoutName {
    fn from(a: ReadoutArg) -> Self {
        match a {
            ReadoutArg::StateInclusive => ReadoutName::StateInclusive,
            ReadoutArg::Decoder => ReadoutName::Decoder,
        }
    }
}

/// `--kfit`: which codes `K` is fitted from ([`KFitName`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum KFitArg {
    /// The demo's clean codes only.
    Clean,
    /// Clean codes plus noise-augmented copies.
    Noisy,
}

impl From<KFitArg> for KFitName {
    fn from(a: KFitArg) -> Self {
        match a {
            KFitArg::Clean => KFitName::Clean,
            KFitArg::Noisy => KFitName::Noisy,
        }
    }
}

/// `--filter`: the eigenmode filter applied to a fitted `K`, or the stable fit ([`FilterName`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FilterArg {
    /// No filtering.
    None,
    /// Remove the modes with `|lambda| > 1 + tol` (the paper's filter).
    Drop,
    /// Project the eigenvalues with `|lambda| > 1 + tol` onto the unit circle.
    Stabilize,
    /// No filter, but `K` from the stable fit (spectral radius at most 1 by construction).
    StableFit,
}

impl From<FilterArg> for FilterName {
    fn from(a: FilterArg) -> Self {
        match a {
            FilterArg::None => FilterName::None,
            FilterArg::Drop => FilterName::Drop,
            FilterArg::Stabilize => FilterName::Stabilize,
            FilterArg::StableFit => FilterName::StableFit,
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
