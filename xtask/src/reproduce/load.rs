//! Validating a whole configuration before any work, and loading the protocol's letters.

use anyhow::{bail, Context};
use protocol::{Letter, Protocol};

use crate::config::ReproduceConfig;

/// Validates a whole configuration (protocol, training, evaluation, and their consistency) before
/// any work.
pub(crate) fn checked(
    config: &ReproduceConfig,
) -> anyhow::Result<(Protocol, training::ValidRunConfig)> {
    let protocol = config
        .protocol
        .params()?
        .check()
        .context("invalid [protocol] configuration")?;
    let n_d = 2 * (protocol.params().delays + 1);
    if config.training.model.input_dim != n_d {
        bail!(
            "invalid configuration: training.model.input_dim = {} but the protocol's {} delays on \
             2-D letters give delay states of n(d+1) = {n_d}",
            config.training.model.input_dim,
            protocol.params().delays
        );
    }
    if config.training.truncation != config.protocol.truncation {
        bail!(
            "invalid configuration: training.truncation ({:?}) differs from protocol.truncation \
             ({:?}); the loss and the evaluation must fit K the same way",
            config.training.truncation,
            config.protocol.truncation
        );
    }
    let training_config = config
        .training
        .check()
        .context("invalid [training] configuration")?;
    config
        .evaluation
        .check()
        .context("invalid [evaluation] configuration")?;
    config
        .augmentation
        .check()
        .context("invalid [augmentation] configuration")?;
    Ok((protocol, training_config))
}

/// Opens (fetching if needed) the LASA data and prepares the protocol's letters.
pub(crate) fn load_letters(protocol: &Protocol) -> anyhow::Result<(lasa::Lasa, Vec<Letter>)> {
    let lasa = lasa::Lasa::open_default().context("the LASA dataset is not available")?;
    let shapes = protocol
        .params()
        .shapes
        .iter()
        .map(|name| lasa.shape(name))
        .collect::<Result<Vec<_>, _>>()
        .context("cannot read the LASA files")?;
    let letters = protocol.prepare(&shapes)?;
    Ok((lasa, letters))
}
