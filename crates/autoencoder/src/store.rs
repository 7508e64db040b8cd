//! Saving and loading weights as safetensors, with the architecture embedded in the file's metadata.
//!
//! Layout: one tensor per parameter (`enc0.weight`, `enc0.bias`, ..., `dec0.weight`, ...), F64,
//! little-endian; metadata key [`CONFIG_KEY`] holds the [`AutoencoderConfig`] as JSON and
//! [`FORMAT_KEY`] = [`FORMAT`]. The file is written atomically (`atomic_file::write`: a
//! temporary name, synced, then renamed), so a crash never leaves a half-written file under the
//! final name.
//!
//! # Validation on load (the one place)
//! Every file read goes through [`from_safetensors_bytes`] (a complete, well-formed safetensors
//! file; every tensor F64 and finite: the first NaN or infinity is named with its multi-index)
//! and, for a model, [`Autoencoder::from_st_file`] (a valid embedded config; exactly its tensors,
//! each of the shape it implies, checked *before* the model is allocated, so a header declaring
//! a huge architecture allocates nothing beyond the file). Every error names the file and, where
//! there is one, the tensor; code holding an [`Autoencoder`] may trust its weights.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};

use crate::config::{AutoencoderConfig, ValidAutoencoderConfig};
use crate::model::Autoencoder;
use crate::{Error, Result};

/// Metadata key of the embedded configuration.
pub const CONFIG_KEY: &str = "kdmp.autoencoder.config";
/// Metadata key of the format tag.
pub const FORMAT_KEY: &str = "kdmp.format";
/// Format tag written by this version.
pub const FORMAT: &str = "kdmp-autoencoder-v1";

/// A parsed safetensors file: its metadata and its (F64) tensors.
#[derive(Debug)]
pub struct StFile {
    /// The `__metadata__` map (empty if absent).
    pub metadata: HashMap<String, String>,
    /// Every tensor, by name.
    pub tensors: HashMap<String, Tensor>,
}

/// Serialises named f64 tensors and metadata into safetensors bytes (names sorted by the format).
pub fn to_safetensors_bytes(
    tensors: &[(String, Tensor)],
    metadata: HashMap<String, String>,
    path_for_errors: &Path,
) -> Result<Vec<u8>> {
    let contiguous: Vec<(String, Tensor)> = tensors
        .iter()
        .map(|(n, t)| Ok((n.clone(), t.contiguous()?)))
        .collect::<Result<_>>()?;
    safetensors::serialize(contiguous, Some(metadata)).map_err(|source| Error::Safetensors {
        path: path_for_errors.to_path_buf(),
        source,
    })
}

/// Parses safetensors bytes; every tensor must be F64 and finite.
///
/// # Errors
/// [`Error::NotSafetensors`] for a truncated or garbled file, [`Error::WrongDtype`],
/// [`Error::NonFiniteTensor`] (the first non-finite entry of the first such tensor by name).
pub fn from_safetensors_bytes(bytes: &[u8], path: &Path) -> Result<StFile> {
    let st_err = |source| Error::NotSafetensors {
        path: path.to_path_buf(),
        source,
    };
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).map_err(st_err)?;
    let metadata = meta.metadata().clone().unwrap_or_default();
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(st_err)?;
    let mut views = st.tensors();
    views.sort_by(|a, b| a.0.cmp(&b.0));
    let mut tensors = HashMap::new();
    for (name, view) in views {
        if view.dtype() != safetensors::Dtype::F64 {
            return Err(Error::WrongDtype {
                path: path.to_path_buf(),
                name,
                found: format!("{:?}", view.dtype()),
            });
        }
        let v: Vec<f64> = view
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect();
        if let Some(flat) = v.iter().position(|x| !x.is_finite()) {
            return Err(Error::NonFiniteTensor {
                path: path.to_path_buf(),
                index: unravel(flat, view.shape()),
                value: v[flat],
                name,
            });
        }
        tensors.insert(name, Tensor::from_vec(v, view.shape(), &Device::Cpu)?);
    }
    Ok(StFile { metadata, tensors })
}

/// The row-major multi-index of flat position `flat` in `shape`.
fn unravel(mut flat: usize, shape: &[usize]) -> Vec<usize> {
    let mut index = vec![0; shape.len()];
    for (i, &d) in shape.iter().enumerate().rev() {
        if d > 0 {
            index[i] = flat % d;
            flat /= d;
        }
    }
    index
}

/// The tensor names and shapes `config` implies, in [`Autoencoder::params`] order: per layer
/// `<prefix><i>.weight` (`out x in`) and `<prefix><i>.bias` (`out`), encoder (`enc`) first.
pub fn expected_tensors(config: &ValidAutoencoderConfig) -> Vec<(String, Vec<usize>)> {
    let mut out = Vec::new();
    for (prefix, layers) in [
        ("enc", config.encoder_layers()),
        ("dec", config.decoder_layers()),
    ] {
        for (i, (fan_in, fan_out)) in layers.into_iter().enumerate() {
            out.push((format!("{prefix}{i}.weight"), vec![fan_out, fan_in]));
            out.push((format!("{prefix}{i}.bias"), vec![fan_out]));
        }
    }
    out
}

/// `tensors` are exactly the ones `config` implies, each of its shape.
///
/// # Errors
/// [`Error::UnexpectedTensor`] (the first by name), [`Error::MissingTensor`],
/// [`Error::ShapeMismatch`] (in parameter order), naming `path`.
pub fn check_tensors(
    tensors: &HashMap<String, Tensor>,
    config: &ValidAutoencoderConfig,
    path: &Path,
) -> Result<()> {
    let expected = expected_tensors(config);
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    if let Some(extra) = names
        .into_iter()
        .find(|n| !expected.iter().any(|(e, _)| e == *n))
    {
        return Err(Error::UnexpectedTensor {
            path: path.to_path_buf(),
            name: extra.clone(),
        });
    }
    for (name, shape) in expected {
        let t = tensors.get(&name).ok_or_else(|| Error::MissingTensor {
            path: path.to_path_buf(),
            name: name.clone(),
        })?;
        if t.dims() != shape.as_slice() {
            return Err(Error::ShapeMismatch {
                path: path.to_path_buf(),
                name,
                expected: shape,
                found: t.dims().to_vec(),
            });
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically (`atomic_file::write`: a temporary name, synced, then
/// renamed).
///
/// # Errors
/// [`Error::Io`] naming `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    atomic_file::write(path, bytes).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e.into_source(),
    })
}

impl Autoencoder {
    /// The parameters as named tensors plus the metadata (config JSON, format tag).
    pub fn to_named_tensors(&self) -> (Vec<(String, Tensor)>, HashMap<String, String>) {
        let tensors = self
            .params()
            .iter()
            .map(|p| (p.name.clone(), p.var.as_tensor().clone()))
            .collect();
        let mut meta = HashMap::new();
        meta.insert(
            CONFIG_KEY.to_string(),
            serde_json::to_string(self.config().get()).expect("config serialises"),
        );
        meta.insert(FORMAT_KEY.to_string(), FORMAT.to_string());
        (tensors, meta)
    }

    /// Saves weights and config to `path` (safetensors, atomic).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let (tensors, meta) = self.to_named_tensors();
        write_atomic(path, &to_safetensors_bytes(&tensors, meta, path)?)
    }

    /// Loads a model saved by [`Autoencoder::save`], rebuilding it from the embedded config.
    ///
    /// # Errors
    /// I/O, a file without a readable config ([`Error::MissingConfig`]), an invalid config, or
    /// tensors that do not match it ([`Error::MissingTensor`], [`Error::ShapeMismatch`], ...).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_st_file(&from_safetensors_bytes(&bytes, path)?, path)
    }

    /// Like [`Autoencoder::load`], but the embedded config must equal `expected`
    /// ([`Error::ConfigMismatch`] otherwise).
    pub fn load_expecting(path: impl AsRef<Path>, expected: &AutoencoderConfig) -> Result<Self> {
        let path = path.as_ref();
        let model = Self::load(path)?;
        if model.config().get() != expected {
            return Err(Error::ConfigMismatch {
                path: path.to_path_buf(),
                expected: serde_json::to_string(expected).expect("config serialises"),
                found: serde_json::to_string(model.config().get()).expect("config serialises"),
            });
        }
        Ok(model)
    }

    /// Builds a model from a parsed file: config from the metadata [`CONFIG_KEY`] (checked), the
    /// tensors checked against it ([`check_tensors`]: exactly its names, each of its shape) before
    /// anything is allocated, then every parameter from `file.tensors` (which must hold exactly
    /// the parameter names; filter first if the file carries other tensors too).
    ///
    /// # Errors
    /// [`Error::MissingConfig`] (absent, unparsable or invalid config), the errors of
    /// [`check_tensors`]; each names `path`.
    pub fn from_st_file(file: &StFile, path: &Path) -> Result<Self> {
        let missing = |reason: String| Error::MissingConfig {
            path: path.to_path_buf(),
            key: CONFIG_KEY,
            reason,
        };
        let raw = file
            .metadata
            .get(CONFIG_KEY)
            .ok_or_else(|| missing("key absent".into()))?;
        let config: AutoencoderConfig =
            serde_json::from_str(raw).map_err(|e| missing(e.to_string()))?;
        let config = config.check().map_err(|e| missing(e.to_string()))?;
        check_tensors(&file.tensors, &config, path)?;
        let model = Autoencoder::new(&config, 0)?;
        model.set_params(&file.tensors, path)?;
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Autoencoder {
        let config = AutoencoderConfig {
            input_dim: 6,
            latent_dim: 3,
            hidden: vec![8],
            ..Default::default()
        };
        Autoencoder::new(&config.check().expect("valid"), 1).expect("model")
    }

    /// The bytes of `model` with entry `flat` of tensor `name` replaced by `value`.
    fn with_entry(model: &Autoencoder, name: &str, flat: usize, value: f64) -> Vec<u8> {
        let (mut tensors, meta) = model.to_named_tensors();
        for (n, t) in &mut tensors {
            if n == name {
                let mut v: Vec<f64> = t.flatten_all().unwrap().to_vec1().unwrap();
                v[flat] = value;
                *t = Tensor::from_vec(v, t.dims(), &Device::Cpu).unwrap();
            }
        }
        to_safetensors_bytes(&tensors, meta, Path::new("m.safetensors")).unwrap()
    }

    /// A NaN or an infinity in any tensor (the decoder's too, which a state-inclusive readout
    /// never reads) is refused on load, naming the file, the tensor and the multi-index.
    #[test]
    fn a_non_finite_entry_is_named_with_its_tensor_and_index() {
        let m = small();
        let path = Path::new("m.safetensors");
        // dec1.weight is 6 x 8: flat 3 * 8 + 7 is [3, 7].
        let e =
            from_safetensors_bytes(&with_entry(&m, "dec1.weight", 31, f64::NAN), path).unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.safetensors: tensor `dec1.weight` has NaN at [3, 7]"
        );
        let e = from_safetensors_bytes(&with_entry(&m, "enc0.bias", 5, f64::NEG_INFINITY), path)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.safetensors: tensor `enc0.bias` has -inf at [5]"
        );
        // The same bytes with a finite value load.
        let ok = from_safetensors_bytes(&with_entry(&m, "dec1.weight", 31, 0.5), path).unwrap();
        assert!(Autoencoder::from_st_file(&ok, path).is_ok());
    }

    /// Every truncation of a valid file is a one-line `NotSafetensors` error, never a panic.
    #[test]
    fn a_truncated_file_is_refused() {
        let bytes = with_entry(&small(), "enc0.bias", 0, 0.0);
        for cut in [0, 4, 8, 20, bytes.len() / 2, bytes.len() - 1] {
            let e = from_safetensors_bytes(&bytes[..cut], Path::new("m.safetensors")).unwrap_err();
            assert!(matches!(e, Error::NotSafetensors { .. }), "cut {cut}: {e}");
            assert!(
                e.to_string().starts_with("m.safetensors: not a readable"),
                "{e}"
            );
        }
    }

    /// An embedded config declaring a huge network (64 layers of 65536) with the tensors of a
    /// small one is refused by [`check_tensors`] before the model is allocated (about 2 TiB).
    #[test]
    fn a_huge_declared_architecture_allocates_nothing() {
        let m = small();
        let (tensors, mut meta) = m.to_named_tensors();
        let huge = AutoencoderConfig {
            hidden: vec![crate::MAX_WIDTH; 64],
            ..m.config().get().clone()
        };
        meta.insert(CONFIG_KEY.into(), serde_json::to_string(&huge).unwrap());
        let path = Path::new("m.safetensors");
        let bytes = to_safetensors_bytes(&tensors, meta, path).unwrap();
        let file = from_safetensors_bytes(&bytes, path).unwrap();
        let e = Autoencoder::from_st_file(&file, path).unwrap_err();
        assert!(
            matches!(e, Error::ShapeMismatch { ref name, .. } if name == "enc0.weight"),
            "{e}"
        );
    }

    /// An extra tensor and a missing one are named.
    #[test]
    fn extra_and_missing_tensors_are_named() {
        let m = small();
        let path = Path::new("m.safetensors");
        let (mut tensors, meta) = m.to_named_tensors();
        tensors.push((
            "enc9.weight".into(),
            Tensor::zeros(2, candle_core::DType::F64, &Device::Cpu).unwrap(),
        ));
        let file = from_safetensors_bytes(
            &to_safetensors_bytes(&tensors, meta.clone(), path).unwrap(),
            path,
        )
        .unwrap();
        let e = Autoencoder::from_st_file(&file, path).unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.safetensors: unexpected tensor `enc9.weight` (not part of this architecture)"
        );
        tensors.retain(|(n, _)| n != "enc9.weight" && n != "dec0.bias");
        let file =
            from_safetensors_bytes(&to_safetensors_bytes(&tensors, meta, path).unwrap(), path)
                .unwrap();
        let e = Autoencoder::from_st_file(&file, path).unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.safetensors: tensor `dec0.bias` is missing"
        );
    }
}
