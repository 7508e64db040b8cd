//! Tests of the Box-Muller generator: the polynomials against std, the word layout, seeking and
//! splitting, every vector path, and the distribution of the draws.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::{noise_rng, EpochNoise, NOISE_WORDS_PER_TRAJECTORY};

/// Relative error of `got` against `want` (absolute where `want` is 0).
fn rel(got: f64, want: f64) -> f64 {
    if want == 0.0 {
        got.abs()
    } else {
        ((got - want) / want).abs()
    }
}

/// The words the accuracy tests sweep: every 4096th word and the 8192 words at each end (the
/// tail of `ln u1` and the radii near 0).
fn word_grid() -> impl Iterator<Item = u32> {
    (0..=u32::MAX / 4096)
        .map(|i| i * 4096)
        .chain(0..8192)
        .chain(u32::MAX - 8191..=u32::MAX)
}

/// Trajectory `traj`'s draws `first..first + n` with `sigma = 1` (added to zeros).
fn draws(noise: &EpochNoise, traj: usize, first: usize, n: usize) -> Vec<f64> {
    let mut v = vec![0.0; n];
    noise.add(traj, first, &mut v);
    v
}

fn unit_noise(seed: u64, epoch: usize) -> EpochNoise {
    EpochNoise {
        sigma: 1.0,
        seed,
        epoch,
    }
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn ln_matches_std_over_the_words() {
    let mut worst = 0.0f64;
    for w in word_grid() {
        let u = unit_open0(w);
        worst = worst.max(rel(ln_unit(w), u.ln()));
    }
    // The reduced range itself, densely: 1 + f in [sqrt(2)/2, sqrt(2)], k = 0, and k = -32.
    let (lo, hi) = (std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::SQRT_2);
    let n = 1 << 20;
    for i in 0..=n {
        let m = lo + (hi - lo) * i as f64 / n as f64;
        worst = worst.max(rel(ln_reduced(m - 1.0, 0.0), m.ln()));
        let u = m * TWO_M32;
        worst = worst.max(rel(ln_reduced(m - 1.0, -32.0), u.ln()));
    }
    eprintln!("ln: max relative error {worst:.2e}");
    assert!(worst < 1e-15, "ln: max relative error {worst:e}");
    assert_eq!(unit_open0(0), TWO_M32, "u1 is never 0");
    assert_eq!(unit_open0(u32::MAX), 1.0);
    assert_eq!(ln_unit(u32::MAX), 0.0);
}

#[test]
fn sin_and_cos_match_std_on_the_reduced_range() {
    let n = 1 << 20;
    let (mut worst_sin, mut worst_cos) = (0.0f64, 0.0f64);
    for i in 0..=n {
        let a = std::f64::consts::FRAC_PI_4 * (2.0 * i as f64 / n as f64 - 1.0);
        worst_sin = worst_sin.max(rel(sin_reduced(a), a.sin()));
        worst_cos = worst_cos.max(rel(cos_reduced(a), a.cos()));
    }
    // Tiny arguments, where sin's relative error is the hard part.
    for e in 1..=60 {
        let a = 2f64.powi(-e) * 0.7;
        worst_sin = worst_sin.max(rel(sin_reduced(a), a.sin()));
        worst_sin = worst_sin.max(rel(sin_reduced(-a), (-a).sin()));
    }
    eprintln!("sin: max relative error {worst_sin:.2e}, cos: {worst_cos:.2e}");
    assert!(worst_sin < 1e-15, "sin: {worst_sin:e}");
    assert!(worst_cos < 1e-15, "cos: {worst_cos:e}");
}

#[test]
fn the_quadrants_give_sin_and_cos_of_the_whole_turn() {
    // Against std on the same angle: the only difference beyond the kernels is the rounding of
    // 2 pi u2 (about 4e-16 absolute), so the bound is absolute.
    let mut worst = 0.0f64;
    for w in word_grid().chain((0..8).flat_map(|q| {
        let c: u32 = q << 29;
        [c.wrapping_sub(1), c, c + 1]
    })) {
        let theta = std::f64::consts::TAU * (f64::from(w) * TWO_M32);
        let (s, c) = sin_cos_turn(w);
        worst = worst
            .max((s - theta.sin()).abs())
            .max((c - theta.cos()).abs());
        assert!((s * s + c * c - 1.0).abs() < 1e-15, "w {w}");
    }
    eprintln!("sin/cos of 2 pi u2: max absolute error {worst:.2e}");
    assert!(worst < 2e-15, "{worst:e}");
    assert_eq!(sin_cos_turn(0), (0.0, 1.0));
    assert_eq!(sin_cos_turn(1 << 30), (1.0, -0.0));
    assert_eq!(sin_cos_turn(1 << 31), (-0.0, -1.0));
}

#[test]
fn the_radius_is_bounded_by_6_66() {
    let r_max = (-2.0 * ln_unit(0)).sqrt();
    assert!((r_max - (64.0 * std::f64::consts::LN_2).sqrt()).abs() < 1e-15);
    assert!((r_max - 6.660_4).abs() < 1e-4, "{r_max}");
    let mut z = [0.0; 2 * LANES];
    let words = [0u32; 2 * LANES];
    box_muller_kernel(&words, &mut z);
    assert_eq!(z[0], r_max);
    assert_eq!(z[1], 0.0);
}

#[test]
fn draws_follow_the_word_layout() {
    // Draw 2p and 2p + 1 of trajectory i: the words i 2^40 + 2p and + 1 of the epoch's stream,
    // as r cos(theta) and r sin(theta); the values are those of the plain formula to ~1e-15.
    let noise = unit_noise(11, 4);
    for traj in [0, 1, 6] {
        let got = draws(&noise, traj, 0, 100);
        let mut rng = noise_rng(11, 5);
        rng.set_word_pos(traj as u128 * NOISE_WORDS_PER_TRAJECTORY);
        for p in 0..50 {
            let (w1, w2) = (rng.next_u32(), rng.next_u32());
            let r = (-2.0 * ln_unit(w1)).sqrt();
            let (s, c) = sin_cos_turn(w2);
            assert_eq!(
                got[2 * p].to_bits(),
                (r * c).to_bits(),
                "traj {traj}, pair {p}"
            );
            assert_eq!(got[2 * p + 1].to_bits(), (r * s).to_bits());
            let r_std = (-2.0 * ((f64::from(w1) + 1.0) * TWO_M32).ln()).sqrt();
            let theta = std::f64::consts::TAU * f64::from(w2) * TWO_M32;
            assert!((got[2 * p] - r_std * theta.cos()).abs() < 1e-14);
            assert!((got[2 * p + 1] - r_std * theta.sin()).abs() < 1e-14);
        }
    }
}

#[test]
fn draws_are_deterministic_and_distinct_per_seed_epoch_and_trajectory() {
    let base = draws(&unit_noise(3, 2), 1, 0, 257);
    assert!(same_bits(&base, &draws(&unit_noise(3, 2), 1, 0, 257)));
    for other in [
        draws(&unit_noise(3, 2), 2, 0, 257),
        draws(&unit_noise(3, 3), 1, 0, 257),
        draws(&unit_noise(4, 2), 1, 0, 257),
    ] {
        assert!(base.iter().zip(&other).all(|(a, b)| a != b));
    }
    // sigma scales, and the values are added.
    let mut v = vec![1.0; 257];
    EpochNoise {
        sigma: 0.05,
        ..unit_noise(3, 2)
    }
    .add(1, 0, &mut v);
    assert!(v.iter().zip(&base).all(|(x, z)| *x == 1.0 + 0.05 * z));
}

#[test]
fn any_split_gives_the_same_bits() {
    // Random lengths, starts and cut points (odd ones split a pair), up to 4 pieces, against one
    // call over the whole range; and a range drawn from `first` equals that slice of the whole.
    let noise = unit_noise(5, 9);
    let mut pick = ChaCha8Rng::seed_from_u64(42);
    for case in 0..300 {
        let traj = pick.random_range(0..8);
        let n = pick.random_range(0..1200);
        let whole = draws(&noise, traj, 0, n + 7);
        let first = pick.random_range(0..=7.min(n));
        let mut cuts: Vec<usize> = (0..pick.random_range(0..4))
            .map(|_| pick.random_range(first..=n))
            .collect();
        cuts.push(first);
        cuts.push(n);
        cuts.sort_unstable();
        let mut pieces = vec![0.0; n - first];
        for w in cuts.windows(2) {
            noise.add(traj, w[0], &mut pieces[w[0] - first..w[1] - first]);
        }
        assert!(
            same_bits(&pieces, &whole[first..n]),
            "case {case}: traj {traj}, cuts {cuts:?}"
        );
    }
    // Every cut of one short range, including both ends.
    let whole = draws(&noise, 3, 0, 2 * CHUNK_PAIRS + 5);
    for a in 0..=whole.len() {
        let mut v = vec![0.0; whole.len()];
        noise.add(3, 0, &mut v[..a]);
        noise.add(3, a, &mut v[a..]);
        assert!(same_bits(&v, &whole), "cut {a}");
    }
}

#[test]
fn every_vector_path_gives_the_same_bits() {
    // The kernel compiled for the baseline against each path this CPU has, on random words and
    // on the words at the quadrant boundaries and the ends of u1.
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut words = vec![0u32; 2 * LANES * 512];
    rng.fill(&mut words[..]);
    let special = [
        0,
        1,
        u32::MAX,
        u32::MAX - 1,
        1 << 29,
        (1 << 29) - 1,
        1 << 30,
        3 << 29,
    ];
    for (i, s) in special.iter().enumerate() {
        words[2 * i] = *s;
        words[2 * i + 1] = *s;
        words[2 * i + 2 * LANES] = *s;
        words[2 * i + 2 * LANES + 1] = s.wrapping_add(1 << 30);
    }
    let mut want = vec![0.0; words.len()];
    box_muller_kernel(&words, &mut want);
    let want_noise = draws(&unit_noise(1, 1), 2, 3, 1001);
    for isa in cpu_dispatch::Isa::supported() {
        let mut z = vec![0.0; words.len()];
        cpu_dispatch::with_isa(isa, || box_muller(&words, &mut z));
        assert!(same_bits(&z, &want), "{isa:?}");
        let v = cpu_dispatch::with_isa(isa, || draws(&unit_noise(1, 1), 2, 3, 1001));
        assert!(same_bits(&v, &want_noise), "{isa:?}");
    }
}

/// `Phi(x)`, the standard normal CDF, by the everywhere convergent series
/// `Phi(x) = 1/2 + phi(x) sum_n x^(2n+1) / (1 3 5 ... (2n+1))` (Abramowitz & Stegun 26.2.11);
/// all terms have the sign of `x`, so for `|x| <= 5` it is accurate to a few 1e-16.
fn normal_cdf(x: f64) -> f64 {
    let mut term = x;
    let mut sum = x;
    let mut n = 0.0;
    while term.abs() > 1e-17 * sum.abs() {
        n += 1.0;
        term *= x * x / (2.0 * n + 1.0);
        sum += term;
    }
    0.5 + (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt() * sum
}

#[test]
fn the_normal_cdf_series_matches_the_tables() {
    // Abramowitz & Stegun, Table 26.1 (P(x), 15 decimals).
    for (x, p) in [
        (0.5, 0.691_462_461_274_013),
        (1.0, 0.841_344_746_068_543),
        (2.0, 0.977_249_868_051_821),
        (3.0, 0.998_650_101_968_370),
        (4.0, 0.999_968_328_758_167),
    ] {
        assert!((normal_cdf(x) - p).abs() < 1e-14, "{x}: {}", normal_cdf(x));
        assert!((normal_cdf(-x) - (1.0 - p)).abs() < 1e-14, "{x}");
    }
}

#[test]
fn the_draws_are_standard_normal() {
    // 10 trajectories x 1e6 draws. Moments within 5 standard errors (mean sqrt(1/n), variance
    // sqrt(2/n), skewness sqrt(6/n), excess kurtosis sqrt(24/n)), and a chi-square test on 66
    // bins (edges -4, -3.875, .., 4 and the two tails; expected counts >= 317) against Phi.
    let (n_traj, per_traj) = (10, 1_000_000);
    let n = (n_traj * per_traj) as f64;
    let noise = unit_noise(2024, 1);
    let edges: Vec<f64> = (0..=64).map(|i| -4.0 + 0.125 * i as f64).collect();
    let mut counts = vec![0u64; edges.len() + 1];
    let (mut s1, mut s2, mut s3, mut s4) = (0.0, 0.0, 0.0, 0.0);
    let mut buf = vec![0.0; per_traj];
    for traj in 0..n_traj {
        buf.iter_mut().for_each(|v| *v = 0.0);
        noise.add(traj, 0, &mut buf);
        for &z in &buf {
            let z2 = z * z;
            s1 += z;
            s2 += z2;
            s3 += z2 * z;
            s4 += z2 * z2;
            let bin = if z < -4.0 {
                0
            } else if z >= 4.0 {
                edges.len()
            } else {
                1 + ((z + 4.0) * 8.0) as usize
            };
            counts[bin] += 1;
        }
    }
    let mean = s1 / n;
    let var = s2 / n - mean * mean;
    let m3 = s3 / n - 3.0 * mean * s2 / n + 2.0 * mean.powi(3);
    let m4 = s4 / n - 4.0 * mean * s3 / n + 6.0 * mean * mean * s2 / n - 3.0 * mean.powi(4);
    let skew = m3 / var.powf(1.5);
    let kurt = m4 / (var * var) - 3.0;
    eprintln!(
        "mean {mean:.2e}, var - 1 {:.2e}, skew {skew:.2e}, kurt {kurt:.2e}",
        var - 1.0
    );
    assert!(mean.abs() < 5.0 * (1.0 / n).sqrt(), "mean {mean}");
    assert!((var - 1.0).abs() < 5.0 * (2.0 / n).sqrt(), "var {var}");
    assert!(skew.abs() < 5.0 * (6.0 / n).sqrt(), "skew {skew}");
    assert!(kurt.abs() < 5.0 * (24.0 / n).sqrt(), "kurt {kurt}");

    let mut cdf = vec![0.0];
    cdf.extend(edges.iter().map(|&x| normal_cdf(x)));
    cdf.push(1.0);
    let chi2: f64 = counts
        .iter()
        .zip(cdf.windows(2))
        .map(|(&c, p)| {
            let e = n * (p[1] - p[0]);
            (c as f64 - e).powi(2) / e
        })
        .sum();
    // The chi-square quantile at 1 - 1e-6 for 65 degrees of freedom by Wilson-Hilferty
    // (z = 4.753, the normal's upper 1e-6 point): about 135, against a mean of 65.
    let df = (counts.len() - 1) as f64;
    let h = 2.0 / (9.0 * df);
    let threshold = df * (1.0 - h + 4.753 * h.sqrt()).powi(3);
    eprintln!("chi-square {chi2:.1} on {df} degrees of freedom (threshold {threshold:.1})");
    assert!(chi2 < threshold, "chi-square {chi2} >= {threshold}");
}

#[test]
fn the_two_draws_of_a_pair_are_uncorrelated() {
    // Over 5e6 pairs the sample correlations of (z0, z1) and of (z0^2, z1^2) have standard
    // error ~ 1 / sqrt(5e6) = 4.5e-4 when independent; allow 5 of them.
    let pairs = 5_000_000;
    let z = draws(&unit_noise(77, 3), 0, 0, 2 * pairs);
    let corr = |f: &dyn Fn(f64) -> f64| {
        let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for p in z.chunks_exact(2) {
            let (a, b) = (f(p[0]), f(p[1]));
            sa += a;
            sb += b;
            saa += a * a;
            sbb += b * b;
            sab += a * b;
        }
        let n = pairs as f64;
        let cov = sab / n - sa * sb / (n * n);
        cov / ((saa / n - (sa / n).powi(2)) * (sbb / n - (sb / n).powi(2))).sqrt()
    };
    let (c1, c2) = (corr(&|x| x), corr(&|x| x * x));
    eprintln!("corr(z0, z1) {c1:.2e}, corr(z0^2, z1^2) {c2:.2e}");
    let bound = 5.0 / (pairs as f64).sqrt();
    assert!(c1.abs() < bound, "{c1}");
    assert!(c2.abs() < bound, "{c2}");
}
