//! Seeded noisy initial conditions for the paper's noisy reconstructions.
//!
//! Each component of the initial condition is perturbed independently by `sigma * z` with `z` a
//! standard normal truncated to `|z| <= truncation_sigmas` by rejection (redraw until accepted).
//! The generator is `rand_chacha::ChaCha8Rng::seed_from_u64(seed)` switched to stream `stream`
//! (one stream per trajectory, see [`stream_for_name`]), so draws are reproducible and do not
//! depend on which other trajectories are evaluated or in which order. Draw order: initial
//! condition by initial condition, component by component.
//!
//! For aDMD the initial condition is the first delay vector `x^(d)_1` (every component perturbed);
//! for pEDMD it is `x_1`.

use faer::{Mat, MatRef};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::error::{Error, Result};

/// Unchecked parameters of the noisy-initial-condition sampler.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoisyIcParams {
    /// Number of perturbed initial conditions (paper: 100).
    pub count: usize,
    /// Standard deviation of the perturbation per component (paper: 0.05, in scaled units).
    pub sigma: f64,
    /// Truncation of the normal, in multiples of `sigma` (paper: "truncated", bound not stated;
    /// default 2). `f64::INFINITY` means no truncation.
    pub truncation_sigmas: f64,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
}

impl Default for NoisyIcParams {
    /// 100 initial conditions, sigma 0.05, truncated at 2 sigma, seed 0.
    fn default() -> Self {
        Self {
            count: 100,
            sigma: 0.05,
            truncation_sigmas: 2.0,
            seed: 0,
        }
    }
}

impl NoisyIcParams {
    /// Validates the parameters.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for `count == 0`, a negative or non-finite `sigma`, or a
    /// non-positive (or NaN) truncation.
    pub fn check(self) -> Result<NoisyIcSampler> {
        if self.count == 0 {
            return Err(Error::InvalidParameter {
                name: "count",
                value: "0".into(),
                why: "need at least one initial condition",
            });
        }
        if !(self.sigma.is_finite() && self.sigma >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "sigma",
                value: self.sigma.to_string(),
                why: "must be finite and >= 0",
            });
        }
        // Below ~0.01 sigma rejection would take ~100 draws per component; refuse it.
        if self.truncation_sigmas.is_nan() || self.truncation_sigmas < 0.01 {
            return Err(Error::InvalidParameter {
                name: "truncation_sigmas",
                value: self.truncation_sigmas.to_string(),
                why: "must be >= 0.01 (rejection sampling), or infinity for no truncation",
            });
        }
        Ok(NoisyIcSampler { params: self })
    }
}

/// Checked sampler of noisy initial conditions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoisyIcSampler {
    params: NoisyIcParams,
}

impl NoisyIcSampler {
    /// The validated parameters.
    #[must_use]
    pub fn params(&self) -> NoisyIcParams {
        self.params
    }

    /// `count` perturbed copies of `x0` as an `n x count` matrix (column `i` = initial condition `i`),
    /// drawn from stream `stream` of the seeded generator.
    ///
    /// # Errors
    /// [`Error::Empty`] for an empty `x0`, [`Error::NonFinite`] for a non-finite one.
    pub fn sample(&self, x0: &[f64], stream: u64) -> Result<Mat<f64>> {
        if x0.is_empty() {
            return Err(Error::Empty {
                what: "initial condition",
            });
        }
        if x0.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "initial condition",
            });
        }
        let p = self.params;
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
        rng.set_stream(stream);
        let mut out = Mat::<f64>::zeros(x0.len(), p.count);
        for i in 0..p.count {
            for (j, &x) in x0.iter().enumerate() {
                let z = loop {
                    let z: f64 = rng.sample(StandardNormal);
                    if z.abs() <= p.truncation_sigmas {
                        break z;
                    }
                };
                out[(j, i)] = x + p.sigma * z;
            }
        }
        Ok(out)
    }

    /// As [`sample`](Self::sample) for the initial condition stored as column `col` of `x`.
    ///
    /// # Errors
    /// As [`sample`](Self::sample); [`Error::Empty`] if `col` is out of range.
    pub fn sample_column(&self, x: MatRef<'_, f64>, col: usize, stream: u64) -> Result<Mat<f64>> {
        if col >= x.ncols() {
            return Err(Error::Empty {
                what: "initial-condition column",
            });
        }
        let x0: Vec<f64> = (0..x.nrows()).map(|i| x[(i, col)]).collect();
        self.sample(&x0, stream)
    }
}

/// A stable per-trajectory stream id: 64-bit FNV-1a of the name's UTF-8 bytes.
#[must_use]
pub fn stream_for_name(name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproducible_and_truncated() {
        let s = NoisyIcParams {
            seed: 7,
            ..NoisyIcParams::default()
        }
        .check()
        .unwrap();
        let x0 = [0.3, -0.4];
        let a = s.sample(&x0, stream_for_name("Angle")).unwrap();
        let b = s.sample(&x0, stream_for_name("Angle")).unwrap();
        let c = s.sample(&x0, stream_for_name("GShape")).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!((a.nrows(), a.ncols()), (2, 100));
        let mut mean = [0.0; 2];
        for i in 0..100 {
            for j in 0..2 {
                let d = a[(j, i)] - x0[j];
                assert!(d.abs() <= 2.0 * 0.05 + 1e-15);
                mean[j] += d / 100.0;
            }
        }
        // Standard error of the mean of a 2-sigma truncated normal: 0.05*0.88/sqrt(100) = 0.0044;
        // 4 standard errors.
        assert!(mean.iter().all(|m| m.abs() < 0.018), "{mean:?}");
    }

    #[test]
    fn rejects_bad_parameters() {
        for p in [
            NoisyIcParams {
                count: 0,
                ..NoisyIcParams::default()
            },
            NoisyIcParams {
                sigma: -1.0,
                ..NoisyIcParams::default()
            },
            NoisyIcParams {
                sigma: f64::NAN,
                ..NoisyIcParams::default()
            },
            NoisyIcParams {
                truncation_sigmas: 0.0,
                ..NoisyIcParams::default()
            },
        ] {
            assert!(p.check().is_err(), "{p:?}");
        }
        let s = NoisyIcParams::default().check().unwrap();
        assert!(s.sample(&[], 0).is_err());
        assert!(s.sample(&[f64::NAN], 0).is_err());
    }

    #[test]
    fn fnv_reference() {
        // FNV-1a 64 test vectors (Fowler/Noll/Vo reference: "" and "a").
        assert_eq!(stream_for_name(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(stream_for_name("a"), 0xaf63_dc4c_8601_ec8c);
    }
}
