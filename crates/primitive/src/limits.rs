//! The documented limits on the sizes a caller asks for: how many values one `generate` call
//! returns ([`MAX_GENERATE_VALUES`]) and how many demo samples one output step may span
//! ([`MAX_STEP_RATIO`]). Every size is checked here before anything is allocated, so an absurd
//! request (`--steps 1000000000`, `tau = 1e-300`) is one [`Error::InvalidParameter`], never an
//! allocation failure, an overflow or an endless loop.

use crate::{Error, Result};

/// Most values (samples x state dimension) one `generate` call returns: `2^23` (8.4 million
/// values, 64 MiB of f64 for the motion itself). A call holds several matrices of the motion's
/// length (the lifted rollout, the blended and moved motion, the caller's copy): measured, a 2-D
/// primitive of 20 codes peaks at about 125 bytes per sample (0.51 GB of peak RSS for 4e6
/// samples through `kdmp generate`), so a call at the limit stays well under a 2 GiB memory cap.
/// At 1 kHz the limit is 70 minutes of a 2-D motion or 20 minutes of a 7-D one; a longer motion
/// is generated in pieces (each with its own start) or run through the closed-loop stepper,
/// which holds no trajectory.
pub const MAX_GENERATE_VALUES: usize = 1 << 23;

/// Largest step ratio `h = dt_out / (tau dt_demo)`: demo samples spanned by one output sample
/// (generation) or one control step (the steppers, which build `K^h` from `h` products for an
/// integer `h`). `10^4`: one step spans 10 000 demo samples, far past the end of any motion this
/// crate fits; a larger `h` (a `tau` near 0) is refused rather than looped over.
pub const MAX_STEP_RATIO: f64 = 1e4;

/// `Ok` if `samples` samples of an `n`-dimensional motion are within [`MAX_GENERATE_VALUES`].
///
/// # Errors
/// [`Error::InvalidParameter`] (`samples`) for 0 or above the limit.
pub fn check_samples(samples: usize, n: usize) -> Result<()> {
    if samples == 0 {
        return Err(Error::InvalidParameter {
            field: "samples",
            value: "0".into(),
            reason: "must be >= 1",
        });
    }
    if samples.saturating_mul(n.max(1)) > MAX_GENERATE_VALUES {
        return Err(Error::InvalidParameter {
            field: "samples",
            value: format!("{samples} (x {n} dimensions)"),
            reason: "above the limit of 2^23 values per call (primitive::MAX_GENERATE_VALUES): \
                     generate in pieces or use the closed-loop stepper",
        });
    }
    Ok(())
}

/// The samples spanning `span` output periods, `round(span) + 1` (the start included), checked
/// by [`check_samples`]: the one conversion of a duration into a sample count (default lengths,
/// cycles).
///
/// # Errors
/// [`Error::InvalidParameter`] (`samples`) for a span not finite and `>= 0`, or above the limit.
pub fn samples_for_span(span: f64, n: usize) -> Result<usize> {
    let limit = (MAX_GENERATE_VALUES / n.max(1)) as f64;
    if !(span.is_finite() && span >= 0.0 && span < limit) {
        return Err(Error::InvalidParameter {
            field: "samples",
            value: format!("{span} output periods (x {n} dimensions)"),
            reason: "must be finite, >= 0 and within the limit of 2^23 values per call \
                     (primitive::MAX_GENERATE_VALUES)",
        });
    }
    let samples = span.round() as usize + 1;
    check_samples(samples, n)?;
    Ok(samples)
}

/// `Ok(h)` if the step ratio `h` is at most [`MAX_STEP_RATIO`].
pub(crate) fn check_step_ratio(h: f64) -> Result<f64> {
    if h > MAX_STEP_RATIO {
        return Err(Error::InvalidParameter {
            field: "dt / (tau * demo dt)",
            value: h.to_string(),
            reason: "above primitive::MAX_STEP_RATIO (10^4 demo samples per output step): \
                     raise tau or lower dt",
        });
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_above_the_limits_are_refused() {
        assert!(check_samples(1, 7).is_ok());
        assert!(check_samples(MAX_GENERATE_VALUES / 2, 2).is_ok());
        assert!(check_samples(MAX_GENERATE_VALUES / 2 + 1, 2).is_err());
        assert!(check_samples(0, 2).is_err());
        let e = check_samples(1_000_000_000, 2).unwrap_err();
        assert!(
            e.is_caller_input() && e.to_string().contains("1000000000"),
            "{e}"
        );
        assert!(check_samples(usize::MAX, usize::MAX).is_err());
        assert_eq!(samples_for_span(30.0, 2).unwrap(), 31);
        assert_eq!(samples_for_span(0.4, 2).unwrap(), 1);
        for bad in [
            f64::NAN,
            f64::INFINITY,
            -1.0,
            1e300,
            (MAX_GENERATE_VALUES / 2) as f64,
        ] {
            assert!(samples_for_span(bad, 2).is_err(), "{bad}");
        }
        assert_eq!(check_step_ratio(MAX_STEP_RATIO).unwrap(), MAX_STEP_RATIO);
        assert!(check_step_ratio(1e12).is_err());
    }
}
