//! The modal form of `K` that generation uses: eigenvalues, the condition of the real
//! eigenvector basis, and per mode the state rows of its amplitude for the lifted start.

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use crate::Result;

/// One mode as generation uses it: `lambda`, its weight (1, or 2 for a conjugate pair), and the
/// `n` complex state-row coefficients of `a_j v_j`.
pub(crate) type Mode = ([f64; 2], f64, Vec<[f64; 2]>);

/// The eigendecomposition of `K` as generation uses it: per mode (a real eigenvalue, or the
/// positive-imaginary member of a conjugate pair, weight 2), `lambda_j` and the state rows of
/// `a_j v_j` for the lifted start `z_0` (`V a = z_0`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Modal {
    /// Every eigenvalue `[re, im]`, descending modulus (koopman-linalg's order).
    pub eigenvalues: Vec<[f64; 2]>,
    /// Spectral radius of `K`.
    pub spectral_radius: f64,
    /// Condition number of the real eigenvector basis (`inf` if the decomposition failed; 1 for
    /// the rhythmic kind, which needs no decomposition).
    pub condition: f64,
    /// Whether fractional powers go through the modes (`condition <= max_mode_condition`).
    pub usable: bool,
    /// Per kept mode: `lambda`, weight (1 or 2), then `n` complex coefficients.
    modes: Vec<Mode>,
}

pub(crate) fn cmul(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0]]
}

/// `lambda^h`, principal branch (`lambda = 0`: 0).
pub(crate) fn cpow(l: [f64; 2], h: f64) -> [f64; 2] {
    let r = l[0].hypot(l[1]);
    if r == 0.0 {
        return [0.0, 0.0];
    }
    let th = l[1].atan2(l[0]) * h;
    let rh = r.powf(h);
    [rh * th.cos(), rh * th.sin()]
}

impl Modal {
    /// Modal data with the given eigenvalues and no usable modes (the rhythmic kind, whose
    /// generation does not go through `K`'s powers; condition recorded as 1, finite so that the
    /// primitive serialises to JSON).
    pub(crate) fn designed(eigenvalues: Vec<[f64; 2]>, spectral_radius: f64) -> Self {
        Modal {
            eigenvalues,
            spectral_radius,
            condition: 1.0,
            usable: false,
            modes: Vec::new(),
        }
    }

    pub(crate) fn new(
        k: MatRef<'_, f64>,
        z0: &[f64],
        readout: MatRef<'_, f64>,
        max_condition: f64,
    ) -> Result<Self> {
        let n = readout.nrows();
        let unusable = |eigenvalues: Vec<[f64; 2]>, rho: f64| Modal {
            eigenvalues,
            spectral_radius: rho,
            condition: f64::INFINITY,
            usable: false,
            modes: Vec::new(),
        };
        let Ok(eig) = koopman_linalg::eigen(k) else {
            let rho = koopman_linalg::spectral_radius(k)?;
            let ev = koopman_linalg::eigenvalues(k)?;
            return Ok(unusable(ev.iter().map(|l| [l.re, l.im]).collect(), rho));
        };
        let rho = eig.spectral_radius();
        let eigenvalues: Vec<[f64; 2]> = eig.eigenvalues.iter().map(|l| [l.re, l.im]).collect();
        let r = eig.dim();
        let w = Mat::from_fn(r, r, |i, j| {
            let l = eig.eigenvalues[j];
            if l.im < 0.0 {
                eig.modes[(i, j - 1)].im
            } else {
                eig.modes[(i, j)].re
            }
        });
        let s = koopman_linalg::thin_svd(w.as_ref())?.s;
        let condition = match (s.first(), s.last()) {
            (Some(&a), Some(&b)) if b > 0.0 => a / b,
            _ => f64::INFINITY,
        };
        if condition.is_nan() || condition > max_condition {
            let mut u = unusable(eigenvalues, rho);
            u.condition = condition;
            return Ok(u);
        }
        let Ok(a) = eig.amplitudes(z0) else {
            let mut u = unusable(eigenvalues, rho);
            u.condition = condition;
            return Ok(u);
        };
        let mut modes = Vec::new();
        for (j, (l, aj)) in eig.eigenvalues.iter().zip(&a).enumerate() {
            let l = *l;
            if l.im < 0.0 {
                continue;
            }
            let weight = if l.im > 0.0 { 2.0 } else { 1.0 };
            let coef = (0..n)
                .map(|i| {
                    let mut v = [0.0, 0.0];
                    for q in 0..r {
                        let cq = readout[(i, q)];
                        if cq != 0.0 {
                            let e = eig.modes[(q, j)];
                            v[0] += cq * e.re;
                            v[1] += cq * e.im;
                        }
                    }
                    cmul([aj.re, aj.im], v)
                })
                .collect();
            modes.push(([l.re, l.im], weight, coef));
        }
        Ok(Modal {
            eigenvalues,
            spectral_radius: rho,
            condition,
            usable: true,
            modes,
        })
    }
}

impl Modal {
    /// Per kept mode: `lambda`, weight (1 or 2), then `n` complex coefficients.
    pub(crate) fn modes(&self) -> &[Mode] {
        &self.modes
    }
}

#[cfg(test)]
pub(crate) fn cpow_for_tests(l: [f64; 2], h: f64) -> [f64; 2] {
    cpow(l, h)
}
