//! Hankel (delay) embedding `X -> X^(d)` and its three inverses.

use faer::{Mat, MatRef};

use crate::error::{Error, Result};

/// Checks that `x` is non-empty and finite.
pub(crate) fn check_finite(x: MatRef<'_, f64>) -> Result<()> {
    if x.nrows() == 0 || x.ncols() == 0 {
        return Err(Error::EmptyInput {
            rows: x.nrows(),
            cols: x.ncols(),
        });
    }
    for j in 0..x.ncols() {
        for i in 0..x.nrows() {
            let value = x[(i, j)];
            if !value.is_finite() {
                return Err(Error::NonFinite {
                    row: i,
                    col: j,
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Hankel embedding with `d` delays, oldest sample first.
///
/// For an `n x N` trajectory `x` (columns = samples) returns the `n(d+1) x (N-d)` matrix whose column
/// `i` is `[x_i; x_{i+1}; ...; x_{i+d}]`. `d = 0` returns a copy of `x`.
///
/// # Errors
/// [`Error::EmptyInput`] if `x` has no rows or columns, [`Error::TooManyDelays`] if `d >= N`,
/// [`Error::NonFinite`] if an entry is NaN or infinite.
pub fn embed(x: MatRef<'_, f64>, d: usize) -> Result<Mat<f64>> {
    check_finite(x)?;
    let (n, big_n) = (x.nrows(), x.ncols());
    if d >= big_n {
        return Err(Error::TooManyDelays {
            delays: d,
            samples: big_n,
        });
    }
    Ok(Mat::from_fn(n * (d + 1), big_n - d, |r, i| {
        x[(r % n, i + r / n)]
    }))
}

/// Number of delays `d` of an embedding with `rows` rows for state dimension `n`.
fn delays_of(rows: usize, n: usize) -> Result<usize> {
    if n == 0 || rows == 0 || !rows.is_multiple_of(n) {
        return Err(Error::BadStateDimension { n, rows });
    }
    Ok(rows / n - 1)
}

/// The paper's inverse `h`: the first `n` rows of every column, i.e. the `N - d` samples
/// `x_0, ..., x_{N-d-1}` (the last `d` samples are not recovered).
///
/// # Panics
/// If `n == 0` or `n` exceeds the number of rows of `xd` (caller shape misuse).
#[track_caller]
pub fn unembed_first(xd: MatRef<'_, f64>, n: usize) -> Mat<f64> {
    assert!(
        n >= 1 && n <= xd.nrows(),
        "unembed_first: state dimension n = {n} must be in 1..={} (rows of the embedding)",
        xd.nrows()
    );
    xd.subrows(0, n).to_owned()
}

/// Full-length inverse by copying: the `d + 1` blocks of the first column give `x_0..x_d`, then the
/// last row block of every later column gives `x_{d+1}..x_{N-1}`. Exact inverse of [`embed`].
///
/// # Errors
/// [`Error::BadStateDimension`] if `n` is zero or does not divide the rows; [`Error::EmptyInput`] if `xd`
/// has no columns.
pub fn unembed_full(xd: MatRef<'_, f64>, n: usize) -> Result<Mat<f64>> {
    let d = delays_of(xd.nrows(), n)?;
    if xd.ncols() == 0 {
        return Err(Error::EmptyInput {
            rows: xd.nrows(),
            cols: 0,
        });
    }
    let big_n = xd.ncols() + d;
    Ok(Mat::from_fn(n, big_n, |r, t| {
        if t <= d {
            xd[(t * n + r, 0)]
        } else {
            xd[(d * n + r, t - d)]
        }
    }))
}

/// Full-length inverse by averaging: sample `x_t` appears in block `b` of column `t - b` for every
/// `b in 0..=d` with `0 <= t - b < N - d`; the result is the mean of those copies. For an exact
/// embedding this equals [`unembed_full`] up to rounding; for a predicted (inconsistent) embedding it is
/// the least-squares Hankel projection sample by sample.
///
/// # Errors
/// As [`unembed_full`].
pub fn unembed_average(xd: MatRef<'_, f64>, n: usize) -> Result<Mat<f64>> {
    let d = delays_of(xd.nrows(), n)?;
    let nd = xd.ncols();
    if nd == 0 {
        return Err(Error::EmptyInput {
            rows: xd.nrows(),
            cols: 0,
        });
    }
    let big_n = nd + d;
    let mut out = Mat::<f64>::zeros(n, big_n);
    let mut count = vec![0usize; big_n];
    for i in 0..nd {
        for b in 0..=d {
            let t = i + b;
            count[t] += 1;
            for r in 0..n {
                out[(r, t)] += xd[(b * n + r, i)];
            }
        }
    }
    for (t, &c) in count.iter().enumerate() {
        // Every t in 0..N is covered at least once (by column min(t, nd-1)).
        let inv = 1.0 / c as f64;
        for r in 0..n {
            out[(r, t)] *= inv;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn traj(n: usize, big_n: usize) -> Mat<f64> {
        Mat::from_fn(n, big_n, |i, j| (10 * j + i) as f64)
    }

    #[test]
    fn embed_layout_matches_the_paper() {
        // Paper, Delay Coordinates section: column i = [x_i; x_{i+1}; ...; x_{i+d}].
        let x = traj(2, 5);
        let xd = embed(x.as_ref(), 2).unwrap();
        assert_eq!((xd.nrows(), xd.ncols()), (6, 3));
        for i in 0..3 {
            for b in 0..3 {
                for r in 0..2 {
                    assert_eq!(xd[(2 * b + r, i)], x[(r, i + b)]);
                }
            }
        }
        assert_eq!(xd[(0, 0)], 0.0);
        assert_eq!(xd[(5, 2)], 41.0);
    }

    #[test]
    fn zero_delays_is_a_copy() {
        let x = traj(3, 4);
        assert_eq!(embed(x.as_ref(), 0).unwrap(), x);
    }

    #[test]
    fn maximal_delay_gives_one_column() {
        let x = traj(2, 4);
        let xd = embed(x.as_ref(), 3).unwrap();
        assert_eq!((xd.nrows(), xd.ncols()), (8, 1));
        assert_eq!(unembed_full(xd.as_ref(), 2).unwrap(), x);
    }

    #[test]
    fn errors() {
        let x = traj(2, 4);
        assert_eq!(
            embed(x.as_ref(), 4),
            Err(Error::TooManyDelays {
                delays: 4,
                samples: 4
            })
        );
        let empty = Mat::<f64>::zeros(2, 0);
        assert!(matches!(
            embed(empty.as_ref(), 0),
            Err(Error::EmptyInput { .. })
        ));
        let empty = Mat::<f64>::zeros(0, 3);
        assert!(matches!(
            embed(empty.as_ref(), 0),
            Err(Error::EmptyInput { .. })
        ));
        let mut bad = traj(2, 4);
        bad[(1, 2)] = f64::NAN;
        assert!(matches!(
            embed(bad.as_ref(), 1),
            Err(Error::NonFinite { row: 1, col: 2, .. })
        ));
        bad[(1, 2)] = f64::INFINITY;
        assert!(matches!(
            embed(bad.as_ref(), 1),
            Err(Error::NonFinite { row: 1, col: 2, .. })
        ));
        let xd = embed(x.as_ref(), 1).unwrap();
        assert_eq!(
            unembed_full(xd.as_ref(), 3),
            Err(Error::BadStateDimension { n: 3, rows: 4 })
        );
        assert_eq!(
            unembed_average(xd.as_ref(), 0),
            Err(Error::BadStateDimension { n: 0, rows: 4 })
        );
    }

    #[test]
    #[should_panic(expected = "state dimension n = 0")]
    fn unembed_first_panics_on_zero_n() {
        let x = traj(2, 4);
        let _ = unembed_first(x.as_ref(), 0);
    }

    #[test]
    fn unembed_average_of_inconsistent_embedding() {
        // Hand computation: n = 1, d = 1, columns [1;2] and [4;6]: x_0 = 1, x_1 = (2+4)/2 = 3, x_2 = 6.
        let xd = Mat::from_fn(2, 2, |i, j| [[1.0, 4.0], [2.0, 6.0]][i][j]);
        let x = unembed_average(xd.as_ref(), 1).unwrap();
        assert_eq!(x, Mat::from_fn(1, 3, |_, j| [1.0, 3.0, 6.0][j]));
    }

    fn arb_traj() -> impl Strategy<Value = (Mat<f64>, usize)> {
        (1usize..4, 1usize..30)
            .prop_flat_map(|(n, big_n)| {
                (
                    proptest::collection::vec(-1e3f64..1e3, n * big_n),
                    Just(n),
                    Just(big_n),
                    0..big_n,
                )
            })
            .prop_map(|(v, n, big_n, d)| (Mat::from_fn(n, big_n, |i, j| v[j * n + i]), d))
    }

    proptest! {
        #[test]
        fn full_copy_inverse_is_exact((x, d) in arb_traj()) {
            let xd = embed(x.as_ref(), d).unwrap();
            prop_assert_eq!(xd.nrows(), x.nrows() * (d + 1));
            prop_assert_eq!(xd.ncols(), x.ncols() - d);
            prop_assert_eq!(unembed_full(xd.as_ref(), x.nrows()).unwrap(), x.clone());
            let first = unembed_first(xd.as_ref(), x.nrows());
            prop_assert_eq!(first, x.subcols(0, x.ncols() - d).to_owned());
        }

        #[test]
        fn average_inverse_is_identity_within_eps((x, d) in arb_traj()) {
            let xd = embed(x.as_ref(), d).unwrap();
            let back = unembed_average(xd.as_ref(), x.nrows()).unwrap();
            // Mean of c <= d+1 identical copies: relative rounding <= (d+1) eps.
            let tol = (d + 2) as f64 * f64::EPSILON * x.norm_max().max(1.0);
            prop_assert!((&back - &x).norm_max() <= tol);
        }
    }
}
