//! Standard normal draws for the training noise: Box-Muller on ChaCha8 words, a fixed number of
//! words per draw (so any draw can be reached with `set_word_pos`), vectorised.
//!
//! # Maths
//! Draws come in pairs. Pair `p` of a stream region starting at word `base` reads the two 32-bit
//! ChaCha8 words `w1 = word(base + 2p)` and `w2 = word(base + 2p + 1)` and gives
//! `z_{2p} = r cos(theta)` and `z_{2p+1} = r sin(theta)` with
//! `r = sqrt(-2 ln u1)`, `theta = 2 pi u2`, `u1 = (w1 + 1) 2^-32` in `(0, 1]` (never 0) and
//! `u2 = w2 2^-32` in `[0, 1)` (Box & Muller 1958). If `u1` and `u2` are independent and uniform,
//! `z_{2p}` and `z_{2p+1}` are independent standard normals. A draw thus takes exactly one word:
//! draw `j` belongs to the pair at word `base + 2 floor(j / 2)`, and a caller that wants draws
//! `first..` sets the position to the pair of `first` and drops its cosine half when `first` is
//! odd ([`add_normals`]). Each value depends only on its own two words, so the draws do not
//! depend on where a range starts or how it is split.
//!
//! # Resolution of the uniforms
//! One 32-bit word per uniform, i.e. one `u64` per pair, the cheapest layout: the ChaCha8 words
//! are the larger part of the cost. `u1 >= 2^-32` bounds `|z|` by `sqrt(64 ln 2) = 6.660`;
//! the normal puts `P(|z| > 6.660) = 2.7e-11` beyond it, so a sample of `1e7` has an expected
//! `3e-4` draws there and cannot tell. The tail is quantised (the largest radii are
//! `sqrt(-2 ln(k 2^-32))`, `k = 1, 2, ...`: 6.660, 6.557, 6.494, ...) but each value carries
//! probability `2^-32`, and near `r = 0` the radii are spaced `~1e-5`; neither is visible to a
//! test of `1e7` draws (or to training with `sigma ~ 0.05`). A 53-bit `u1` would push the
//! bound to 8.57 sigma at the price of a third word per pair (and an odd word layout) or of a
//! second `u64` (twice the ChaCha8 cost), for no effect the noise augmentation could feel.
//!
//! # Polynomials
//! All four functions are branch-free on lanes (`LANES` pairs per block), written with plain
//! `*` and `+` (Rust never contracts them into FMAs), so every vector path
//! ([`cpu_dispatch::multiversion!`]) gives the same bits; divisions and `sqrt` are IEEE
//! correctly rounded, so they are the same everywhere too.
//! - `ln u1`: `u1 = 2^k m` with `m` in `[sqrt(2)/2, sqrt(2)]` (exponent and mantissa from the
//!   bits; `u1` is normal and exact: `w1 + 1` has at most 33 bits), `f = m - 1`,
//!   `s = f / (2 + f)` (`|s| <= 0.1716`), `ln m = f - (f^2/2 - s (f^2/2 + R(s^2)))` with
//!   fdlibm's degree-14 minimax `R` (`e_log.c`, coefficients `Lg1..Lg7`, error `< 2^-58.45` on
//!   that range), and `ln u1 = k ln2_hi - ((f^2/2 - (s (f^2/2 + R) + k ln2_lo)) - f)`
//!   (`ln2_hi` has 32 trailing zero bits, so `k ln2_hi` is exact). Measured against
//!   `f64::ln` over every 4096th word, the 8192 words at each end and `2^20 + 1` points of the
//!   reduced range: relative error `<= 2.3e-16` (tests).
//! - `sqrt`: the hardware square root (`f64::sqrt`, correctly rounded), not a polynomial.
//! - `sin`, `cos` of `theta`: the quadrant `q = round(4 u2) mod 4` and the remainder
//!   `a = (w2 - q 2^30) (pi/2) 2^-30` in `[-pi/4, pi/4]` come from the word's integer bits
//!   (exact up to the one rounding of `a`), then fdlibm's kernels (`k_sin.c`: degree-13 minimax,
//!   `S1..S6`, error `< 2^-58`; `k_cos.c`: degree-14, `C1..C6`, evaluated as
//!   `1 - (z/2 - z r)`, `z = a^2`, without fdlibm's extra-precise `1 - z/2` for `|a| > 0.3`, which
//!   costs three operations for half an ulp), swapped and negated by quadrant. Measured
//!   against `f64::sin`/`f64::cos` on `2^20 + 1` points of `[-pi/4, pi/4]`: relative error
//!   `<= 2.3e-16` (sin) and `<= 1.6e-16` (cos); `sin`/`cos` of the whole turn `2 pi u2` within
//!   `7e-16` absolute of std's on the rounded angle (tests).
//!
//! The coefficients are fdlibm 5.3's (Sun Microsystems, 1993, freely distributable), given by
//! their bits as in its sources.
//!
//! # Speed
//! ChaCha8 fills a buffer of `CHUNK_PAIRS` pairs at a time (`fill_bytes`), and the kernel turns
//! its words into draws `LANES` pairs at a time; see `docs/performance.md` and the `noise` group
//! of `benches/train.rs` for the measured ns per draw.

use rand::RngCore;
use rand_chacha::ChaCha8Rng;

/// ChaCha8 words (32 bits each) per Box-Muller pair (two draws).
pub(crate) const WORDS_PER_PAIR: u128 = 2;

/// Pairs per kernel block (the lanes the polynomials are evaluated on).
const LANES: usize = 8;

/// Pairs per ChaCha8 refill of the buffer (a multiple of [`LANES`]).
const CHUNK_PAIRS: usize = 128;

/// `2^-32`.
const TWO_M32: f64 = 1.0 / 4_294_967_296.0;

/// `2^52`, the magic constant of [`small_to_f64`].
const TWO_52: f64 = 4_503_599_627_370_496.0;

// fdlibm 5.3 e_log.c.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
const LG1: f64 = f64::from_bits(0x3fe5_5555_5555_5593);
const LG2: f64 = f64::from_bits(0x3fd9_9999_9997_fa04);
const LG3: f64 = f64::from_bits(0x3fd2_4924_9422_9359);
const LG4: f64 = f64::from_bits(0x3fcc_71c5_1d8e_78af);
const LG5: f64 = f64::from_bits(0x3fc7_4664_96cb_03de);
const LG6: f64 = f64::from_bits(0x3fc3_9a09_d078_c69f);
const LG7: f64 = f64::from_bits(0x3fc2_f112_df3e_5244);

// fdlibm 5.3 k_sin.c.
const S1: f64 = f64::from_bits(0xbfc5_5555_5555_5549);
const S2: f64 = f64::from_bits(0x3f81_1111_1110_f8a6);
const S3: f64 = f64::from_bits(0xbf2a_01a0_19c1_61d5);
const S4: f64 = f64::from_bits(0x3ec7_1de3_57b1_fe7d);
const S5: f64 = f64::from_bits(0xbe5a_e5e6_8a2b_9ceb);
const S6: f64 = f64::from_bits(0x3de5_d93a_5acf_d57c);

// fdlibm 5.3 k_cos.c.
const C1: f64 = f64::from_bits(0x3fa5_5555_5555_554c);
const C2: f64 = f64::from_bits(0xbf56_c16c_16c1_5177);
const C3: f64 = f64::from_bits(0x3efa_01a0_19cb_1590);
const C4: f64 = f64::from_bits(0xbe92_7e4f_809c_52ad);
const C5: f64 = f64::from_bits(0x3e21_ee9e_bdb4_b1c4);
const C6: f64 = f64::from_bits(0xbda8_fae9_be88_38d4);

/// Adds `sigma z_{first + k}` to `values[k]` for every `k`, where `z_0, z_1, ...` are the standard
/// normals of the region of `rng`'s stream that starts at word `base` (pair `p` at word
/// `base + 2p`, see the module docs). `rng`'s position is set here; its key and stream are the
/// caller's. The result does not depend on how a range of draws is split between calls.
pub(crate) fn add_normals(
    rng: &mut ChaCha8Rng,
    base: u128,
    first: usize,
    sigma: f64,
    values: &mut [f64],
) {
    if values.is_empty() {
        return;
    }
    rng.set_word_pos(base + WORDS_PER_PAIR * (first / 2) as u128);
    let mut bytes = [0u8; 8 * CHUNK_PAIRS];
    let mut words = [0u32; 2 * CHUNK_PAIRS];
    let mut z = [0.0f64; 2 * CHUNK_PAIRS];
    let mut skip = first % 2;
    let mut rest = values;
    while !rest.is_empty() {
        // Only the last chunk is short, so rounding it up to whole blocks never shifts a later
        // chunk's words.
        let pairs = (skip + rest.len()).div_ceil(2).min(CHUNK_PAIRS);
        let n_words = 2 * pairs.next_multiple_of(LANES);
        rng.fill_bytes(&mut bytes[..4 * n_words]);
        for (w, b) in words[..n_words].iter_mut().zip(bytes.chunks_exact(4)) {
            *w = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        box_muller(&words[..n_words], &mut z[..n_words]);
        let take = (2 * pairs - skip).min(rest.len());
        let (head, tail) = rest.split_at_mut(take);
        for (v, zk) in head.iter_mut().zip(&z[skip..]) {
            *v += sigma * zk;
        }
        rest = tail;
        skip = 0;
    }
}

cpu_dispatch::multiversion! {
    /// The Box-Muller pairs of `words` (`z[2p], z[2p + 1]` from `words[2p], words[2p + 1]`;
    /// lengths equal and a multiple of `2 LANES`), on the vector unit
    /// [`cpu_dispatch::Isa::active`] picks ([`box_muller_kernel`]; every path gives the same bits).
    fn box_muller(words: &[u32], z: &mut [f64]) => box_muller_kernel
}

#[inline(always)]
fn box_muller_kernel(words: &[u32], z: &mut [f64]) {
    assert!(
        words.len() == z.len() && words.len().is_multiple_of(2 * LANES),
        "box_muller: lengths"
    );
    for (w, out) in words
        .chunks_exact(2 * LANES)
        .zip(z.chunks_exact_mut(2 * LANES))
    {
        let mut radius = [0.0; LANES];
        let mut cos = [0.0; LANES];
        let mut sin = [0.0; LANES];
        for k in 0..LANES {
            radius[k] = (-2.0 * ln_unit(w[2 * k])).sqrt();
            (sin[k], cos[k]) = sin_cos_turn(w[2 * k + 1]);
        }
        for k in 0..LANES {
            out[2 * k] = radius[k] * cos[k];
            out[2 * k + 1] = radius[k] * sin[k];
        }
    }
}

/// `x` as `f64` for `x < 2^52`, exactly, with bit operations and one subtraction (vectorises
/// where an integer conversion would not).
#[inline(always)]
fn small_to_f64(x: u64) -> f64 {
    f64::from_bits(0x4330_0000_0000_0000 | x) - TWO_52
}

/// `u1 = (w + 1) 2^-32`, exact, in `(0, 1]`.
#[inline(always)]
fn unit_open0(w: u32) -> f64 {
    (small_to_f64(u64::from(w)) + 1.0) * TWO_M32
}

/// `ln u1` for `u1 = (w + 1) 2^-32` (fdlibm's `log` without its special cases, branch-free).
#[inline(always)]
fn ln_unit(w: u32) -> f64 {
    let bits = unit_open0(w).to_bits();
    // u1 is normal and positive: exponent field and mantissa in [1, 2).
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = m > std::f64::consts::SQRT_2;
    let m = if big { 0.5 * m } else { m };
    let k = small_to_f64(bits >> 52) - 1023.0 + if big { 1.0 } else { 0.0 };
    ln_reduced(m - 1.0, k)
}

/// `k ln 2 + ln(1 + f)` for `1 + f` in `[sqrt(2)/2, sqrt(2)]` (fdlibm `e_log.c`).
#[inline(always)]
fn ln_reduced(f: f64, k: f64) -> f64 {
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    k * LN2_HI - ((hfsq - (s * (hfsq + r) + k * LN2_LO)) - f)
}

/// `sin a` for `|a| <= pi/4` (fdlibm `k_sin.c`).
#[inline(always)]
fn sin_reduced(a: f64) -> f64 {
    let z = a * a;
    let v = z * a;
    let r = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)));
    a + v * (S1 + z * r)
}

/// `cos a` for `|a| <= pi/4` (fdlibm `k_cos.c`, its short form `1 - (z/2 - z r)`).
#[inline(always)]
fn cos_reduced(a: f64) -> f64 {
    let z = a * a;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    1.0 - (0.5 * z - z * r)
}

/// `(sin, cos)` of `2 pi w 2^-32`: quadrant and remainder from the integer bits, then the
/// reduced kernels swapped and negated by quadrant.
#[inline(always)]
fn sin_cos_turn(w: u32) -> (f64, f64) {
    // Nearest quadrant (mod 4) and the signed remainder in [-2^29, 2^29) quarter-turn units.
    let q = w.wrapping_add(1 << 29) >> 30;
    let rem = w.wrapping_sub(q << 30) as i32;
    let a = f64::from(rem) * (std::f64::consts::FRAC_PI_2 * TWO_M32 * 4.0);
    let (sa, ca) = (sin_reduced(a), cos_reduced(a));
    let (s, c) = if q & 1 != 0 { (ca, sa) } else { (sa, ca) };
    let s = if q & 2 != 0 { -s } else { s };
    let c = if (q + 1) & 2 != 0 { -c } else { c };
    (s, c)
}

#[cfg(test)]
mod tests;
