//! Forward kinematics: `min_x |L(x) - l|^2` by Levenberg-Marquardt with the analytic Jacobian
//! built from the unit cable directions, warm-started from a guess.
//!
//! The orientation is updated on the left by a rotation vector in H_O (`R <- exp(dtheta) R`),
//! so the Jacobian row of cable i is `[-u_i^T, -((R b_i) x u_i)^T]` (the derivative of the
//! wrapped length with respect to the platform point is `-u_i`; the wrap term cancels), and the
//! solve has no Euler-angle singularity.

use nalgebra::{Matrix6, Rotation3, Vector3, Vector6};

use crate::error::{check_finite, Error, Result};
use crate::geometry::Robot;
use crate::rotation::{pose_from_parts, pose_parts, Pose};

/// Options of the FK solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FkOptions {
    /// Iteration budget; running out of it is an error.
    pub max_iterations: usize,
    /// Converged once a step is shorter than this (m and rad).
    pub step_tolerance: f64,
    /// Largest accepted RMS length residual (m) at convergence: beyond it the lengths are
    /// inconsistent with the model (or the solve found a wrong local minimum) and it is an error.
    pub max_residual: f64,
}

impl Default for FkOptions {
    fn default() -> Self {
        FkOptions {
            max_iterations: 100,
            step_tolerance: 1e-12,
            max_residual: 1e-6,
        }
    }
}

/// The result of a converged FK solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FkSolution {
    pub pose: Pose,
    pub iterations: usize,
    /// RMS of `L(x) - l` (m).
    pub residual_rms: f64,
}

impl Robot {
    /// Residuals `L(x) - l` into `f` and, when `jac` is given, the Jacobian (m x 6, row-major).
    fn fk_eval(
        &self,
        r: &Vector3<f64>,
        rot: &Rotation3<f64>,
        lengths: &[f64],
        f: &mut [f64],
        jac: Option<&mut [[f64; 6]]>,
    ) -> Result<()> {
        match jac {
            None => {
                let pose = pose_from_parts(r, rot);
                self.ik_into(&pose, f)?;
            }
            Some(j) => {
                for i in 0..self.cables.len() {
                    let rb = rot * self.cables[i].platform;
                    let s = self.cable_state(i, &(r + rb))?;
                    f[i] = s.length;
                    let m = rb.cross(&s.direction);
                    j[i] = [
                        -s.direction.x,
                        -s.direction.y,
                        -s.direction.z,
                        -m.x,
                        -m.y,
                        -m.z,
                    ];
                }
            }
        }
        for (fi, li) in f.iter_mut().zip(lengths) {
            *fi -= li;
        }
        Ok(())
    }

    /// Forward kinematics from `lengths`, starting at `guess` (default: [`Robot::default_guess`]).
    pub fn fk(&self, lengths: &[f64], guess: Option<&Pose>, opt: &FkOptions) -> Result<FkSolution> {
        let m = self.cables.len();
        if lengths.len() != m {
            return Err(Error::Input(format!(
                "lengths: expected {m} values (one per cable), got {}",
                lengths.len()
            )));
        }
        check_finite("lengths", lengths)?;
        if let Some(i) = lengths.iter().position(|&l| l <= 0.0) {
            return Err(Error::Input(format!(
                "lengths[{i}]: must be > 0, got {}",
                lengths[i]
            )));
        }
        let x0 = match guess {
            Some(g) => {
                check_finite("guess", g)?;
                *g
            }
            None => self.default_guess(),
        };
        let (mut r, mut rot) = pose_parts(&x0);
        // Small stack buffers for the usual robots (<= 16 cables), heap otherwise.
        let mut f = vec![0.0; m];
        let mut f_try = vec![0.0; m];
        let mut jac = vec![[0.0; 6]; m];
        self.fk_eval(&r, &rot, lengths, &mut f, Some(&mut jac))
            .map_err(|e| crate::ik::prefix(e, "fk: the guess is not a valid pose: "))?;
        let mut cost: f64 = f.iter().map(|x| x * x).sum();
        let mut lambda = 1e-6;
        for it in 1..=opt.max_iterations {
            let mut a = Matrix6::<f64>::zeros();
            let mut g = Vector6::<f64>::zeros();
            for (row, fi) in jac.iter().zip(&f) {
                let jr = Vector6::from_row_slice(row);
                a += jr * jr.transpose();
                g += jr * *fi;
            }
            let mut accepted = false;
            while lambda < 1e12 {
                let mut damped = a;
                for k in 0..6 {
                    damped[(k, k)] += lambda * (a[(k, k)] + 1e-9);
                }
                let Some(ch) = damped.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let step = -ch.solve(&g);
                let r_try = r + step.fixed_rows::<3>(0);
                let rot_try = Rotation3::new(step.fixed_rows::<3>(3).into_owned()) * rot;
                let ok = self
                    .fk_eval(&r_try, &rot_try, lengths, &mut f_try, None)
                    .is_ok();
                let cost_try: f64 = if ok {
                    f_try.iter().map(|x| x * x).sum()
                } else {
                    f64::INFINITY
                };
                if cost_try <= cost {
                    r = r_try;
                    rot = rot_try;
                    cost = cost_try;
                    lambda = (lambda / 3.0).max(1e-12);
                    accepted = true;
                    let small = step.amax() < opt.step_tolerance || cost < 1e-26 * m as f64;
                    self.fk_eval(&r, &rot, lengths, &mut f, Some(&mut jac))?;
                    if small {
                        return self.fk_finish(&r, &rot, cost, it, opt);
                    }
                    break;
                }
                lambda *= 4.0;
            }
            if !accepted {
                // No step reduces the cost: a stationary point (the gradient is zero to rounding).
                return self.fk_finish(&r, &rot, cost, it, opt);
            }
        }
        Err(Error::Kinematics(format!(
            "fk: no convergence in {} iterations (RMS residual {:.3e} m)",
            opt.max_iterations,
            (cost / m as f64).sqrt()
        )))
    }

    fn fk_finish(
        &self,
        r: &Vector3<f64>,
        rot: &Rotation3<f64>,
        cost: f64,
        iterations: usize,
        opt: &FkOptions,
    ) -> Result<FkSolution> {
        let residual_rms = (cost / self.cables.len() as f64).sqrt();
        if residual_rms > opt.max_residual {
            return Err(Error::Kinematics(format!(
                "fk: lengths inconsistent with the model or a poor guess: RMS residual \
                 {residual_rms:.3e} m > max_residual {:.1e} m",
                opt.max_residual
            )));
        }
        Ok(FkSolution {
            pose: pose_from_parts(r, rot),
            iterations,
            residual_rms,
        })
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use crate::ik::tests::ipanema;
    use crate::rotation::matrix_from_euler;
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn fk_from_default_guess() {
        let r = ipanema();
        let x = [0.3, -0.4, 1.2, 0.05, -0.03, 0.2];
        let l = r.ik(&x).unwrap();
        let s = r.fk(&l, None, &FkOptions::default()).unwrap();
        for k in 0..6 {
            assert!(
                (s.pose[k] - x[k]).abs() < 1e-7,
                "{k}: {:?} vs {x:?}",
                s.pose
            );
        }
    }

    #[test]
    fn inconsistent_lengths_are_an_error() {
        let r = ipanema();
        let mut l = r.ik(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]).unwrap();
        l[0] += 0.05;
        let e = r.fk(&l, None, &FkOptions::default()).unwrap_err();
        assert!(e.to_string().contains("residual"), "{e}");
        // ... but a looser bound accepts the least-squares pose, as the simulator needs.
        let opt = FkOptions {
            max_residual: 0.1,
            ..FkOptions::default()
        };
        assert!(r.fk(&l, None, &opt).is_ok());
        assert!(r.fk(&l[..7], None, &opt).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        #[test]
        fn fk_of_ik_round_trips(x in -3.0f64..3.0, y in -2.0f64..2.0, z in -0.3f64..2.5,
                                a in -0.4f64..0.4, b in -0.4f64..0.4, c in -0.4f64..0.4,
                                dx in -0.05f64..0.05, da in -0.05f64..0.05) {
            let r = ipanema();
            let pose = [x, y, z, a, b, c];
            let l = r.ik(&pose).unwrap();
            let guess = [x + dx, y - dx, z + dx, a + da, b - da, c + da];
            let s = r.fk(&l, Some(&guess), &FkOptions::default()).unwrap();
            for k in 0..3 {
                prop_assert!((s.pose[k] - pose[k]).abs() < 1e-7);
            }
            let d = matrix_from_euler([s.pose[3], s.pose[4], s.pose[5]])
                * matrix_from_euler([a, b, c]).inverse();
            // |R_fk R^T - I| bounds the angle; `angle()` itself loses precision near zero (acos).
            prop_assert!((d.matrix() - nalgebra::Matrix3::identity()).amax() < 1e-7);
        }
    }
}
