//! The least-squares fit of `K` on the clean and noisy snapshot pairs of the codes.

use autoencoder::Autoencoder;
use faer::{Mat, MatRef};
use koopman_linalg::{DmdFit, Truncation};

use crate::config::EvalConfig;
use crate::eval::{encode_blocks, noisy_fit, FitRoute, GramRoute, KFit, StateRows};
use crate::Result;

/// The unconstrained fit, the pair it was fitted on (for the stable fit) and the clean codes.
pub(super) struct PairFit {
    pub(super) fit: DmdFit,
    pub(super) y1: Mat<f64>,
    pub(super) y2: Mat<f64>,
    pub(super) codes: Mat<f64>,
    pub(super) route: FitRoute,
}

/// `K Y1 ~= Y2` over the clean and (for [`KFit::NoisyCodes`]) noise-augmented snapshot pairs,
/// by `koopman_linalg::fit_dmd_augmented` (the Gram route when `route` allows and
/// `gram` certifies it, else the truncated SVD of the stacked pairs); the
/// observables are the codes plus the `state` rows of the delay state ([`Readout::state_rows`]).
#[allow(clippy::too_many_arguments)]
#[track_caller]
pub(super) fn fit_pairs(
    model: &Autoencoder,
    traj_delay: MatRef<'_, f64>,
    kfit: KFit,
    truncation: Truncation,
    noisy: &EvalConfig,
    stream: u64,
    route: FitRoute,
    gram: GramRoute,
    state: StateRows,
) -> Result<PairFit> {
    let (nd, n) = (traj_delay.nrows(), traj_delay.ncols());
    if n < 2 {
        // The same error the plain shifted fit gives.
        return Err(koopman_linalg::Error::EmptyInput {
            what: "shifted snapshots (need >= 2 delay states)",
            rows: nd,
            cols: n,
        }
        .into());
    }
    let (copies, weight) = match kfit {
        KFit::Clean => (0, 1.0),
        KFit::NoisyCodes => {
            let f = noisy_fit(noisy)?;
            (f.copies_for(n), f.weight_for(n))
        }
    };
    assert!(
        state.first + state.count <= nd,
        "fit: state rows {}..{} asked of {nd}-dimensional delay states",
        state.first,
        state.first + state.count
    );
    let codes = encode_blocks(model, traj_delay, copies, noisy, stream, weight, state)?;
    let a = koopman_linalg::fit_dmd_augmented(
        codes.clean(),
        codes.copies(),
        codes.weight,
        truncation,
        route,
        gram,
    )?;
    Ok(PairFit {
        fit: a.fit,
        y1: a.y1,
        y2: a.y2,
        codes: codes.clean().to_owned(),
        route: a.route,
    })
}
