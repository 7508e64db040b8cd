//! A demonstration (or a generated motion) in memory: `n x T` samples at a uniform step.

use faer::Mat;

use crate::{Error, Result};

/// Relative tolerance on the sampling step: every `t_{j+1} - t_j` must be within this fraction of
/// the mean step (the Koopman model advances by one fixed step).
pub const UNIFORM_DT_TOL: f64 = 0.01;

/// A demonstration or a generated motion: `n x T` samples with their times.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Name (the file stem; `stem#k` for demo `k` of a `.mat` file).
    pub name: String,
    /// Column names of the state (`x1..xn` unless the CSV header names them).
    pub columns: Vec<String>,
    /// Times, one per sample.
    pub t: Vec<f64>,
    /// The step between samples.
    pub dt: f64,
    /// States, `n x T` (rows = dimensions, columns = samples), user units.
    pub x: Mat<f64>,
}

impl Trajectory {
    /// State dimension `n`.
    #[must_use]
    pub fn dim(&self) -> usize {
        self.x.nrows()
    }

    /// Number of samples `T`.
    #[must_use]
    pub fn len(&self) -> usize {
        self.x.ncols()
    }

    /// True without samples.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.x.ncols() == 0
    }

    /// Every `every`-th sample, starting with the first (`dt` multiplied by `every`).
    ///
    /// # Errors
    /// [`Error::Usage`] for `every == 0`.
    pub fn subsampled(&self, every: usize) -> Result<Self> {
        if every == 0 {
            return Err(Error::usage("--subsample must be >= 1"));
        }
        if every == 1 {
            return Ok(self.clone());
        }
        let x = delay_coordinates::subsample(self.x.as_ref(), every)?;
        let t = self.t.iter().step_by(every).copied().collect();
        Ok(Self {
            name: self.name.clone(),
            columns: self.columns.clone(),
            t,
            dt: self.dt * every as f64,
            x,
        })
    }
}
