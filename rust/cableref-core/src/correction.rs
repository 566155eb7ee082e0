//! The paper's correction law (eqs. 10 to 15): orientation first, one elementary rotation per
//! iteration about the axis of largest error, then position; each saturated, and accumulated on
//! the commanded pose of the controller.

use nalgebra::Vector3;

use crate::error::{check_finite, Error, Result};
use crate::rotation::{elementary, pose_parts, Pose, PoseError};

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
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::{matrix_from_euler, pose_error};
    use nalgebra::Rotation3;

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
