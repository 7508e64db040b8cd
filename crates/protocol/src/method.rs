//! One evaluation for every method: which method runs ([`Evaluation`], with its settings; each
//! letter's evaluation reports an [`Evaluated`]), and a method's identity in the tables
//! ([`Method`], whose `Display` is the row name of `table1.json` and `results.json`).

use std::fmt;

use autoencoder::Autoencoder;
use koopman_linalg::FilterPolicy;
use training::{EvalSettings, FilterName, Horizon, Readout};

use crate::error::Result;
use crate::evaluate::{evaluate_pedmd_with_reconstructions_fit, PedmdFit};
use crate::hankel::HankelDmd;
use crate::paper::PaperMethod;
use crate::params::{Letter, Protocol};
use crate::result::Evaluated;

/// One method's evaluation on the protocol's letters, with its settings: each letter gets its
/// own fit (observables -> `K` -> roll out -> read out -> score).
#[derive(Debug, Clone, Copy)]
pub enum Evaluation<'a> {
    /// Polynomial eDMD of `degree` ([`crate::evaluate_pedmd_with_reconstructions_fit`]).
    Pedmd {
        /// Monomial degree.
        degree: usize,
        /// Eigenmode filter of the rollouts.
        policy: FilterPolicy,
        /// Clean or noise-augmented fit.
        fit: PedmdFit,
    },
    /// aDMD with the frozen encoder `model` ([`crate::evaluate_admd`]).
    Admd {
        /// The trained autoencoder.
        model: &'a Autoencoder,
        /// The per-demo evaluation's settings.
        settings: EvalSettings,
        /// Samples scored.
        horizon: Horizon,
    },
    /// The per-letter DMP ([`crate::evaluate_dmp`]).
    Dmp(&'a dmp::ValidDmpParams),
    /// DMP on the letter's own delay windows ([`crate::evaluate_hankel_dmd`]).
    HankelDmd(HankelDmd),
}

/// Evaluates `evaluation` on every letter, results in the letters' order.
///
/// # Errors
/// The method's errors, naming the letter (see each method's function).
pub fn evaluate(
    protocol: &Protocol,
    letters: &[Letter],
    evaluation: &Evaluation<'_>,
) -> Result<Vec<Evaluated>> {
    match *evaluation {
        Evaluation::Pedmd {
            degree,
            policy,
            fit,
        } => Ok(
            evaluate_pedmd_with_reconstructions_fit(protocol, letters, degree, policy, fit)?
                .into_iter()
                .map(|(result, reconstructions)| Evaluated {
                    result,
                    reconstructions,
                })
                .collect(),
        ),
        Evaluation::Admd {
            model,
            ref settings,
            horizon,
        } => {
            crate::admd::evaluate_admd_reconstructions(model, protocol, letters, settings, horizon)
        }
        Evaluation::Dmp(params) => crate::dmp_baseline::evaluate_dmp(protocol, letters, params),
        Evaluation::HankelDmd(ref method) => {
            crate::hankel::evaluate_hankel_reconstructions(protocol, letters, method)
        }
    }
}

/// A method's identity in the tables: `Display` gives its row name (`aDMD`,
/// `aDMD[paper horizon]`, `aDMD[decoder, drop, sigma 0.05]`, `pEDMD-3`, `pEDMD-3[noisy fit]`,
/// `DMP`, `Hankel DMD`), the strings of `table1.json` and `results.json`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// aDMD as labelled by [`AdmdLabel`].
    Admd(AdmdLabel),
    /// Polynomial eDMD.
    Pedmd {
        /// Monomial degree.
        degree: usize,
        /// The noise-augmented fit (`[noisy fit]`) instead of the clean one.
        noisy_fit: bool,
    },
    /// The per-letter DMP.
    Dmp,
    /// DMD on the delay windows.
    HankelDmd,
}

/// Which aDMD row a run is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AdmdLabel {
    /// The configuration's default evaluation over every sample (`aDMD`).
    Default,
    /// The default evaluation over the paper's `N_d`-step horizon (`aDMD[paper horizon]`).
    PaperHorizon,
    /// Another evaluation of the same model (`aDMD[readout, fit, sigma s]`, the fit named by
    /// `training::fit_label`).
    Variant {
        /// Readout.
        readout: Readout,
        /// Whether `K` comes from the stable fit.
        stable_fit: bool,
        /// Eigenmode filter.
        filter: FilterName,
        /// Sigma of the noise-augmented fit.
        noisy_fit_sigma: f64,
    },
}

impl Method {
    /// The paper's method whose Table 1 values a row of this method is compared with (`aDMD`
    /// for every aDMD row, `pEDMD-3` for both pEDMD-3 fits, ...); `None` if the paper has none.
    #[must_use]
    pub fn paper(self) -> Option<PaperMethod> {
        match self {
            Method::Admd(_) => Some(PaperMethod::Admd),
            Method::Pedmd { degree, .. } => PaperMethod::pedmd(degree),
            Method::Dmp | Method::HankelDmd => None,
        }
    }

    /// Whether this is the paper's own aDMD variant: the decoder readout `h(Psi(z))` with the
    /// paper's eigenvalue drop filter (any sigma).
    #[must_use]
    pub fn is_paper_variant(self) -> bool {
        matches!(
            self,
            Method::Admd(AdmdLabel::Variant {
                readout: Readout::Decoder,
                stable_fit: false,
                filter: FilterName::Drop,
                ..
            })
        )
    }

    /// Whether `E_lin` applies (not for the DMP, which has no observable space).
    #[must_use]
    pub fn has_lin(self) -> bool {
        self != Method::Dmp
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Method::Admd(AdmdLabel::Default) => f.write_str("aDMD"),
            Method::Admd(AdmdLabel::PaperHorizon) => f.write_str("aDMD[paper horizon]"),
            Method::Admd(AdmdLabel::Variant {
                readout,
                stable_fit,
                filter,
                noisy_fit_sigma,
            }) => write!(
                f,
                "aDMD[{}, {}, sigma {noisy_fit_sigma}]",
                readout.as_str(),
                training::fit_label(*stable_fit, *filter)
            ),
            Method::Pedmd {
                degree,
                noisy_fit: false,
            } => write!(f, "pEDMD-{degree}"),
            Method::Pedmd {
                degree,
                noisy_fit: true,
            } => write!(f, "pEDMD-{degree}[noisy fit]"),
            Method::Dmp => f.write_str("DMP"),
            Method::HankelDmd => f.write_str("Hankel DMD"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_are_the_table_rows() {
        // The row names of table1.json / results.json (the baseline run's strings).
        let variant = |readout, stable_fit, filter, noisy_fit_sigma| {
            Method::Admd(AdmdLabel::Variant {
                readout,
                stable_fit,
                filter,
                noisy_fit_sigma,
            })
        };
        let cases = [
            (Method::Admd(AdmdLabel::Default), "aDMD"),
            (Method::Admd(AdmdLabel::PaperHorizon), "aDMD[paper horizon]"),
            (
                variant(Readout::StateInclusive, true, FilterName::None, 0.015),
                "aDMD[state_inclusive, stable_fit, sigma 0.015]",
            ),
            (
                variant(Readout::Decoder, false, FilterName::Drop, 0.05),
                "aDMD[decoder, drop, sigma 0.05]",
            ),
            (
                Method::Pedmd {
                    degree: 3,
                    noisy_fit: false,
                },
                "pEDMD-3",
            ),
            (
                Method::Pedmd {
                    degree: 4,
                    noisy_fit: true,
                },
                "pEDMD-4[noisy fit]",
            ),
            (Method::Dmp, "DMP"),
            (Method::HankelDmd, "Hankel DMD"),
        ];
        for (method, name) in cases {
            assert_eq!(method.to_string(), name);
        }
    }

    #[test]
    fn every_admd_and_pedmd_row_meets_its_paper_method() {
        let noisy3 = Method::Pedmd {
            degree: 3,
            noisy_fit: true,
        };
        assert_eq!(noisy3.paper(), Some(PaperMethod::Pedmd3));
        assert_eq!(
            Method::Admd(AdmdLabel::PaperHorizon).paper(),
            Some(PaperMethod::Admd)
        );
        assert_eq!(Method::Dmp.paper(), None);
        let paper_variant = Method::Admd(AdmdLabel::Variant {
            readout: Readout::Decoder,
            stable_fit: false,
            filter: FilterName::Drop,
            noisy_fit_sigma: 0.05,
        });
        assert!(paper_variant.is_paper_variant());
        assert!(!Method::Admd(AdmdLabel::Default).is_paper_variant());
        assert!(!Method::Dmp.has_lin() && noisy3.has_lin());
    }
}
