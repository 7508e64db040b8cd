//! The keyword options of `kdmp.eval`: the flags of `kdmp eval`
//! (`kdmp_model::FitOptions`), with the same names (`_` for `-`) and defaults.

use kdmp_model::{FilterName, FitOptions, KFit, Readout};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::{type_err, value};

/// The K-fit options of `kdmp.eval` (`kdmp eval`'s flags: the paper's plain per-demo fit).
pub(crate) const FIT_KEYS: [&str; 8] = [
    "subsample",
    "readout",
    "kfit",
    "stable_fit",
    "filter",
    "filter_tol",
    "noisy_fit_sigma",
    "noisy_fit_column_budget",
];

/// A parsed set of `kdmp eval` options plus the demo-reading ones (`names`, `dt`).
#[derive(Debug, Clone)]
pub(crate) struct FitRequest {
    /// `names=`: one name per demo (`eval`).
    pub(crate) names: Option<Vec<String>>,
    /// `dt=`: sampling step of plain arrays.
    pub(crate) dt: Option<f64>,
    /// `subsample=` (default: the model's training subsampling).
    pub(crate) subsample: Option<usize>,
    /// The K fit.
    pub(crate) options: FitOptions,
}

/// The value named `v` among `names` (case-insensitive, `_` read as `-`).
fn parse_enum<T: Copy>(key: &str, v: &Bound<'_, PyAny>, names: &[(&str, T)]) -> PyResult<T> {
    let s: String = v
        .extract()
        .map_err(|_| type_err(format!("{key}: expected a string")))?;
    let wanted = s.replace('_', "-");
    names
        .iter()
        .find(|(name, _)| name.eq_ignore_ascii_case(&wanted))
        .map(|&(_, value)| value)
        .ok_or_else(|| {
            let names: Vec<String> = names.iter().map(|(n, _)| format!("'{n}'")).collect();
            value(format!(
                "{key} = '{s}': expected one of {}",
                names.join(", ")
            ))
        })
}

/// The option's name in the one vocabulary: `noisy_sigma` and `noisy_columns` (the names before
/// it) are accepted for `noisy_fit_sigma` and `noisy_fit_column_budget`.
fn legacy_fit_key(key: String) -> String {
    match key.as_str() {
        "noisy_sigma" => "noisy_fit_sigma".into(),
        "noisy_columns" => "noisy_fit_column_budget".into(),
        _ => key,
    }
}

fn extract<'py, T: FromPyObjectOwned<'py>>(
    key: &str,
    v: &Bound<'py, PyAny>,
    what: &str,
) -> PyResult<T> {
    v.extract()
        .map_err(|_| type_err(format!("{key}: expected {what}")))
}

impl FitRequest {
    /// Parses `**kwargs`: [`FIT_KEYS`] plus `extra` (some of `names`, `dt`); `None`
    /// values mean the default. Unknown keys are a `TypeError` listing the known ones.
    pub(crate) fn from_kwargs(
        kwargs: Option<&Bound<'_, PyDict>>,
        extra: &[&str],
    ) -> PyResult<Self> {
        let mut r = Self {
            names: None,
            dt: None,
            subsample: None,
            options: FitOptions::default(),
        };
        let Some(kwargs) = kwargs else {
            return Ok(r);
        };
        for (k, v) in kwargs.iter() {
            let key = legacy_fit_key(k.extract()?);
            if !(FIT_KEYS.contains(&key.as_str()) || extra.contains(&key.as_str())) {
                let mut known: Vec<&str> = extra.to_vec();
                known.extend(FIT_KEYS);
                return Err(type_err(format!(
                    "unexpected option `{key}`; the options are {}",
                    known.join(", ")
                )));
            }
            if v.is_none() {
                continue;
            }
            let o = &mut r.options;
            match key.as_str() {
                "names" => r.names = Some(extract(&key, &v, "a list of strings")?),
                "dt" => r.dt = Some(crate::arrays::check_dt(extract(&key, &v, "a number")?)?),
                "subsample" => {
                    let s: usize = extract(&key, &v, "an integer >= 1")?;
                    if s == 0 {
                        return Err(value("subsample = 0: must be >= 1"));
                    }
                    r.subsample = Some(s);
                }
                "readout" => o.readout = parse_enum(&key, &v, &Readout::NAMES)?,
                "kfit" => o.kfit = parse_enum(&key, &v, &KFit::NAMES)?,
                "stable_fit" => o.stable_fit = extract(&key, &v, "True or False")?,
                "filter" => o.filter = parse_enum(&key, &v, &FilterName::NAMES)?,
                "filter_tol" => o.filter_tol = Some(extract(&key, &v, "a number")?),
                "noisy_fit_sigma" => o.noisy_fit_sigma = Some(extract(&key, &v, "a number")?),
                "noisy_fit_column_budget" => {
                    let c: usize = extract(&key, &v, "an integer >= 0")?;
                    o.noisy_fit_column_budget = (c > 0).then_some(c);
                }
                _ => return Err(type_err(format!("option `{key}` is not accepted here"))),
            }
        }
        Ok(r)
    }
}
