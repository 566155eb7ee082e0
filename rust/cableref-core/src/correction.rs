//! Correction laws. The paper's (eqs. 10 to 15): orientation first, one elementary rotation per
//! iteration about the axis of largest error, then position; each saturated, and accumulated on
//! the commanded pose of the controller. Beyond the paper: `geodesic` (the whole orientation error
//! in one rotation about its axis, then position) and `Broyden` (a simultaneous 6-DOF correction
//! from a sensitivity matrix that starts from the model and learns from each observed response).

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use crate::error::{check_finite, Error, Result};
use crate::rotation::{elementary, exp, log, pose_parts, Pose, PoseError};

/// Thresholds and saturations of the correction (rad, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectionParams {
    /// Converged when every Euler angle of `E^T` is below this (paper: 0.01 deg).
    pub threshold_angle: f64,
    /// Converged when every component of `dc_O` is below this (paper: 0.1 mm).
    pub threshold_position: f64,
    /// Largest elementary rotation per iteration (paper: 3 deg).
    pub saturation_angle: f64,
    /// Largest translation per component and iteration (paper: 5 mm).
    pub saturation_position: f64,
}

impl Default for CorrectionParams {
    fn default() -> Self {
        CorrectionParams {
            threshold_angle: 0.01f64.to_radians(),
            threshold_position: 0.1e-3,
            saturation_angle: 3f64.to_radians(),
            saturation_position: 5e-3,
        }
    }
}

impl CorrectionParams {
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("threshold_angle", self.threshold_angle),
            ("threshold_position", self.threshold_position),
            ("saturation_angle", self.saturation_angle),
            ("saturation_position", self.saturation_position),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Input(format!(
                    "{name}: must be a finite number > 0, got {v}"
                )));
            }
        }
        Ok(())
    }
}

/// One decision of the paper's strategy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Every error below its threshold.
    Converged,
    /// Rotate the platform by `angle` about axis `axis` (0, 1, 2 = x, y, z) of H_O (eq. 12).
    Rotate { axis: usize, angle: f64 },
    /// Translate the platform by `delta` in H_O (eq. 14: `-dc_O`, saturated).
    Translate { delta: Vector3<f64> },
    /// Rotate by the rotation vector `rotvec` (in H_O, about P) and translate by `delta`, in one
    /// motion (`R <- exp(rotvec) R`, `r <- r + delta`).
    Twist {
        delta: Vector3<f64>,
        rotvec: Vector3<f64>,
    },
}

/// Whether every Euler angle of `E^T` and every component of `dc_O` is below its threshold.
pub fn converged(err: &PoseError, p: &CorrectionParams) -> bool {
    err.euler_et.iter().all(|a| a.abs() < p.threshold_angle)
        && err.dc_o.iter().all(|x| x.abs() < p.threshold_position)
}

fn saturate_rotvec(v: Vector3<f64>, limit: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > limit {
        v * (limit / n)
    } else {
        v
    }
}

/// Strategy `geodesic`: while the orientation is off, the whole `E^T` as one rotation about its
/// axis (saturated by angle); then the position as in the paper.
pub fn geodesic_step(err: &PoseError, p: &CorrectionParams) -> Result<Step> {
    p.validate()?;
    check_finite("euler_et", &err.euler_et)?;
    check_finite("dc_o", err.dc_o.as_slice())?;
    if err.euler_et.iter().any(|a| a.abs() >= p.threshold_angle) {
        let rotvec = saturate_rotvec(log(&err.e.inverse()), p.saturation_angle);
        return Ok(Step::Twist {
            delta: Vector3::zeros(),
            rotvec,
        });
    }
    paper_step(err, p)
}

/// Strategy `jacobian`: a Broyden-type sensitivity of the error `e = [dc_O; log E]` (m, rad) to a
/// commanded twist `dx = [dr; dtheta]` (m, rad, in H_O), started from the model
/// `[[I, -[l]x], [0, I]]` (a rotation about P moves P' by the lever arm `l`) and corrected after
/// every move by the response actually observed. Steps are Newton steps `dx = -J^-1 e`,
/// saturated per component (position) and by angle (rotation), within a trust region.
#[derive(Debug, Clone, PartialEq)]
pub struct Broyden {
    /// The current sensitivity `de/dx`.
    pub jacobian: Matrix6<f64>,
    /// Length (m) that makes radians comparable to metres in the norms.
    pub scale: f64,
    /// Trust radius in the scaled norm (m).
    pub radius: f64,
    last: Option<(Vector6<f64>, Vector6<f64>)>,
    /// Updates applied so far.
    pub updates: usize,
    /// The structure of the sensitivity, `[[Q, -Q [l]x], [0, Q]]`: `Q` is the error of the
    /// given `R_og` (it turns position and orientation errors alike), `l` the lever arm.
    q: Matrix3<f64>,
    lever: Vector3<f64>,
    /// Observed responses `(dx, de)` of moves well above the noise floor.
    history: Vec<(Vector6<f64>, Vector6<f64>)>,
}

fn structured(q: &Matrix3<f64>, lever: &Vector3<f64>) -> Matrix6<f64> {
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(q);
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(q);
    j.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-q * lever.cross_matrix()));
    j
}

impl Broyden {
    /// Start from the model with lever arm `lever` (P to P' in H_O, a guess; zero is allowed).
    pub fn new(lever: Vector3<f64>, scale: f64, radius: f64) -> Result<Broyden> {
        check_finite("lever", lever.as_slice())?;
        for (name, v) in [("scale", scale), ("radius", radius)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Input(format!(
                    "{name}: must be a finite number > 0, got {v}"
                )));
            }
        }
        let j = structured(&Matrix3::identity(), &lever);
        Ok(Broyden {
            q: Matrix3::identity(),
            lever,
            history: Vec::new(),
            jacobian: j,
            scale,
            radius,
            last: None,
            updates: 0,
        })
    }

    /// The error vector `[dc_O; log E]` of a measurement.
    pub fn error_vector(err: &PoseError) -> Vector6<f64> {
        let mut e = Vector6::zeros();
        e.fixed_rows_mut::<3>(0).copy_from(&err.dc_o);
        e.fixed_rows_mut::<3>(3).copy_from(&log(&err.e));
        e
    }

    fn weighted_norm(&self, v: &Vector6<f64>) -> f64 {
        let s = self.scale;
        (v.fixed_rows::<3>(0).norm_squared() + s * s * v.fixed_rows::<3>(3).norm_squared()).sqrt()
    }

    /// Learn from the last move's response, then decide the next step.
    pub fn step(&mut self, err: &PoseError, p: &CorrectionParams) -> Result<Step> {
        p.validate()?;
        check_finite("dc_o", err.dc_o.as_slice())?;
        let e = Self::error_vector(err);
        if let Some((dx, e_prev)) = self.last.take() {
            let de = e - e_prev;
            // Trust region: the achieved against the decrease the sensitivity predicted.
            let predicted =
                self.weighted_norm(&e_prev) - self.weighted_norm(&(e_prev + self.jacobian * dx));
            let achieved = self.weighted_norm(&e_prev) - self.weighted_norm(&e);
            let ratio = if predicted > 0.0 {
                achieved / predicted
            } else {
                0.0
            };
            let taken = self.weighted_norm(&dx);
            if ratio < 0.25 {
                self.radius = (0.5 * taken).max(1e-5);
            } else if ratio > 0.75 {
                self.radius = self.radius.max(2.0 * taken);
            }
            // Learn from moves well above the measurement's floor only: a structured secant fit
            // of Q and the lever arm to every response seen so far, which fixes a wrong R_og from
            // one move; then a good Broyden update for what the structure does not hold.
            let floor = 5.0 * p.threshold_position.max(self.scale * p.threshold_angle);
            if taken > floor {
                self.history.push((dx, de));
                self.refit();
                let s2 = self.scale * self.scale;
                let w = Vector6::new(1.0, 1.0, 1.0, s2, s2, s2);
                let wdx = dx.component_mul(&w);
                let denom = dx.dot(&wdx);
                if denom > 0.0 {
                    self.jacobian += (de - self.jacobian * dx) * wdx.transpose() / denom;
                }
                self.updates += 1;
            }
        }
        if converged(err, p) {
            return Ok(Step::Converged);
        }
        let Some(lu) = Some(self.jacobian.lu()).filter(|lu| lu.is_invertible()) else {
            return Err(Error::Input(
                "jacobian: the sensitivity became singular".into(),
            ));
        };
        let mut dx = -lu.solve(&e).expect("invertible");
        // Saturation (per position component, rotation by angle), then the trust region.
        let delta = dx
            .fixed_rows::<3>(0)
            .map(|v| saturate(v, p.saturation_position));
        let rot = saturate_rotvec(dx.fixed_rows::<3>(3).into_owned(), p.saturation_angle);
        dx.fixed_rows_mut::<3>(0).copy_from(&delta);
        dx.fixed_rows_mut::<3>(3).copy_from(&rot);
        let n = self.weighted_norm(&dx);
        if n > self.radius {
            dx *= self.radius / n;
        }
        self.last = Some((dx, e));
        Ok(Step::Twist {
            delta: dx.fixed_rows::<3>(0).into_owned(),
            rotvec: dx.fixed_rows::<3>(3).into_owned(),
        })
    }

    /// Fit `Q` (weighted Kabsch of observed against modelled responses) and then the lever arm
    /// (least squares, where the rotations seen span it) to the history.
    fn refit(&mut self) {
        for _ in 0..2 {
            let mut h = Matrix3::zeros();
            for (dx, de) in &self.history {
                let dr = dx.fixed_rows::<3>(0).into_owned();
                let dth = dx.fixed_rows::<3>(3).into_owned();
                let a_pos = dr + dth.cross(&self.lever);
                let b_pos = de.fixed_rows::<3>(0).into_owned();
                let b_rot = de.fixed_rows::<3>(3).into_owned() * self.scale;
                h += b_pos * a_pos.transpose() + b_rot * (dth * self.scale).transpose();
            }
            let svd = h.svd(true, true);
            let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
                return;
            };
            let d = (u * vt).determinant().signum();
            self.q = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt;
            // Q^T dc - dr = dth x l = -[dth]x l, for every move with a rotation in it
            let mut ata = Matrix3::zeros();
            let mut aty = Vector3::zeros();
            for (dx, de) in &self.history {
                let dr = dx.fixed_rows::<3>(0).into_owned();
                let dth = dx.fixed_rows::<3>(3).into_owned();
                let a = -dth.cross_matrix();
                let y = self.q.transpose() * de.fixed_rows::<3>(0).into_owned() - dr;
                ata += a.transpose() * a;
                aty += a.transpose() * y;
            }
            let eig = ata.symmetric_eigen();
            let min = eig.eigenvalues.min();
            let max = eig.eigenvalues.max();
            if max > 0.0 && min > 1e-3 * max {
                if let Some(l) = ata.cholesky().map(|c| c.solve(&aty)) {
                    self.lever = l;
                }
            }
        }
        self.jacobian = structured(&self.q, &self.lever);
    }

    /// Forget the last step (the move was not made).
    pub fn cancel(&mut self) {
        self.last = None;
    }

    /// The lever-arm block `-[l]x` of the current sensitivity, as the lever `l` it implies.
    pub fn lever(&self) -> Vector3<f64> {
        let m: Matrix3<f64> = -self.jacobian.fixed_view::<3, 3>(0, 3).into_owned();
        Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        ) * 0.5
    }
}

#[inline]
fn saturate(x: f64, limit: f64) -> f64 {
    x.clamp(-limit, limit)
}

/// The paper's decision for one measured error (eq. 15: orientation has priority).
pub fn paper_step(err: &PoseError, p: &CorrectionParams) -> Result<Step> {
    p.validate()?;
    check_finite("euler_et", &err.euler_et)?;
    check_finite("dc_o", err.dc_o.as_slice())?;
    let e = err.euler_et;
    if e.iter().any(|a| a.abs() >= p.threshold_angle) {
        // Only one elementary rotation per iteration: the product of elementary rotations does not
        // commute, so they cannot be run together along one move (the paper's footnote, eq. 11).
        let axis = (0..3)
            .max_by(|&i, &j| e[i].abs().total_cmp(&e[j].abs()))
            .expect("three axes");
        return Ok(Step::Rotate {
            axis,
            angle: saturate(e[axis], p.saturation_angle),
        });
    }
    let dc = err.dc_o;
    if dc.iter().any(|x| x.abs() >= p.threshold_position) {
        let delta = -dc.map(|x| saturate(x, p.saturation_position));
        return Ok(Step::Translate { delta });
    }
    Ok(Step::Converged)
}

/// The next commanded pose: `R <- R_k(angle) R_cmd` (eq. 12, accumulated on the controller's
/// commanded orientation) or `r <- r_cmd + delta` (eq. 14).
pub fn apply_step(commanded: &Pose, step: &Step) -> Result<Pose> {
    check_finite("commanded", commanded)?;
    let (r, rot) = pose_parts(commanded);
    Ok(match step {
        Step::Converged => *commanded,
        Step::Rotate { axis, angle } => {
            let rot = elementary(*axis, *angle)? * rot;
            crate::rotation::pose_from_parts(&r, &rot)
        }
        Step::Translate { delta } => crate::rotation::pose_from_parts(&(r + delta), &rot),
        Step::Twist { delta, rotvec } => {
            check_finite("rotvec", rotvec.as_slice())?;
            crate::rotation::pose_from_parts(&(r + delta), &(exp(rotvec) * rot))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::{matrix_from_euler, pose_error};
    use nalgebra::Rotation3;
    use std::ops::AddAssign;

    fn err(euler_et: [f64; 3], dc: [f64; 3]) -> PoseError {
        PoseError {
            e: Rotation3::identity(),
            euler_et,
            dc_o: Vector3::from(dc),
        }
    }

    #[test]
    fn orientation_first_largest_axis_saturated() {
        let p = CorrectionParams::default();
        let deg = 1f64.to_radians();
        // y has the largest error: one rotation about y, saturated at 3 deg, position ignored.
        let s = paper_step(
            &err([0.5 * deg, -4.0 * deg, 1.0 * deg], [0.02, 0.0, 0.0]),
            &p,
        )
        .unwrap();
        assert_eq!(
            s,
            Step::Rotate {
                axis: 1,
                angle: -3.0 * deg
            }
        );
        let s = paper_step(&err([0.0, 0.0, 0.02 * deg], [0.0, 0.0, 0.0]), &p).unwrap();
        assert_eq!(
            s,
            Step::Rotate {
                axis: 2,
                angle: 0.02 * deg
            }
        );
        // Orientation within threshold: position, each component saturated at 5 mm.
        let s = paper_step(&err([0.005 * deg, 0.0, 0.0], [0.012, -0.002, 0.00005]), &p).unwrap();
        assert_eq!(
            s,
            Step::Translate {
                delta: Vector3::new(-0.005, 0.002, -0.00005)
            }
        );
        let s = paper_step(&err([0.009 * deg; 3], [0.00009, -0.00009, 0.0]), &p).unwrap();
        assert_eq!(s, Step::Converged);
    }

    #[test]
    fn steps_accumulate_on_commanded_pose() {
        let cmd = [0.1, 0.2, 1.0, 0.01, -0.02, 0.3];
        let rot = apply_step(
            &cmd,
            &Step::Rotate {
                axis: 0,
                angle: 0.001,
            },
        )
        .unwrap();
        let want = elementary(0, 0.001).unwrap() * matrix_from_euler([0.01, -0.02, 0.3]);
        let got = matrix_from_euler([rot[3], rot[4], rot[5]]);
        assert!((got.matrix() - want.matrix()).amax() < 1e-15);
        assert_eq!(&rot[..3], &cmd[..3]);
        let tr = apply_step(
            &cmd,
            &Step::Translate {
                delta: Vector3::new(-0.001, 0.0, 0.002),
            },
        )
        .unwrap();
        assert!((tr[0] - 0.099).abs() < 1e-15 && (tr[2] - 1.002).abs() < 1e-15);
    }

    #[test]
    fn an_exact_rotation_removes_the_error() {
        // With the true R_og, rotating the commanded orientation by E^T (one axis) zeroes E.
        let r_og = matrix_from_euler([0.1, -0.2, 0.5]);
        let target = matrix_from_euler([0.0, 0.0, 0.3]);
        let current = r_og.inverse() * elementary(2, 0.01).unwrap() * r_og * target;
        let e = pose_error(
            &r_og,
            &current,
            &target,
            &Vector3::zeros(),
            &Vector3::zeros(),
        );
        let s = paper_step(&e, &CorrectionParams::default()).unwrap();
        let Step::Rotate { axis, angle } = s else {
            panic!("{s:?}")
        };
        assert_eq!(axis, 2);
        assert!((angle + 0.01).abs() < 1e-12);
    }

    #[test]
    fn geodesic_removes_the_whole_rotation() {
        let r_og = matrix_from_euler([0.1, -0.2, 0.5]);
        let target = matrix_from_euler([0.0, 0.0, 0.3]);
        let off = matrix_from_euler([0.004, -0.003, 0.002]);
        let current = r_og.inverse() * off * r_og * target;
        let e = pose_error(
            &r_og,
            &current,
            &target,
            &Vector3::zeros(),
            &Vector3::zeros(),
        );
        let Step::Twist { rotvec, delta } =
            geodesic_step(&e, &CorrectionParams::default()).unwrap()
        else {
            panic!()
        };
        assert_eq!(delta, Vector3::zeros());
        assert!((exp(&rotvec) * off).angle() < 1e-9);
    }

    #[test]
    fn broyden_learns_a_wrong_model() {
        // A linear plant: e = A x with A the model rotated by 60 deg (a wrong R_og) and a lever.
        let lever = Vector3::new(0.0, 0.1, -0.3);
        let mut a = Matrix6::identity();
        a.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-lever.cross_matrix()));
        let wrong = elementary(2, 60f64.to_radians()).unwrap();
        let mut rot6 = Matrix6::zeros();
        rot6.fixed_view_mut::<3, 3>(0, 0).copy_from(wrong.matrix());
        rot6.fixed_view_mut::<3, 3>(3, 3).copy_from(wrong.matrix());
        let a = rot6 * a;
        let mut x = Vector6::new(0.004, -0.003, 0.009, 0.004, -0.002, 0.005);
        let p = CorrectionParams::default();
        let mut b = Broyden::new(Vector3::zeros(), 0.5, 0.02).unwrap();
        let mut iterations = 0;
        loop {
            let e = a * x;
            let err = PoseError {
                e: exp(&e.fixed_rows::<3>(3).into_owned()),
                euler_et: crate::rotation::euler_from_rotation(
                    &exp(&e.fixed_rows::<3>(3).into_owned()).inverse(),
                ),
                dc_o: e.fixed_rows::<3>(0).into_owned(),
            };
            match b.step(&err, &p).unwrap() {
                Step::Converged => break,
                Step::Twist { delta, rotvec } => {
                    x.fixed_rows_mut::<3>(0).add_assign(delta);
                    x.fixed_rows_mut::<3>(3).add_assign(rotvec);
                }
                s => panic!("{s:?}"),
            }
            iterations += 1;
            assert!(iterations < 20, "no convergence");
        }
        assert!(iterations <= 12, "{iterations} iterations");
    }

    #[test]
    fn bad_params_are_refused() {
        let p = CorrectionParams {
            saturation_angle: 0.0,
            ..CorrectionParams::default()
        };
        assert!(paper_step(&err([0.0; 3], [0.0; 3]), &p).is_err());
        assert!(paper_step(
            &err([f64::NAN, 0.0, 0.0], [0.0; 3]),
            &CorrectionParams::default()
        )
        .is_err());
    }
}
