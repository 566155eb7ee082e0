//! The arctangent without a libm call: Cephes' rational approximation after range reduction,
//! about 1e-16 relative, inline and free of branches (selects only) so that the lane kernel
//! (`crate::lanes`) vectorises it. A libm `atan` call cost a third of a sampled move, and
//! `atan2` a sixth.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};

/// `atan(x) = x + x z P(z) / Q(z)`, `z = x^2`, on [0, tan(pi/8)] (Cephes atan.c).
const P: [f64; 5] = [
    -8.750_608_600_031_904e-1,
    -1.615_753_718_733_365e1,
    -7.500_855_792_314_705e1,
    -1.228_866_684_490_136e2,
    -6.485_021_904_942_025e1,
];
const Q: [f64; 5] = [
    2.485_846_490_142_306e1,
    1.650_270_098_316_988e2,
    4.328_810_604_912_903e2,
    4.853_903_996_359_137e2,
    1.945_506_571_482_614e2,
];
/// tan(3 pi / 8), and the part of pi / 2 that an f64 does not hold.
const TAN_3PI_8: f64 = 2.414_213_562_373_095;
const PI_2_LOW: f64 = 6.123_233_995_736_766e-17;

/// `atan(ay / ax)` in [0, pi/2] for `ax, ay >= 0` (0 when both are 0). The ratio is reduced to
/// [0, tan(pi/8)] with one division: `atan t = pi/2 - atan(1/t)` above tan(3 pi/8) and
/// `pi/4 + atan((t-1)/(t+1))` above 0.66.
#[inline(always)]
fn first_quadrant(ax: f64, ay: f64) -> f64 {
    let big = ay > TAN_3PI_8 * ax;
    let mid = ay > 0.66 * ax;
    let num = if big {
        -ax
    } else if mid {
        ay - ax
    } else {
        ay
    };
    let den = if big {
        ay
    } else if mid {
        ay + ax
    } else {
        ax
    };
    let base = if big {
        FRAC_PI_2
    } else if mid {
        FRAC_PI_4
    } else {
        0.0
    };
    let low = if big {
        PI_2_LOW
    } else if mid {
        0.5 * PI_2_LOW
    } else {
        0.0
    };
    let x = if den > 0.0 { num / den } else { 0.0 };
    let z = x * x;
    let p = (((P[0] * z + P[1]) * z + P[2]) * z + P[3]) * z + P[4];
    let q = ((((z + Q[0]) * z + Q[1]) * z + Q[2]) * z + Q[3]) * z + Q[4];
    base + (x * (z * p / q) + x + low)
}

/// `atan2(y, x)` in [-pi, pi] (positive for y = -0, 0 for (0, 0)).
#[inline(always)]
pub(crate) fn atan2(y: f64, x: f64) -> f64 {
    let a = first_quadrant(x.abs(), y.abs());
    let r = if x >= 0.0 { a } else { PI - a };
    if y < 0.0 {
        -r
    } else {
        r
    }
}

/// The argument of `re + i im` in `[0, 2 pi)` (a pulley's wrap angle lies in `[0, 3 pi / 2]`).
#[inline(always)]
pub(crate) fn wrap_angle(re: f64, im: f64) -> f64 {
    let a = first_quadrant(re.abs(), im.abs());
    let upper = im >= 0.0;
    if re >= 0.0 {
        if upper {
            a
        } else {
            TAU - a
        }
    } else if upper {
        PI - a
    } else {
        PI + a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Units in the last place between two angles.
    fn ulps(a: f64, b: f64) -> f64 {
        (a - b).abs() / (f64::EPSILON * a.abs().max(b.abs()).max(f64::MIN_POSITIVE))
    }

    #[test]
    fn atan2_within_two_ulps_of_libm() {
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for k in 0..n {
            let t = -PI + TAU * (k as f64 + 0.5) / n as f64;
            let (y, x) = t.sin_cos();
            for scale in [1e-3, 1.0, 7.5e2] {
                let (y, x) = (y * scale, x * scale);
                worst = worst.max(ulps(atan2(y, x), y.atan2(x)));
            }
        }
        // ratios near the reduction's seams (0.66, tan(3 pi/8)) and tiny ones
        for x in [0.66, TAN_3PI_8, 1.0, 1e-300, 1e-8, 1e8] {
            for d in [-1e-15, 0.0, 1e-15] {
                let y = x * (1.0 + d);
                worst = worst.max(ulps(atan2(y, 1.0), y.atan()));
            }
        }
        assert!(worst <= 2.0, "worst {worst} ulp");
    }

    #[test]
    fn atan2_at_the_axes_and_signs() {
        assert_eq!(atan2(0.0, 0.0), 0.0);
        assert_eq!(atan2(0.0, 1.0), 0.0);
        assert_eq!(atan2(1.0, 0.0), FRAC_PI_2);
        assert_eq!(atan2(-1.0, 0.0), -FRAC_PI_2);
        assert_eq!(atan2(0.0, -1.0), PI);
        assert!((atan2(-1e-300, -1.0) + PI).abs() < 1e-15);
        assert!(atan2(f64::NAN, 1.0).is_nan());
    }

    #[test]
    fn wrap_angle_is_the_argument_in_zero_two_pi() {
        for k in 0..7200 {
            let t = k as f64 * TAU / 7200.0;
            let (im, re) = t.sin_cos();
            let want = im.atan2(re).rem_euclid(TAU);
            let got = wrap_angle(re * 3.0, im * 3.0);
            assert!((0.0..TAU).contains(&got), "{t}: {got}");
            let d = (got - want).abs();
            assert!(
                d < 4e-16 * TAU || (d - TAU).abs() < 1e-15,
                "{t}: {got} vs {want}"
            );
        }
        assert_eq!(wrap_angle(0.0, 2.0), FRAC_PI_2);
        assert_eq!(wrap_angle(0.0, -2.0), 1.5 * PI);
        assert_eq!(wrap_angle(-2.0, 0.0), PI);
    }
}
