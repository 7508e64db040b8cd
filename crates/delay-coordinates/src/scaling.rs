//! Uniform scaling of trajectories (the paper normalises data before training) and its inverse.

use faer::{Mat, MatRef};

use crate::embed::check_finite;
use crate::error::{Error, Result};

/// A uniform scaling `x -> x / factor` (origin kept, so LASA's goal at the origin stays there).
///
/// `factor` is the *divisor*: [`Scaling::apply`] divides by it and [`Scaling::invert`] multiplies by it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scaling {
    /// The divisor (finite, > 0), e.g. the max |entry| of the data.
    pub factor: f64,
}

impl Scaling {
    /// A checked scaling.
    ///
    /// # Errors
    /// [`Error::BadScale`] unless `factor` is finite and `> 0`.
    pub fn new(factor: f64) -> Result<Self> {
        if factor.is_finite() && factor > 0.0 {
            Ok(Self { factor })
        } else {
            Err(Error::BadScale { factor })
        }
    }

    /// The identity scaling (`factor = 1`).
    pub fn identity() -> Self {
        Self { factor: 1.0 }
    }

    /// Returns `x / factor`.
    pub fn apply(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        let inv = 1.0 / self.factor;
        Mat::from_fn(x.nrows(), x.ncols(), |i, j| x[(i, j)] * inv)
    }

    /// Returns `x * factor`, the inverse of [`Scaling::apply`] (exact when `factor` is a power of two,
    /// otherwise within a few ulps).
    pub fn invert(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        Mat::from_fn(x.nrows(), x.ncols(), |i, j| x[(i, j)] * self.factor)
    }
}

/// The scaling that maps the largest |entry| over all `trajs` to 1 (`factor = max |x|`).
///
/// # Errors
/// [`Error::EmptyInput`] if `trajs` is empty or one of them is empty; [`Error::NonFinite`] for NaN/inf;
/// [`Error::RowMismatch`] if the row counts differ; [`Error::BadScale`] if all data are zero.
pub fn scale_by_max_abs(trajs: &[MatRef<'_, f64>]) -> Result<Scaling> {
    let first = trajs
        .first()
        .ok_or(Error::EmptyInput { rows: 0, cols: 0 })?;
    let mut m = 0.0f64;
    for (index, t) in trajs.iter().enumerate() {
        check_finite(*t)?;
        if t.nrows() != first.nrows() {
            return Err(Error::RowMismatch {
                index,
                rows: t.nrows(),
                expected: first.nrows(),
            });
        }
        m = m.max(t.norm_max());
    }
    Scaling::new(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_abs_over_all_trajectories() {
        let a = Mat::from_fn(2, 3, |i, j| (i + j) as f64);
        let b = Mat::from_fn(2, 2, |i, j| -((i * j) as f64) - 4.0);
        let s = scale_by_max_abs(&[a.as_ref(), b.as_ref()]).unwrap();
        assert_eq!(s.factor, 5.0); // |b[(1,1)]| = 5
        let sb = s.apply(b.as_ref());
        assert_eq!(sb.norm_max(), 1.0);
        let back = s.invert(sb.as_ref());
        assert!((&back - &b).norm_max() <= 4.0 * f64::EPSILON * 5.0);
        assert_eq!(s.apply(Mat::<f64>::zeros(1, 1).as_ref())[(0, 0)], 0.0);
    }

    #[test]
    fn errors() {
        assert!(matches!(
            scale_by_max_abs(&[]),
            Err(Error::EmptyInput { .. })
        ));
        let z = Mat::<f64>::zeros(2, 3);
        assert_eq!(
            scale_by_max_abs(&[z.as_ref()]),
            Err(Error::BadScale { factor: 0.0 })
        );
        let a = Mat::<f64>::ones(2, 3);
        let b = Mat::<f64>::ones(3, 3);
        assert!(matches!(
            scale_by_max_abs(&[a.as_ref(), b.as_ref()]),
            Err(Error::RowMismatch { index: 1, .. })
        ));
        assert!(Scaling::new(f64::NAN).is_err());
        assert!(Scaling::new(-1.0).is_err());
        assert_eq!(Scaling::identity().factor, 1.0);
    }
}
