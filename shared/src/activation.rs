//! Node activation functions.
//!
//! All of them go through the pure-Rust `libm` so that a network gives the same bits on
//! every host (the system libm is not guaranteed to). [`Activation::apply_lanes`] applies a
//! function to several values at once with the same bits: its exponential is libm's
//! algorithm written lane by lane ([`exp_lanes`]).

use serde::{Deserialize, Serialize};

/// The function a node applies to `bias + sum(weight * input)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `2 * tanh(x)`, range (-2, 2): the reference report's activation.
    TwoTanh,
    /// `1 / (1 + exp(-4.9 x))`, range (0, 1): the 2002 NEAT paper's steepened sigmoid.
    SteepSigmoid,
    /// `tanh(x)`, range (-1, 1).
    Tanh,
    /// `1 / (1 + exp(-x))`, range (0, 1).
    Sigmoid,
    /// `max(0, x)`.
    Relu,
    /// `x`.
    Identity,
}

impl Activation {
    /// Every activation, in a fixed order (used by docs, exports and tests).
    pub const ALL: [Activation; 6] = [
        Activation::TwoTanh,
        Activation::SteepSigmoid,
        Activation::Tanh,
        Activation::Sigmoid,
        Activation::Relu,
        Activation::Identity,
    ];

    /// Applies the function.
    #[inline]
    pub fn apply(self, x: f64) -> f64 {
        match self {
            Activation::TwoTanh => 2.0 * libm::tanh(x),
            Activation::SteepSigmoid => logistic(libm::exp(-STEEPNESS * x)),
            Activation::Tanh => libm::tanh(x),
            Activation::Sigmoid => logistic(libm::exp(-x)),
            Activation::Relu => x.max(0.0),
            Activation::Identity => x,
        }
    }

    /// [`Activation::apply`] on `N` values at once, the same bits value for value. The
    /// sigmoids' exponentials go through [`exp_lanes`], two lanes at a time in SSE2
    /// registers: XOR's four cases spent a sixteenth of a run in the exponential, one
    /// value at a time.
    #[inline]
    pub fn apply_lanes<const N: usize>(self, x: [f64; N]) -> [f64; N] {
        match self {
            Activation::SteepSigmoid => exp_lanes(x.map(|x| -STEEPNESS * x)).map(logistic),
            Activation::Sigmoid => exp_lanes(x.map(|x| -x)).map(logistic),
            other => x.map(|x| other.apply(x)),
        }
    }

    /// The open interval of the function's values, for the bounded ones. Tasks that
    /// want an output in [0, 1] rescale it from this range.
    pub fn range(self) -> Option<(f64, f64)> {
        match self {
            Activation::TwoTanh => Some((-2.0, 2.0)),
            Activation::SteepSigmoid | Activation::Sigmoid => Some((0.0, 1.0)),
            Activation::Tanh => Some((-1.0, 1.0)),
            Activation::Relu | Activation::Identity => None,
        }
    }

    /// Maps a value from the function's range onto [0, 1] (clamped; unbounded functions
    /// are clamped only). A NaN stays NaN.
    pub fn to_unit(self, value: f64) -> f64 {
        match self.range() {
            Some((lo, hi)) => ((value - lo) / (hi - lo)).clamp(0.0, 1.0),
            None => value.clamp(0.0, 1.0),
        }
    }

    /// The name used in config files and exports.
    pub fn name(self) -> &'static str {
        match self {
            Activation::TwoTanh => "two_tanh",
            Activation::SteepSigmoid => "steep_sigmoid",
            Activation::Tanh => "tanh",
            Activation::Sigmoid => "sigmoid",
            Activation::Relu => "relu",
            Activation::Identity => "identity",
        }
    }
}

/// The 2002 paper's steepening of the sigmoid.
const STEEPNESS: f64 = 4.9;

/// The sigmoids' last step, `1 / (1 + e)` for `e = exp(-a x)`: one definition for
/// [`Activation::apply`] and [`Activation::apply_lanes`].
#[inline]
fn logistic(e: f64) -> f64 {
    1.0 / (1.0 + e)
}

// libm 0.2's `exp` (FreeBSD's e_exp.c): its constants, for `exp_lanes`, as the bits its
// source gives beside them.
const LN2HI: f64 = f64::from_bits(0x3fe62e42fee00000);
const LN2LO: f64 = f64::from_bits(0x3dea39ef35793c76);
const INVLN2: f64 = f64::from_bits(0x3ff71547652b82fe);
const P1: f64 = f64::from_bits(0x3fc555555555553e);
const P2: f64 = f64::from_bits(0xbf66c16c16bebd93);
const P3: f64 = f64::from_bits(0x3f11566aaf25de2c);
const P4: f64 = f64::from_bits(0xbebbbd41c5d26bf1);
const P5: f64 = f64::from_bits(0x3e66376972bea4d0);

/// `libm::exp` of each value, bit for bit: on x86-64, libm's own algorithm (argument
/// reduction, the degree-5 polynomial, the scaling by `2^k`) two lanes at a time in SSE2
/// registers (x86-64's baseline), its branches turned into per-lane choices; elsewhere
/// libm value by value. The same IEEE operations in the same order on each lane give the
/// same results. The lanes libm treats apart (`|x| >= 708.39`, where it overflows or
/// underflows, NaN, and `|x| <= 2^-28`, where it returns `1 + x`) are computed by libm
/// itself; in range `k` lies in [-1022, 1022], where libm's `scalbn(y, k)` is the one
/// multiplication by `2^k` done here. The test checks the bits against libm on millions
/// of values across the range and at each branch's edges.
#[inline]
pub fn exp_lanes<const N: usize>(x: [f64; N]) -> [f64; N] {
    let mut y = [0.0; N];
    #[cfg(target_arch = "x86_64")]
    for (pair, out) in x.as_chunks::<2>().0.iter().zip(y.as_chunks_mut::<2>().0) {
        *out = exp_pair(*pair);
    }
    #[cfg(target_arch = "x86_64")]
    let done = N / 2 * 2;
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    for i in done..N {
        y[i] = libm::exp(x[i]);
    }
    y
}

/// libm's exp on two lanes ([`exp_lanes`]).
#[cfg(target_arch = "x86_64")]
#[inline]
fn exp_pair(x: [f64; 2]) -> [f64; 2] {
    use std::arch::x86_64::*;
    // |x| compared as a double against a bound with a zero low word is libm's comparison
    // of |x|'s high word against the bound's (the order of non-negative doubles is that of
    // their bits); NaN fails every comparison.
    let bound = |high: u64| f64::from_bits(high << 32);
    // SAFETY: SSE2 is part of x86-64's baseline; the loads and stores are of two-element
    // arrays.
    unsafe {
        let splat = |v: f64| _mm_set1_pd(v);
        let select = |mask: __m128d, a: __m128d, b: __m128d| _mm_or_pd(_mm_and_pd(mask, a), _mm_andnot_pd(mask, b));
        let given = _mm_loadu_pd(x.as_ptr());
        let magnitude = |v: __m128d| _mm_and_pd(v, _mm_castsi128_pd(_mm_set1_epi64x(i64::MAX)));
        let in_range = _mm_and_pd(
            _mm_cmpge_pd(magnitude(given), splat(bound(0x3e30_0001))),
            _mm_cmplt_pd(magnitude(given), splat(bound(0x4086_232b))),
        );
        // A lane libm treats apart runs on 1.0 (harmless) and is replaced below.
        let v = select(in_range, given, splat(1.0));
        let negative = _mm_cmplt_pd(v, _mm_setzero_pd());
        // |x| >= 1.5 ln 2: k = (int)(x / ln 2 +- 0.5), truncated as libm's cast (|x| < 708.4:
        // no overflow); 0.5 ln 2 < |x| < 1.5 ln 2: k = +-1; below: k = 0.
        let rounded = _mm_add_pd(_mm_mul_pd(splat(INVLN2), v), select(negative, splat(-0.5), splat(0.5)));
        let k_far = _mm_cvtepi32_pd(_mm_cvttpd_epi32(rounded));
        let k_near = select(negative, splat(-1.0), splat(1.0));
        let far = _mm_cmpge_pd(magnitude(v), splat(bound(0x3ff0_a2b2)));
        let near = _mm_cmpge_pd(magnitude(v), splat(bound(0x3fd6_2e43)));
        let k = select(far, k_far, select(near, k_near, _mm_setzero_pd()));
        // For k = 0 these are libm's `hi = x, lo = 0` exactly (x - 0 * c = x).
        let hi = _mm_sub_pd(v, _mm_mul_pd(k, splat(LN2HI)));
        let lo = _mm_mul_pd(k, splat(LN2LO));
        let r = _mm_sub_pd(hi, lo);
        let rr = _mm_mul_pd(r, r);
        let mut p = _mm_add_pd(splat(P4), _mm_mul_pd(rr, splat(P5)));
        p = _mm_add_pd(splat(P3), _mm_mul_pd(rr, p));
        p = _mm_add_pd(splat(P2), _mm_mul_pd(rr, p));
        p = _mm_add_pd(splat(P1), _mm_mul_pd(rr, p));
        let c = _mm_sub_pd(r, _mm_mul_pd(rr, p));
        let quotient = _mm_div_pd(_mm_mul_pd(r, c), _mm_sub_pd(splat(2.0), c));
        let e = _mm_add_pd(splat(1.0), _mm_add_pd(_mm_sub_pd(quotient, lo), hi));
        // 2^k from its exponent bits, k + 1023 in [1, 2045]: a normal number; 2^0 = 1.
        let biased = _mm_add_epi32(_mm_cvttpd_epi32(k), _mm_set1_epi32(1023));
        let scale = _mm_castsi128_pd(_mm_slli_epi64(_mm_unpacklo_epi32(biased, _mm_setzero_si128()), 52));
        let mut y = [0.0; 2];
        _mm_storeu_pd(y.as_mut_ptr(), _mm_mul_pd(e, scale));
        let apart = _mm_movemask_pd(in_range) ^ 0b11;
        for (i, out) in y.iter_mut().enumerate() {
            if apart & (1 << i) != 0 {
                *out = libm::exp(x[i]);
            }
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_lanes_is_libm_exp_bit_for_bit() {
        // Every branch of libm's exp and both sides of its edges, then a sweep of the range
        // (a simple xorshift: this crate has no RNG), four values a call, so that each
        // lane of both pairs meets all kinds.
        let mut values = vec![0.0, -0.0, 1.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MIN_POSITIVE];
        for edge in [0x3e30_0000u64, 0x3fd6_2e42, 0x3ff0_a2b2, 0x4086_232b] {
            for bits in [(edge << 32) - 1, edge << 32, (edge << 32) + 1, (edge + 1) << 32] {
                values.extend([f64::from_bits(bits), -f64::from_bits(bits)]);
            }
        }
        values.extend([708.39, 709.78, 709.79, -708.39, -708.4, -745.13, -745.14, 1e-300, 1e300]);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for i in 0..2_000_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let unit = (state >> 11) as f64 / (1u64 << 53) as f64;
            values.push(match i % 4 {
                0 => (unit - 0.5) * 1500.0,
                1 => (unit - 0.5) * 20.0,
                2 => (unit - 0.5) * 1.5,
                _ => f64::from_bits(state), // any bit pattern: tiny, huge, NaN
            });
        }
        for chunk in values.chunks_exact(4) {
            let lanes: [f64; 4] = chunk.try_into().unwrap();
            for (got, &v) in exp_lanes(lanes).iter().zip(chunk) {
                let want = libm::exp(v);
                assert!(
                    got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                    "exp({v:e}): {got:e} against libm's {want:e}"
                );
            }
        }
        for a in Activation::ALL {
            for chunk in values.chunks_exact(3).take(100_000) {
                let lanes: [f64; 3] = chunk.try_into().unwrap();
                for (got, &v) in a.apply_lanes(lanes).iter().zip(chunk) {
                    let want = a.apply(v);
                    assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "{a:?}({v:e})");
                }
            }
        }
    }

    #[test]
    fn known_values() {
        assert_eq!(Activation::TwoTanh.apply(0.0), 0.0);
        assert!((Activation::TwoTanh.apply(10.0) - 2.0).abs() < 1e-6);
        assert_eq!(Activation::SteepSigmoid.apply(0.0), 0.5);
        assert!(Activation::SteepSigmoid.apply(1.0) > Activation::Sigmoid.apply(1.0));
        assert_eq!(Activation::Relu.apply(-3.0), 0.0);
        assert_eq!(Activation::Identity.apply(-3.0), -3.0);
        assert!((Activation::Tanh.apply(0.5) - 0.5f64.tanh()).abs() < 1e-15);
    }

    #[test]
    fn names_round_trip_through_serde() {
        for a in Activation::ALL {
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(json, format!("\"{}\"", a.name()));
            let back: Activation = serde_json::from_str(&json).unwrap();
            assert_eq!(back, a);
        }
    }
}
