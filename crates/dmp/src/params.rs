//! Hyper-parameters of a discrete DMP, linfa-style: [`DmpParams`] (unchecked, builder methods)
//! -> [`DmpParams::check`] -> [`ValidDmpParams`] (what [`crate::Dmp::fit`] takes).

use crate::error::{Error, Result};

/// Default number of Gaussian basis functions (see the crate doc, "Defaults").
pub const DEFAULT_N_BASIS: usize = 50;
/// Default transformation-system gain `alpha_z` (Ijspeert et al. 2013, section 2.1).
pub const DEFAULT_ALPHA_Z: f64 = 25.0;
/// Default canonical-system gain: `ln(100)`, so that `x(tau) = 0.01` at the end of the demo.
pub const DEFAULT_ALPHA_X: f64 = std::f64::consts::LN_10 * 2.0;
/// Default RK4 substeps per sample period.
pub const DEFAULT_SUBSTEPS: usize = 4;
/// Default relative ridge parameter of the weight regression.
pub const DEFAULT_REGULARISATION: f64 = 1e-8;
/// Default relative threshold on `|g - y0|` below which a dimension is not amplitude-scaled.
pub const DEFAULT_MIN_GOAL_SPAN: f64 = 1e-3;

/// How the forcing term is scaled when the DMP is rolled out from a new start `y0` to a new
/// goal `g`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ForcingScaling {
    /// Ijspeert et al. 2013, eq. 2.3: per dimension by `g - y0` (the trajectory scales with the
    /// goal span), except dimensions whose demo span is too small
    /// ([`DmpParams::min_goal_span`]), which use scale 1.
    #[default]
    GoalSpan,
    /// Scale 1 in every dimension: the forcing term is learned and replayed in absolute units,
    /// so a new start or goal changes only where the spring pulls, not the size of the shape.
    Unit,
}

/// How the weights are fitted to the target forcing term (see the crate doc, "Fitting").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FitMethod {
    /// Ridge-regularised least squares on the normalised basis `x psi_i / sum psi` (all
    /// weights jointly); the default, it reproduces the demo best.
    #[default]
    LeastSquares,
    /// Locally weighted regression, one weight per basis function independently (Ijspeert et
    /// al. 2013, eq. 2.14): `w_i = sum_k s_k psi_i(x_k) f_k / sum_k s_k^2 psi_i(x_k)`, `s_k = x_k`.
    /// `regularisation` is not used.
    Lwr,
}

/// Unchecked DMP hyper-parameters. Build with [`DmpParams::new`] (the defaults) and the builder
/// methods, then call [`DmpParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct DmpParams {
    /// Number of Gaussian basis functions per dimension (>= 1). Default [`DEFAULT_N_BASIS`].
    pub n_basis: usize,
    /// Gain `alpha_z` of the transformation system (> 0). Default [`DEFAULT_ALPHA_Z`] = 25.
    pub alpha_z: f64,
    /// Gain `beta_z` (> 0). Default `alpha_z / 4` (critical damping).
    pub beta_z: f64,
    /// Canonical-system gain `alpha_x` (> 0): `x(t) = exp(-alpha_x t / tau)`. Default
    /// [`DEFAULT_ALPHA_X`] = ln 100, so `x = 0.01` at the end of the demo.
    pub alpha_x: f64,
    /// RK4 substeps per sample period `dt` (>= 1). Default [`DEFAULT_SUBSTEPS`].
    pub substeps: usize,
    /// Relative ridge parameter `r >= 0` of the weight regression: the penalty is
    /// `lambda = r * sigma_max(Phi)^2` (see the crate doc). Default [`DEFAULT_REGULARISATION`].
    pub regularisation: f64,
    /// Dimensions whose demo span `|g - y0|` is at most `min_goal_span` times the demo's largest
    /// excursion `max_k |y_k - y0|` in that dimension are fitted and rolled out with forcing
    /// scale 1 instead of `g - y0` (in `[0, 1)`). Default [`DEFAULT_MIN_GOAL_SPAN`].
    pub min_goal_span: f64,
    /// Forcing-term scaling rule. Default [`ForcingScaling::GoalSpan`].
    pub scaling: ForcingScaling,
    /// Weight-fitting method. Default [`FitMethod::LeastSquares`].
    pub fit_method: FitMethod,
}

impl Default for DmpParams {
    fn default() -> Self {
        Self::new()
    }
}

impl DmpParams {
    /// The defaults: 50 basis functions, `alpha_z = 25`, `beta_z = 6.25`, `alpha_x = ln 100`,
    /// 4 RK4 substeps, relative ridge `1e-8`, `min_goal_span = 1e-3`.
    pub fn new() -> Self {
        Self {
            n_basis: DEFAULT_N_BASIS,
            alpha_z: DEFAULT_ALPHA_Z,
            beta_z: DEFAULT_ALPHA_Z / 4.0,
            alpha_x: DEFAULT_ALPHA_X,
            substeps: DEFAULT_SUBSTEPS,
            regularisation: DEFAULT_REGULARISATION,
            min_goal_span: DEFAULT_MIN_GOAL_SPAN,
            scaling: ForcingScaling::GoalSpan,
            fit_method: FitMethod::LeastSquares,
        }
    }
    /// Sets [`DmpParams::n_basis`].
    pub fn n_basis(mut self, n: usize) -> Self {
        self.n_basis = n;
        self
    }
    /// Sets [`DmpParams::alpha_z`] and `beta_z = alpha_z / 4` (critical damping).
    pub fn alpha_z(mut self, alpha_z: f64) -> Self {
        self.alpha_z = alpha_z;
        self.beta_z = alpha_z / 4.0;
        self
    }
    /// Sets [`DmpParams::beta_z`] (call after [`DmpParams::alpha_z`]).
    pub fn beta_z(mut self, beta_z: f64) -> Self {
        self.beta_z = beta_z;
        self
    }
    /// Sets [`DmpParams::alpha_x`].
    pub fn alpha_x(mut self, alpha_x: f64) -> Self {
        self.alpha_x = alpha_x;
        self
    }
    /// Sets [`DmpParams::substeps`].
    pub fn substeps(mut self, substeps: usize) -> Self {
        self.substeps = substeps;
        self
    }
    /// Sets [`DmpParams::regularisation`].
    pub fn regularisation(mut self, r: f64) -> Self {
        self.regularisation = r;
        self
    }
    /// Sets [`DmpParams::min_goal_span`].
    pub fn min_goal_span(mut self, s: f64) -> Self {
        self.min_goal_span = s;
        self
    }

    /// Sets [`DmpParams::scaling`].
    pub fn scaling(mut self, scaling: ForcingScaling) -> Self {
        self.scaling = scaling;
        self
    }

    /// Sets [`DmpParams::fit_method`].
    pub fn fit_method(mut self, m: FitMethod) -> Self {
        self.fit_method = m;
        self
    }

    /// Validates every field; the error names the first bad one and its value.
    pub fn check(&self) -> Result<ValidDmpParams> {
        fn positive(field: &'static str, v: f64) -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidParam {
                    field,
                    value: v.to_string(),
                    reason: "must be finite and > 0",
                })
            }
        }
        if self.n_basis == 0 {
            return Err(Error::InvalidParam {
                field: "n_basis",
                value: "0".into(),
                reason: "at least one basis function is needed",
            });
        }
        positive("alpha_z", self.alpha_z)?;
        positive("beta_z", self.beta_z)?;
        positive("alpha_x", self.alpha_x)?;
        if self.substeps == 0 {
            return Err(Error::InvalidParam {
                field: "substeps",
                value: "0".into(),
                reason: "at least one RK4 step per sample is needed",
            });
        }
        if !(self.regularisation.is_finite() && self.regularisation >= 0.0) {
            return Err(Error::InvalidParam {
                field: "regularisation",
                value: self.regularisation.to_string(),
                reason: "must be finite and >= 0",
            });
        }
        if !(self.min_goal_span >= 0.0 && self.min_goal_span < 1.0) {
            return Err(Error::InvalidParam {
                field: "min_goal_span",
                value: self.min_goal_span.to_string(),
                reason: "must be in [0, 1)",
            });
        }
        Ok(ValidDmpParams(self.clone()))
    }
}

/// Checked DMP hyper-parameters (only [`DmpParams::check`] makes one).
#[derive(Debug, Clone, PartialEq)]
pub struct ValidDmpParams(DmpParams);

impl ValidDmpParams {
    /// The checked values.
    pub fn params(&self) -> &DmpParams {
        &self.0
    }
}

impl std::ops::Deref for ValidDmpParams {
    type Target = DmpParams;
    fn deref(&self) -> &DmpParams {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_check() {
        let p = DmpParams::new().check().unwrap();
        assert_eq!(p.n_basis, 50);
        assert_eq!(p.beta_z, 6.25);
        // x(tau) = exp(-alpha_x) = 0.01 by construction.
        assert!(((-p.alpha_x).exp() - 0.01).abs() < 1e-15);
    }

    #[test]
    fn bad_values_are_named() {
        let cases: Vec<(DmpParams, &str)> = vec![
            (DmpParams::new().n_basis(0), "n_basis"),
            (DmpParams::new().alpha_z(-1.0), "alpha_z"),
            (DmpParams::new().beta_z(f64::NAN), "beta_z"),
            (DmpParams::new().alpha_x(0.0), "alpha_x"),
            (DmpParams::new().substeps(0), "substeps"),
            (DmpParams::new().regularisation(-1e-3), "regularisation"),
            (
                DmpParams::new().regularisation(f64::INFINITY),
                "regularisation",
            ),
            (DmpParams::new().min_goal_span(1.0), "min_goal_span"),
            (DmpParams::new().min_goal_span(f64::NAN), "min_goal_span"),
        ];
        for (p, name) in cases {
            match p.check() {
                Err(Error::InvalidParam { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: expected InvalidParam, got {other:?}"),
            }
        }
    }
}
