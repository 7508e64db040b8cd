//! The monomial dictionary: all monomials of an `n`-dimensional state up to total degree `p`.
//!
//! Order: by total degree, then lexicographically by exponent vector in descending order of the
//! first variable's exponent (for n = 2: `1, x, y, x², xy, y², x³, x²y, xy², y³, ...`). Row 0 is the
//! constant and rows `1..=n` are the coordinates themselves, so the map back to measurement space
//! (the paper's `h`) is "take rows 1..=n".

use faer::{Mat, MatRef};

use crate::error::{Error, Result};

/// Largest dictionary accepted by [`MonomialDictionary::new`] (C(n+p, p) monomials).
pub const MAX_DICTIONARY_SIZE: usize = 100_000;

/// Number of monomials of `n` variables with total degree `<= p`: C(n+p, p).
/// Saturates at `usize::MAX` instead of overflowing.
#[must_use]
pub fn dictionary_size(n: usize, p: usize) -> usize {
    // C(n+p, p) = prod_{i=1..p} (n+i)/i, exact at every step.
    let mut c: u128 = 1;
    for i in 1..=p as u128 {
        c = c.saturating_mul(n as u128 + i) / i;
        if c > usize::MAX as u128 {
            return usize::MAX;
        }
    }
    c as usize
}

/// The exponent vectors of all monomials of `n` variables up to total degree `p`, in dictionary
/// order (degree, then descending lexicographic).
#[must_use]
pub fn monomial_exponents(n: usize, p: usize) -> Vec<Vec<u32>> {
    let mut out = Vec::with_capacity(dictionary_size(n, p).min(MAX_DICTIONARY_SIZE));
    for deg in 0..=p {
        let mut cur = vec![0u32; n];
        push_degree(&mut out, &mut cur, 0, deg as u32);
    }
    out
}

/// Appends all exponent vectors with `cur[..i]` fixed and `remaining` degree left for `cur[i..]`,
/// largest exponent of variable `i` first.
fn push_degree(out: &mut Vec<Vec<u32>>, cur: &mut [u32], i: usize, remaining: u32) {
    let n = cur.len();
    if n == 0 {
        if remaining == 0 {
            out.push(Vec::new());
        }
        return;
    }
    if i == n - 1 {
        cur[i] = remaining;
        out.push(cur.to_vec());
        cur[i] = 0;
        return;
    }
    for e in (0..=remaining).rev() {
        cur[i] = e;
        push_degree(out, cur, i + 1, remaining - e);
    }
    cur[i] = 0;
}

/// A monomial dictionary `g: R^n -> R^k`, `k = C(n+p, p)`.
///
/// Each monomial of degree >= 2 is stored as `parent * x_var`, with `parent` an earlier monomial
/// one degree lower, so lifting a point costs one multiplication per monomial.
#[derive(Debug, Clone, PartialEq)]
pub struct MonomialDictionary {
    n: usize,
    degree: usize,
    exponents: Vec<Vec<u32>>,
    /// For monomial j >= n+1: (index of the parent monomial, variable multiplied in).
    recipe: Vec<(usize, usize)>,
}

impl MonomialDictionary {
    /// The dictionary of all monomials of `n` variables up to total degree `degree`.
    ///
    /// # Errors
    /// [`Error::ZeroDimension`], [`Error::DegreeTooSmall`] (degree 0), [`Error::DictionaryTooLarge`].
    pub fn new(n: usize, degree: usize) -> Result<Self> {
        if n == 0 {
            return Err(Error::ZeroDimension);
        }
        if degree == 0 {
            return Err(Error::DegreeTooSmall(degree));
        }
        let size = dictionary_size(n, degree);
        if size > MAX_DICTIONARY_SIZE {
            return Err(Error::DictionaryTooLarge {
                n,
                degree,
                size,
                limit: MAX_DICTIONARY_SIZE,
            });
        }
        let exponents = monomial_exponents(n, degree);
        debug_assert_eq!(exponents.len(), size);
        let index: std::collections::HashMap<&[u32], usize> = exponents
            .iter()
            .enumerate()
            .map(|(j, e)| (e.as_slice(), j))
            .collect();
        let mut recipe = Vec::with_capacity(size.saturating_sub(n + 1));
        for e in &exponents[n + 1..] {
            // Divide by the first variable with a positive exponent.
            let var = e.iter().position(|&a| a > 0).unwrap_or(0);
            let mut parent = e.clone();
            parent[var] -= 1;
            recipe.push((index[parent.as_slice()], var));
        }
        Ok(Self {
            n,
            degree,
            exponents,
            recipe,
        })
    }

    /// State dimension `n`.
    #[must_use]
    pub fn n(&self) -> usize {
        self.n
    }

    /// Total degree `p`.
    #[must_use]
    pub fn degree(&self) -> usize {
        self.degree
    }

    /// Number of monomials `k = C(n+p, p)`.
    #[must_use]
    pub fn len(&self) -> usize {
        self.exponents.len()
    }

    /// Always false (a dictionary has at least the constant and the linear terms).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.exponents.is_empty()
    }

    /// Exponent vectors in dictionary order.
    #[must_use]
    pub fn exponents(&self) -> &[Vec<u32>] {
        &self.exponents
    }

    /// Rows of the lifted state that hold the coordinates themselves (`1..=n`): the paper's `h`.
    #[must_use]
    pub fn linear_rows(&self) -> std::ops::Range<usize> {
        1..self.n + 1
    }

    /// Human-readable names (`1`, `x0`, `x0^2*x1`, ...).
    #[must_use]
    pub fn names(&self) -> Vec<String> {
        self.exponents
            .iter()
            .map(|e| {
                let parts: Vec<String> = e
                    .iter()
                    .enumerate()
                    .filter(|(_, &a)| a > 0)
                    .map(|(i, &a)| {
                        if a == 1 {
                            format!("x{i}")
                        } else {
                            format!("x{i}^{a}")
                        }
                    })
                    .collect();
                if parts.is_empty() {
                    "1".to_owned()
                } else {
                    parts.join("*")
                }
            })
            .collect()
    }

    /// Lifts one point: `out[j] = prod_i x_i^{e_ji}`.
    ///
    /// # Panics
    /// If `x.len() != n` or `out.len() != k` (caller bug).
    #[track_caller]
    pub fn lift_point_into(&self, x: &[f64], out: &mut [f64]) {
        assert_eq!(x.len(), self.n, "lift_point_into: point has wrong length");
        assert_eq!(
            out.len(),
            self.len(),
            "lift_point_into: output has wrong length"
        );
        out[0] = 1.0;
        out[1..=self.n].copy_from_slice(x);
        for (j, &(parent, var)) in self.recipe.iter().enumerate() {
            out[self.n + 1 + j] = out[parent] * x[var];
        }
    }

    /// Lifts one point into a new vector.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if `x.len() != n`.
    pub fn lift_point(&self, x: &[f64]) -> Result<Vec<f64>> {
        if x.len() != self.n {
            return Err(Error::DimensionMismatch {
                expected: self.n,
                got: x.len(),
            });
        }
        let mut out = vec![0.0; self.len()];
        self.lift_point_into(x, &mut out);
        Ok(out)
    }

    /// Lifts a trajectory `n x T` to `k x T` (column by column).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if `x.nrows() != n`.
    pub fn lift(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        if x.nrows() != self.n {
            return Err(Error::DimensionMismatch {
                expected: self.n,
                got: x.nrows(),
            });
        }
        let k = self.len();
        let mut out = Mat::<f64>::zeros(k, x.ncols());
        let mut p = vec![0.0; self.n];
        for t in 0..x.ncols() {
            for (i, pi) in p.iter_mut().enumerate() {
                *pi = x[(i, t)];
            }
            let g = out
                .col_mut(t)
                .try_as_col_major_mut()
                .expect("faer Mat columns are contiguous")
                .as_slice_mut();
            self.lift_point_into(&p, g);
        }
        Ok(out)
    }

    /// The paper's `h`: rows `1..=n` of a lifted trajectory (`k x T -> n x T`).
    ///
    /// # Panics
    /// If `z.nrows() != k` (caller bug).
    #[track_caller]
    #[must_use]
    pub fn project(&self, z: MatRef<'_, f64>) -> Mat<f64> {
        assert_eq!(
            z.nrows(),
            self.len(),
            "project: lifted state has wrong number of rows"
        );
        z.subrows(1, self.n).to_owned()
    }
}

/// The monomial dictionary as polynomial eDMD's [`metrics::Observables`]: `n` state rows in,
/// the `k` monomials out (`MonomialDictionary::lift`).
impl metrics::Observables for MonomialDictionary {
    type Error = Error;

    fn input_dim(&self) -> usize {
        self.n
    }

    fn dim(&self) -> usize {
        self.len()
    }

    fn lift(&self, states: MatRef<'_, f64>) -> Result<Mat<f64>> {
        MonomialDictionary::lift(self, states)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_binomial() {
        // C(2+3,3) = 10, C(2+4,4) = 15 (the brief), C(3+2,2) = 10.
        assert_eq!(dictionary_size(2, 3), 10);
        assert_eq!(dictionary_size(2, 4), 15);
        assert_eq!(dictionary_size(3, 2), 10);
        for (n, p) in [(1, 5), (2, 1), (2, 3), (2, 4), (3, 3), (4, 2)] {
            assert_eq!(monomial_exponents(n, p).len(), dictionary_size(n, p));
            assert_eq!(
                MonomialDictionary::new(n, p).unwrap().len(),
                dictionary_size(n, p)
            );
        }
    }

    #[test]
    fn order_is_degree_then_lexicographic() {
        let d = MonomialDictionary::new(2, 3).unwrap();
        assert_eq!(
            d.names(),
            ["1", "x0", "x1", "x0^2", "x0*x1", "x1^2", "x0^3", "x0^2*x1", "x0*x1^2", "x1^3"]
        );
        let d3 = MonomialDictionary::new(3, 2).unwrap();
        assert_eq!(
            d3.names(),
            ["1", "x0", "x1", "x2", "x0^2", "x0*x1", "x0*x2", "x1^2", "x1*x2", "x2^2"]
        );
    }

    #[test]
    fn lift_matches_powers() {
        let d = MonomialDictionary::new(2, 4).unwrap();
        let x = [0.7, -1.3];
        let g = d.lift_point(&x).unwrap();
        for (e, gj) in d.exponents().iter().zip(&g) {
            let want = x[0].powi(e[0] as i32) * x[1].powi(e[1] as i32);
            assert!((gj - want).abs() <= 4.0 * f64::EPSILON * want.abs().max(1.0));
        }
        let traj = Mat::from_fn(2, 3, |i, j| (i as f64 + 1.0) * (j as f64 - 1.0));
        let z = d.lift(traj.as_ref()).unwrap();
        assert_eq!((z.nrows(), z.ncols()), (15, 3));
        assert_eq!(d.project(z.as_ref()), traj);
    }

    #[test]
    fn rejects_bad_input() {
        assert!(matches!(
            MonomialDictionary::new(2, 0),
            Err(Error::DegreeTooSmall(0))
        ));
        assert!(matches!(
            MonomialDictionary::new(0, 2),
            Err(Error::ZeroDimension)
        ));
        assert!(matches!(
            MonomialDictionary::new(50, 50),
            Err(Error::DictionaryTooLarge { .. })
        ));
        let d = MonomialDictionary::new(2, 2).unwrap();
        assert!(d.lift_point(&[1.0]).is_err());
        assert!(d.lift(Mat::<f64>::zeros(3, 2).as_ref()).is_err());
    }
}
