//! The RK4 step of the transformation system, shared by the discrete and the rhythmic DMP.
//!
//! Both DMPs integrate, per dimension `d`,
//!
//! ```text
//! tau dy/dt = z,   tau dz/dt = alpha_z (beta_z (g - y) - z) + f
//! ```
//!
//! with classical RK4; they differ only in how the forcing term `f` is evaluated at each stage
//! (the discrete DMP at the stage's own canonical phase `x`, which it integrates alongside; the
//! rhythmic DMP at the exact phase `phi(t)`), so that evaluation is the caller's closure.

/// The nodes `c_s` of classical RK4: stage `s` is evaluated at `t + c_s h`.
pub(crate) const RK4_NODES: [f64; 4] = [0.0, 0.5, 0.5, 1.0];

/// The constants of the transformation system: gains, time constant and goal (or centre).
pub(crate) struct Transformation<'a> {
    /// The spring gain `alpha_z`.
    pub(crate) alpha_z: f64,
    /// The spring-to-damper ratio `beta_z`.
    pub(crate) beta_z: f64,
    /// The time constant `tau`.
    pub(crate) tau: f64,
    /// The goal `g` (the rhythmic DMP's cycle centre), one entry per dimension.
    pub(crate) goal: &'a [f64],
}

/// Reusable scratch of [`rk4_step`] for `n` dimensions.
pub(crate) struct Rk4Scratch {
    ky: Vec<[f64; 4]>,
    kz: Vec<[f64; 4]>,
    ys: Vec<f64>,
    zs: Vec<f64>,
    f: Vec<f64>,
}

impl Rk4Scratch {
    /// Scratch for `n` dimensions.
    pub(crate) fn new(n: usize) -> Self {
        Self {
            ky: vec![[0.0; 4]; n],
            kz: vec![[0.0; 4]; n],
            ys: vec![0.0; n],
            zs: vec![0.0; n],
            f: vec![0.0; n],
        }
    }
}

/// One classical RK4 step of length `h` of the transformation system `sys`, updating `y` and
/// `z` in place. Before each stage `s` (in order 0, 1, 2, 3; node [`RK4_NODES`]`[s]`),
/// `forcing(s, f)` writes the forcing term of every dimension into `f`.
pub(crate) fn rk4_step(
    sys: &Transformation<'_>,
    h: f64,
    y: &mut [f64],
    z: &mut [f64],
    scratch: &mut Rk4Scratch,
    mut forcing: impl FnMut(usize, &mut [f64]),
) {
    let Rk4Scratch { ky, kz, ys, zs, f } = scratch;
    let (alpha_z, beta_z, tau, goal) = (sys.alpha_z, sys.beta_z, sys.tau, sys.goal);
    for (stage, &c) in RK4_NODES.iter().enumerate() {
        forcing(stage, f);
        for d in 0..y.len() {
            if stage == 0 {
                ys[d] = y[d];
                zs[d] = z[d];
            } else {
                ys[d] = y[d] + c * h * ky[d][stage - 1];
                zs[d] = z[d] + c * h * kz[d][stage - 1];
            }
            ky[d][stage] = zs[d] / tau;
            kz[d][stage] = (alpha_z * (beta_z * (goal[d] - ys[d]) - zs[d]) + f[d]) / tau;
        }
    }
    for d in 0..y.len() {
        y[d] += h / 6.0 * (ky[d][0] + 2.0 * ky[d][1] + 2.0 * ky[d][2] + ky[d][3]);
        z[d] += h / 6.0 * (kz[d][0] + 2.0 * kz[d][1] + 2.0 * kz[d][2] + kz[d][3]);
    }
}
