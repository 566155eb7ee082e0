//! Seventh-order (septic) rest-to-rest motions and the cycle sampler (paper section 3.3).
//!
//! `s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7` (docs/DESIGN.md): position, velocity,
//! acceleration and jerk are continuous; velocity, acceleration and jerk vanish at both ends.
//! In the operational space the position runs along the straight line and the orientation along
//! the geodesic `R(t) = exp(s(t) log(R_end R_start^T)) R_start`, a rotation about one fixed axis
//! of H_O; in the joint space the cable lengths are interpolated with `s(t)` instead.
//!
//! Every sample of a trajectory is checked against the cable length limits and the workspace box
//! when it is built for a cycle time: one that leaves them is refused before its first sample.

use std::sync::Arc;

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::lanes::{lengths_lanes, PoseLanes, TwistLanes, LANES};

use crate::error::{check_finite, Error, Result};
use crate::fk::FkOptions;
use crate::geometry::Robot;
use crate::rotation::{euler_from_rows, euler_regular, pose_parts, Pose};

/// Batches of at least this many operational samples are spread over the cores. The lane kernel
/// samples a 2 s move at 1 ms in about 0.1 ms on one core; below this size waking a second
/// thread (which may have to wait for a busy core) costs more than it saves.
const PARALLEL_SAMPLES: usize = 32_768;

/// Peak of `|s'|` (at tau = 1/2).
pub const PEAK_VELOCITY: f64 = 35.0 / 16.0;
/// Peak of `|s''|` (at tau = (5 -+ sqrt 5) / 10): `84 sqrt(5) / 25`.
pub const PEAK_ACCELERATION: f64 = 7.513_188_404_399_292;
/// Peak of `|s'''|` (at tau = 1/2).
pub const PEAK_JERK: f64 = 52.5;

/// `[s, s', s'', s''']` at `tau` (clamped to [0, 1]), derivatives with respect to tau.
#[inline]
pub fn septic(tau: f64) -> [f64; 4] {
    let t = tau.clamp(0.0, 1.0);
    let u = 1.0 - t;
    let t2 = t * t;
    let t3 = t2 * t;
    [
        t3 * t * (35.0 + t * (-84.0 + t * (70.0 - 20.0 * t))),
        140.0 * t3 * u * u * u,
        420.0 * t2 * u * u * (1.0 - 2.0 * t),
        840.0 * t * u * (1.0 - 5.0 * t + 5.0 * t2),
    ]
}

/// Velocity, acceleration and jerk limits, linear (m/s, m/s^2, m/s^3) and angular (rad/s, ...).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub linear: [f64; 3],
    pub angular: [f64; 3],
}

impl Default for Limits {
    /// Moderate limits for corrections of millimetres and tenths of a degree.
    fn default() -> Self {
        Limits {
            linear: [0.1, 0.5, 5.0],
            angular: [10f64.to_radians(), 50f64.to_radians(), 500f64.to_radians()],
        }
    }
}

impl Limits {
    fn validate(&self) -> Result<()> {
        for (name, v) in [("linear", self.linear), ("angular", self.angular)] {
            for (k, what) in ["velocity", "acceleration", "jerk"].iter().enumerate() {
                if !(v[k].is_finite() && v[k] > 0.0) {
                    return Err(Error::Input(format!(
                        "limits.{name}_{what}: must be a finite number > 0, got {}",
                        v[k]
                    )));
                }
            }
        }
        Ok(())
    }

    /// The shortest duration of a septic move over `distance` (m) and `angle` (rad) that respects
    /// every limit: each peak derivative scales as `amount * peak / T^k`.
    pub fn min_duration(&self, distance: f64, angle: f64) -> f64 {
        let mut t: f64 = 0.0;
        for (amount, lim) in [(distance, self.linear), (angle, self.angular)] {
            t = t
                .max(amount * PEAK_VELOCITY / lim[0])
                .max((amount * PEAK_ACCELERATION / lim[1]).sqrt())
                .max((amount * PEAK_JERK / lim[2]).cbrt());
        }
        t
    }
}

/// Where the interpolation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Space {
    /// Straight line and geodesic of the platform pose; IK at every sample (the paper's way).
    Operational,
    /// Cable lengths interpolated between the IK of both ends.
    Joint,
}

/// How the duration of a move is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Timing {
    /// A given duration (s).
    Duration(f64),
    /// The shortest duration within the limits, rounded up to whole cycles of `cycle` (s) and
    /// never below `min_duration` (s).
    Limits {
        limits: Limits,
        min_duration: f64,
        cycle: f64,
    },
}

/// A rest-to-rest septic move.
#[derive(Debug, Clone)]
pub struct Trajectory {
    robot: Arc<Robot>,
    start: Pose,
    end: Pose,
    duration: f64,
    space: Space,
    r0: Vector3<f64>,
    dr: Vector3<f64>,
    rot0: Rotation3<f64>,
    /// `log(R_end R_start^T)`: the fixed axis of H_O times the angle.
    dtheta: Vector3<f64>,
    /// Its angle and, with `K` the cross-product matrix of its axis, `K R_start` and
    /// `K^2 R_start`: `R(s) = R_start + sin(s theta) K R_start + (1 - cos(s theta)) K^2 R_start`
    /// (Rodrigues), one `sin_cos` per sample.
    theta: f64,
    k_r0: Matrix3<f64>,
    kk_r0: Matrix3<f64>,
    l0: Vec<f64>,
    dl: Vec<f64>,
}

/// The batch samples of a trajectory, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    pub t: Vec<f64>,
    pub poses: Vec<Pose>,
    pub lengths: Vec<f64>,
    pub velocities: Vec<f64>,
}

/// A sample's pose, with the Euler angles that the lane kernel computes (`euler_from_rows`).
fn pose_of(r: &Vector3<f64>, rot: &Rotation3<f64>) -> Pose {
    let m = rot.matrix();
    let rows = std::array::from_fn(|k| m[(k / 3, k % 3)]);
    let e = euler_from_rows(&rows);
    [r.x, r.y, r.z, e[0], e[1], e[2]]
}

/// Number of cycles of `dt` covering `duration` (the last sample is at `duration` exactly).
fn n_cycles(duration: f64, dt: f64) -> usize {
    ((duration / dt) - 1e-9).ceil().max(0.0) as usize
}

fn check_dt(dt: f64) -> Result<()> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::Input(format!(
            "dt: must be a finite number > 0, got {dt}"
        )));
    }
    Ok(())
}

impl Trajectory {
    /// Plan a move; the duration comes from `timing`.
    pub fn new(
        robot: Arc<Robot>,
        start: &Pose,
        end: &Pose,
        timing: Timing,
        space: Space,
    ) -> Result<Self> {
        check_finite("start", start)?;
        check_finite("end", end)?;
        let (r0, rot0) = pose_parts(start);
        let (r1, rot1) = pose_parts(end);
        let dr = r1 - r0;
        let dtheta = crate::rotation::log(&(rot1 * rot0.inverse()));
        let duration = match timing {
            Timing::Duration(d) => {
                if !(d.is_finite() && d > 0.0) {
                    return Err(Error::Input(format!(
                        "duration: must be a finite number > 0 s, got {d}"
                    )));
                }
                d
            }
            Timing::Limits {
                limits,
                min_duration,
                cycle,
            } => {
                limits.validate()?;
                check_dt(cycle)?;
                if !(min_duration.is_finite() && min_duration > 0.0) {
                    return Err(Error::Input(format!(
                        "min_duration: must be a finite number > 0 s, got {min_duration}"
                    )));
                }
                let t = limits
                    .min_duration(dr.norm(), dtheta.norm())
                    .max(min_duration);
                (t / cycle - 1e-9).ceil() * cycle
            }
        };
        let (l0, dl) = match space {
            Space::Operational => (Vec::new(), Vec::new()),
            Space::Joint => {
                let l0 = robot
                    .ik(start)
                    .map_err(|e| crate::ik::prefix(e, "start: "))?;
                let l1 = robot.ik(end).map_err(|e| crate::ik::prefix(e, "end: "))?;
                let dl = l1.iter().zip(&l0).map(|(a, b)| a - b).collect();
                (l0, dl)
            }
        };
        let theta = dtheta.norm();
        let k = if theta > 0.0 {
            (dtheta / theta).cross_matrix()
        } else {
            Matrix3::zeros()
        };
        Ok(Trajectory {
            robot,
            start: *start,
            end: *end,
            duration,
            space,
            r0,
            dr,
            rot0,
            dtheta,
            theta,
            k_r0: k * rot0.matrix(),
            kk_r0: k * k * rot0.matrix(),
            l0,
            dl,
        })
    }

    pub fn duration(&self) -> f64 {
        self.duration
    }

    pub fn start(&self) -> &Pose {
        &self.start
    }

    pub fn end(&self) -> &Pose {
        &self.end
    }

    pub fn space(&self) -> Space {
        self.space
    }

    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// `[s, ds/dt, d2s/dt2, d3s/dt3]` at time `t`.
    pub fn profile(&self, t: f64) -> [f64; 4] {
        let big_t = self.duration;
        let [s, s1, s2, s3] = septic(t / big_t);
        [
            s,
            s1 / big_t,
            s2 / (big_t * big_t),
            s3 / (big_t * big_t * big_t),
        ]
    }

    /// Position and rotation at path parameter `s`.
    #[inline]
    fn pose_rt(&self, s: f64) -> (Vector3<f64>, Rotation3<f64>) {
        let (sn, cs) = (self.theta * s).sin_cos();
        let m = self.rot0.matrix() + self.k_r0 * sn + self.kk_r0 * (1.0 - cs);
        (self.r0 + self.dr * s, Rotation3::from_matrix_unchecked(m))
    }

    /// Lengths and cable velocities at time `t` (the operational path runs IK here).
    fn state_into(
        &self,
        t: f64,
        lengths: &mut [f64],
        velocities: Option<&mut [f64]>,
    ) -> Result<()> {
        let [s, sd, _, _] = self.profile(t);
        match self.space {
            Space::Operational => {
                let (r, rot) = self.pose_rt(s);
                let m: &Matrix3<f64> = rot.matrix();
                match velocities {
                    None => self.robot.lengths_rt(&r, m, lengths, None),
                    Some(ld) => {
                        let (v, w) = (self.dr * sd, self.dtheta * sd);
                        self.robot.lengths_rt(&r, m, lengths, Some((&v, &w, ld)))
                    }
                }
            }
            Space::Joint => {
                for (i, l) in lengths.iter_mut().enumerate() {
                    *l = self.l0[i] + self.dl[i] * s;
                }
                if let Some(ld) = velocities {
                    for (i, v) in ld.iter_mut().enumerate() {
                        *v = self.dl[i] * sd;
                    }
                }
                Ok(())
            }
        }
    }

    /// Pose, lengths and cable velocities at time `t` (clamped to [0, T]). In the joint space the
    /// pose is the forward kinematics of the interpolated lengths (least squares), from `guess`.
    pub fn at(&self, t: f64, guess: Option<&Pose>) -> Result<(Pose, Vec<f64>, Vec<f64>)> {
        if !t.is_finite() {
            return Err(Error::Input(format!("t: must be finite, got {t}")));
        }
        let m = self.robot.n_cables();
        let (mut l, mut v) = (vec![0.0; m], vec![0.0; m]);
        self.state_into(t, &mut l, Some(&mut v))
            .map_err(|e| crate::ik::prefix(e, &format!("t = {t:.3} s: ")))?;
        let pose = match self.space {
            Space::Operational => {
                let (r, rot) = self.pose_rt(self.profile(t)[0]);
                pose_of(&r, &rot)
            }
            Space::Joint => self.joint_pose(&l, guess.unwrap_or(&self.start))?,
        };
        Ok((pose, l, v))
    }

    fn joint_pose(&self, lengths: &[f64], guess: &Pose) -> Result<Pose> {
        // Interpolated lengths of a redundant robot fit no pose exactly: a least-squares pose.
        let opt = FkOptions {
            max_residual: 1e-2,
            ..FkOptions::default()
        };
        Ok(self.robot.fk(lengths, Some(guess), &opt)?.pose)
    }

    /// Check one sample against the limits, naming the cable or the axis and the time.
    fn check_sample(&self, t: f64, lengths: &[f64], r: Option<&Vector3<f64>>) -> Result<()> {
        if let Some((i, l)) = self.robot.limit_violation(lengths) {
            let [lo, hi] = self.robot.cables[i].length_limits;
            return Err(Error::Trajectory(format!(
                "cable {i}: length {l:.4} m leaves its limits [{lo}, {hi}] m at t = {t:.3} s"
            )));
        }
        if let (Some(ws), Some(r)) = (&self.robot.workspace, r) {
            if let Some((k, x)) = ws.violation(r) {
                return Err(Error::Trajectory(format!(
                    "position {} = {x:.4} m leaves the workspace [{}, {}] m at t = {t:.3} s",
                    ["x", "y", "z"][k],
                    ws.min[k],
                    ws.max[k]
                )));
            }
        }
        Ok(())
    }

    /// Times of the samples at cycle `dt`: `0, dt, 2 dt, ..., T` (the last one at T exactly).
    pub fn times(&self, dt: f64) -> Result<Vec<f64>> {
        check_dt(dt)?;
        let n = n_cycles(self.duration, dt);
        Ok((0..=n)
            .map(|k| (k as f64 * dt).min(self.duration))
            .collect())
    }

    /// Check every sample at cycle `dt` without keeping any (what a sampler does first).
    pub fn check(&self, dt: f64) -> Result<()> {
        let m = self.robot.n_cables();
        let times = self.times(dt)?;
        if self.space == Space::Operational {
            const CHUNK: usize = 32 * LANES;
            let (mut l, mut v) = (vec![0.0; CHUNK * m], vec![0.0; CHUNK * m]);
            for ts in times.chunks(CHUNK) {
                let n = ts.len() * m;
                self.fill_operational(ts, None, &mut l[..n], &mut v[..n])?;
            }
            return Ok(());
        }
        let mut l = vec![0.0; m];
        for t in times {
            self.sample_checked(t, &mut l, None)?;
        }
        Ok(())
    }

    fn sample_checked(&self, t: f64, l: &mut [f64], v: Option<&mut [f64]>) -> Result<()> {
        self.state_into(t, l, v)
            .map_err(|e| Error::Trajectory(format!("t = {t:.3} s: {e}")))?;
        let r = match self.space {
            Space::Operational => Some(self.r0 + self.dr * self.profile(t)[0]),
            Space::Joint => None, // the ends were checked by IK; lengths are checked below
        };
        self.check_sample(t, l, r.as_ref())
    }

    /// All samples at cycle `dt`, checked; refused as a whole when one leaves the limits.
    /// Operational moves are split over the available cores (rayon's pool).
    pub fn sample(&self, dt: f64) -> Result<Samples> {
        let times = self.times(dt)?;
        let m = self.robot.n_cables();
        let n = times.len();
        let mut poses = vec![[0.0; 6]; n];
        let mut lengths = vec![0.0; n * m];
        let mut velocities = vec![0.0; n * m];
        if self.space == Space::Joint {
            self.fill(&times, &mut poses, &mut lengths, &mut velocities)?;
        } else if n < PARALLEL_SAMPLES || rayon::current_num_threads() < 2 {
            self.fill_operational(&times, Some(&mut poses), &mut lengths, &mut velocities)?;
        } else {
            // rayon's pool: no thread start-up per call (it cost as much as the work here).
            use rayon::prelude::*;
            let chunk = PARALLEL_SAMPLES / 4;
            times
                .par_chunks(chunk)
                .zip(poses.par_chunks_mut(chunk))
                .zip(
                    lengths
                        .par_chunks_mut(chunk * m)
                        .zip(velocities.par_chunks_mut(chunk * m)),
                )
                .map(|((t, p), (l, v))| self.fill_operational(t, Some(p), l, v))
                .collect::<Result<()>>()?;
        }
        Ok(Samples {
            t: times,
            poses,
            lengths,
            velocities,
        })
    }

    /// Operational samples at `times` into the given rows, eight at a time through the lane
    /// kernel (`crate::lanes`): the same arithmetic as `fill`, to the last bit. A block that the
    /// kernel refuses or that leaves a limit runs `fill`, which names the sample and the cable.
    fn fill_operational(
        &self,
        times: &[f64],
        mut poses: Option<&mut [Pose]>,
        lengths: &mut [f64],
        velocities: &mut [f64],
    ) -> Result<()> {
        let m = self.robot.n_cables();
        let r0m = *self.rot0.matrix();
        let (mut lanes, mut tw) = (PoseLanes::default(), TwistLanes::default());
        let (mut len, mut rate) = (vec![[0.0; LANES]; m], vec![[0.0; LANES]; m]);
        let mut scratch = [[0.0; 6]; LANES];
        for (b, ts) in times.chunks(LANES).enumerate() {
            let (k0, n) = (b * LANES, ts.len());
            // lane loops innermost, so that each line is one vector instruction
            let (mut s, mut sd, mut sn, mut omc) =
                ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
            for j in 0..LANES {
                [s[j], sd[j], _, _] = self.profile(ts[j.min(n - 1)]);
            }
            for j in 0..LANES {
                let (a, c) = (self.theta * s[j]).sin_cos();
                (sn[j], omc[j]) = (a, 1.0 - c);
            }
            for k in 0..3 {
                for j in 0..LANES {
                    lanes.r[k][j] = self.r0[k] + self.dr[k] * s[j];
                    tw.v[k][j] = self.dr[k] * sd[j];
                    tw.omega[k][j] = self.dtheta[k] * sd[j];
                }
                for col in 0..3 {
                    let (a, b, c) = (r0m[(k, col)], self.k_r0[(k, col)], self.kk_r0[(k, col)]);
                    for j in 0..LANES {
                        lanes.rot[3 * k + col][j] = a + b * sn[j] + c * omc[j];
                    }
                }
            }
            let rows_l = &mut lengths[k0 * m..(k0 + n) * m];
            let rows_v = &mut velocities[k0 * m..(k0 + n) * m];
            let mut ok = lengths_lanes(&self.robot, &lanes, Some(&tw), &mut len, &mut rate);
            if ok {
                for (j, row) in rows_l.chunks_exact_mut(m).enumerate() {
                    for i in 0..m {
                        row[i] = len[i][j];
                        rows_v[j * m + i] = rate[i][j];
                    }
                    let r = Vector3::new(lanes.r[0][j], lanes.r[1][j], lanes.r[2][j]);
                    ok &= self.check_sample(ts[j], row, Some(&r)).is_ok();
                }
            }
            if !ok {
                let p = match poses.as_deref_mut() {
                    Some(p) => &mut p[k0..k0 + n],
                    None => &mut scratch[..n],
                };
                self.fill(ts, p, rows_l, rows_v)?;
                continue;
            }
            if let Some(p) = poses.as_deref_mut() {
                let mut e = [[0.0; 3]; LANES];
                for (j, e) in e.iter_mut().enumerate() {
                    *e = euler_regular(&std::array::from_fn(|k| lanes.rot[k][j]));
                }
                for j in 0..n {
                    let rows = std::array::from_fn(|k| lanes.rot[k][j]);
                    if rows[6].abs() >= 1.0 {
                        e[j] = euler_from_rows(&rows); // gimbal lock: nalgebra's convention
                    }
                    let r = [lanes.r[0][j], lanes.r[1][j], lanes.r[2][j]];
                    p[k0 + j] = [r[0], r[1], r[2], e[j][0], e[j][1], e[j][2]];
                }
            }
        }
        Ok(())
    }

    /// Samples at `times` into the given rows: one profile, one pose and one IK per sample.
    fn fill(
        &self,
        times: &[f64],
        poses: &mut [Pose],
        lengths: &mut [f64],
        velocities: &mut [f64],
    ) -> Result<()> {
        let m = self.robot.n_cables();
        let mut guess = self.start;
        let rows = lengths
            .chunks_exact_mut(m)
            .zip(velocities.chunks_exact_mut(m));
        for (k, (l, v)) in rows.enumerate() {
            let t = times[k];
            poses[k] = match self.space {
                Space::Operational => {
                    let [s, sd, _, _] = self.profile(t);
                    let (r, rot) = self.pose_rt(s);
                    let (lin, ang) = (self.dr * sd, self.dtheta * sd);
                    self.robot
                        .lengths_rt(&r, rot.matrix(), l, Some((&lin, &ang, v)))
                        .map_err(|e| Error::Trajectory(format!("t = {t:.3} s: {e}")))?;
                    self.check_sample(t, l, Some(&r))?;
                    pose_of(&r, &rot)
                }
                Space::Joint => {
                    self.sample_checked(t, l, Some(v))?;
                    guess = self.joint_pose(l, &guess)?;
                    guess
                }
            };
        }
        Ok(())
    }

    /// A cycle-by-cycle sampler at `dt`; every sample is checked before the first is given.
    pub fn sampler(self: &Arc<Self>, dt: f64) -> Result<Sampler> {
        self.check(dt)?;
        let n = n_cycles(self.duration, dt) + 1;
        Ok(Sampler {
            traj: Arc::clone(self),
            dt,
            k: 0,
            n,
        })
    }
}

/// Gives one sample per cycle, allocation-free (`next_into`).
#[derive(Debug, Clone)]
pub struct Sampler {
    traj: Arc<Trajectory>,
    dt: f64,
    k: usize,
    n: usize,
}

impl Sampler {
    /// Write the next sample's lengths into `out` and return its time, or None at the end.
    #[inline]
    pub fn next_into(&mut self, out: &mut [f64]) -> Result<Option<f64>> {
        if self.k >= self.n {
            return Ok(None);
        }
        let t = (self.k as f64 * self.dt).min(self.traj.duration);
        self.traj.state_into(t, out, None)?;
        self.k += 1;
        Ok(Some(t))
    }

    /// Start again from the first sample (the samples were checked when the sampler was made).
    pub fn rewind(&mut self) {
        self.k = 0;
    }

    /// Samples given so far and in all.
    pub fn progress(&self) -> (usize, usize) {
        (self.k, self.n)
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use crate::ik::tests::ipanema;
    use crate::rotation::matrix_from_euler;

    fn robot() -> Arc<Robot> {
        Arc::new(ipanema())
    }

    /// A 1 s move with every coordinate changing (1001 samples at 1 ms).
    const SWING_START: Pose = [0.1, 0.2, 1.0, 0.1, -0.05, 0.2];
    const SWING_END: Pose = [-0.2, 0.4, 1.3, -0.1, 0.1, -0.3];

    /// A 2 s move that takes cable 1 below 1 m, under its length limit, near the end.
    const TOO_FAR: (Pose, Pose) = (
        [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        [8.0, 5.0, 2.9, 0.0, 0.0, 0.0],
    );

    fn too_far() -> Trajectory {
        let timing = Timing::Duration(2.0);
        Trajectory::new(robot(), &TOO_FAR.0, &TOO_FAR.1, timing, Space::Operational).unwrap()
    }

    fn swing() -> Trajectory {
        let timing = Timing::Duration(1.0);
        Trajectory::new(
            robot(),
            &SWING_START,
            &SWING_END,
            timing,
            Space::Operational,
        )
        .unwrap()
    }

    #[test]
    fn septic_boundary_and_peaks() {
        assert_eq!(septic(0.0), [0.0; 4]);
        let e = septic(1.0);
        assert!((e[0] - 1.0).abs() < 1e-15 && e[1..].iter().all(|x| x.abs() < 1e-12));
        let n = 100_000;
        let mut peak = [0.0f64; 3];
        for k in 0..=n {
            let s = septic(k as f64 / n as f64);
            for j in 0..3 {
                peak[j] = peak[j].max(s[j + 1].abs());
            }
        }
        assert!((peak[0] - PEAK_VELOCITY).abs() < 1e-9);
        assert!((peak[1] - PEAK_ACCELERATION).abs() < 1e-6);
        assert!((peak[2] - PEAK_JERK).abs() < 1e-9);
        assert!((septic(0.5)[1] - 35.0 / 16.0).abs() < 1e-15);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let h = 1e-6;
        for k in 1..100 {
            let t = k as f64 / 100.0;
            let (a, b) = (septic(t - h), septic(t + h));
            for j in 0..3 {
                let num = (b[j] - a[j]) / (2.0 * h);
                assert!(
                    (num - septic(t)[j + 1]).abs() < 1e-5,
                    "tau {t} order {}",
                    j + 1
                );
            }
        }
    }

    #[test]
    fn duration_respects_limits_and_cycles() {
        let lim = Limits::default();
        let start = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        let end = [0.3, -0.2, 1.1, 0.0, 0.0, 0.3];
        let timing = Timing::Limits {
            limits: lim,
            min_duration: 0.2,
            cycle: 1e-3,
        };
        let tr = Trajectory::new(robot(), &start, &end, timing, Space::Operational).unwrap();
        let big_t = tr.duration();
        assert!(((big_t / 1e-3).round() - big_t / 1e-3).abs() < 1e-9);
        let dist = 0.3f64.hypot(0.2).hypot(0.1);
        assert!(dist * PEAK_VELOCITY / big_t <= lim.linear[0] * (1.0 + 1e-12));
        assert!(dist * PEAK_ACCELERATION / big_t.powi(2) <= lim.linear[1]);
        assert!(dist * PEAK_JERK / big_t.powi(3) <= lim.linear[2]);
        assert!(0.3 * PEAK_VELOCITY / big_t <= lim.angular[0]);
        // ... and one cycle less would break one of them.
        let shorter = big_t - 1e-3;
        let m = lim.min_duration(dist, 0.3);
        assert!(shorter < m);
        // a tiny move lasts min_duration
        let tiny = [0.0, 0.0, 1.0005, 0.0, 0.0, 0.0];
        let tr = Trajectory::new(robot(), &start, &tiny, timing, Space::Operational).unwrap();
        assert!((tr.duration() - 0.2).abs() < 1e-12);
    }

    #[test]
    fn path_on_line_and_geodesic() {
        let (start, end) = (SWING_START, SWING_END);
        let tr = swing();
        let s = tr.sample(1e-3).unwrap();
        assert_eq!(s.t.len(), 1001);
        let first = s.poses[0];
        let last = *s.poses.last().unwrap();
        for k in 0..6 {
            assert!((first[k] - start[k]).abs() < 1e-12);
            assert!((last[k] - end[k]).abs() < 1e-12);
        }
        let r0 = matrix_from_euler([start[3], start[4], start[5]]);
        let r1 = matrix_from_euler([end[3], end[4], end[5]]);
        let axis = crate::rotation::log(&(r1 * r0.inverse())).normalize();
        for (k, p) in s.poses.iter().enumerate() {
            // on the line
            let d = Vector3::new(p[0] - start[0], p[1] - start[1], p[2] - start[2]);
            let line = Vector3::new(end[0] - start[0], end[1] - start[1], end[2] - start[2]);
            assert!(d.cross(&line).norm() < 1e-12);
            // on the geodesic: R(t) R0^T is a rotation about the same fixed axis
            let rel = crate::rotation::log(&(matrix_from_euler([p[3], p[4], p[5]]) * r0.inverse()));
            if rel.norm() > 1e-9 {
                assert!((rel.normalize() - axis).norm() < 1e-7, "sample {k}");
            }
            // lengths are the IK of the sampled pose
            let l = tr.robot().ik(p).unwrap();
            for i in 0..8 {
                assert!((l[i] - s.lengths[k * 8 + i]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn velocities_match_finite_differences() {
        let start = [0.1, 0.2, 1.0, 0.1, -0.05, 0.2];
        let end = [-0.2, 0.4, 1.3, -0.1, 0.1, -0.3];
        // The joint-space pose is a least-squares FK: keep its move small enough to fit well.
        let near = [0.12, 0.18, 1.02, 0.09, -0.04, 0.18];
        for (space, end) in [(Space::Operational, end), (Space::Joint, near)] {
            let tr = Trajectory::new(robot(), &start, &end, Timing::Duration(1.0), space).unwrap();
            let h = 1e-6;
            for k in 1..20 {
                let t = k as f64 / 20.0;
                let (_, _, v) = tr.at(t, None).unwrap();
                let (_, a, _) = tr.at(t - h, None).unwrap();
                let (_, b, _) = tr.at(t + h, None).unwrap();
                for i in 0..8 {
                    let num = (b[i] - a[i]) / (2.0 * h);
                    assert!(
                        (num - v[i]).abs() < 1e-6,
                        "{space:?} t {t} cable {i}: {num} vs {}",
                        v[i]
                    );
                }
            }
        }
    }

    #[test]
    fn batch_samples_equal_the_scalar_path_bit_for_bit() {
        // 1001 samples: the lane kernel's blocks of eight and a last block of one
        let tr = swing();
        let s = tr.sample(1e-3).unwrap();
        assert_eq!(s.t.len() % LANES, 1);
        for (k, &t) in s.t.iter().enumerate() {
            let (pose, l, v) = tr.at(t, None).unwrap();
            assert_eq!(
                pose.map(f64::to_bits),
                s.poses[k].map(f64::to_bits),
                "pose {k}"
            );
            for i in 0..8 {
                assert_eq!(
                    l[i].to_bits(),
                    s.lengths[k * 8 + i].to_bits(),
                    "length {k} {i}"
                );
                assert_eq!(
                    v[i].to_bits(),
                    s.velocities[k * 8 + i].to_bits(),
                    "rate {k} {i}"
                );
            }
        }
        // the cycle sampler gives the same lengths
        let arc = Arc::new(tr);
        let mut sp = arc.sampler(1e-3).unwrap();
        let mut out = vec![0.0; 8];
        let mut k = 0;
        while sp.next_into(&mut out).unwrap().is_some() {
            assert_eq!(out, s.lengths[k * 8..(k + 1) * 8], "sample {k}");
            k += 1;
        }
    }

    #[test]
    fn the_first_sample_leaving_a_limit_is_named_from_inside_a_block() {
        let tr = too_far();
        // the first time at which the scalar path finds a length out of its limits
        let times = tr.times(1e-3).unwrap();
        let first = times
            .iter()
            .position(|&t| {
                let (_, l, _) = tr.at(t, None).unwrap();
                tr.robot().limit_violation(&l).is_some()
            })
            .unwrap();
        assert_ne!(
            first % LANES,
            0,
            "pick a move whose first violation is inside a block"
        );
        let want = format!("t = {:.3} s", times[first]);
        for e in [tr.sample(1e-3).unwrap_err(), tr.check(1e-3).unwrap_err()] {
            let e = e.to_string();
            assert!(
                e.contains(&want) && e.contains("cable 1"),
                "{e} (want {want})"
            );
        }
    }

    #[test]
    fn refuses_moves_leaving_limits() {
        let (start, far) = (TOO_FAR.0, TOO_FAR.1);
        let tr = too_far();
        let Err(e) = tr.sample(1e-3) else {
            panic!("not refused")
        };
        let e = e.to_string();
        assert!(e.contains("cable 1") && e.contains("t = "), "{e}");
        assert!(tr.sampler_arc(1e-3).is_err());
        assert!(tr.check(1e-3).is_err());
        assert!(tr.sample(0.0).is_err());
        assert!(tr.sample(f64::NAN).is_err());
        assert!(Trajectory::new(
            robot(),
            &start,
            &far,
            Timing::Duration(0.0),
            Space::Operational
        )
        .is_err());
        let nan = [f64::NAN, 0.0, 1.0, 0.0, 0.0, 0.0];
        assert!(Trajectory::new(
            robot(),
            &nan,
            &far,
            Timing::Duration(1.0),
            Space::Operational
        )
        .is_err());
    }

    #[test]
    fn zero_length_move_and_sampler() {
        let start = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        let timing = Timing::Limits {
            limits: Limits::default(),
            min_duration: 0.2,
            cycle: 1e-3,
        };
        let tr =
            Arc::new(Trajectory::new(robot(), &start, &start, timing, Space::Operational).unwrap());
        let want = tr.robot().ik(&start).unwrap();
        let mut s = tr.sampler(1e-3).unwrap();
        let mut out = vec![0.0; 8];
        let mut count = 0;
        while let Some(t) = s.next_into(&mut out).unwrap() {
            assert!(t <= 0.2 + 1e-12);
            assert!(out.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-12));
            count += 1;
        }
        assert_eq!(count, 201);
    }

    impl Trajectory {
        fn sampler_arc(&self, dt: f64) -> Result<Sampler> {
            Arc::new(self.clone()).sampler(dt)
        }
    }
}
