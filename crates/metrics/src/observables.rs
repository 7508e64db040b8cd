//! The observables `g` of a method: the map from the states it is given (delay windows, or
//! plain states) to the space its `K` is fitted and rolled out in.
//!
//! Every method of the evaluation lifts its states through one [`Observables`]: the frozen
//! encoder of aDMD (`training::EncoderObservables`, the codes `Phi(x^(d))`, optionally with the
//! current state appended), the monomial dictionary of polynomial eDMD
//! (`poly_edmd::MonomialDictionary`) and the identity on delay windows of the Hankel DMD
//! baseline ([`DelayWindows`]). `E_lin` is measured in this space, which is why it is not
//! comparable across methods.
//!
//! # Example
//! ```
//! use faer::Mat;
//! use metrics::{DelayWindows, Observables};
//!
//! let windows = Mat::from_fn(4, 3, |i, j| (i + 4 * j) as f64);
//! let g = DelayWindows { dim: 4 };
//! assert_eq!((g.input_dim(), g.dim()), (4, 4));
//! assert_eq!(g.lift(windows.as_ref())?, windows);
//! Ok::<(), metrics::Error>(())
//! ```

use faer::{Mat, MatRef};

use crate::{Error, Result};

/// A method's observables: `g(x)` of each column `x` of a state matrix.
///
/// `lift` maps an `input_dim() x N` matrix (columns = states, in the order they were given) to
/// the `dim() x N` matrix of their observables, column by column: column `j` of the output
/// depends on column `j` of the input only, so lifting a subset of the columns gives the same
/// columns (the same bits).
pub trait Observables {
    /// The implementer's typed error.
    type Error;

    /// Rows of the states [`Observables::lift`] takes.
    fn input_dim(&self) -> usize;

    /// Rows of the observables [`Observables::lift`] returns.
    fn dim(&self) -> usize;

    /// The observables of every column of `states` (`input_dim() x N` -> `dim() x N`).
    ///
    /// # Errors
    /// The implementer's: non-finite input, or `states.nrows() != input_dim()`.
    fn lift(&self, states: MatRef<'_, f64>) -> std::result::Result<Mat<f64>, Self::Error>;
}

/// The identity on delay windows (or any states): the Hankel DMD baseline's observables, the
/// window `x^(d)` itself (`dim = input_dim = n (d + 1)`), so `K` is fitted in the delay space.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DelayWindows {
    /// Rows of a window (`n (d + 1)`).
    pub dim: usize,
}

impl Observables for DelayWindows {
    type Error = Error;

    fn input_dim(&self) -> usize {
        self.dim
    }

    fn dim(&self) -> usize {
        self.dim
    }

    /// A copy of `states`.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if `states` does not have `dim` rows.
    fn lift(&self, states: MatRef<'_, f64>) -> Result<Mat<f64>> {
        if states.nrows() != self.dim {
            return Err(Error::ShapeMismatch {
                what: "delay windows",
                a_rows: states.nrows(),
                a_cols: states.ncols(),
                b_rows: self.dim,
                b_cols: states.ncols(),
            });
        }
        Ok(states.to_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_windows_lift_is_the_identity_and_checks_rows() {
        let w = Mat::from_fn(6, 5, |i, j| (i as f64 - 2.0) * (j as f64 + 0.5));
        let g = DelayWindows { dim: 6 };
        assert_eq!(g.lift(w.as_ref()).unwrap(), w);
        assert!(matches!(
            DelayWindows { dim: 4 }.lift(w.as_ref()),
            Err(Error::ShapeMismatch { .. })
        ));
    }
}
