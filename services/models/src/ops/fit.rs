//! tract's f32 sigmoid and tanh fits (`tract_linalg::generic::{ssigmoid, stanh}`, 0.23.10), as
//! inlinable functions.
//!
//! tract's own are plain `pub fn`s: across the crate boundary they stay scalar calls, so the LSTM's
//! gate loops, compiled for AVX2 or AVX-512 (see [`crate::lstm`]), could not vectorise through them.
//! These are the same rational minimax fits, clamp for clamp and coefficient for coefficient, evaluated
//! in the same order (Rust does not contract `a * b + c` into a fused multiply-add), so they return the
//! same bits — which `the_fits_equal_tracts_bit_for_bit` checks.

#![allow(clippy::excessive_precision)]

/// Horner evaluation of `x · p(x²) / q(x²)` with `p` and `q` given highest coefficient first.
#[inline(always)]
fn odd_rational(x: f32, p: &[f32; 7], q: &[f32; 4]) -> f32 {
    let x2 = x * x;
    let mut num = p[0];
    for &a in &p[1..] {
        num = x2 * num + a;
    }
    let num = num * x;
    let mut den = q[0];
    for &b in &q[1..] {
        den = x2 * den + b;
    }
    num / den
}

/// The logistic sigmoid, as tract fits it: `sigmoid(x) − 0.5` on `[−14.5, 14.5]`, plus 0.5.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    const LIMIT: f32 = 14.5;
    const P: [f32; 7] = [
        -4.433153405e-18,
        1.169974371e-14,
        -1.875289645e-11,
        4.257889523e-8,
        0.00004811817576,
        0.008163842030,
        0.2499999971,
    ];
    const Q: [f32; 4] = [3.922935744e-6, 0.001524872358, 0.1159886749, 1.0];
    odd_rational(x.clamp(-LIMIT, LIMIT), &P, &Q) + 0.5
}

/// The hyperbolic tangent, as tract fits it on `[−7.5, 7.5]`.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    const LIMIT: f32 = 7.5;
    const P: [f32; 7] = [
        -8.488492677e-14,
        5.277853000e-11,
        -2.022500419e-8,
        0.00001115424833,
        0.003103950131,
        0.1308400453,
        0.9999999934,
    ];
    const Q: [f32; 4] = [0.0002546136580, 0.02449515379, 0.4641733162, 1.0];
    odd_rational(x.clamp(-LIMIT, LIMIT), &P, &Q)
}

#[cfg(test)]
mod tests {
    use tract_onnx::tract_hir::tract_core::tract_linalg::generic::{
        sigmoid::ssigmoid, tanh::stanh,
    };

    #[test]
    fn the_fits_equal_tracts_bit_for_bit() {
        // A dense sweep over and beyond both clamps, the special values, and every exponent's edges.
        let mut xs: Vec<f32> = (-400_000..=400_000).map(|i| i as f32 * 5e-5).collect();
        xs.extend([
            0.0,
            -0.0,
            f32::MIN_POSITIVE,
            1e-30,
            7.5,
            -7.5,
            14.5,
            -14.5,
            1e30,
            -1e30,
        ]);
        xs.extend([f32::INFINITY, f32::NEG_INFINITY]);
        for x in xs {
            assert_eq!(
                super::sigmoid(x).to_bits(),
                ssigmoid(x).to_bits(),
                "sigmoid({x})"
            );
            assert_eq!(super::tanh(x).to_bits(), stanh(x).to_bits(), "tanh({x})");
        }
        assert!(super::sigmoid(f32::NAN).is_nan() && super::tanh(f32::NAN).is_nan());
    }
}
