//! Unit quaternions `[w, x, y, z]` and the rotation-vector (log / exp) maps.
//!
//! A rotation by angle `theta` about the unit axis `n` is the quaternion
//! `q = (cos(theta / 2), sin(theta / 2) n)`, and also `-q`; its rotation vector is `r = theta n`
//! (radians). The maps:
//!
//! ```text
//! exp(r)  = (cos(|r| / 2), sin(|r| / 2) r / |r|)          (any r; exp(0) = (1, 0, 0, 0))
//! log(q)  = 2 atan2(|v|, w) v / |v|   with q = (w, v) flipped to w >= 0 first
//! ```
//!
//! [`log_map`] is the principal branch: `|r| <= pi`, and it does not depend on the sign of `q`.
//! Every rotation vector of the same rotation is `r + 2 pi k n` for an integer `k` (`n = r / |r|`),
//! and `exp(r + 2 pi k n) = (-1)^k exp(r)`: choosing `k` is choosing the quaternion's hemisphere
//! and, beyond that, which turn of the axis the angle is on. [`unwrap_rotation_vector`] picks the
//! `k` closest to the previous frame's vector, so a path of rotations gives a continuous path of
//! rotation vectors (no jump when the angle crosses `pi`, where the principal branch flips to the
//! opposite side, nor after a full turn). The one place no choice is continuous: a path that
//! passes close to a rotation by a multiple of `2 pi` (the identity) while `|r|` is `2 pi k`,
//! `k != 0`, because that whole sphere of vectors is one rotation. A path that stays below half
//! a turn (`|r| < pi`) never meets it; a root orientation that turns over (a flip, a cartwheel)
//! can. docs/mocap.md has what the clips do.
//!
//! Small angles use series: `log` takes `theta / |v| = 2 / w` below
//! [`SMALL_VECTOR_NORM`], `exp` takes `sin(theta / 2) / theta = 1/2 - theta^2 / 48` below
//! [`SMALL_ANGLE`]; both truncation errors are below 1e-17 there.

use std::f64::consts::PI;

/// A quaternion `[w, x, y, z]` (scalar first, as in the DeepMimic files).
pub type Quat = [f64; 4];

/// The identity rotation.
pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

/// Below this `|v|` (vector part of a unit quaternion) [`log_map`] uses `theta / |v| = 2 / w`.
pub const SMALL_VECTOR_NORM: f64 = 1e-8;

/// Below this angle (radians) [`exp_map`] uses the series of `sin(theta / 2) / theta`.
pub const SMALL_ANGLE: f64 = 1e-8;

/// Euclidean norm of `q`.
pub fn norm(q: &Quat) -> f64 {
    (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt()
}

/// `q / |q|`, or `None` if `|q|` is 0 or not finite.
pub fn normalize(q: &Quat) -> Option<Quat> {
    let n = norm(q);
    (n.is_finite() && n > 0.0).then(|| [q[0] / n, q[1] / n, q[2] / n, q[3] / n])
}

/// Dot product of two quaternions.
pub fn dot(a: &Quat, b: &Quat) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

/// `-q` if `q` is on the other hemisphere from `reference` (`q . reference < 0`), else `q`:
/// the sign that keeps `q` nearest to `reference` (the same rotation either way).
pub fn align_hemisphere(q: &Quat, reference: &Quat) -> Quat {
    if dot(q, reference) < 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        *q
    }
}

/// Hamilton product `a b` (rotation `b` first, then `a`).
pub fn mul(a: &Quat, b: &Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// The conjugate `(w, -v)`, the inverse of a unit quaternion.
pub fn conj(q: &Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// Rotation angle (radians, in `[0, pi]`) between the rotations of two unit quaternions:
/// `2 acos(|a . b|)`, computed as `2 atan2(|v|, |w|)` of `conj(a) b` for accuracy near 0.
pub fn angle_between(a: &Quat, b: &Quat) -> f64 {
    let d = mul(&conj(a), b);
    let v = (d[1] * d[1] + d[2] * d[2] + d[3] * d[3]).sqrt();
    2.0 * v.atan2(d[0].abs())
}

/// Principal rotation vector of the unit quaternion `q` (radians, `|r| <= pi`); `q` and `-q`
/// give the same vector. See the module doc.
pub fn log_map(q: &Quat) -> [f64; 3] {
    let q = if q[0] < 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        *q
    };
    let v = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let scale = if v < SMALL_VECTOR_NORM {
        2.0 / q[0]
    } else {
        2.0 * v.atan2(q[0]) / v
    };
    [scale * q[1], scale * q[2], scale * q[3]]
}

/// The unit quaternion of the rotation vector `r` (radians, any length), with
/// `w = cos(|r| / 2)`; the inverse of [`log_map`] up to the sign of `q`.
pub fn exp_map(r: &[f64; 3]) -> Quat {
    let theta = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let (w, s) = if theta < SMALL_ANGLE {
        (1.0 - theta * theta / 8.0, 0.5 - theta * theta / 48.0)
    } else {
        ((theta / 2.0).cos(), (theta / 2.0).sin() / theta)
    };
    [w, s * r[0], s * r[1], s * r[2]]
}

/// The rotation vector of the same rotation as `r` (any branch) that is nearest to `previous`:
/// `r' = (theta + 2 pi k) n` with `theta = |r|`, `n = r / theta` and
/// `k = round((previous . n - theta) / (2 pi))`, which minimises `|r' - previous|` over `k`.
/// `exp_map(r') = +-exp_map(r)`. If `r = 0` the axis is taken along `previous` (`r` itself if
/// `previous = 0` too).
pub fn unwrap_rotation_vector(r: &[f64; 3], previous: &[f64; 3]) -> [f64; 3] {
    let theta = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let n = if theta > 0.0 {
        [r[0] / theta, r[1] / theta, r[2] / theta]
    } else {
        let p = (previous[0] * previous[0] + previous[1] * previous[1] + previous[2] * previous[2])
            .sqrt();
        if p == 0.0 {
            return *r;
        }
        [previous[0] / p, previous[1] / p, previous[2] / p]
    };
    let s = previous[0] * n[0] + previous[1] * n[1] + previous[2] * n[2];
    let k = ((s - theta) / (2.0 * PI)).round();
    let a = theta + 2.0 * PI * k;
    [a * n[0], a * n[1], a * n[2]]
}

/// Spherical linear interpolation from `a` (`t = 0`) to `b` (`t = 1`) along the shorter arc
/// (`b` is first aligned to `a`'s hemisphere); both unit. Falls back to normalised linear
/// interpolation when the arc is below [`SMALL_ANGLE`].
pub fn slerp(a: &Quat, b: &Quat, t: f64) -> Quat {
    let b = align_hemisphere(b, a);
    let d = dot(a, &b).clamp(-1.0, 1.0);
    let half = d.acos();
    let (wa, wb) = if half < SMALL_ANGLE {
        (1.0 - t, t)
    } else {
        let s = half.sin();
        (((1.0 - t) * half).sin() / s, (t * half).sin() / s)
    };
    let q = [
        wa * a[0] + wb * b[0],
        wa * a[1] + wb * b[1],
        wa * a[2] + wb * b[2],
        wa * a[3] + wb * b[3],
    ];
    normalize(&q).unwrap_or(*a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: &Quat, b: &Quat, tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }
    fn close_up_to_sign(a: &Quat, b: &Quat, tol: f64) -> bool {
        close(a, b, tol) || close(a, &[-b[0], -b[1], -b[2], -b[3]], tol)
    }

    fn unit_quat() -> impl Strategy<Value = Quat> {
        (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
            .prop_filter_map("non-zero", |(w, x, y, z)| normalize(&[w, x, y, z]))
    }

    #[test]
    fn known_values() {
        // 90 degrees about z: q = (cos 45, 0, 0, sin 45), r = (0, 0, pi/2).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = [h, 0.0, 0.0, h];
        let r = log_map(&q);
        assert!((r[2] - PI / 2.0).abs() < 1e-15 && r[0] == 0.0 && r[1] == 0.0);
        assert!(close(&exp_map(&r), &q, 1e-15));
        // The sign of q does not matter for log.
        assert_eq!(log_map(&[-h, 0.0, 0.0, -h]), r);
        assert_eq!(log_map(&IDENTITY), [0.0, 0.0, 0.0]);
        assert_eq!(exp_map(&[0.0; 3]), IDENTITY);
        // Half a turn about x: |r| = pi.
        let r = log_map(&[0.0, 1.0, 0.0, 0.0]);
        assert!((r[0] - PI).abs() < 1e-15);
    }

    #[test]
    fn full_turn_about_a_fixed_axis_unwraps_to_a_straight_line() {
        // theta from 0 to 3 turns about a tilted axis in 1000 steps: the unwrapped vectors are
        // theta * n exactly (up to rounding), with no jump at pi, 2 pi, ...
        let n = [0.6, 0.0, 0.8];
        let mut prev = [0.0; 3];
        for i in 0..=1000 {
            let th = 6.0 * PI * i as f64 / 1000.0;
            let q = exp_map(&[th * n[0], th * n[1], th * n[2]]);
            let r = unwrap_rotation_vector(&log_map(&q), &prev);
            for (a, b) in r.iter().zip([th * n[0], th * n[1], th * n[2]]) {
                assert!((a - b).abs() < 1e-9, "step {i}: {r:?} vs theta {th}");
            }
            prev = r;
        }
    }

    #[test]
    fn angle_between_and_slerp() {
        let a = exp_map(&[0.0, 0.0, 0.2]);
        let b = exp_map(&[0.0, 0.0, 0.8]);
        assert!((angle_between(&a, &b) - 0.6).abs() < 1e-14);
        let neg_b = [-b[0], -b[1], -b[2], -b[3]];
        assert!((angle_between(&a, &neg_b) - 0.6).abs() < 1e-14);
        let m = slerp(&a, &neg_b, 0.5);
        assert!(close_up_to_sign(&m, &exp_map(&[0.0, 0.0, 0.5]), 1e-14));
        assert!(close(&slerp(&a, &b, 0.0), &a, 1e-15));
    }

    proptest! {
        #[test]
        fn exp_of_log_is_plus_or_minus_q(q in unit_quat()) {
            let r = log_map(&q);
            prop_assert!((r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt() <= PI + 1e-12);
            prop_assert!(close_up_to_sign(&exp_map(&r), &q, 1e-12));
        }

        #[test]
        fn log_of_exp_is_r_for_principal_vectors(
            x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0, len in 0.0f64..3.1,
        ) {
            let n = (x * x + y * y + z * z).sqrt();
            prop_assume!(n > 1e-3);
            let r = [len * x / n, len * y / n, len * z / n];
            let back = log_map(&exp_map(&r));
            for (a, b) in back.iter().zip(r) {
                prop_assert!((a - b).abs() < 1e-12);
            }
        }

        #[test]
        fn unwrapped_vector_is_the_same_rotation_and_nearest(
            q in unit_quat(), px in -8.0f64..8.0, py in -8.0f64..8.0, pz in -8.0f64..8.0,
        ) {
            let prev = [px, py, pz];
            let r = unwrap_rotation_vector(&log_map(&q), &prev);
            prop_assert!(close_up_to_sign(&exp_map(&r), &q, 1e-10));
            // No other branch r + 2 pi j n is nearer to prev.
            let th = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
            prop_assume!(th > 1e-6);
            let n = [r[0] / th, r[1] / th, r[2] / th];
            let d = |a: f64| {
                ((a * n[0] - px).powi(2) + (a * n[1] - py).powi(2) + (a * n[2] - pz).powi(2)).sqrt()
            };
            for j in [-1.0, 1.0] {
                prop_assert!(d(th) <= d(th + 2.0 * PI * j) + 1e-9);
            }
        }

        #[test]
        fn small_steps_give_small_jumps(
            q in unit_quat(), dx in -0.05f64..0.05, dy in -0.05f64..0.05, dz in -0.05f64..0.05,
        ) {
            // Continuity away from the identity-equivalent shells: a rotation step of angle
            // a gives a rotation-vector step of at most (pi / 2) a (the largest gain of the
            // inverse differential of exp for |r| <= pi) plus second-order terms.
            let r0 = log_map(&q);
            prop_assume!((r0[0] * r0[0] + r0[1] * r0[1] + r0[2] * r0[2]).sqrt() < 2.9);
            let q1 = mul(&q, &exp_map(&[dx, dy, dz]));
            let r1 = unwrap_rotation_vector(&log_map(&q1), &r0);
            let step = ((r1[0] - r0[0]).powi(2) + (r1[1] - r0[1]).powi(2) + (r1[2] - r0[2]).powi(2)).sqrt();
            let a = angle_between(&q, &q1);
            prop_assert!(step <= 4.0 * a + 1e-9, "step {} for angle {}", step, a);
        }
    }
}
