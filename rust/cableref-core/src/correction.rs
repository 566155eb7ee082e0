//! Correction laws. The paper's (eqs. 10 to 15): orientation first, one elementary rotation per
//! iteration about the axis of largest error, then position; each saturated, and accumulated on
//! the commanded pose of the controller. Beyond the paper: `geodesic` (the whole orientation error
//! in one rotation about its axis, then position) and `Broyden` (a simultaneous 6-DOF correction
//! from a sensitivity matrix that starts from the model and learns from each observed response).

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use crate::error::{check_finite, Error, Result};
use crate::rotation::{elementary, exp, log, pose_parts, rotation_maximising, Pose, PoseError};

/// Default convergence threshold on every Euler angle of `E^T` (deg; paper section 4.3).
pub const THRESHOLD_ANGLE_DEG: f64 = 0.01;
/// Default convergence threshold on every component of `dc_O` (mm; paper section 4.3).
pub const THRESHOLD_POSITION_MM: f64 = 0.1;
/// Default largest elementary rotation per iteration (deg; paper eq. 12).
pub const SATURATION_ANGLE_DEG: f64 = 3.0;
/// Default largest translation per component and iteration (mm; paper eq. 14).
pub const SATURATION_POSITION_MM: f64 = 5.0;
/// Strategy jacobian: default length (m) that makes radians comparable to metres in its norms.
pub const JACOBIAN_SCALE_M: f64 = 0.5;
/// Strategy jacobian: default initial trust radius (m, in the scaled norm).
pub const JACOBIAN_RADIUS_M: f64 = 0.02;
/// A measurement's standard error is never taken below this fraction of the thresholds: the
/// frames of one window share the detector's pose-dependent bias, which averaging does not
/// remove. Used by `cableref.procedure.correction.measurement_noise` and by [`Broyden::step`]
/// when no noise is given.
pub const MEASUREMENT_NOISE_FLOOR: f64 = 0.1;
/// A different concept from [`MEASUREMENT_NOISE_FLOOR`]: a purely numerical floor (fraction of
/// the thresholds, far below any camera's noise) under standard errors *given* to
/// [`Broyden::step`], so that the inverse-variance weights stay finite for a zero response or a
/// zero given noise. Through the Python loop the given noise is already floored at
/// [`MEASUREMENT_NOISE_FLOOR`], so there this one never binds.
pub const WEIGHT_NOISE_FLOOR: f64 = 1e-3;

/// Thresholds and saturations of the correction (rad, m), and the tuning of the strategies.
/// Every default is one of the named constants above, converted to SI here only.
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
    /// Strategy jacobian: see [`Broyden::scale`] (m).
    pub jacobian_scale: f64,
    /// Strategy jacobian: see [`Broyden::radius`] (m).
    pub jacobian_radius: f64,
    /// See [`MEASUREMENT_NOISE_FLOOR`] (fraction of the thresholds).
    pub noise_floor: f64,
}

impl Default for CorrectionParams {
    fn default() -> Self {
        CorrectionParams {
            threshold_angle: THRESHOLD_ANGLE_DEG.to_radians(),
            threshold_position: THRESHOLD_POSITION_MM / 1000.0,
            saturation_angle: SATURATION_ANGLE_DEG.to_radians(),
            saturation_position: SATURATION_POSITION_MM / 1000.0,
            jacobian_scale: JACOBIAN_SCALE_M,
            jacobian_radius: JACOBIAN_RADIUS_M,
            noise_floor: MEASUREMENT_NOISE_FLOOR,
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
            ("jacobian_scale", self.jacobian_scale),
            ("jacobian_radius", self.jacobian_radius),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Input(format!(
                    "{name}: must be a finite number > 0, got {v}"
                )));
            }
        }
        if !(self.noise_floor.is_finite() && self.noise_floor >= 0.0) {
            return Err(Error::Input(format!(
                "noise_floor: must be a finite number >= 0, got {}",
                self.noise_floor
            )));
        }
        Ok(())
    }

    /// The floor `[position (m), rotation (rad)]` under a measurement's standard errors.
    pub fn noise_floor_si(&self) -> [f64; 2] {
        [
            self.noise_floor * self.threshold_position,
            self.noise_floor * self.threshold_angle,
        ]
    }
}

/// The correction strategies: the paper's, and two beyond it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Strategy {
    /// Eqs. 10 to 15: one elementary rotation per iteration, orientation first, then position.
    Paper,
    /// The whole orientation error in one rotation about its axis, then position as the paper.
    Geodesic,
    /// A simultaneous 6-DOF correction from a learnt sensitivity ([`Broyden`]).
    Jacobian,
}

impl Strategy {
    /// Every strategy, in the order the documentation lists them.
    pub const ALL: [Strategy; 3] = [Strategy::Paper, Strategy::Geodesic, Strategy::Jacobian];

    /// The name used in cell files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Paper => "paper",
            Strategy::Geodesic => "geodesic",
            Strategy::Jacobian => "jacobian",
        }
    }
}

impl std::str::FromStr for Strategy {
    type Err = Error;
    fn from_str(s: &str) -> Result<Strategy> {
        Strategy::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                Error::Input(format!(
                    "strategy: must be one of paper, geodesic, jacobian, got {s:?}"
                ))
            })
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

/// The kind of a [`Step`], without its values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StepKind {
    Converged,
    Rotate,
    Translate,
    Twist,
}

impl StepKind {
    pub const ALL: [StepKind; 4] = [
        StepKind::Converged,
        StepKind::Rotate,
        StepKind::Translate,
        StepKind::Twist,
    ];

    /// The name in logs and reports (`Step.to_dict()["kind"]`).
    pub fn name(self) -> &'static str {
        match self {
            StepKind::Converged => "converged",
            StepKind::Rotate => "rotate",
            StepKind::Translate => "translate",
            StepKind::Twist => "twist",
        }
    }
}

impl Step {
    pub fn kind(&self) -> StepKind {
        match self {
            Step::Converged => StepKind::Converged,
            Step::Rotate { .. } => StepKind::Rotate,
            Step::Translate { .. } => StepKind::Translate,
            Step::Twist { .. } => StepKind::Twist,
        }
    }

    /// The step of a kind from its values; the values a kind has no use for are ignored.
    pub fn from_parts(
        kind: StepKind,
        axis: usize,
        angle: f64,
        delta: Vector3<f64>,
        rotvec: Vector3<f64>,
    ) -> Step {
        match kind {
            StepKind::Converged => Step::Converged,
            StepKind::Rotate => Step::Rotate { axis, angle },
            StepKind::Translate => Step::Translate { delta },
            StepKind::Twist => Step::Twist { delta, rotvec },
        }
    }

    /// Axis of a rotation (0 for the other kinds).
    pub fn axis(&self) -> usize {
        match self {
            Step::Rotate { axis, .. } => *axis,
            _ => 0,
        }
    }

    /// Angle of a rotation (rad; 0 for the other kinds).
    pub fn angle(&self) -> f64 {
        match self {
            Step::Rotate { angle, .. } => *angle,
            _ => 0.0,
        }
    }

    /// Translation of a translation or a twist (m; zero for the other kinds).
    pub fn delta(&self) -> Vector3<f64> {
        match self {
            Step::Translate { delta } | Step::Twist { delta, .. } => *delta,
            _ => Vector3::zeros(),
        }
    }

    /// Rotation vector of a twist (rad; zero for the other kinds).
    pub fn rotvec(&self) -> Vector3<f64> {
        match self {
            Step::Twist { rotvec, .. } => *rotvec,
            _ => Vector3::zeros(),
        }
    }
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

/// Strategy `jacobian`: a simultaneous 6-DOF correction from the sensitivity `J = de/dx` of the
/// error `e = [dc_O; log E]` (m, rad) to a commanded twist `dx = [dr; dtheta]` (m, rad, in H_O,
/// about P). Steps are Newton steps `dx = -J^-1 e`, saturated per component (position) and by
/// angle (rotation), within a trust region.
///
/// Why a structured sensitivity: with eqs. 7 to 9, a twist of the platform moves P' by
/// `dr + dtheta x l` (`l` the lever arm from P to P', in H_O) and turns it by `dtheta`; the camera
/// sees both through the true `R_og`, while the error is formed with the given one, so
/// `J = [[Q, -Q [l]x], [0, Q]]`, i.e. `de_pos = Q (dr + dtheta x l)` and `de_rot = Q dtheta`,
/// with `Q = R_og(given) R_og(true)^T` the error of the given `R_og`. Six numbers, against 36
/// for a general matrix: one or two moves determine them where rank-one updates need six.
///
/// The update (Broyden-type, multi-secant): after every move, `Q` and `l` are refitted to the
/// secant equations `de_k = J dx_k` of *all* moves so far, each weighted by the inverse variance
/// of its response (the two measurements' standard errors, plus a 2 % model error), with a prior
/// pulling `l` to the guess (`lever_sigma`) and `Q` to the identity (`rog_sigma`). Small moves
/// at the noise floor thus carry little weight and cannot corrupt what larger moves taught.
#[derive(Debug, Clone, PartialEq)]
pub struct Broyden {
    /// The current sensitivity `de/dx`.
    pub jacobian: Matrix6<f64>,
    /// Length (m) that makes radians comparable to metres in the norms.
    pub scale: f64,
    /// Trust radius in the scaled norm (m).
    pub radius: f64,
    /// Refits done so far (one per observed move).
    pub updates: usize,
    /// Prior spread of the lever-arm guess (m).
    pub lever_sigma: f64,
    /// Prior spread of the given `R_og` (rad).
    pub rog_sigma: f64,
    q: Matrix3<f64>,
    lever: Vector3<f64>,
    lever_prior: Vector3<f64>,
    history: Vec<Secant>,
    last: Option<Pending>,
}

/// One observed response: commanded twist, error change, and the variances of its position
/// (m^2) and rotation (rad^2) components.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Secant {
    dx: Vector6<f64>,
    de: Vector6<f64>,
    var_pos: f64,
    var_rot: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    dx: Vector6<f64>,
    e: Vector6<f64>,
    noise: [f64; 2],
}

/// Relative error of the structured model (IPAnema 3 with anchors, pulleys and cables off by
/// the simulator's spreads: the true sensitivity differs from the structure by up to 2 %).
const MODEL_ERROR: f64 = 0.02;

fn structured(q: &Matrix3<f64>, lever: &Vector3<f64>) -> Matrix6<f64> {
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(q);
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(q);
    // dtheta x l = -[l]x dtheta
    j.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-q * lever.cross_matrix()));
    j
}

fn split(v: &Vector6<f64>) -> (Vector3<f64>, Vector3<f64>) {
    (
        v.fixed_rows::<3>(0).into_owned(),
        v.fixed_rows::<3>(3).into_owned(),
    )
}

impl Broyden {
    /// Start from the model with lever arm `lever` (P to P' in H_O, a guess; zero is allowed),
    /// with the tuning `jacobian_scale` and `jacobian_radius` of `p`.
    pub fn new(lever: Vector3<f64>, p: &CorrectionParams) -> Result<Broyden> {
        check_finite("lever", lever.as_slice())?;
        p.validate()?;
        Ok(Broyden {
            jacobian: structured(&Matrix3::identity(), &lever),
            scale: p.jacobian_scale,
            radius: p.jacobian_radius,
            updates: 0,
            lever_sigma: 0.1,
            rog_sigma: 30f64.to_radians(),
            q: Matrix3::identity(),
            lever,
            lever_prior: lever,
            history: Vec::new(),
            last: None,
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

    /// Learn from the last move's response, then decide the next step. `noise`: the standard
    /// errors `[position (m), rotation (rad)]` of this measurement; `None` takes the floor
    /// `p.noise_floor` of the thresholds.
    pub fn step(
        &mut self,
        err: &PoseError,
        p: &CorrectionParams,
        noise: Option<[f64; 2]>,
    ) -> Result<Step> {
        p.validate()?;
        check_finite("dc_o", err.dc_o.as_slice())?;
        let noise = match noise {
            Some(n) => {
                if !n.iter().all(|v| v.is_finite() && *v >= 0.0) {
                    return Err(Error::Input(format!(
                        "noise: standard errors must be finite and >= 0, got {n:?}"
                    )));
                }
                // A floor far below any camera's: weights stay finite for a zero response.
                [
                    n[0].max(WEIGHT_NOISE_FLOOR * p.threshold_position),
                    n[1].max(WEIGHT_NOISE_FLOOR * p.threshold_angle),
                ]
            }
            None => p.noise_floor_si(),
        };
        let e = Self::error_vector(err);
        if let Some(prev) = self.last.take() {
            self.learn(&prev, &e, noise);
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
        self.last = Some(Pending { dx, e, noise });
        Ok(Step::Twist {
            delta: dx.fixed_rows::<3>(0).into_owned(),
            rotvec: dx.fixed_rows::<3>(3).into_owned(),
        })
    }

    fn learn(&mut self, prev: &Pending, e: &Vector6<f64>, noise: [f64; 2]) {
        let (dx, e_prev) = (prev.dx, prev.e);
        let de = e - e_prev;
        let (de_pos, de_rot) = split(&de);
        let s = Secant {
            dx,
            de,
            var_pos: prev.noise[0].powi(2)
                + noise[0].powi(2)
                + (MODEL_ERROR * de_pos.norm()).powi(2),
            var_rot: prev.noise[1].powi(2)
                + noise[1].powi(2)
                + (MODEL_ERROR * de_rot.norm()).powi(2),
        };
        let predicted_before =
            self.weighted_norm(&e_prev) - self.weighted_norm(&(e_prev + self.jacobian * dx));
        self.history.push(s);
        self.refit();
        self.updates += 1;
        // Trust region: the decrease achieved against the one predicted. A step that failed only
        // because the sensitivity was wrong, and that the refitted one now explains, is no reason
        // to shrink (that is how a wrong R_og is learnt); responses within the noise say nothing.
        let achieved = self.weighted_norm(&e_prev) - self.weighted_norm(e);
        let noise_norm = (s.var_pos.sqrt() + self.scale * s.var_rot.sqrt()) * 3.0;
        if predicted_before.abs() < noise_norm {
            return;
        }
        let ratio = achieved / predicted_before;
        let taken = self.weighted_norm(&dx);
        let residual = de - self.jacobian * dx;
        let (r_pos, r_rot) = split(&residual);
        let explained = r_pos.norm_squared() / s.var_pos + r_rot.norm_squared() / s.var_rot < 25.0;
        if ratio < 0.25 && !explained {
            self.radius = (0.5 * taken).max(1e-5);
        } else if ratio > 0.75 {
            self.radius = self.radius.max(2.0 * taken);
        }
    }

    /// Fit `Q` (weighted Kabsch of observed against modelled responses, with the prior) and the
    /// lever arm (weighted least squares with the prior), alternately, to every response seen.
    fn refit(&mut self) {
        let prior_q = 1.0 / (2.0 * self.rog_sigma * self.rog_sigma);
        let prior_l = 1.0 / (self.lever_sigma * self.lever_sigma);
        let (mut q, mut lever) = (self.q, self.lever);
        for _ in 0..50 {
            // Q maximises tr(Q^T H): H = sum w b a^T, plus the prior's pull to the identity.
            let mut h = Matrix3::identity() * prior_q;
            for s in &self.history {
                let (dr, dth) = split(&s.dx);
                let (b_pos, b_rot) = split(&s.de);
                let a_pos = dr + dth.cross(&lever);
                h += b_pos * a_pos.transpose() / s.var_pos + b_rot * dth.transpose() / s.var_rot;
            }
            // No span check here (unlike `kabsch`): the prior keeps H full rank.
            let Some(fit) = rotation_maximising(&h) else {
                return;
            };
            q = fit;
            // Q^T de_pos - dr = dtheta x l = [dtheta]x l, for every move.
            let mut ata = Matrix3::identity() * prior_l;
            let mut aty = self.lever_prior * prior_l;
            for s in &self.history {
                let (dr, dth) = split(&s.dx);
                let (b_pos, _) = split(&s.de);
                let a = dth.cross_matrix();
                let y = q.transpose() * b_pos - dr;
                ata += a.transpose() * a / s.var_pos;
                aty += a.transpose() * y / s.var_pos;
            }
            let Some(l) = ata.cholesky().map(|c| c.solve(&aty)) else {
                return;
            };
            let change = (l - lever).norm();
            lever = l;
            if change < 1e-9 {
                break;
            }
        }
        // Keep the last good fit when this one is not finite (it cannot be, with the variances'
        // floors, but a NaN here would reach the robot as a command).
        if q.iter().chain(lever.iter()).all(|v| v.is_finite()) {
            self.q = q;
            self.lever = lever;
            self.jacobian = structured(&q, &lever);
        }
    }

    /// Forget the last step (the move was not made).
    pub fn cancel(&mut self) {
        self.last = None;
    }

    /// The lever arm of the current sensitivity (m, in H_O).
    pub fn lever(&self) -> Vector3<f64> {
        self.lever
    }

    /// The fitted error of the given `R_og` (`Q`, identity when it is right).
    pub fn rog_error(&self) -> Matrix3<f64> {
        self.q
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

    /// A linear plant with the structure: `e = A (x - x*)`, `A` the model turned by `wrong` (an
    /// error of the given R_og) with lever arm `lever`.
    fn plant(wrong: Rotation3<f64>, lever: Vector3<f64>) -> Matrix6<f64> {
        structured(wrong.matrix(), &lever)
    }

    fn error_of(e: Vector6<f64>) -> PoseError {
        let rot = exp(&e.fixed_rows::<3>(3).into_owned());
        PoseError {
            e: rot,
            euler_et: crate::rotation::euler_from_rotation(&rot.inverse()),
            dc_o: e.fixed_rows::<3>(0).into_owned(),
        }
    }

    /// Runs the strategy on `a` from `x`, with measurement noise `sigma` (m, rad) drawn from a
    /// fixed LCG; returns the iterations to convergence and the final true error.
    fn run(
        b: &mut Broyden,
        a: &Matrix6<f64>,
        mut x: Vector6<f64>,
        sigma: [f64; 2],
        seed: u64,
    ) -> (usize, Vector6<f64>) {
        let p = CorrectionParams::default();
        let mut state = seed;
        let mut gauss = move || {
            // Box-Muller on a 64-bit LCG: deterministic noise, no dependency.
            let mut u = || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (u1, u2) = (u(), u());
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        };
        for iterations in 0..30 {
            let mut e = a * x;
            for i in 0..6 {
                e[i] += gauss() * sigma[i / 3];
            }
            match b.step(&error_of(e), &p, Some(sigma)).unwrap() {
                Step::Converged => return (iterations, a * x),
                Step::Twist { delta, rotvec } => {
                    x.fixed_rows_mut::<3>(0).add_assign(delta);
                    x.fixed_rows_mut::<3>(3).add_assign(rotvec);
                }
                s => panic!("{s:?}"),
            }
        }
        panic!("no convergence in 30 iterations: {x:?}")
    }

    #[test]
    fn broyden_learns_a_wrong_rog_and_the_lever() {
        // R_og 60 deg off about x, the lever guessed 5 cm off: after one move Q is known, after
        // two the lever; the paper-like start (about 10 mm, 0.5 deg) needs a few iterations only.
        let lever = Vector3::new(-0.1, -0.07, -0.3);
        let a = plant(elementary(0, 60f64.to_radians()).unwrap(), lever);
        let x = Vector6::new(0.004, -0.003, 0.009, 0.004, -0.002, 0.005);
        let mut b = Broyden::new(
            lever + Vector3::new(0.03, -0.03, 0.03),
            &CorrectionParams::default(),
        )
        .unwrap();
        let (iterations, e) = run(&mut b, &a, x, [0.0, 0.0], 1);
        assert!(iterations <= 5, "{iterations} iterations");
        assert!(e.fixed_rows::<3>(0).amax() < 1e-4 && e.fixed_rows::<3>(3).amax() < 1.75e-4);
        let q = elementary(0, 60f64.to_radians()).unwrap();
        // Up to the priors' pull (to the identity, to the guess), against a 2 % model error.
        let angle = Rotation3::from_matrix(&(b.rog_error() * q.matrix().transpose())).angle();
        assert!(angle < 0.1f64.to_radians(), "Q off by {angle} rad");
        assert!((b.lever() - lever).norm() < 5e-3, "{}", b.lever());
    }

    #[test]
    fn broyden_learns_with_noisy_measurements() {
        // Noise at a quarter of the thresholds (the early stop of a measurement window): small
        // moves near the end must not corrupt what the large ones taught.
        let lever = Vector3::new(0.0, 0.75, 0.0);
        let a = plant(elementary(2, 60f64.to_radians()).unwrap(), lever);
        let x = Vector6::new(-0.018, 0.009, -0.006, -0.005, -0.015, 0.008);
        for seed in 0..20 {
            let mut b =
                Broyden::new(Vector3::new(0.0, 0.7, 0.05), &CorrectionParams::default()).unwrap();
            let sigma = [0.025e-3, 0.0025f64.to_radians()];
            let (iterations, e) = run(&mut b, &a, x, sigma, seed);
            assert!(iterations <= 8, "seed {seed}: {iterations} iterations");
            // Converged on a noisy measurement: the truth is within threshold + a few sigma.
            assert!(e.fixed_rows::<3>(0).amax() < 0.2e-3, "seed {seed}: {e}");
            let q = elementary(2, 60f64.to_radians()).unwrap();
            let angle = Rotation3::from_matrix(&(b.rog_error() * q.matrix().transpose())).angle();
            assert!(
                angle < 1f64.to_radians(),
                "seed {seed}: Q off by {angle} rad"
            );
        }
    }

    #[test]
    fn broyden_trust_region() {
        let p = CorrectionParams::default();
        let e0 = Vector6::new(0.004, -0.003, 0.004, 0.002, -0.001, 0.001);
        let after = |b: &mut Broyden, a: &Matrix6<f64>| -> f64 {
            let Step::Twist { delta, rotvec } = b.step(&error_of(e0), &p, None).unwrap() else {
                panic!()
            };
            let mut dx = Vector6::zeros();
            dx.fixed_rows_mut::<3>(0).copy_from(&delta);
            dx.fixed_rows_mut::<3>(3).copy_from(&rotvec);
            b.step(&error_of(e0 + a * dx), &p, None).unwrap();
            b.radius
        };
        // A response no rotation Q and lever can explain (a tenth of the move: a rotation keeps
        // lengths): shrink to half the step taken.
        let mut b = Broyden::new(Vector3::zeros(), &CorrectionParams::default()).unwrap();
        assert!(after(&mut b, &(Matrix6::identity() * 0.1)) < 0.005);
        // A wrong R_og: the step fails, but the refit explains it, so the radius stays.
        let mut b = Broyden::new(Vector3::zeros(), &CorrectionParams::default()).unwrap();
        let wrong = plant(
            elementary(1, 100f64.to_radians()).unwrap(),
            Vector3::zeros(),
        );
        assert_eq!(after(&mut b, &wrong), 0.02);
    }

    #[test]
    fn broyden_with_a_robot_that_does_not_move() {
        // Every response zero (a controller that ignores commands), noise given as zero: the
        // steps stay finite and the trust region shrinks, so the loop's stall check ends it.
        let p = CorrectionParams::default();
        let mut b =
            Broyden::new(Vector3::new(0.0, 0.0, -0.3), &CorrectionParams::default()).unwrap();
        let e = error_of(Vector6::new(0.004, -0.003, 0.009, 0.004, -0.002, 0.005));
        for _ in 0..12 {
            match b.step(&e, &p, Some([0.0, 0.0])).unwrap() {
                Step::Twist { delta, rotvec } => {
                    assert!(delta.iter().chain(rotvec.iter()).all(|v| v.is_finite()));
                }
                s => panic!("{s:?}"),
            }
        }
        assert!(b.radius < 1e-4, "{}", b.radius);
        assert!(b
            .rog_error()
            .iter()
            .chain(b.lever().iter())
            .all(|v| v.is_finite()));
    }

    #[test]
    fn broyden_refuses_bad_noise() {
        let mut b = Broyden::new(Vector3::zeros(), &CorrectionParams::default()).unwrap();
        let e = error_of(Vector6::new(0.001, 0.0, 0.0, 0.0, 0.0, 0.0));
        let p = CorrectionParams::default();
        assert!(b.step(&e, &p, Some([f64::NAN, 0.0])).is_err());
        assert!(b.step(&e, &p, Some([-1.0, 0.0])).is_err());
        assert!(b.step(&e, &p, None).is_ok());
    }

    #[test]
    fn defaults_are_the_papers_values() {
        // The SI values the loop has always used (bit for bit: runs are reproducible).
        let p = CorrectionParams::default();
        assert_eq!(p.threshold_angle, 0.01f64.to_radians());
        assert_eq!(p.threshold_position, 0.1e-3);
        assert_eq!(p.saturation_angle, 3f64.to_radians());
        assert_eq!(p.saturation_position, 5e-3);
        assert_eq!((p.jacobian_scale, p.jacobian_radius), (0.5, 0.02));
        assert_eq!(
            p.noise_floor_si(),
            [0.1 * p.threshold_position, 0.1 * p.threshold_angle]
        );
        assert!(p.validate().is_ok());
        let bad = CorrectionParams {
            noise_floor: -1.0,
            ..p
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn strategies_and_step_kinds_by_name() {
        for s in Strategy::ALL {
            assert_eq!(s.name().parse::<Strategy>().unwrap(), s);
        }
        assert!("newton".parse::<Strategy>().is_err());
        let twist = Step::Twist {
            delta: Vector3::new(1e-3, 0.0, 0.0),
            rotvec: Vector3::new(0.0, 0.0, 0.01),
        };
        let back = Step::from_parts(twist.kind(), 0, 0.0, twist.delta(), twist.rotvec());
        assert_eq!(back, twist);
        assert_eq!(StepKind::Twist.name(), "twist");
        let rot = Step::from_parts(StepKind::Rotate, 2, 0.1, Vector3::x(), Vector3::y());
        assert_eq!(
            rot,
            Step::Rotate {
                axis: 2,
                angle: 0.1
            }
        );
        assert_eq!(
            (rot.delta(), rot.rotvec()),
            (Vector3::zeros(), Vector3::zeros())
        );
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
