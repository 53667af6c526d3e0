//! `sin` and `cos` of one angle together, for the kinematics' hot path.
//!
//! Why not `f64::sin_cos`: glibc's `sincos` costs about 130 instructions a call, and a control
//! step makes three of them (one per link): a quarter of the step. The angles here are joint and
//! pitch angles, a few radians, so a short argument reduction suffices: `x = k pi/2 + r` with
//! `|r| <= pi/4`, `pi/2` split in three parts (Cody and Waite) so that `k * part` is exact for
//! `|k| < 2^20`; then the Taylor polynomials of degree 15 (sin) and 16 (cos), whose truncation
//! errors on `[-pi/4, pi/4]` are below 5e-17, evaluated by Estrin's scheme (a shallow tree of
//! multiply-adds, not a long Horner chain), and the quadrant of `k`. The result is within a few
//! units in the last place of `f64::sin_cos` (property tests below). Outside `|x| <= 1e5`, and
//! for NaN and infinities, it falls back to `f64::sin_cos`.

/// `(sin x, cos x)`.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x == 0.0 {
        // Exact, sign of zero kept; frequent for the pitch of a level floater.
        return (x, 1.0);
    }
    // NaN-safe: NaN fails `in_range` too.
    let in_range = x.abs() <= 1.0e5;
    if !in_range {
        return x.sin_cos();
    }
    // Round x * 2/pi to the nearest integer without a libm call: adding 1.5 * 2^52 leaves the
    // integer in the low mantissa bits (valid for |x * 2/pi| < 2^51).
    const ROUNDER: f64 = 6_755_399_441_055_744.0;
    // pi/2 = PIO2_1 + PIO2_2 + PIO2_3; the first two have 33 significant bits.
    const PIO2_1: f64 = 1.570_796_326_734_125_6;
    const PIO2_2: f64 = 6.077_100_506_303_966e-11;
    const PIO2_3: f64 = 2.022_266_248_795_950_6e-21;
    let t = x * std::f64::consts::FRAC_2_PI + ROUNDER;
    let quadrant = t.to_bits() & 3;
    let k = t - ROUNDER;
    let r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3;

    // sin r = r + r^3 P(r^2), P = S1 + S2 z + ... + S7 z^6, S_n = (-1)^n / (2n+1)!
    // cos r = 1 + r^2 Q(r^2), Q = C1 + C2 z + ... + C8 z^7, C_n = (-1)^n / (2n)!
    const S1: f64 = -0.166_666_666_666_666_66;
    const S2: f64 = 0.008_333_333_333_333_333;
    const S3: f64 = -0.000_198_412_698_412_698_4;
    const S4: f64 = 2.755_731_922_398_589_3e-6;
    const S5: f64 = -2.505_210_838_544_172e-8;
    const S6: f64 = 1.605_904_383_682_161_3e-10;
    const S7: f64 = -7.647_163_731_819_816e-13;
    const C1: f64 = -0.5;
    const C2: f64 = 0.041_666_666_666_666_664;
    const C3: f64 = -0.001_388_888_888_888_889;
    const C4: f64 = 2.480_158_730_158_73e-5;
    const C5: f64 = -2.755_731_922_398_589e-7;
    const C6: f64 = 2.087_675_698_786_81e-9;
    const C7: f64 = -1.147_074_559_772_972_5e-11;
    const C8: f64 = 4.779_477_332_387_385e-14;
    let z = r * r;
    let z2 = z * z;
    let z4 = z2 * z2;
    // Estrin: pair the terms, then combine the pairs with z^2 and z^4.
    let p = ((S1 + S2 * z) + (S3 + S4 * z) * z2) + ((S5 + S6 * z) + S7 * z2) * z4;
    let q = ((C1 + C2 * z) + (C3 + C4 * z) * z2) + ((C5 + C6 * z) + (C7 + C8 * z) * z2) * z4;
    let s = r + r * z * p;
    let c = 1.0 + z * q;
    match quadrant {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn check(x: f64) -> Result<(), TestCaseError> {
        let (s, c) = sin_cos(x);
        let (s0, c0) = x.sin_cos();
        // A few ulps of 1, plus the reduction's error growing with |x|.
        let tol = 4e-16 + 1e-20 * x.abs();
        prop_assert!((s - s0).abs() <= tol, "sin({x}) = {s}, std {s0}");
        prop_assert!((c - c0).abs() <= tol, "cos({x}) = {c}, std {c0}");
        Ok(())
    }

    proptest! {
        #[test]
        fn matches_std_on_joint_angles(x in -20.0f64..20.0) {
            check(x)?;
        }

        #[test]
        fn matches_std_on_large_angles(x in -1.0e5f64..1.0e5) {
            check(x)?;
        }

        #[test]
        fn stays_on_the_unit_circle(x in -20.0f64..20.0) {
            let (s, c) = sin_cos(x);
            prop_assert!((s * s + c * c - 1.0).abs() <= 4e-16);
        }
    }

    #[test]
    fn exact_at_zero_and_close_at_quadrant_edges() {
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        let q = std::f64::consts::FRAC_PI_4;
        for k in -12..=12 {
            for dx in [-1e-12, 0.0, 1e-12] {
                check(k as f64 * q + dx).unwrap();
            }
        }
        // Small angles keep their relative accuracy (sin x ~ x).
        let (s, _) = sin_cos(1e-10);
        assert!((s - 1e-10).abs() <= 1e-26);
    }

    #[test]
    fn non_finite_and_huge_fall_back_to_std() {
        assert!(sin_cos(f64::NAN).0.is_nan());
        assert!(sin_cos(f64::INFINITY).1.is_nan());
        let x = 1.0e9;
        assert_eq!(sin_cos(x), x.sin_cos());
    }
}
