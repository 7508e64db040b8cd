//! The pinned evaluation protocol: parameters, defaults, and letter preparation.

use delay_coordinates::Scaling;
use faer::Mat;
use koopman_linalg::Truncation;
use metrics::{NoisyIcParams, NoisyIcSampler};

use crate::error::{Error, Result};

/// Default pseudo-inverse truncation: keep `sigma_j > 1e-10 * sigma_max` (see `docs/protocol.md`).
pub const DEFAULT_TRUNCATION: Truncation = Truncation::RelTol(Truncation::DEFAULT_REL_TOL);

/// Largest conditioning `cond_r = s_1 / s_r` of the fit (kept singular values of `Y1`) for which
/// [`evaluate_pedmd`](crate::evaluate_pedmd) evaluates the noisy errors by the centred route (see its doc); above it the
/// explicit route (every noisy initial condition rolled out) is kept. For such
/// ill-conditioned fits the noisy errors depend on rounding far above `1e-9` whatever the route:
/// for the straight `Line` (`cond_r` 1e8 at degree 3, 5e8 at degree 4) the two routes differ by
/// 1.0e-6 and 1.3e-5 relative; against a double-double reference rollout the explicit route is
/// off by 1.3e-6 and 1.5e-5 (the centred one by 3.3e-7 and 3.3e-6), while with noise 1e-7 the
/// centred one is the worse (2.2e-4 against 3.6e-6 at degree 4). Keeping the reference route
/// there (as `poly_edmd::QR_FIT_MAX_COND` does for the fit) keeps the published values
/// independent of the optimisation. Every other LASA fit has `cond_r <= 4.9e5`, where the two
/// routes agree to `<= 1.7e-11` relative (`<= 2.5e-9` with noise 1e-7).
///
/// The default of `ProtocolParams::centred_max_cond`.
pub const CENTRED_MAX_COND: f64 = 1e6;

/// Largest per-step total squared error (summed over the noisy reconstructions, all `k`
/// monomials) up to which the centred route of `evaluate_pedmd` certifies that no
/// reconstruction diverged; `f64`
/// overflows at ~1.8e308, so the margin of ~1e58 covers any rounding difference between the
/// centred and the explicit evaluation.
///
/// The default, and the largest allowed value, of `ProtocolParams::certified_max_step_sum`.
pub const CERTIFIED_MAX_STEP_SUM: f64 = 1e250;

/// Default seed of the noisy initial conditions (an arbitrary fixed value).
pub const DEFAULT_SEED: u64 = 20_260_101;

/// Unchecked protocol parameters. `Default` gives the documented protocol (`docs/protocol.md`);
/// build others with `ProtocolParams { field: value, ..Default::default() }`.
#[derive(Debug, Clone, PartialEq)]
pub struct ProtocolParams {
    /// Shapes evaluated, in order (default: the 26 single-stroke shapes in file-name order).
    pub shapes: Vec<String>,
    /// 0-based demonstration used per shape (default 0 = demo 1).
    pub demo_index: usize,
    /// Keep every `subsample`-th sample, starting with the first (default 10: T = 100).
    pub subsample: usize,
    /// Delay coordinates for aDMD, oldest first (default 20; pEDMD does not use them).
    pub delays: usize,
    /// Pseudo-inverse truncation of every `K = Y2 pinv(Y1)` (default [`DEFAULT_TRUNCATION`]).
    pub truncation: Truncation,
    /// Number of noisy initial conditions per letter (default 100).
    pub noisy_ics: usize,
    /// Standard deviation of each component's perturbation, in scaled units (default 0.05).
    pub noise_sigma: f64,
    /// Truncation of the perturbation's normal, in sigmas, by rejection (default 2).
    pub noise_truncation_sigmas: f64,
    /// Every `train_every`-th shape of `shapes`, starting with the first, is a training letter
    /// (default 4: Angle, GShape, LShape, NShape, Sharpc, Sshape, Zshape).
    pub train_every: usize,
    /// Seed of the noisy initial conditions (default [`DEFAULT_SEED`]).
    pub seed: u64,
    /// Largest `cond_r = s_1 / s_r` (kept singular values of a pEDMD fit's `Y1`) for which
    /// `evaluate_pedmd` computes the noisy errors by the centred route; above it every noisy
    /// initial condition is rolled out (default [`CENTRED_MAX_COND`] = `1e6`, see there; finite,
    /// `>= 1`; `1` sends every fit to the explicit route in practice).
    pub centred_max_cond: f64,
    /// Largest per-step total squared error over the noisy reconstructions up to which the
    /// centred route certifies that none diverged; above it the explicit route types each
    /// reconstruction (default and maximum [`CERTIFIED_MAX_STEP_SUM`] = `1e250`, the margin below
    /// `f64` overflow that keeps the certificate sound; `> 0`).
    pub certified_max_step_sum: f64,
}

impl Default for ProtocolParams {
    fn default() -> Self {
        Self {
            shapes: lasa::single_stroke_names()
                .into_iter()
                .map(str::to_owned)
                .collect(),
            demo_index: 0,
            subsample: 10,
            delays: 20,
            truncation: DEFAULT_TRUNCATION,
            noisy_ics: 100,
            noise_sigma: 0.05,
            noise_truncation_sigmas: 2.0,
            train_every: 4,
            seed: DEFAULT_SEED,
            centred_max_cond: CENTRED_MAX_COND,
            certified_max_step_sum: CERTIFIED_MAX_STEP_SUM,
        }
    }
}

fn invalid(name: &'static str, value: impl ToString, why: &'static str) -> Error {
    Error::InvalidParameter {
        name,
        value: value.to_string(),
        why,
    }
}

impl ProtocolParams {
    /// Validates the parameters.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for an empty or duplicated shape list, a name that is not a
    /// LASA shape, `subsample == 0`, `train_every == 0`, an invalid truncation, invalid noise
    /// parameters, `centred_max_cond` not finite or `< 1`, or `certified_max_step_sum` not in
    /// `(0, CERTIFIED_MAX_STEP_SUM]`.
    pub fn check(self) -> Result<Protocol> {
        if self.shapes.is_empty() {
            return Err(invalid("shapes", "[]", "need at least one shape"));
        }
        for (i, s) in self.shapes.iter().enumerate() {
            if !lasa::is_shape_name(s) {
                return Err(invalid("shapes", s, "not a LASA shape name"));
            }
            if self.shapes[..i].contains(s) {
                return Err(invalid("shapes", s, "listed twice"));
            }
        }
        if self.subsample == 0 {
            return Err(invalid("subsample", 0, "must be >= 1"));
        }
        if self.train_every == 0 {
            return Err(invalid("train_every", 0, "must be >= 1"));
        }
        if !(self.centred_max_cond.is_finite() && self.centred_max_cond >= 1.0) {
            return Err(invalid(
                "centred_max_cond",
                self.centred_max_cond,
                "must be finite and >= 1",
            ));
        }
        if !(self.certified_max_step_sum > 0.0
            && self.certified_max_step_sum <= CERTIFIED_MAX_STEP_SUM)
        {
            return Err(invalid(
                "certified_max_step_sum",
                self.certified_max_step_sum,
                "must be in (0, 1e250]",
            ));
        }
        poly_edmd::check_truncation(self.truncation).map_err(|_| {
            invalid(
                "truncation",
                format!("{:?}", self.truncation),
                "need 0 <= rel < 1, abs >= 0, rank >= 1",
            )
        })?;
        let sampler = NoisyIcParams {
            count: self.noisy_ics,
            sigma: self.noise_sigma,
            truncation_sigmas: self.noise_truncation_sigmas,
            seed: self.seed,
        }
        .check()
        .map_err(|source| Error::Metrics {
            name: String::new(),
            source,
        })?;
        Ok(Protocol {
            params: self,
            sampler,
        })
    }
}

/// A checked protocol.
#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    params: ProtocolParams,
    sampler: NoisyIcSampler,
}

/// One prepared letter.
#[derive(Debug, Clone, PartialEq)]
pub struct Letter {
    /// Shape name (file stem).
    pub name: String,
    /// Position in the protocol's shape list.
    pub index: usize,
    /// Training letter (for methods with a shared model; pEDMD fits every letter on itself).
    pub train: bool,
    /// Scaled, subsampled positions, `2 x T`.
    pub traj: Mat<f64>,
    /// The shape's scaling (divide by max |pos| over all its demonstrations).
    pub scaling: Scaling,
    /// Time between kept samples, dataset time units (`demo.dt * subsample`).
    pub dt: f64,
}

impl Letter {
    /// The trajectory in dataset units (`traj * scaling.factor`).
    #[must_use]
    pub fn traj_dataset_units(&self) -> Mat<f64> {
        self.scaling.invert(self.traj.as_ref())
    }
}

impl Protocol {
    /// The validated parameters.
    #[must_use]
    pub fn params(&self) -> &ProtocolParams {
        &self.params
    }

    /// The noisy-initial-condition sampler (stream per letter: `metrics::stream_for_name`).
    #[must_use]
    pub fn sampler(&self) -> &NoisyIcSampler {
        &self.sampler
    }

    /// Whether the shape at `index` of the protocol's list is a training letter.
    #[must_use]
    pub fn is_train(&self, index: usize) -> bool {
        index.is_multiple_of(self.params.train_every)
    }

    /// Prepares the protocol's letters from loaded shapes (any order, extra shapes ignored):
    /// scaling by the max |pos| over all the shape's demonstrations, then the chosen demonstration
    /// subsampled.
    ///
    /// # Errors
    /// [`Error::MissingShape`], [`Error::DemoOutOfRange`], [`Error::TooShort`] (needs
    /// `T > delays + 1` so aDMD has at least two delay snapshots), [`Error::Delay`].
    pub fn prepare(&self, shapes: &[lasa::Shape]) -> Result<Vec<Letter>> {
        let p = &self.params;
        p.shapes
            .iter()
            .enumerate()
            .map(|(index, name)| {
                let shape = shapes
                    .iter()
                    .find(|s| &s.name == name)
                    .ok_or_else(|| Error::MissingShape { name: name.clone() })?;
                let demo = shape
                    .demos
                    .get(p.demo_index)
                    .ok_or_else(|| Error::DemoOutOfRange {
                        name: name.clone(),
                        index: p.demo_index,
                        available: shape.demos.len(),
                    })?;
                let delay_err = |source| Error::Delay {
                    name: name.clone(),
                    source,
                };
                let all: Vec<_> = shape.demos.iter().map(|d| d.pos.as_ref()).collect();
                let scaling = delay_coordinates::scale_by_max_abs(&all).map_err(delay_err)?;
                let sub = delay_coordinates::subsample(demo.pos.as_ref(), p.subsample)
                    .map_err(delay_err)?;
                if sub.ncols() <= p.delays + 1 {
                    return Err(Error::TooShort {
                        name: name.clone(),
                        samples: sub.ncols(),
                        min: p.delays + 1,
                    });
                }
                Ok(Letter {
                    name: name.clone(),
                    index,
                    train: self.is_train(index),
                    traj: scaling.apply(sub.as_ref()),
                    scaling,
                    dt: demo.dt * p.subsample as f64,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_split_is_documented_one() {
        let p = ProtocolParams::default().check().unwrap();
        let names = &p.params().shapes;
        assert_eq!(names.len(), 26);
        let train: Vec<&str> = names
            .iter()
            .enumerate()
            .filter(|(i, _)| p.is_train(*i))
            .map(|(_, n)| n.as_str())
            .collect();
        // The split stated in docs/protocol.md.
        assert_eq!(
            train,
            ["Angle", "GShape", "LShape", "NShape", "Sharpc", "Sshape", "Zshape"]
        );
    }

    #[test]
    fn bad_parameters_are_rejected() {
        let d = ProtocolParams::default;
        for p in [
            ProtocolParams {
                shapes: vec![],
                ..d()
            },
            ProtocolParams {
                shapes: vec!["Nope".into()],
                ..d()
            },
            ProtocolParams {
                shapes: vec!["Angle".into(), "Angle".into()],
                ..d()
            },
            ProtocolParams {
                subsample: 0,
                ..d()
            },
            ProtocolParams {
                train_every: 0,
                ..d()
            },
            ProtocolParams {
                truncation: Truncation::RelTol(2.0),
                ..d()
            },
            ProtocolParams {
                noisy_ics: 0,
                ..d()
            },
            ProtocolParams {
                noise_sigma: -0.1,
                ..d()
            },
            ProtocolParams {
                centred_max_cond: 0.5,
                ..d()
            },
            ProtocolParams {
                centred_max_cond: f64::NAN,
                ..d()
            },
            ProtocolParams {
                certified_max_step_sum: 0.0,
                ..d()
            },
            ProtocolParams {
                certified_max_step_sum: 1e300,
                ..d()
            },
            ProtocolParams {
                certified_max_step_sum: f64::NAN,
                ..d()
            },
        ] {
            assert!(p.clone().check().is_err(), "{p:?}");
        }
    }

    fn synthetic_shape(name: &str, scale: f64) -> lasa::Shape {
        let demo = |s: f64| lasa::Demo {
            pos: Mat::from_fn(2, 1000, |i, j| {
                s * (1.0 - j as f64 / 999.0) * (i as f64 + 1.0)
            }),
            vel: Mat::zeros(2, 1000),
            acc: Mat::zeros(2, 1000),
            t: (0..1000).map(|j| j as f64 * 0.01).collect(),
            dt: 0.01,
        };
        lasa::Shape {
            name: name.into(),
            demos: vec![demo(scale), demo(2.0 * scale)],
        }
    }

    #[test]
    fn prepare_scales_over_all_demos_and_subsamples() {
        let p = ProtocolParams {
            shapes: vec!["CShape".into(), "Angle".into()],
            ..ProtocolParams::default()
        }
        .check()
        .unwrap();
        let shapes = [
            synthetic_shape("Angle", 3.0),
            synthetic_shape("CShape", 1.0),
        ];
        let letters = p.prepare(&shapes).unwrap();
        assert_eq!(letters[0].name, "CShape");
        assert!(letters[0].train && !letters[1].train);
        let a = &letters[1];
        assert_eq!(a.traj.ncols(), 100);
        // Max |pos| over both demos of Angle is 2 * 3 * 2 = 12; demo 1 starts at (3, 6).
        assert_eq!(a.scaling.factor, 12.0);
        assert!((a.traj[(1, 0)] - 0.5).abs() < 1e-15);
        assert!((a.dt - 0.1).abs() < 1e-15);
        let missing = ProtocolParams {
            shapes: vec!["Sine".into()],
            ..ProtocolParams::default()
        }
        .check()
        .unwrap();
        assert!(matches!(
            missing.prepare(&shapes),
            Err(Error::MissingShape { .. })
        ));
    }
}
