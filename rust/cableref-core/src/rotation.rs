//! Rotations and the pose-error algebra of the referencing procedure (paper section 3.2).
//!
//! Orientation convention (docs/DESIGN.md, paper 3.2): `R = Rz(c) Ry(b) Rx(a)`, rotations about the
//! *fixed* axes x, then y, then z of H_O. That is exactly nalgebra's roll-pitch-yaw
//! (`Rotation3::from_euler_angles(roll = a, pitch = b, yaw = c)`), so nalgebra does the work.

use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};

use crate::atan::atan2;
use crate::error::{check_finite, Error, Result};

/// A platform pose `[x, y, z, a, b, c]` (m, rad).
pub type Pose = [f64; 6];

/// `R = Rz(c) Ry(b) Rx(a)` from the fixed-axis triplet `[a, b, c]`.
#[inline]
pub fn matrix_from_euler(abc: [f64; 3]) -> Rotation3<f64> {
    Rotation3::from_euler_angles(abc[0], abc[1], abc[2])
}

/// The fixed-axis triplet `[a, b, c]` of a rotation, with `b` in `[-pi/2, pi/2]`.
#[inline]
pub fn euler_from_rotation(r: &Rotation3<f64>) -> [f64; 3] {
    let (a, b, c) = r.euler_angles();
    [a, b, c]
}

/// The fixed-axis triplet `[a, b, c]` of a rotation matrix given row-major, away from gimbal lock
/// (`|R_20| < 1`): `a = atan2(R_21, R_22)`, `b = atan2(-R_20, |(R_00, R_10)|)`,
/// `c = atan2(R_10, R_00)`, by the branch-free `atan2` of `crate::atan`, so that batches
/// vectorise it. The same angles as nalgebra's `euler_angles` to about 1e-15 rad.
#[inline(always)]
pub(crate) fn euler_regular(m: &[f64; 9]) -> [f64; 3] {
    let cb = (m[0] * m[0] + m[3] * m[3]).sqrt();
    [atan2(m[7], m[8]), atan2(-m[6], cb), atan2(m[3], m[0])]
}

/// `euler_regular`, or nalgebra's convention at gimbal lock.
#[inline]
pub(crate) fn euler_from_rows(m: &[f64; 9]) -> [f64; 3] {
    if m[6].abs() < 1.0 {
        euler_regular(m)
    } else {
        euler_from_rotation(&Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(
            m,
        )))
    }
}

/// Check that a 3 x 3 matrix is a proper rotation (orthonormal to `tol`, determinant +1).
pub fn rotation_from_matrix(what: &str, m: &Matrix3<f64>, tol: f64) -> Result<Rotation3<f64>> {
    check_finite(what, m.as_slice())?;
    let ortho = (m.transpose() * m - Matrix3::identity()).amax();
    if ortho > tol {
        return Err(Error::Input(format!(
            "{what}: not a rotation matrix (|R^T R - I| = {ortho:.3e} > {tol:.1e})"
        )));
    }
    if m.determinant() < 0.0 {
        return Err(Error::Input(format!(
            "{what}: determinant is negative (a reflection, not a rotation)"
        )));
    }
    Ok(Rotation3::from_matrix_unchecked(*m))
}

/// Euler triplet of a matrix that must be a rotation.
pub fn euler_from_matrix(m: &Matrix3<f64>) -> Result<[f64; 3]> {
    Ok(euler_from_rotation(&rotation_from_matrix("R", m, 1e-6)?))
}

/// Elementary rotation about axis `k` (0 = x, 1 = y, 2 = z) of H_O by `angle`.
pub fn elementary(k: usize, angle: f64) -> Result<Rotation3<f64>> {
    let axis = match k {
        0 => Vector3::x_axis(),
        1 => Vector3::y_axis(),
        2 => Vector3::z_axis(),
        _ => {
            return Err(Error::Input(format!(
                "axis must be 0, 1 or 2 (x, y, z), got {k}"
            )))
        }
    };
    Ok(Rotation3::from_axis_angle(&axis, angle))
}

/// Rotation vector (axis times angle, the matrix logarithm) of a rotation.
///
/// Through the unit quaternion `(w, v)` as `2 atan2(|v|, w) v / |v|`: exact for tiny angles, where
/// nalgebra's `Rotation3::scaled_axis` (an `acos` of the trace) loses them or returns NaN.
pub fn log(r: &Rotation3<f64>) -> Vector3<f64> {
    let q = UnitQuaternion::from_rotation_matrix(r);
    let v0: Vector3<f64> = q.vector().into_owned();
    let (w, v) = if q.w < 0.0 { (-q.w, -v0) } else { (q.w, v0) };
    let n = v.norm();
    if n < 1e-300 {
        return Vector3::zeros();
    }
    v * (2.0 * n.atan2(w) / n)
}

/// Rotation from a rotation vector (the matrix exponential).
#[inline]
pub fn exp(v: &Vector3<f64>) -> Rotation3<f64> {
    Rotation3::new(*v)
}

/// Unit quaternion `[w, x, y, z]` of a rotation.
pub fn quaternion_from_rotation(r: &Rotation3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(r);
    [q.w, q.i, q.j, q.k]
}

/// Rotation of a quaternion `[w, x, y, z]` (normalised here; zero is refused).
pub fn rotation_from_quaternion(q: [f64; 4]) -> Result<Rotation3<f64>> {
    check_finite("quaternion", &q)?;
    let qq = nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]);
    if qq.norm() < 1e-12 {
        return Err(Error::Input("quaternion: zero norm".into()));
    }
    Ok(Unit::new_normalize(qq).to_rotation_matrix())
}

/// The error between the measured and the stored relative pose (paper eqs. 6 to 9).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseError {
    /// `E = R_og R_gp R_gp*^T R_og^T` (eq. 7): maps the target orientation of P' onto the current.
    pub e: Rotation3<f64>,
    /// Euler triplet of `E^T`, the rotation that brings P' back to the target (eq. 10).
    pub euler_et: [f64; 3],
    /// `dc_O = R_og (c - c*)` (eqs. 8, 9), in H_O.
    pub dc_o: Vector3<f64>,
}

/// Eqs. 6 to 9: the orientation error `E` and the position error `dc_O` from the measured
/// `(c, R_gp)` and the stored `(c*, R_gp*)`, with only `R_og` known.
pub fn pose_error(
    r_og: &Rotation3<f64>,
    r_gp: &Rotation3<f64>,
    r_gp_star: &Rotation3<f64>,
    c: &Vector3<f64>,
    c_star: &Vector3<f64>,
) -> PoseError {
    let b = r_gp * r_gp_star.inverse(); // eq. 6
    let e = r_og * b * r_og.inverse(); // eq. 7
    let dc_o = r_og * (c - c_star); // eqs. 8 and 9
    PoseError {
        e,
        euler_et: euler_from_rotation(&e.inverse()),
        dc_o,
    }
}

/// The rotation `R` (det +1) maximising `tr(R^T H)` for a correlation matrix `H`: with
/// `H = sum w_i b_i a_i^T` it minimises `sum w_i |R a_i - b_i|^2` (Kabsch; the sign of the last
/// singular vector is flipped when `U V^T` is a reflection). `None` when the SVD fails.
///
/// The one implementation of the orthogonal fit: [`kabsch`] (R_og from probe moves) and the
/// Broyden refit of `Q` (whose prior adds `I` to `H`) both end here.
pub fn rotation_maximising(h: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    Some(u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt)
}

/// Weighted Kabsch fit: the rotation `R` (det +1) minimising `sum w_i |R observed_i -
/// commanded_i|^2` (unit weights when `weights` is `None`). The vectors are used as given
/// (centre point sets first).
///
/// Refused: different lengths, non-finite or negative values, and vectors that do not span at
/// least a plane (the second singular value of `H` below `1e-6` of the first): a rotation about
/// their common line would be undetermined.
pub fn kabsch(
    observed: &[Vector3<f64>],
    commanded: &[Vector3<f64>],
    weights: Option<&[f64]>,
) -> Result<Rotation3<f64>> {
    if observed.len() != commanded.len() {
        return Err(Error::Input(format!(
            "kabsch: {} observed against {} commanded vectors",
            observed.len(),
            commanded.len()
        )));
    }
    if let Some(w) = weights {
        if w.len() != observed.len() {
            return Err(Error::Input(format!(
                "kabsch: {} weights for {} vectors",
                w.len(),
                observed.len()
            )));
        }
        check_finite("kabsch: weights", w)?;
        if let Some(i) = w.iter().position(|v| *v < 0.0) {
            return Err(Error::Input(format!(
                "kabsch: weights[{i}] is negative ({})",
                w[i]
            )));
        }
    }
    for (what, vs) in [("observed", observed), ("commanded", commanded)] {
        for (i, v) in vs.iter().enumerate() {
            check_finite(&format!("kabsch: {what}[{i}]"), v.as_slice())?;
        }
    }
    // R maps observed onto commanded: H = sum w commanded observed^T.
    let mut h = Matrix3::zeros();
    for (i, (b, a)) in observed.iter().zip(commanded).enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        h += a * b.transpose() * w;
    }
    let mut s: Vec<f64> = h.singular_values().iter().copied().collect();
    s.sort_by(|x, y| y.total_cmp(x));
    if !(s[0] > 0.0 && s[1] > 1e-6 * s[0]) {
        return Err(Error::Input(
            "kabsch: the displacements do not span a plane (degenerate probes)".into(),
        ));
    }
    let r = rotation_maximising(&h).ok_or_else(|| Error::Input("kabsch: SVD failed".into()))?;
    Ok(Rotation3::from_matrix_unchecked(r))
}

/// Split a pose into position and rotation.
#[inline]
pub fn pose_parts(x: &Pose) -> (Vector3<f64>, Rotation3<f64>) {
    (
        Vector3::new(x[0], x[1], x[2]),
        matrix_from_euler([x[3], x[4], x[5]]),
    )
}

/// Join position and rotation into a pose.
#[inline]
pub fn pose_from_parts(r: &Vector3<f64>, rot: &Rotation3<f64>) -> Pose {
    let e = euler_from_rotation(rot);
    [r.x, r.y, r.z, e[0], e[1], e[2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn rx(t: f64) -> Matrix3<f64> {
        Matrix3::new(1.0, 0.0, 0.0, 0.0, t.cos(), -t.sin(), 0.0, t.sin(), t.cos())
    }
    fn ry(t: f64) -> Matrix3<f64> {
        Matrix3::new(t.cos(), 0.0, t.sin(), 0.0, 1.0, 0.0, -t.sin(), 0.0, t.cos())
    }
    fn rz(t: f64) -> Matrix3<f64> {
        Matrix3::new(t.cos(), -t.sin(), 0.0, t.sin(), t.cos(), 0.0, 0.0, 0.0, 1.0)
    }

    #[test]
    fn convention_is_rz_ry_rx() {
        let (a, b, c) = (0.3, -0.2, 1.1);
        let m = matrix_from_euler([a, b, c]);
        assert_relative_eq!(*m.matrix(), rz(c) * ry(b) * rx(a), epsilon = 1e-15);
    }

    #[test]
    fn e_transpose_of_known_pair() {
        // Target orientation of P' in G: identity; current: rotated 0.5 deg about x of G.
        // With R_og a quarter turn about z, the x axis of G is the y axis of O, so E^T must be a
        // rotation of -0.5 deg about y of O.
        let r_og = elementary(2, std::f64::consts::FRAC_PI_2).unwrap();
        let r_gp = elementary(0, 0.5f64.to_radians()).unwrap();
        let err = pose_error(
            &r_og,
            &r_gp,
            &Rotation3::identity(),
            &Vector3::new(0.001, 0.0, 0.0),
            &Vector3::zeros(),
        );
        assert_relative_eq!(err.euler_et[0], 0.0, epsilon = 1e-12);
        assert_relative_eq!(err.euler_et[1], -0.5f64.to_radians(), epsilon = 1e-12);
        assert_relative_eq!(err.euler_et[2], 0.0, epsilon = 1e-12);
        // c moved 1 mm along x of G = y of O.
        assert_relative_eq!(err.dc_o, Vector3::new(0.0, 0.001, 0.0), epsilon = 1e-15);
    }

    #[test]
    fn rejects_non_rotations() {
        let mut m = Matrix3::identity();
        m[(0, 0)] = -1.0;
        assert!(euler_from_matrix(&m).is_err());
        m[(0, 0)] = 1.1;
        assert!(euler_from_matrix(&m).is_err());
        assert!(elementary(3, 0.1).is_err());
        assert!(rotation_from_quaternion([0.0; 4]).is_err());
    }

    #[test]
    fn kabsch_recovers_a_rotation_and_refuses_bad_input() {
        let r = matrix_from_euler([0.4, -0.3, 1.2]);
        let commanded: Vec<Vector3<f64>> = [[1.0, 0.2, -0.3], [-0.4, 1.0, 0.5], [0.3, -0.2, 0.9]]
            .iter()
            .map(|v| Vector3::from(*v))
            .collect();
        // observed = R^T commanded, so R observed = commanded
        let observed: Vec<Vector3<f64>> = commanded.iter().map(|a| r.inverse() * a).collect();
        let got = kabsch(&observed, &commanded, None).unwrap();
        assert_relative_eq!(*got.matrix(), *r.matrix(), epsilon = 1e-12);
        // two vectors span a plane: enough, and det +1 (not the reflection)
        let two = kabsch(&observed[..2], &commanded[..2], Some(&[1.0, 2.0])).unwrap();
        assert_relative_eq!(two.matrix().determinant(), 1.0, epsilon = 1e-12);
        assert_relative_eq!(*two.matrix(), *r.matrix(), epsilon = 1e-12);
        // weights: an outlier with zero weight changes nothing
        let mut bad = observed.clone();
        bad[2] = Vector3::new(5.0, 5.0, 5.0);
        let w = kabsch(&bad, &commanded, Some(&[1.0, 1.0, 0.0])).unwrap();
        assert_relative_eq!(*w.matrix(), *r.matrix(), epsilon = 1e-12);
        assert!(kabsch(&observed[..1], &commanded[..1], None).is_err());
        assert!(kabsch(&observed[..2], &commanded, None).is_err());
        assert!(kabsch(&observed, &commanded, Some(&[1.0, 1.0])).is_err());
        assert!(kabsch(&observed, &commanded, Some(&[1.0, -1.0, 1.0])).is_err());
        bad[0][1] = f64::NAN;
        assert!(kabsch(&bad, &commanded, None).is_err());
    }

    #[test]
    fn euler_regular_matches_nalgebra_and_falls_back_at_gimbal_lock() {
        for k in 0..2000 {
            let t = k as f64 * 0.001;
            let abc = [
                (t * 7.0).sin() * 3.1,
                (t * 3.0).cos() * 1.55,
                (t * 11.0).sin() * 3.1,
            ];
            let r = matrix_from_euler(abc);
            let m = r.matrix();
            let rows = [
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(1, 0)],
                m[(1, 1)],
                m[(1, 2)],
                m[(2, 0)],
                m[(2, 1)],
                m[(2, 2)],
            ];
            let got = euler_from_rows(&rows);
            let want = euler_from_rotation(&r);
            for i in 0..3 {
                assert!(
                    (got[i] - want[i]).abs() < 2e-14,
                    "{abc:?}: {got:?} vs {want:?}"
                );
            }
        }
        let lock = Rotation3::from_euler_angles(0.3, std::f64::consts::FRAC_PI_2, 0.0);
        let m = lock.matrix();
        let mut rows = [0.0; 9];
        for k in 0..9 {
            rows[k] = m[(k / 3, k % 3)];
        }
        rows[6] = -1.0; // exactly at the lock
        let want = euler_from_rotation(&Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(
            &rows,
        )));
        assert_eq!(euler_from_rows(&rows), want);
    }

    proptest! {
        #[test]
        fn euler_round_trip(a in -3.1f64..3.1, b in -1.5f64..1.5, c in -3.1f64..3.1) {
            let e = euler_from_rotation(&matrix_from_euler([a, b, c]));
            prop_assert!((e[0] - a).abs() < 1e-12 && (e[1] - b).abs() < 1e-12 && (e[2] - c).abs() < 1e-12);
        }

        #[test]
        fn log_of_tiny_rotations(e in -20.0f64..-3.0, k in 0usize..3) {
            let angle = 10f64.powf(e);
            let base = matrix_from_euler([0.05, -0.05, 0.2]);
            let r = elementary(k, angle).unwrap() * base;
            let v = log(&(r * base.inverse()));
            prop_assert!(v.iter().all(|x| x.is_finite()));
            prop_assert!((v[k] - angle).abs() <= 1e-15 + 1e-9 * angle);
        }

        #[test]
        fn quaternion_and_log_round_trip(a in -3.1f64..3.1, b in -1.5f64..1.5, c in -3.1f64..3.1) {
            let r = matrix_from_euler([a, b, c]);
            let q = rotation_from_quaternion(quaternion_from_rotation(&r)).unwrap();
            prop_assert!((q.matrix() - r.matrix()).amax() < 1e-12);
            let back = exp(&log(&r));
            prop_assert!((back.matrix() - r.matrix()).amax() < 1e-12);
        }

        #[test]
        fn e_is_identity_at_target(a in -3.0f64..3.0, b in -1.4f64..1.4, c in -3.0f64..3.0,
                                   d in -3.0f64..3.0) {
            let r_og = matrix_from_euler([d, 0.2, -d]);
            let r_gp = matrix_from_euler([a, b, c]);
            let v = Vector3::new(a, b, c);
            let err = pose_error(&r_og, &r_gp, &r_gp, &v, &v);
            prop_assert!(err.euler_et.iter().all(|x| x.abs() < 1e-12));
            prop_assert!(err.dc_o.amax() < 1e-15);
        }
    }
}
