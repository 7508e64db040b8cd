//! The model directory: the trainer's own files plus [`META_FILE`], and loading it with every
//! consistency check.

use std::path::{Path, PathBuf};

use autoencoder::{Autoencoder, AutoencoderConfig};
use delay_coordinates::Scaling;
use serde::{Deserialize, Serialize};
use training::{RunConfig, ValidRunConfig};

use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// The metadata file this tool adds to the trainer's output.
pub const META_FILE: &str = "kdmp.json";
/// The exact run configuration of the training (TOML).
pub const CONFIG_FILE: &str = "config.toml";
/// Format tag of [`ModelMeta`].
pub const MODEL_FORMAT: &str = "kdmp-model-v1";

/// One training demonstration as recorded in [`ModelMeta`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoRecord {
    /// Name (file stem, `stem#k` for a `.mat` demo).
    pub name: String,
    /// Path as given on the command line.
    pub path: String,
    /// Samples after subsampling.
    pub samples: usize,
}

/// `kdmp.json`: what the model needs besides its weights to read a new demonstration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMeta {
    /// [`MODEL_FORMAT`].
    pub format: String,
    /// State dimension `n` of the demonstrations.
    pub state_dim: usize,
    /// Delay coordinates `d` (so `model.input_dim = n (d + 1)`).
    pub delays: usize,
    /// Scale divisor: max |x| over the training demos (after subsampling); every later demo is
    /// divided by it before encoding and outputs are multiplied back.
    pub scale_factor: f64,
    /// `scale_factor.to_bits()`: the exact value (a JSON number may be read back one ulp off;
    /// this field makes the scaling, and so a resumed training, bit-exact).
    pub scale_factor_bits: u64,
    /// Subsampling step used in training (the default of `fit` and `eval`).
    pub subsample: usize,
    /// Sampling step of the first training demo after subsampling.
    pub dt: f64,
    /// Column names of the first training demo.
    pub columns: Vec<String>,
    /// The training demonstrations.
    pub demos: Vec<DemoRecord>,
}

/// A loaded, consistent model directory.
#[derive(Debug)]
pub struct Model {
    /// The directory.
    pub dir: PathBuf,
    /// `kdmp.json`.
    pub meta: ModelMeta,
    /// `config.toml`, checked.
    pub config: ValidRunConfig,
    /// The frozen autoencoder from `model.safetensors`.
    pub autoencoder: Autoencoder,
}

fn dir_err(dir: &Path, file: &str, what: impl Into<String>) -> Error {
    Error::ModelDir {
        dir: dir.to_path_buf(),
        file: file.to_string(),
        what: what.into(),
    }
}

impl ModelMeta {
    /// The scaling applied to every demonstration.
    ///
    /// # Errors
    /// A non-positive factor (a corrupted file).
    pub fn scaling(&self) -> Result<Scaling> {
        Ok(Scaling::new(self.scale_factor)?)
    }

    /// Reads and checks `dir/kdmp.json`.
    ///
    /// # Errors
    /// [`Error::ModelDir`] for a missing or unparsable file, another format version, or a field
    /// out of range.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(META_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            dir_err(
                dir,
                META_FILE,
                format!("cannot read it ({e}); is this a directory written by `kdmp train`?"),
            )
        })?;
        Self::from_json(&text, dir)
    }

    /// Parses and checks the text of `kdmp.json` (no I/O); `dir` names the model directory in
    /// errors.
    ///
    /// # Errors
    /// [`Error::ModelDir`] for invalid JSON, another format version, or a field out of range.
    pub fn from_json(text: &str, dir: &Path) -> Result<Self> {
        let raw: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| dir_err(dir, META_FILE, format!("invalid JSON: {e}")))?;
        let format = raw.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if format != MODEL_FORMAT {
            return Err(dir_err(
                dir,
                META_FILE,
                format!("field `format` is `{format}`, this kdmp reads `{MODEL_FORMAT}`"),
            ));
        }
        let mut meta: ModelMeta = serde_json::from_value(raw)
            .map_err(|e| dir_err(dir, META_FILE, format!("invalid field: {e}")))?;
        let exact = f64::from_bits(meta.scale_factor_bits);
        if !rel_close(meta.scale_factor, exact) {
            return Err(dir_err(
                dir,
                META_FILE,
                format!(
                    "fields `scale_factor` = {} and `scale_factor_bits` (= {exact}) disagree",
                    meta.scale_factor
                ),
            ));
        }
        meta.scale_factor = exact;
        if meta.state_dim == 0 {
            return Err(dir_err(dir, META_FILE, "field `state_dim` is 0"));
        }
        if meta.subsample == 0 {
            return Err(dir_err(dir, META_FILE, "field `subsample` is 0"));
        }
        if !(meta.scale_factor.is_finite() && meta.scale_factor > 0.0) {
            return Err(dir_err(
                dir,
                META_FILE,
                format!(
                    "field `scale_factor` = {} must be finite and > 0",
                    meta.scale_factor
                ),
            ));
        }
        Ok(meta)
    }
}

/// `|a - b| <= 1e-12 |b|` (false for NaN): a JSON number read back may be one ulp off.
pub(crate) fn rel_close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs()
}

/// `config.toml`'s architecture equals the one the weights were built with (embedded in
/// `model.safetensors`); otherwise [`Error::ModelDir`] naming the first differing field.
fn check_architecture(
    dir: &Path,
    toml: &AutoencoderConfig,
    weights: &AutoencoderConfig,
) -> Result<()> {
    let differ = |field: &str, a: String, b: String| {
        Err(dir_err(
            dir,
            CONFIG_FILE,
            format!(
                "`model.{field}` = {a}, but {} was trained with {b}: the files come from \
                 different runs",
                training::MODEL_FILE
            ),
        ))
    };
    if toml.input_dim != weights.input_dim {
        return differ(
            "input_dim",
            toml.input_dim.to_string(),
            weights.input_dim.to_string(),
        );
    }
    if toml.latent_dim != weights.latent_dim {
        return differ(
            "latent_dim",
            toml.latent_dim.to_string(),
            weights.latent_dim.to_string(),
        );
    }
    if toml.hidden != weights.hidden {
        return differ(
            "hidden",
            format!("{:?}", toml.hidden),
            format!("{:?}", weights.hidden),
        );
    }
    if toml.activation != weights.activation {
        return differ(
            "activation",
            format!("{:?}", toml.activation),
            format!("{:?}", weights.activation),
        );
    }
    Ok(())
}

/// Reads `dir/config.toml` and checks it.
pub(crate) fn read_config(dir: &Path) -> Result<ValidRunConfig> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| dir_err(dir, CONFIG_FILE, format!("cannot read it ({e})")))?;
    RunConfig::from_toml(&text)
        .and_then(|c| c.check())
        .map_err(|e| dir_err(dir, CONFIG_FILE, config_error_line(&text, &e)))
}

/// A run-configuration error of `text` as one line: a TOML parse error (several lines, with an
/// excerpt of the file) becomes `cannot parse run config: line L, column C: <message>`.
pub(crate) fn config_error_line(text: &str, e: &training::Error) -> String {
    match e {
        training::Error::ConfigParse(te) => {
            let at = te.span().map_or(0, |s| s.start);
            let before = text.get(..at).unwrap_or("");
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            let message = te
                .message()
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ");
            format!("cannot parse run config: line {line}, column {column}: {message}")
        }
        other => other.to_string(),
    }
}

impl Model {
    /// Loads `dir`: `kdmp.json`, `config.toml`, `model.safetensors`, and checks that they agree
    /// (`model.input_dim = state_dim (delays + 1)`, the weights' embedded architecture equals
    /// `config.toml`'s). The weights are validated by `autoencoder::store` (a complete file;
    /// exactly the architecture's tensors, each F64, of its shape and finite), the one check of
    /// them: code holding a [`Model`] may trust its weights.
    ///
    /// # Errors
    /// [`Error::ModelDir`] naming the file and field; [`Error::Weights`] naming the weights file
    /// and the tensor.
    pub fn load(dir: &Path) -> Result<Self> {
        let meta = ModelMeta::read(dir)?;
        let config = read_config(dir)?;
        let nd = meta.state_dim.saturating_mul(meta.delays.saturating_add(1));
        if config.model.input_dim != nd {
            return Err(dir_err(
                dir,
                CONFIG_FILE,
                format!(
                    "`model.input_dim` = {} but kdmp.json's state_dim {} and delays {} give \
                     n (d + 1) = {nd}: the files come from different runs",
                    config.model.input_dim, meta.state_dim, meta.delays
                ),
            ));
        }
        let weights = dir.join(training::MODEL_FILE);
        if !weights.exists() {
            return Err(dir_err(
                dir,
                training::MODEL_FILE,
                format!(
                    "missing: training has not finished; `kdmp train ... --resume` continues from \
                     {}",
                    training::CHECKPOINT_FILE
                ),
            ));
        }
        let autoencoder = Autoencoder::load(&weights).map_err(Error::Weights)?;
        check_architecture(dir, &config.model, autoencoder.config().get())?;
        Ok(Self {
            dir: dir.to_path_buf(),
            meta,
            config,
            autoencoder,
        })
    }

    /// Checks a demonstration against the model: dimension and length (`>= d + 2` samples).
    ///
    /// # Errors
    /// [`Error::DimMismatch`], [`Error::TooShort`].
    pub fn check_demo(&self, file: &Path, demo: &Trajectory, subsample: usize) -> Result<()> {
        if demo.dim() != self.meta.state_dim {
            return Err(Error::DimMismatch {
                file: file.to_path_buf(),
                found: demo.dim(),
                expected: self.meta.state_dim,
                expected_from: format!("the model {}", self.dir.display()),
            });
        }
        check_length(file, demo, self.meta.delays, subsample)
    }
}

/// Most values the delay embedding of the demonstrations may hold, `n (d + 1) (T - d)` summed
/// over the demos of a run (2^27 values, 1 GiB of f64): the windows every fit, evaluation and
/// training epoch works on, several times over. A LASA letter at 20 delays holds 4.1e4, a
/// 1 kHz, 7-D demo of 1000 s at 10 delays 7.7e7. Larger requests (a long demo with thousands
/// of delays) are refused before anything is allocated; subsample the demo or use fewer delays.
pub const MAX_EMBEDDED_VALUES: usize = 1 << 27;

/// The values of the delay embedding of `demo` with `delays` delays, `n (d + 1) (T - d)`
/// (saturating; 0 for a demo of at most `d` samples).
#[must_use]
pub fn embedded_values(demo: &Trajectory, delays: usize) -> usize {
    demo.dim()
        .saturating_mul(delays.saturating_add(1))
        .saturating_mul(demo.len().saturating_sub(delays))
}

/// The error of an embedding above [`MAX_EMBEDDED_VALUES`] (`what` names the demos).
pub(crate) fn too_large(file: &Path, what: &str, values: usize, delays: usize) -> Error {
    Error::input(
        file,
        format!(
            "with {delays} delays {what} {values} values, above the limit of 2^27 \
             (kdmp_model::MAX_EMBEDDED_VALUES): subsample the demo or use fewer delays"
        ),
    )
}

/// `demo` has at least `delays + 2` samples (two delay states, one snapshot pair), and its delay
/// embedding at most [`MAX_EMBEDDED_VALUES`] values.
///
/// # Errors
/// [`Error::TooShort`]; [`Error::Input`] for an embedding above the limit.
pub fn check_length(file: &Path, demo: &Trajectory, delays: usize, subsample: usize) -> Result<()> {
    let need = delays.saturating_add(2);
    if demo.len() < need {
        return Err(Error::TooShort {
            file: file.to_path_buf(),
            samples: demo.len(),
            subsample,
            delays,
            need,
        });
    }
    let values = embedded_values(demo, delays);
    if values > MAX_EMBEDDED_VALUES {
        return Err(too_large(file, "the delay embedding holds", values, delays));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A demo whose delay embedding passes the limit is refused naming the file and the limit;
    /// one just below it passes.
    #[test]
    fn an_embedding_above_the_limit_is_refused() {
        let demo = |n: usize, t: usize| Trajectory {
            name: "d".into(),
            dt: 0.01,
            columns: (0..n).map(|i| format!("x{i}")).collect(),
            t: (0..t).map(|j| j as f64 * 0.01).collect(),
            x: faer::Mat::zeros(n, t),
        };
        let f = Path::new("long.csv");
        // n = 1, d = 127: 128 (T - 127) values; T - 127 = 2^20 is exactly the limit.
        let at_limit = demo(1, (1 << 20) + 127);
        assert_eq!(embedded_values(&at_limit, 127), MAX_EMBEDDED_VALUES);
        assert!(check_length(f, &at_limit, 127, 1).is_ok());
        let above = demo(1, (1 << 20) + 128);
        let e = check_length(f, &above, 127, 1).unwrap_err();
        let s = e.to_string();
        assert!(
            s.starts_with("long.csv: ") && s.contains("MAX_EMBEDDED_VALUES"),
            "{s}"
        );
        assert!(e.is_caller_error());
        assert_eq!(embedded_values(&demo(2, 10), usize::MAX), 0);
    }

    /// A TOML parse error (several lines with an excerpt of the file) is one line naming the
    /// line and column of the key.
    #[test]
    fn a_config_parse_error_is_one_line_with_its_position() {
        let text = format!("{}\ngamma = 1\n", RunConfig::default().to_toml());
        let e = RunConfig::from_toml(&text).unwrap_err();
        assert!(
            e.to_string().contains('\n'),
            "the parser's own message: {e}"
        );
        let line = config_error_line(&text, &e);
        let at = text.lines().count();
        assert!(!line.contains('\n'), "{line}");
        assert!(
            line.starts_with(&format!(
                "cannot parse run config: line {at}, column 1: unknown field `gamma`"
            )),
            "{line}"
        );
    }

    /// `config.toml` against the weights' architecture: the first differing field, both values.
    #[test]
    fn an_architecture_mismatch_names_the_field() {
        let weights = AutoencoderConfig::default();
        let dir = Path::new("m");
        assert!(check_architecture(dir, &weights, &weights).is_ok());
        let toml = AutoencoderConfig {
            hidden: vec![20, 21],
            ..weights.clone()
        };
        let e = check_architecture(dir, &toml, &weights).unwrap_err();
        assert_eq!(
            e.to_string(),
            "model directory m: config.toml: `model.hidden` = [20, 21], but model.safetensors \
             was trained with [20, 20]: the files come from different runs"
        );
        assert!(e.is_caller_error());
    }
}
