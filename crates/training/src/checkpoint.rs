//! Checkpoints: one safetensors file with the weights, Adam's moments and the run state.
//!
//! Tensors: every model parameter under its own name (`enc0.weight`, ...), and `adam.m.<name>`,
//! `adam.v.<name>` for the moments. Metadata: the autoencoder config (the key
//! `autoencoder::store::CONFIG_KEY`), `kdmp.run_config` (the [`RunConfig`] as JSON),
//! `kdmp.epoch` (epochs completed), `kdmp.adam_step`, `kdmp.last_terms` (JSON, may be absent),
//! `kdmp.format` = [`FORMAT`] and `kdmp.noise_rng`, a description of the noise generator.
//!
//! There is no random-generator state to store: the noise of epoch e is drawn from
//! `ChaCha8(seed)` on stream `1 + e`, a function of `(seed, e)` only, so resuming at epoch e
//! redraws exactly what the uninterrupted run would have drawn. Files are written atomically
//! (`autoencoder::store::write_atomic`: a temporary name, synced, then renamed over `path`), so
//! a crash or `kill -9` leaves the previous checkpoint intact (or none), never a torn one.

use std::collections::HashMap;
use std::path::Path;

use autoencoder::{store, Autoencoder};
use candle_core::Tensor;

use crate::adam::Adam;
use crate::config::RunConfig;
use crate::loss::LossTerms;
use crate::{Error, Result};

/// Format tag of this version.
pub const FORMAT: &str = "kdmp-checkpoint-v1";

/// What [`write()`] stores (borrowed).
#[derive(Debug)]
pub struct CheckpointRef<'a> {
    /// The run configuration.
    pub config: &'a RunConfig,
    /// The model.
    pub model: &'a Autoencoder,
    /// The optimiser state.
    pub adam: &'a Adam,
    /// Epochs completed.
    pub epoch: usize,
    /// Last epoch's loss terms.
    pub last: Option<LossTerms<f64>>,
}

/// A checkpoint read back.
#[derive(Debug)]
pub struct Checkpoint {
    /// The run configuration it was written with.
    pub config: RunConfig,
    /// The model (weights restored).
    pub model: Autoencoder,
    /// The optimiser state.
    pub adam: Adam,
    /// Epochs completed.
    pub epoch: usize,
    /// Last epoch's loss terms.
    pub last: Option<LossTerms<f64>>,
}

/// Writes a checkpoint atomically.
///
/// # Errors
/// Serialisation or I/O errors.
pub fn write(path: &Path, ck: &CheckpointRef<'_>) -> Result<()> {
    let (mut tensors, mut meta) = ck.model.to_named_tensors();
    let dev = ck.model.device();
    for (i, p) in ck.model.params().iter().enumerate() {
        let shape = p.var.shape();
        tensors.push((
            format!("adam.m.{}", p.name),
            Tensor::from_vec(ck.adam.m[i].clone(), shape, dev)?,
        ));
        tensors.push((
            format!("adam.v.{}", p.name),
            Tensor::from_vec(ck.adam.v[i].clone(), shape, dev)?,
        ));
    }
    meta.insert("kdmp.format".into(), FORMAT.into());
    meta.insert("kdmp.run_config".into(), json(ck.config));
    meta.insert("kdmp.epoch".into(), ck.epoch.to_string());
    meta.insert("kdmp.adam_step".into(), ck.adam.step.to_string());
    if let Some(last) = &ck.last {
        meta.insert("kdmp.last_terms".into(), json(last));
    }
    meta.insert(
        "kdmp.noise_rng".into(),
        "ChaCha8Rng::seed_from_u64(seed), stream 1 + epoch, trajectory i from word i * 2^40 (stateless)".into(),
    );
    let bytes = store::to_safetensors_bytes(&tensors, meta, path)?;
    store::write_atomic(path, &bytes)?;
    Ok(())
}

fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("metadata serialises")
}

fn bad(path: &Path, what: impl Into<String>) -> Error {
    Error::BadCheckpoint {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

/// Reads a checkpoint written by [`write()`]. Its tensors are validated like a model's
/// (`autoencoder::store`: a complete file, every tensor F64 and finite, the weights exactly the
/// architecture's), and the Adam moments are exactly one `m` and one `v` per parameter, each of
/// its shape.
///
/// # Errors
/// I/O, format, missing or malformed fields, tensors not matching the stored architecture
/// (each naming the file, and the tensor where there is one).
pub fn read(path: &Path) -> Result<Checkpoint> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let file = store::from_safetensors_bytes(&bytes, path)?;
    let meta = &file.metadata;
    let get = |k: &str| {
        meta.get(k)
            .ok_or_else(|| bad(path, format!("metadata `{k}` absent")))
    };
    if get("kdmp.format")? != FORMAT {
        return Err(bad(
            path,
            format!("format `{}`, expected `{FORMAT}`", get("kdmp.format")?),
        ));
    }
    let config: RunConfig = serde_json::from_str(get("kdmp.run_config")?)
        .map_err(|e| bad(path, format!("kdmp.run_config: {e}")))?;
    let epoch: usize = get("kdmp.epoch")?
        .parse()
        .map_err(|e| bad(path, format!("kdmp.epoch: {e}")))?;
    let step: u64 = get("kdmp.adam_step")?
        .parse()
        .map_err(|e| bad(path, format!("kdmp.adam_step: {e}")))?;
    let last: Option<LossTerms<f64>> = match meta.get("kdmp.last_terms") {
        Some(s) => {
            Some(serde_json::from_str(s).map_err(|e| bad(path, format!("last_terms: {e}")))?)
        }
        None => None,
    };
    let (params, rest): (HashMap<String, Tensor>, HashMap<String, Tensor>) = file
        .tensors
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .partition(|(k, _)| !k.starts_with("adam."));
    let model = Autoencoder::from_st_file(
        &store::StFile {
            metadata: file.metadata.clone(),
            tensors: params,
        },
        path,
    )?;
    if model.config().get() != &config.model {
        return Err(bad(
            path,
            "the weights' config differs from the run config's model",
        ));
    }
    let adam = read_moments(path, &config, &model, step, &rest)?;
    Ok(Checkpoint {
        config,
        model,
        adam,
        epoch,
        last,
    })
}

/// The Adam state of a checkpoint: exactly one `adam.m.<name>` and one `adam.v.<name>` per
/// parameter of `model` (`rest` holds the file's tensors other than the weights), each of the
/// parameter's shape.
fn read_moments(
    path: &Path,
    config: &RunConfig,
    model: &Autoencoder,
    step: u64,
    rest: &HashMap<String, Tensor>,
) -> Result<Adam> {
    let moment_names: Vec<String> = model
        .params()
        .iter()
        .flat_map(|p| [format!("adam.m.{}", p.name), format!("adam.v.{}", p.name)])
        .collect();
    let mut unknown: Vec<&String> = rest.keys().filter(|k| !moment_names.contains(k)).collect();
    unknown.sort();
    if let Some(name) = unknown.first() {
        return Err(bad(
            path,
            format!("unexpected tensor `{name}` (not a moment of this architecture)"),
        ));
    }
    let mut adam = Adam::new(config.optimizer, model.params());
    adam.step = step;
    for (i, p) in model.params().iter().enumerate() {
        for (kind, slot) in [("m", &mut adam.m[i]), ("v", &mut adam.v[i])] {
            let name = format!("adam.{kind}.{}", p.name);
            let t = rest
                .get(&name)
                .ok_or_else(|| bad(path, format!("tensor `{name}` absent")))?;
            if t.dims() != p.var.dims() {
                return Err(bad(
                    path,
                    format!("tensor `{name}` has shape {:?}", t.dims()),
                ));
            }
            *slot = t.flatten_all()?.to_vec1()?;
        }
    }
    Ok(adam)
}

/// Checks that a run saved with `saved` can be continued under `now`: everything that shapes the
/// trajectory of the weights (model, loss, optimiser, noise, seed, truncation) must be equal;
/// `epochs`, `checkpoint_every`, `threads` and `eval` may differ.
///
/// # Errors
/// [`Error::ResumeMismatch`] naming the first differing section, with both values.
pub fn check_compatible(saved: &RunConfig, now: &RunConfig, path: &Path) -> Result<()> {
    let mismatch = |what: &str, a: String, b: String| Error::ResumeMismatch {
        path: path.to_path_buf(),
        what: format!("{what}: checkpoint has {a}, this run {b}"),
    };
    macro_rules! same {
        ($field:ident) => {
            if saved.$field != now.$field {
                return Err(mismatch(
                    stringify!($field),
                    format!("{:?}", saved.$field),
                    format!("{:?}", now.$field),
                ));
            }
        };
    }
    same!(model);
    same!(loss);
    same!(optimizer);
    same!(noise);
    same!(seed);
    same!(truncation);
    Ok(())
}
