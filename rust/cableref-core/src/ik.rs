//! Inverse kinematics with swivelling pulleys (paper eq. 2; docs/DESIGN.md steps 1 to 5), which is the
//! point-anchor model of eq. 1 when the pulley radius is zero.

use nalgebra::{DMatrix, Matrix3, Vector3};

use crate::error::{check_finite, Error, Result};
use crate::geometry::{Cable, Robot};
use crate::rotation::{matrix_from_euler, Pose};

/// Below this distance from the swivel axis (m) the swivel angle is undefined: the pose is refused.
const MIN_RHO: f64 = 1e-9;

/// Batches of at least this many poses are spread over the cores.
const PARALLEL_BATCH: usize = 2048;

/// Everything IK knows about one pose.
#[derive(Debug, Clone, PartialEq)]
pub struct IkDetails {
    /// Cable lengths `L_i = r_p beta_i + l_f,i` (m).
    pub lengths: Vec<f64>,
    /// Free (straight) lengths `l_f,i` (m).
    pub free_lengths: Vec<f64>,
    /// Swivel angles `gamma_i` (rad) about each pulley axis, from its zero direction.
    pub swivel_angles: Vec<f64>,
    /// Wrap angles `beta_i` (rad) of the cable on each pulley.
    pub wrap_angles: Vec<f64>,
    /// Leave points `C_i` in H_O, where the cable leaves its pulley.
    pub leave_points: Vec<Vector3<f64>>,
    /// Platform anchor points `p_i = r + R b_i` in H_O.
    pub platform_points: Vec<Vector3<f64>>,
    /// Unit cable directions `u_i = (C_i - p_i) / l_f,i`, from the platform towards the pulley.
    pub directions: Vec<Vector3<f64>>,
    /// Whether every length lies within its cable's limits.
    pub within_limits: bool,
}

/// One cable's geometry at one platform point (steps 1 to 5 of docs/DESIGN.md).
#[derive(Debug, Clone, Copy)]
pub(crate) struct CableState {
    pub length: f64,
    pub free_length: f64,
    pub swivel: f64,
    pub wrap: f64,
    pub leave: Vector3<f64>,
    pub direction: Vector3<f64>,
}

#[inline]
fn check_pose(pose: &Pose) -> Result<()> {
    check_finite("pose", pose)
}

/// Shared by the fast path and the detailed one: `(v, rho, d^2, l_f)` or the reason it fails.
#[inline(always)]
fn pulley_coords(i: usize, c: &Cable, p: &Vector3<f64>) -> Result<(Vector3<f64>, f64, f64, f64)> {
    let r_p = c.pulley_radius;
    let v = c.pulley_frame.tr_mul(&(p - c.base));
    let rho = (v.x * v.x + v.y * v.y).sqrt();
    if r_p > 0.0 && rho < MIN_RHO {
        return Err(Error::Kinematics(format!(
            "cable {i}: platform point on the pulley's swivel axis (swivel angle undefined)"
        )));
    }
    let e = rho - r_p;
    let d2 = e * e + v.z * v.z;
    let lf2 = d2 - r_p * r_p;
    // A finite pose far enough out (|x| ~ 1e154 m) overflows d^2: refused here, or the lengths
    // come out inf or NaN and poison everything downstream (JSON output, the PLC's set-points).
    if !d2.is_finite() {
        return Err(Error::Kinematics(format!(
            "cable {i}: platform point out of range (distance to the anchor overflows)"
        )));
    }
    if lf2 <= 0.0 || d2 <= 0.0 {
        return Err(Error::Kinematics(format!(
            "cable {i}: platform point at or inside the pulley (distance {:.6} m <= radius {r_p} m)",
            d2.sqrt()
        )));
    }
    Ok((v, rho, d2, lf2.sqrt()))
}

/// The argument of `re + i im` in `[0, 2 pi)`: the wrap angle lies in `[0, 3 pi / 2]`. One `atan`
/// of the ratio plus the quadrant, which is cheaper than `atan2` on the 1 ms path.
#[inline(always)]
fn wrap_angle(re: f64, im: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if re > 0.0 {
        let a = (im / re).atan();
        if a < 0.0 {
            a + TAU
        } else {
            a
        }
    } else if re < 0.0 {
        (im / re).atan() + PI
    } else if im >= 0.0 {
        PI / 2.0
    } else {
        1.5 * PI
    }
}

impl Robot {
    #[inline(always)]
    fn platform_point(&self, i: usize, r: &Vector3<f64>, rot: &Matrix3<f64>) -> Vector3<f64> {
        r + rot * self.cables[i].platform
    }

    /// Lengths of one pose into `out` (length `n_cables`), without allocating: the 1 ms path.
    pub fn ik_into(&self, pose: &Pose, out: &mut [f64]) -> Result<()> {
        check_pose(pose)?;
        let rot = *matrix_from_euler([pose[3], pose[4], pose[5]]).matrix();
        let r = Vector3::new(pose[0], pose[1], pose[2]);
        self.lengths_rt(&r, &rot, out, None)
    }

    /// Lengths (and, with a twist `(v, omega)` of P in H_O, cable velocities) from a position and
    /// a rotation matrix, without allocating and without any trigonometry but one atan per
    /// pulley cable.
    #[inline(always)] // ik_into's rates = None then drops the velocity code from the loop
    pub fn lengths_rt(
        &self,
        r: &Vector3<f64>,
        rot: &Matrix3<f64>,
        out: &mut [f64],
        mut rates: Option<(&Vector3<f64>, &Vector3<f64>, &mut [f64])>,
    ) -> Result<()> {
        let m = self.cables.len();
        if out.len() != m || rates.as_ref().is_some_and(|(_, _, d)| d.len() != m) {
            return Err(Error::Input(format!(
                "output has {} entries for {m} cables",
                out.len()
            )));
        }
        for (i, c) in self.cables.iter().enumerate() {
            let rb = rot * c.platform;
            let p = r + rb;
            let (v, rho, d2, l_f) = pulley_coords(i, c, &p)?;
            let r_p = c.pulley_radius;
            // beta = acos(l_f / d) + acos(h / d) (step 4) as one atan2: the two angles are
            // atan2(r_p, l_f) and atan2(|rho - r_p|, h); their sum is the argument of the
            // product (l_f + i r_p)(h + i |rho - r_p|), whose modulus is d^2.
            let e = (rho - r_p).abs();
            let re = l_f * v.z - r_p * e;
            let im = l_f * e + r_p * v.z;
            out[i] = if r_p == 0.0 {
                l_f
            } else {
                r_p * wrap_angle(re, im) + l_f
            };
            if let Some((vel, omega, ldot)) = rates.as_mut() {
                // dL/dt = -u . p_dot (the wrap term cancels); u in the pulley frame from
                // cos/sin of gamma = (v_x, v_y) / rho and of beta = (re, im) / d^2 (step 5).
                let pdot = *vel + omega.cross(&rb);
                let w = c.pulley_frame.tr_mul(&pdot);
                // One division each (they dominate this loop): cos/sin beta, cos/sin gamma, u.
                let inv_d2 = 1.0 / d2;
                let (cb, sb) = (re * inv_d2, im * inv_d2);
                let (cg, sg) = if rho > 0.0 {
                    let inv_rho = 1.0 / rho;
                    (v.x * inv_rho, v.y * inv_rho)
                } else {
                    (1.0, 0.0)
                };
                let radial = r_p * (1.0 - cb);
                let leave = Vector3::new(radial * cg, radial * sg, r_p * sb);
                ldot[i] = -(leave - v).dot(&w) / l_f;
            }
        }
        Ok(())
    }

    /// Lengths of one pose.
    pub fn ik(&self, pose: &Pose) -> Result<Vec<f64>> {
        let mut out = vec![0.0; self.cables.len()];
        self.ik_into(pose, &mut out)?;
        Ok(out)
    }

    /// Lengths of N poses into `out` (N x m, row-major). The error names the pose index.
    /// Large batches are split over the available cores (rayon's pool).
    pub fn ik_batch(&self, poses: &[Pose], out: &mut [f64]) -> Result<()> {
        let m = self.cables.len();
        if out.len() != poses.len() * m {
            return Err(Error::Input(format!(
                "output has {} entries for {} poses x {m} cables",
                out.len(),
                poses.len()
            )));
        }
        if poses.len() < PARALLEL_BATCH {
            return self.ik_rows(poses, out, 0);
        }
        use rayon::prelude::*;
        let chunk = PARALLEL_BATCH / 2;
        poses
            .par_chunks(chunk)
            .zip(out.par_chunks_mut(chunk * m))
            .enumerate()
            .map(|(k, (p, o))| self.ik_rows(p, o, k * chunk))
            .collect::<Result<()>>()
    }

    fn ik_rows(&self, poses: &[Pose], out: &mut [f64], first: usize) -> Result<()> {
        let m = self.cables.len();
        for (k, (pose, row)) in poses.iter().zip(out.chunks_exact_mut(m)).enumerate() {
            self.ik_into(pose, row)
                .map_err(|e| prefix(e, &format!("poses[{}]: ", first + k)))?;
        }
        Ok(())
    }

    pub(crate) fn cable_state(&self, i: usize, p: &Vector3<f64>) -> Result<CableState> {
        let c = &self.cables[i];
        let (v, _rho, d2, l_f) = pulley_coords(i, c, p)?;
        let d = d2.sqrt();
        let r_p = c.pulley_radius;
        let swivel = v.y.atan2(v.x); // step 2
        let wrap = (l_f / d).clamp(-1.0, 1.0).acos() + (v.z / d).clamp(-1.0, 1.0).acos(); // step 4
        let (s, co) = swivel.sin_cos();
        let local = Vector3::new(r_p * (1.0 - wrap.cos()), 0.0, r_p * wrap.sin());
        let rz = Matrix3::new(co, -s, 0.0, s, co, 0.0, 0.0, 0.0, 1.0);
        let leave = c.base + c.pulley_frame * (rz * local); // step 5
        Ok(CableState {
            length: r_p * wrap + l_f,
            free_length: l_f,
            swivel,
            wrap,
            leave,
            direction: (leave - p) / l_f,
        })
    }

    /// All IK quantities of one pose.
    pub fn ik_details(&self, pose: &Pose) -> Result<IkDetails> {
        check_pose(pose)?;
        let rot = *matrix_from_euler([pose[3], pose[4], pose[5]]).matrix();
        let r = Vector3::new(pose[0], pose[1], pose[2]);
        let m = self.cables.len();
        let mut d = IkDetails {
            lengths: Vec::with_capacity(m),
            free_lengths: Vec::with_capacity(m),
            swivel_angles: Vec::with_capacity(m),
            wrap_angles: Vec::with_capacity(m),
            leave_points: Vec::with_capacity(m),
            platform_points: Vec::with_capacity(m),
            directions: Vec::with_capacity(m),
            within_limits: true,
        };
        for i in 0..m {
            let p = self.platform_point(i, &r, &rot);
            let s = self.cable_state(i, &p)?;
            let [lo, hi] = self.cables[i].length_limits;
            d.within_limits &= s.length >= lo && s.length <= hi;
            d.lengths.push(s.length);
            d.free_lengths.push(s.free_length);
            d.swivel_angles.push(s.swivel);
            d.wrap_angles.push(s.wrap);
            d.leave_points.push(s.leave);
            d.platform_points.push(p);
            d.directions.push(s.direction);
        }
        Ok(d)
    }

    /// The structure (wrench) matrix `A^T` (6 x m): column i is `[u_i; (R b_i) x u_i]`, so that
    /// cable forces `f` exert the wrench `A^T f` on the platform at P.
    pub fn structure_matrix(&self, pose: &Pose) -> Result<DMatrix<f64>> {
        let d = self.ik_details(pose)?;
        let r = Vector3::new(pose[0], pose[1], pose[2]);
        let mut a = DMatrix::zeros(6, self.cables.len());
        for i in 0..self.cables.len() {
            let u = d.directions[i];
            let m = (d.platform_points[i] - r).cross(&u);
            a.fixed_view_mut::<3, 1>(0, i).copy_from(&u);
            a.fixed_view_mut::<3, 1>(3, i).copy_from(&m);
        }
        Ok(a)
    }

    /// Which cable (and its length) first leaves its limits, if any.
    pub fn limit_violation(&self, lengths: &[f64]) -> Option<(usize, f64)> {
        self.cables
            .iter()
            .zip(lengths)
            .enumerate()
            .find_map(|(i, (c, &l))| {
                (l < c.length_limits[0] || l > c.length_limits[1]).then_some((i, l))
            })
    }
}

pub(crate) fn prefix(e: Error, p: &str) -> Error {
    match e {
        Error::Config(m) => Error::Config(format!("{p}{m}")),
        Error::Kinematics(m) => Error::Kinematics(format!("{p}{m}")),
        Error::Trajectory(m) => Error::Trajectory(format!("{p}{m}")),
        Error::Input(m) => Error::Input(format!("{p}{m}")),
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::CableSpec;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    pub fn ipanema() -> Robot {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/robots/ipanema3.toml"
        ))
        .unwrap();
        Robot::from_toml_str(&text).unwrap()
    }

    fn with_radius(r: &Robot, r_p: f64) -> Robot {
        let specs: Vec<CableSpec> = r
            .cables
            .iter()
            .map(|c| CableSpec {
                base: c.base.into(),
                platform: c.platform.into(),
                pulley_radius: r_p,
                pulley_axis: c.pulley_axis().into(),
                pulley_ref: c.pulley_ref().into(),
                length_limits: c.length_limits,
            })
            .collect();
        Robot::new(&r.name, &specs, None, None).unwrap()
    }

    /// Six identical cables at the origin with R_A = I, r_p = 0.1 (docs/DESIGN.md check values).
    fn single(b: [f64; 3]) -> Robot {
        let s = CableSpec {
            base: [0.0; 3],
            platform: b,
            pulley_radius: 0.1,
            pulley_axis: [0.0, 0.0, 1.0],
            pulley_ref: [1.0, 0.0, 0.0],
            length_limits: [0.0, 100.0],
        };
        Robot::new("single", &vec![s; 6], None, None).unwrap()
    }

    #[test]
    fn design_check_values() {
        for (b, l) in [
            ([1.0, 0.0, -1.0], 1.5899583),
            ([1.0, 0.0, 1.0], 1.4223621),
            ([0.0, 2.0, 0.0], 2.0597118),
            ([0.5, 0.5, 3.0], 3.0824143),
        ] {
            let r = single(b);
            let got = r.ik(&[0.0; 6]).unwrap()[0];
            assert!((got - l).abs() < 5e-8, "b = {b:?}: {got} vs {l}");
            let det = r.ik_details(&[0.0; 6]).unwrap();
            assert_relative_eq!(det.lengths[0], got, epsilon = 1e-12);
            // The leave point is on the pulley circle and the direction is a unit vector.
            assert_relative_eq!(det.directions[0].norm(), 1.0, epsilon = 1e-12);
        }
    }

    #[test]
    fn refuses_bad_poses() {
        let r = single([0.0, 0.0, 1.0]); // on the swivel axis
        assert!(matches!(r.ik(&[0.0; 6]), Err(Error::Kinematics(m)) if m.contains("cable 0")));
        let r = single([0.05, 0.0, 0.0]); // inside the pulley
        assert!(matches!(r.ik(&[0.0; 6]), Err(Error::Kinematics(_))));
        let r = ipanema();
        let e = r.ik(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("pose[1]"));
        // Finite but far out: an error, never inf or NaN lengths.
        for x in [1e300, -1e200, 1e155] {
            let pose = [x, 0.0, 1.0, 0.0, 0.0, 0.0];
            assert!(matches!(r.ik(&pose), Err(Error::Kinematics(m)) if m.contains("out of range")));
            assert!(matches!(r.ik_details(&pose), Err(Error::Kinematics(_))));
        }
    }

    #[test]
    fn structure_matrix_columns() {
        let r = ipanema();
        let pose = [0.1, -0.2, 1.0, 0.05, -0.02, 0.1];
        let a = r.structure_matrix(&pose).unwrap();
        assert_eq!(a.shape(), (6, 8));
        for i in 0..8 {
            let u = a.fixed_view::<3, 1>(0, i);
            assert_relative_eq!(u.norm(), 1.0, epsilon = 1e-12);
        }
    }

    /// An independent implementation of docs/DESIGN.md's formula, written from the text (hypot, two
    /// acos), to check the fast path's single-atan2 form.
    fn reference_length(c: &Cable, p: &Vector3<f64>) -> f64 {
        let v = c.pulley_frame.transpose() * (p - c.base);
        let rho = v.x.hypot(v.y);
        let h = v.z;
        let r_p = c.pulley_radius;
        let d = (rho - r_p).hypot(h);
        let l_f = (d * d - r_p * r_p).sqrt();
        let beta = (l_f / d).acos() + (h / d).acos();
        r_p * beta + l_f
    }

    #[test]
    fn wrap_angle_quadrants() {
        for k in 0..720 {
            let t = k as f64 * std::f64::consts::TAU / 720.0;
            let (im, re) = t.sin_cos();
            let want = im.atan2(re).rem_euclid(std::f64::consts::TAU);
            let got = wrap_angle(re * 3.0, im * 3.0);
            let d = (got - want).abs();
            assert!(
                d < 1e-12 || (d - std::f64::consts::TAU).abs() < 1e-12,
                "{t}: {got} vs {want}"
            );
        }
    }

    proptest! {
        #[test]
        fn fast_path_equals_formula(x in -3.0f64..3.0, y in -2.0f64..2.0, z in -0.3f64..2.5,
                                    a in -0.5f64..0.5, b in -0.5f64..0.5, c in -0.5f64..0.5) {
            let r = ipanema();
            let pose = [x, y, z, a, b, c];
            let l = r.ik(&pose).unwrap();
            let d = r.ik_details(&pose).unwrap();
            for i in 0..8 {
                let want = reference_length(&r.cables[i], &d.platform_points[i]);
                prop_assert!((l[i] - want).abs() < 1e-9, "cable {}: {} vs {}", i, l[i], want);
                prop_assert!((d.lengths[i] - want).abs() < 1e-9);
            }
        }

        #[test]
        fn zero_radius_is_point_anchor(x in -3.0f64..3.0, y in -2.0f64..2.0, z in -0.3f64..2.5,
                                       a in -0.5f64..0.5, b in -0.5f64..0.5, c in -0.5f64..0.5) {
            let r = with_radius(&ipanema(), 0.0);
            let pose = [x, y, z, a, b, c];
            let l = r.ik(&pose).unwrap();
            let d = r.ik_details(&pose).unwrap();
            for i in 0..8 {
                let point = (r.cables[i].base - d.platform_points[i]).norm(); // eq. 1
                prop_assert!((l[i] - point).abs() < 1e-12);
                prop_assert!((d.leave_points[i] - r.cables[i].base).norm() < 1e-12);
            }
        }
    }
}
