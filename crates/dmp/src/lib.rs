//! Discrete dynamic movement primitives (Ijspeert et al. 2013): the DMP baseline.
#![deny(missing_docs)]

mod dmp;
pub mod error;
pub mod params;

pub use crate::dmp::{Dmp, MIN_SAMPLES};
pub use crate::error::{Error, Result};
pub use crate::params::{DmpParams, FitMethod, ForcingScaling, ValidDmpParams};
