//! Inverse kinematics with swivelling pulleys (paper eq. 2; docs/DESIGN.md steps 1 to 5), which is the
//! point-anchor model of eq. 1 when the pulley radius is zero.

use nalgebra::{DMatrix, Matrix3, Vector3};

use crate::atan::wrap_angle;
use crate::error::{check_finite, Error, Result};
use crate::geometry::{Cable, Robot};
use crate::lanes::{lengths_lanes, set_pose, PoseLanes, LANES};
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

/// The detailed path's pulley coordinates `(v, rho, d^2, l_f)`, or the reason the point is refused
/// (the fast path's `cable_length` refuses the same points and then asks here why).
#[inline]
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

/// One cable at one pose, free of branches (selects only): `(L, dL/dt, ok)`. `rot` is R
/// row-major; `(vel, omega)` is the twist of P in H_O, used when `RATES`. `ok` is false where
/// `pulley_coords` refuses the point (it then names the reason). The scalar path
/// (`Robot::lengths_rt`) and the lane kernel (`crate::lanes`) both run this, so they agree to the
/// last bit.
#[inline(always)]
pub(crate) fn cable_length<const RATES: bool>(
    c: &Cable,
    r: &[f64; 3],
    rot: &[f64; 9],
    vel: &[f64; 3],
    omega: &[f64; 3],
) -> (f64, f64, bool) {
    let b = &c.platform;
    let f = &c.pulley_frame;
    // rb = R b_i, p = r + rb (step 1), v = R_A^T (p - A_i) in the pulley frame
    let rb = [
        rot[0] * b.x + rot[1] * b.y + rot[2] * b.z,
        rot[3] * b.x + rot[4] * b.y + rot[5] * b.z,
        rot[6] * b.x + rot[7] * b.y + rot[8] * b.z,
    ];
    let q = [
        r[0] + rb[0] - c.base.x,
        r[1] + rb[1] - c.base.y,
        r[2] + rb[2] - c.base.z,
    ];
    let vx = f[(0, 0)] * q[0] + f[(1, 0)] * q[1] + f[(2, 0)] * q[2];
    let vy = f[(0, 1)] * q[0] + f[(1, 1)] * q[1] + f[(2, 1)] * q[2];
    let vz = f[(0, 2)] * q[0] + f[(1, 2)] * q[1] + f[(2, 2)] * q[2];
    let r_p = c.pulley_radius;
    let rho = (vx * vx + vy * vy).sqrt();
    let e = rho - r_p;
    let d2 = e * e + vz * vz;
    let lf2 = d2 - r_p * r_p;
    let ok = !(r_p > 0.0 && rho < MIN_RHO) && d2.abs() < f64::INFINITY && lf2 > 0.0 && d2 > 0.0;
    let l_f = lf2.sqrt();
    // beta = acos(l_f / d) + acos(h / d) (step 4) as one argument: the two angles are
    // atan2(r_p, l_f) and atan2(|rho - r_p|, h); their sum is the argument of the product
    // (l_f + i r_p)(h + i |rho - r_p|), whose modulus is d^2.
    let ea = e.abs();
    let re = l_f * vz - r_p * ea;
    let im = l_f * ea + r_p * vz;
    let length = if r_p == 0.0 {
        l_f
    } else {
        r_p * wrap_angle(re, im) + l_f
    };
    if !RATES {
        return (length, 0.0, ok);
    }
    // dL/dt = -u . p_dot (the wrap term cancels); u in the pulley frame from cos/sin of
    // gamma = (v_x, v_y) / rho and of beta = (re, im) / d^2 (step 5).
    let pd = [
        vel[0] + omega[1] * rb[2] - omega[2] * rb[1],
        vel[1] + omega[2] * rb[0] - omega[0] * rb[2],
        vel[2] + omega[0] * rb[1] - omega[1] * rb[0],
    ];
    let wx = f[(0, 0)] * pd[0] + f[(1, 0)] * pd[1] + f[(2, 0)] * pd[2];
    let wy = f[(0, 1)] * pd[0] + f[(1, 1)] * pd[1] + f[(2, 1)] * pd[2];
    let wz = f[(0, 2)] * pd[0] + f[(1, 2)] * pd[1] + f[(2, 2)] * pd[2];
    let inv_d2 = 1.0 / d2;
    let (cb, sb) = (re * inv_d2, im * inv_d2);
    let inv_rho = 1.0 / rho;
    let cg = if rho > 0.0 { vx * inv_rho } else { 1.0 };
    let sg = if rho > 0.0 { vy * inv_rho } else { 0.0 };
    let radial = r_p * (1.0 - cb);
    let dot = (radial * cg - vx) * wx + (radial * sg - vy) * wy + (r_p * sb - vz) * wz;
    (length, -dot / l_f, ok)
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
    /// a rotation matrix, without allocating and without a libm call (`cable_length`). Batches go
    /// through `crate::lanes`, eight poses at a time, with the same arithmetic.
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
        let r = [r.x, r.y, r.z];
        let rot = [
            rot[(0, 0)],
            rot[(0, 1)],
            rot[(0, 2)],
            rot[(1, 0)],
            rot[(1, 1)],
            rot[(1, 2)],
            rot[(2, 0)],
            rot[(2, 1)],
            rot[(2, 2)],
        ];
        for (i, c) in self.cables.iter().enumerate() {
            let (length, _, ok) = match rates.as_mut() {
                None => cable_length::<false>(c, &r, &rot, &[0.0; 3], &[0.0; 3]),
                Some((vel, omega, ldot)) => {
                    let (v, w) = ([vel.x, vel.y, vel.z], [omega.x, omega.y, omega.z]);
                    let out = cable_length::<true>(c, &r, &rot, &v, &w);
                    ldot[i] = out.1;
                    out
                }
            };
            if !ok {
                let p = Vector3::new(r[0], r[1], r[2]) + Matrix3::from_row_slice(&rot) * c.platform;
                pulley_coords(i, c, &p)?;
                // pulley_coords accepts what cable_length refuses only if they disagree:
                return Err(Error::Kinematics(format!(
                    "cable {i}: platform point refused"
                )));
            }
            out[i] = length;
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

    /// Rows of `ik_batch`, eight poses at a time through `crate::lanes`; a block with a pose that
    /// is not finite or that the kernel refuses runs the scalar path, which names the pose.
    fn ik_rows(&self, poses: &[Pose], out: &mut [f64], first: usize) -> Result<()> {
        let m = self.cables.len();
        let mut lanes = PoseLanes::default();
        let (mut len, mut rate) = (vec![[0.0; LANES]; m], vec![[0.0; LANES]; m]);
        let blocks = poses.chunks(LANES).zip(out.chunks_mut(LANES * m));
        for (b, (block, rows)) in blocks.enumerate() {
            if block.iter().all(|p| p.iter().all(|x| x.is_finite())) {
                for j in 0..LANES {
                    let p = &block[j.min(block.len() - 1)];
                    let rot = matrix_from_euler([p[3], p[4], p[5]]);
                    set_pose(&mut lanes, j, &Vector3::new(p[0], p[1], p[2]), rot.matrix());
                }
                if lengths_lanes(self, &lanes, None, &mut len, &mut rate) {
                    for (j, row) in rows.chunks_exact_mut(m).enumerate() {
                        for (o, l) in row.iter_mut().zip(&len) {
                            *o = l[j];
                        }
                    }
                    continue;
                }
            }
            for (k, (pose, row)) in block.iter().zip(rows.chunks_exact_mut(m)).enumerate() {
                self.ik_into(pose, row)
                    .map_err(|e| prefix(e, &format!("poses[{}]: ", first + b * LANES + k)))?;
            }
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
    fn batch_names_the_pose_a_block_refuses() {
        let r = ipanema();
        let mut poses = vec![[0.1, -0.2, 1.0, 0.01, -0.02, 0.05]; 37];
        let mut out = vec![0.0; 37 * 8];
        r.ik_batch(&poses, &mut out).unwrap();
        let one = r.ik(&poses[0]).unwrap();
        assert!(out.chunks(8).all(|row| row == one));
        // pose 13 puts platform point 0 on pulley 0's swivel axis
        let c = &r.cables[0];
        let on_axis = c.base + c.pulley_frame * nalgebra::Vector3::new(0.0, 0.0, -1.0);
        let p = on_axis - c.platform;
        poses[13] = [p.x, p.y, p.z, 0.0, 0.0, 0.0];
        let e = r.ik_batch(&poses, &mut out).unwrap_err().to_string();
        assert!(
            e.starts_with("poses[13]: cable 0:") && e.contains("swivel axis"),
            "{e}"
        );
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
