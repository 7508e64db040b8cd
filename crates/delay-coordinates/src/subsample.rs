//! Subsampling (keep every k-th sample) and its inverses (index map, linear up-sampling).

use faer::{Mat, MatRef};

use crate::embed::check_finite;
use crate::error::{Error, Result};

/// Keeps columns `0, k, 2k, ...` of `x` (`k = every`), i.e. `ceil(N / k)` samples; `every = 1` copies.
///
/// # Errors
/// [`Error::ZeroStep`] if `every == 0`, [`Error::EmptyInput`] / [`Error::NonFinite`] for bad `x`.
pub fn subsample(x: MatRef<'_, f64>, every: usize) -> Result<Mat<f64>> {
    if every == 0 {
        return Err(Error::ZeroStep);
    }
    check_finite(x)?;
    let kept = x.ncols().div_ceil(every);
    Ok(Mat::from_fn(x.nrows(), kept, |i, j| x[(i, j * every)]))
}

/// Original sample indices `0, k, 2k, ...` (`< n_samples`) kept by [`subsample`]: column `j` of the
/// subsampled trajectory is sample `indices[j]` of the original.
///
/// # Errors
/// [`Error::ZeroStep`] if `every == 0`.
pub fn subsample_indices(n_samples: usize, every: usize) -> Result<Vec<usize>> {
    if every == 0 {
        return Err(Error::ZeroStep);
    }
    Ok((0..n_samples).step_by(every).collect())
}

/// Approximate inverse of [`subsample`]: linear interpolation back to `n_samples` columns, where column
/// `j` of `xs` sits at original index `j * every`. Samples past the last kept index (at most
/// `every - 1` of them) are held constant at the last value. Exact on the kept samples.
///
/// # Errors
/// [`Error::ZeroStep`] if `every == 0`; [`Error::EmptyInput`] / [`Error::NonFinite`] for bad `xs`.
///
/// # Panics
/// If `n_samples.div_ceil(every) != xs.ncols()` (caller shape misuse).
#[track_caller]
pub fn upsample_linear(xs: MatRef<'_, f64>, every: usize, n_samples: usize) -> Result<Mat<f64>> {
    if every == 0 {
        return Err(Error::ZeroStep);
    }
    check_finite(xs)?;
    assert!(
        n_samples.div_ceil(every) == xs.ncols(),
        "upsample_linear: {} subsampled columns with step {every} cannot come from {n_samples} samples",
        xs.ncols()
    );
    let last = xs.ncols() - 1;
    Ok(Mat::from_fn(xs.nrows(), n_samples, |i, t| {
        let j = t / every;
        if j >= last {
            xs[(i, last)]
        } else {
            let w = (t % every) as f64 / every as f64;
            (1.0 - w) * xs[(i, j)] + w * xs[(i, j + 1)]
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_every_kth_column() {
        let x = Mat::from_fn(2, 10, |i, j| (10 * j + i) as f64);
        let s = subsample(x.as_ref(), 3).unwrap();
        assert_eq!(s.ncols(), 4); // 0, 3, 6, 9
        for (j, &t) in subsample_indices(10, 3).unwrap().iter().enumerate() {
            assert_eq!(s[(1, j)], x[(1, t)]);
        }
        assert_eq!(subsample(x.as_ref(), 1).unwrap(), x);
        assert_eq!(subsample(x.as_ref(), 100).unwrap().ncols(), 1);
        // LASA: 1000 samples, every 10th -> 100 samples (docs/protocol.md defaults).
        assert_eq!(subsample_indices(1000, 10).unwrap().len(), 100);
    }

    #[test]
    fn errors() {
        let x = Mat::<f64>::zeros(2, 3);
        assert_eq!(subsample(x.as_ref(), 0), Err(Error::ZeroStep));
        assert_eq!(subsample_indices(3, 0), Err(Error::ZeroStep));
        assert!(matches!(
            subsample(Mat::<f64>::zeros(2, 0).as_ref(), 2),
            Err(Error::EmptyInput { .. })
        ));
    }

    #[test]
    fn upsample_is_exact_on_linear_data_and_kept_samples() {
        let x = Mat::from_fn(1, 10, |_, j| 2.0 * j as f64 - 1.0);
        let s = subsample(x.as_ref(), 3).unwrap();
        let up = upsample_linear(s.as_ref(), 3, 10).unwrap();
        // Interpolation weights 1/3, 2/3 round: a few ulps of the data scale (17).
        assert!((&up - &x).norm_max() <= 4.0 * f64::EPSILON * 17.0);
        let x = Mat::from_fn(1, 11, |_, j| (j as f64).sin());
        let s = subsample(x.as_ref(), 5).unwrap();
        let up = upsample_linear(s.as_ref(), 5, 11).unwrap();
        for t in [0, 5, 10] {
            assert_eq!(up[(0, t)], x[(0, t)]);
        }
    }
}
