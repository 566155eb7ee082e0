//! Statics of a CDPR with elastic and sagging cables: where the platform comes to rest for given
//! unstrained cable lengths (docs/DESIGN.md, "The physical plant").
//!
//! Each cable is an elastic element of axial stiffness `EA` (N) on its unstrained length `L0`
//! (m). Two models:
//! - **elastic**: weightless and straight, `T = EA (L - L0) / L0` on the geometric length `L` of
//!   the IK (paper eq. 2, wrap included), zero when `L <= L0` (slack);
//! - **catenary**: the free span from the platform point to the pulley's leave point is Irvine's
//!   elastic catenary (H. M. Irvine, *Cable Structures*, MIT Press 1981, eqs. 2.26-2.27; for CDPRs
//!   Kozak et al., "Static analysis of cable-driven manipulators with non-negligible cable mass",
//!   IEEE T-RO 22(3), 2006) under the cable's weight `w` (N per metre of unstrained cable). The
//!   pulley's leave point and wrap are those of the chord (the sag turns the cable at the pulley by
//!   well under a degree; its change of the wrap is neglected); the wrapped arc carries the tension
//!   at the leave point and stretches under it.
//!
//! The platform carries its weight (`mass`, centre of mass `com` in H_P) and the cables' forces;
//! the equilibrium is found by Newton's method on the wrench, in the coordinates `(dr, dtheta)`
//! (translation of P, rotation vector on the left, both in H_O) with the stiffness matrix
//! `K = -dW/d(dr, dtheta)` assembled from each cable's 3 x 3 stiffness at its platform point (the
//! axial and the geometric stiffness of its tension together) and the gravity's geometric term.

use std::ops::{AddAssign, SubAssign};

use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3, Vector6};

use crate::error::{check_finite, Error, Result};
use crate::geometry::Robot;
use crate::rotation::{pose_from_parts, pose_parts, Pose};

/// Below this weight of a span (N, `w s0`) the catenary is a straight elastic cable: the two
/// agree to far below a nanometre there, and the catenary's `H / w` loses its digits.
const WEIGHTLESS_N: f64 = 1e-9;

/// Step of the central differences of a cable's force (m).
const FD_STEP_M: f64 = 1e-6;

/// The cable model and the platform's load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticsParams {
    /// Axial stiffness `EA` of every cable (N).
    pub ea: f64,
    /// Weight per metre of unstrained cable (N/m); used by the catenary model only.
    pub weight_per_m: f64,
    /// Irvine's elastic catenary (true) or the straight elastic cable (false).
    pub catenary: bool,
    /// Mass carried by the platform (kg): platform and payload.
    pub mass: f64,
    /// Its centre of mass in H_P (m).
    pub com: Vector3<f64>,
    /// Gravitational acceleration (m/s^2), along -z of H_O.
    pub gravity: f64,
}

impl StaticsParams {
    pub fn check(&self) -> Result<()> {
        check_finite(
            "statics",
            &[self.ea, self.weight_per_m, self.mass, self.gravity],
        )?;
        check_finite("statics.com", self.com.as_slice())?;
        if self.ea <= 0.0 {
            return Err(Error::Input(format!(
                "cable_ea_n: must be > 0, got {}",
                self.ea
            )));
        }
        if self.weight_per_m < 0.0 || self.mass < 0.0 {
            return Err(Error::Input(
                "cable_weight_n_per_m and the mass must be >= 0".into(),
            ));
        }
        Ok(())
    }
}

/// Options of the equilibrium solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticsOptions {
    pub max_iterations: usize,
    /// Converged once every force component is below this (N) and every moment below it (N m).
    pub tolerance_n: f64,
}

impl Default for StaticsOptions {
    fn default() -> Self {
        StaticsOptions {
            max_iterations: 60,
            tolerance_n: 1e-10,
        }
    }
}

/// One cable at one platform point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CableForce {
    /// The force the cable exerts on the platform at its anchor, in H_O (N).
    pub force: Vector3<f64>,
    /// Tension at the platform anchor (N).
    pub tension_platform: f64,
    /// Tension where the cable leaves its pulley (N).
    pub tension_pulley: f64,
    /// Largest vertical distance between the cable and its chord (m); 0 for a straight cable.
    pub sag: f64,
    /// The geometric length, pulley to platform (m).
    pub length: f64,
    /// No tension: the cable is longer than the path it spans (elastic model) or carries less
    /// than its own span's weight at the platform (catenary).
    pub slack: bool,
}

/// A static equilibrium of the platform.
#[derive(Debug, Clone, PartialEq)]
pub struct Equilibrium {
    pub pose: Pose,
    pub iterations: usize,
    /// Largest component of the wrench left at the pose (N and N m).
    pub residual: f64,
    pub cables: Vec<CableForce>,
    /// `K = -dW/d(dr, dtheta)` at the pose (N/m, N, N m/rad): symmetric at an equilibrium,
    /// positive definite at a stable one.
    pub stiffness: Matrix6<f64>,
}

/// One span of Irvine's elastic catenary, solved: `h` is the horizontal tension (N) and `v` the
/// vertical component at the far (pulley) end (N, up positive); at the near (platform) end it is
/// `v - w s0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Catenary {
    pub h: f64,
    pub v: f64,
    /// Unstrained length of the span (m).
    pub s0: f64,
    pub iterations: usize,
}

/// `asinh(a) - asinh(b)` without the cancellation of two close values; `d = a - b`, given
/// exactly (`w s / h`: the difference of the two rounded values loses the digits that matter).
#[inline]
fn asinh_diff(a: f64, b: f64, d: f64) -> f64 {
    if a * b > 0.0 {
        let sa = (1.0 + a * a).sqrt();
        let sb = (1.0 + b * b).sqrt();
        a.signum() * (d * (a + b) / (a.abs() * sb + b.abs() * sa)).asinh()
    } else {
        a.asinh() - b.asinh()
    }
}

/// `sqrt(1 + a^2) - sqrt(1 + b^2)` likewise.
#[inline]
fn hyp_diff(a: f64, b: f64, d: f64) -> f64 {
    d * (a + b) / ((1.0 + a * a).sqrt() + (1.0 + b * b).sqrt())
}

/// The far end of a span relative to its near end, `(x, z)`, for `(h, v)` at the far end, and the
/// derivatives `[[dx/dh, dx/dv, dx/ds0], [dz/dh, dz/dv, dz/ds0]]` (Irvine eqs. 2.26-2.27).
fn span_end(h: f64, v: f64, s0: f64, ea: f64, w: f64) -> ((f64, f64), [[f64; 3]; 2]) {
    let a = v / h;
    let b = (v - w * s0) / h;
    let dab = w * s0 / h;
    let (qa, qb) = ((1.0 + a * a).sqrt(), (1.0 + b * b).sqrt());
    let x = h * s0 / ea + h / w * asinh_diff(a, b, dab);
    let z = v * s0 / ea - w * s0 * s0 / (2.0 * ea) + h / w * hyp_diff(a, b, dab);
    let g = (1.0 / qa - 1.0 / qb) / w; // d/dv of x, d/dh of z
    let hd = (a / qa - b / qb) / w;
    let j = [
        [
            s0 / ea + asinh_diff(a, b, dab) / w - hd,
            g,
            h / ea + 1.0 / qb,
        ],
        [g, s0 / ea + hd, (v - w * s0) / ea + b / qb],
    ];
    ((x, z), j)
}

/// A point of the span at unstrained arc length `s` from the near end, `(x, z)`.
fn span_point(h: f64, v_near: f64, s: f64, ea: f64, w: f64) -> (f64, f64) {
    let b = v_near / h;
    let a = (v_near + w * s) / h;
    let d = w * s / h;
    (
        h * s / ea + h / w * asinh_diff(a, b, d),
        v_near * s / ea + w * s * s / (2.0 * ea) + h / w * hyp_diff(a, b, d),
    )
}

/// Solve one span: horizontal span `x` (> 0) and rise `z` of the far end, unstrained length
/// `s0(T) = l0 - arc / (1 + T / EA)` where `T` is the tension at the far end (`arc`: the
/// stretched length wrapped on the pulley, 0 for a point anchor).
pub fn solve_catenary(
    x: f64,
    z: f64,
    l0: f64,
    arc: f64,
    ea: f64,
    w: f64,
    guess: Option<(f64, f64)>,
) -> Result<Catenary> {
    check_finite("catenary", &[x, z, l0, arc, ea, w])?;
    if x <= 0.0 || w <= 0.0 || ea <= 0.0 || l0 <= arc {
        return Err(Error::Input(format!(
            "catenary: needs a horizontal span > 0, a weight > 0, EA > 0 and a free length > 0 \
             (span {x} m, weight {w} N/m, EA {ea} N, unstrained {l0} m, wrapped {arc} m)"
        )));
    }
    let chord = x.hypot(z);
    let s0_of = |h: f64, v: f64| l0 - arc / (1.0 + h.hypot(v) / ea);
    let (mut h, mut v) = match guess {
        Some(g) if g.0 > 0.0 => g,
        _ => {
            let s0 = l0 - arc;
            // straight elastic cable, and the shallow parabola for a cable longer than its chord
            let t_el = (ea * (chord - s0) / s0).max(0.0);
            let excess = s0 - chord;
            let h_par = if excess > 0.0 {
                w * x * (x / (24.0 * excess)).sqrt()
            } else {
                0.0
            };
            let h0 = (t_el * x / chord).max(h_par).max(1e-3 * w * s0);
            (h0, h0 * z / x + w * s0 / 2.0)
        }
    };
    let scale = 1e-12 * (1.0 + chord);
    let mut polished = false;
    for it in 1..=100 {
        let s0 = s0_of(h, v);
        let ((xe, ze), j) = span_end(h, v, s0, ea, w);
        let (rx, rz) = (xe - x, ze - z);
        if polished || (rx == 0.0 && rz == 0.0) {
            return Ok(Catenary {
                h,
                v,
                s0,
                iterations: it,
            });
        }
        // within 1e-12 of the chord's length: one more (quadratic) step reaches the rounding
        polished = rx.abs().max(rz.abs()) < scale;
        // ds0/dh, ds0/dv through the stretch of the wrapped arc
        let t = h.hypot(v);
        let k = arc / (ea * (1.0 + t / ea).powi(2) * t.max(1e-300));
        let (dsh, dsv) = (k * h, k * v);
        let m = [
            [j[0][0] + j[0][2] * dsh, j[0][1] + j[0][2] * dsv],
            [j[1][0] + j[1][2] * dsh, j[1][1] + j[1][2] * dsv],
        ];
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        if det == 0.0 || !det.is_finite() {
            break;
        }
        let dh = -(m[1][1] * rx - m[0][1] * rz) / det;
        let dv = -(-m[1][0] * rx + m[0][0] * rz) / det;
        // keep h positive: at most a tenfold reduction per step
        let mut lam = 1.0;
        while h + lam * dh < 0.1 * h {
            lam *= 0.5;
        }
        h += lam * dh;
        v += lam * dv;
    }
    Err(Error::Kinematics(format!(
        "catenary: no convergence (span {x:.6} m, rise {z:.6} m, unstrained {l0:.6} m)"
    )))
}

/// The largest vertical distance between a solved span and its chord (m).
pub fn span_sag(c: &Catenary, x: f64, z: f64, ea: f64, w: f64) -> f64 {
    let v_near = c.v - w * c.s0;
    // where the cable's slope v(s) / h equals the chord's
    let s = ((z / x) * c.h - v_near) / w;
    let s = s.clamp(0.0, c.s0);
    let (xs, zs) = span_point(c.h, v_near, s, ea, w);
    (z / x * xs - zs).max(0.0)
}

impl Robot {
    /// This robot with its frame scaled by `s` about `centre` (thermal expansion of the frame:
    /// every anchor moves away from the centre by `(s - 1)` of its distance).
    pub fn with_frame_scale(&self, s: f64, centre: &Vector3<f64>) -> Robot {
        let mut r = self.clone();
        for c in &mut r.cables {
            c.base = centre + (c.base - centre) * s;
        }
        r
    }

    /// The force of cable `i` on the platform at the point `p` (H_O) for unstrained length `l0`.
    pub fn cable_force(
        &self,
        i: usize,
        p: &Vector3<f64>,
        l0: f64,
        prm: &StaticsParams,
    ) -> Result<CableForce> {
        self.cable_force_warm(i, p, l0, prm, None).map(|(f, _)| f)
    }

    fn cable_force_warm(
        &self,
        i: usize,
        p: &Vector3<f64>,
        l0: f64,
        prm: &StaticsParams,
        guess: Option<(f64, f64)>,
    ) -> Result<(CableForce, Option<(f64, f64)>)> {
        let s = self.cable_state(i, p)?;
        let arc = s.length - s.free_length;
        let d = s.leave - p;
        let x = d.x.hypot(d.y);
        let w = prm.weight_per_m;
        let straight = !prm.catenary || x < 1e-9 || w * (l0 - arc).max(0.0) < WEIGHTLESS_N;
        if straight {
            let t = (prm.ea * (s.length - l0) / l0).max(0.0);
            let f = CableForce {
                force: s.direction * t,
                tension_platform: t,
                tension_pulley: t,
                sag: 0.0,
                length: s.length,
                slack: t == 0.0,
            };
            return Ok((f, None));
        }
        if l0 <= arc {
            return Err(Error::Kinematics(format!(
                "cable {i}: unstrained length {l0:.6} m shorter than its wrap on the pulley"
            )));
        }
        let c = solve_catenary(x, d.z, l0, arc, prm.ea, w, guess)
            .map_err(|e| crate::ik::prefix(e, &format!("cable {i}: ")))?;
        let e_h = Vector3::new(d.x / x, d.y / x, 0.0);
        let v_near = c.v - w * c.s0;
        let force = e_h * c.h + Vector3::new(0.0, 0.0, v_near);
        let t_p = c.h.hypot(v_near);
        let f = CableForce {
            force,
            tension_platform: t_p,
            tension_pulley: c.h.hypot(c.v),
            sag: span_sag(&c, x, d.z, prm.ea, w),
            length: s.length,
            slack: t_p < w * c.s0,
        };
        Ok((f, Some((c.h, c.v))))
    }

    /// The cable's 3 x 3 `df/dp` at `p` by central differences (its force's change with the
    /// platform point: axial and geometric stiffness, with the sign of a force derivative).
    fn cable_jacobian(
        &self,
        i: usize,
        p: &Vector3<f64>,
        l0: f64,
        prm: &StaticsParams,
        guess: Option<(f64, f64)>,
    ) -> Result<Matrix3<f64>> {
        let mut j = Matrix3::zeros();
        for k in 0..3 {
            let mut dp = Vector3::zeros();
            dp[k] = FD_STEP_M;
            let (fp, _) = self.cable_force_warm(i, &(p + dp), l0, prm, guess)?;
            let (fm, _) = self.cable_force_warm(i, &(p - dp), l0, prm, guess)?;
            j.set_column(k, &((fp.force - fm.force) / (2.0 * FD_STEP_M)));
        }
        Ok(j)
    }

    fn check_unstrained(&self, l0: &[f64]) -> Result<()> {
        let m = self.cables.len();
        if l0.len() != m {
            return Err(Error::Input(format!(
                "unstrained lengths: expected {m} values (one per cable), got {}",
                l0.len()
            )));
        }
        check_finite("unstrained lengths", l0)?;
        if let Some(i) = l0.iter().position(|&l| l <= 0.0) {
            return Err(Error::Input(format!(
                "unstrained lengths[{i}]: must be > 0, got {}",
                l0[i]
            )));
        }
        Ok(())
    }

    /// The wrench on the platform at P (forces in H_O, moments about P), every cable's force and,
    /// with `stiff`, the stiffness `K = -dW/d(dr, dtheta)`.
    fn wrench_parts(
        &self,
        r: &Vector3<f64>,
        rot: &Rotation3<f64>,
        l0: &[f64],
        prm: &StaticsParams,
        stiff: bool,
        warm: &mut [Option<(f64, f64)>],
    ) -> Result<(Vector6<f64>, Vec<CableForce>, Matrix6<f64>)> {
        let mut wr = Vector6::zeros();
        let mut k = Matrix6::zeros();
        let mut cables = Vec::with_capacity(self.cables.len());
        for i in 0..self.cables.len() {
            let rb = rot * self.cables[i].platform;
            let p = r + rb;
            let (f, hv) = self.cable_force_warm(i, &p, l0[i], prm, warm[i])?;
            warm[i] = hv;
            let m = rb.cross(&f.force);
            wr.fixed_rows_mut::<3>(0).add_assign(&f.force);
            wr.fixed_rows_mut::<3>(3).add_assign(&m);
            if stiff {
                let j = self.cable_jacobian(i, &p, l0[i], prm, hv)?;
                let brx = rb.cross_matrix();
                let frx = f.force.cross_matrix();
                // dW/d(dr, dtheta) of this cable: dp = dr - [Rb]x dtheta
                let d_rr = j;
                let d_rt = -j * brx;
                let d_tr = brx * j;
                let d_tt = -brx * j * brx + frx * brx;
                k.fixed_view_mut::<3, 3>(0, 0).sub_assign(&d_rr);
                k.fixed_view_mut::<3, 3>(0, 3).sub_assign(&d_rt);
                k.fixed_view_mut::<3, 3>(3, 0).sub_assign(&d_tr);
                k.fixed_view_mut::<3, 3>(3, 3).sub_assign(&d_tt);
            }
            cables.push(f);
        }
        let fg = Vector3::new(0.0, 0.0, -prm.mass * prm.gravity);
        let rc = rot * prm.com;
        wr.fixed_rows_mut::<3>(0).add_assign(&fg);
        wr.fixed_rows_mut::<3>(3).add_assign(&rc.cross(&fg));
        if stiff {
            k.fixed_view_mut::<3, 3>(3, 3)
                .sub_assign(&(fg.cross_matrix() * rc.cross_matrix()));
        }
        Ok((wr, cables, k))
    }

    /// The wrench on the platform at `pose` for unstrained lengths `l0` (N, N m about P, in H_O).
    pub fn platform_wrench(
        &self,
        pose: &Pose,
        l0: &[f64],
        prm: &StaticsParams,
    ) -> Result<(Vector6<f64>, Vec<CableForce>)> {
        prm.check()?;
        self.check_unstrained(l0)?;
        check_finite("pose", pose)?;
        let (r, rot) = pose_parts(pose);
        let mut warm = vec![None; self.cables.len()];
        let (w, c, _) = self.wrench_parts(&r, &rot, l0, prm, false, &mut warm)?;
        Ok((w, c))
    }

    /// The stiffness matrix at `pose` (whether or not it is an equilibrium).
    pub fn statics_stiffness(
        &self,
        pose: &Pose,
        l0: &[f64],
        prm: &StaticsParams,
    ) -> Result<Matrix6<f64>> {
        prm.check()?;
        self.check_unstrained(l0)?;
        check_finite("pose", pose)?;
        let (r, rot) = pose_parts(pose);
        let mut warm = vec![None; self.cables.len()];
        Ok(self.wrench_parts(&r, &rot, l0, prm, true, &mut warm)?.2)
    }

    /// The static equilibrium for unstrained lengths `l0`, by Newton's method from `guess` (a
    /// rest pose near it: the last one, or the rigid FK of the lengths).
    pub fn equilibrium(
        &self,
        l0: &[f64],
        guess: &Pose,
        prm: &StaticsParams,
        opt: &StaticsOptions,
    ) -> Result<Equilibrium> {
        prm.check()?;
        self.check_unstrained(l0)?;
        check_finite("guess", guess)?;
        let (mut r, mut rot) = pose_parts(guess);
        let mut warm = vec![None; self.cables.len()];
        let (mut w, mut cables, mut k) = self
            .wrench_parts(&r, &rot, l0, prm, true, &mut warm)
            .map_err(|e| crate::ik::prefix(e, "statics: the guess is not a valid pose: "))?;
        for it in 1..=opt.max_iterations {
            let res = w.amax();
            if res < opt.tolerance_n {
                return Ok(self.finish(r, rot, it, res, cables, k));
            }
            let Some(step) = k.lu().solve(&w) else {
                return Err(self.no_equilibrium(&cables, "the stiffness matrix is singular"));
            };
            if step.amax() < 1e-14 * (1.0 + r.norm()) {
                // the pose is known to its rounding: what wrench is left is the rounding of a
                // very stiff cable's force (EA / L times 1e-16 m)
                return Ok(self.finish(r, rot, it, res, cables, k));
            }
            let mut lam = 1.0;
            let mut accepted = false;
            while lam > 1e-6 {
                let s = step * lam;
                let r_try = r + s.fixed_rows::<3>(0);
                let rot_try = Rotation3::new(s.fixed_rows::<3>(3).into_owned()) * rot;
                let mut warm_try = warm.clone();
                if let Ok((w_try, c_try, _)) =
                    self.wrench_parts(&r_try, &rot_try, l0, prm, false, &mut warm_try)
                {
                    if w_try.amax() < res {
                        r = r_try;
                        rot = rot_try;
                        warm = warm_try;
                        w = w_try;
                        cables = c_try;
                        accepted = true;
                        break;
                    }
                }
                lam *= 0.5;
            }
            if !accepted {
                if step.amax() < 1e-11 * (1.0 + r.norm()) {
                    return Ok(self.finish(r, rot, it, res, cables, k));
                }
                return Err(self.no_equilibrium(&cables, &format!("wrench {res:.3e} left")));
            }
            let (_, _, kk) = self.wrench_parts(&r, &rot, l0, prm, true, &mut warm)?;
            k = kk;
        }
        Err(self.no_equilibrium(
            &cables,
            &format!("no convergence in {} iterations", opt.max_iterations),
        ))
    }

    fn finish(
        &self,
        r: Vector3<f64>,
        rot: Rotation3<f64>,
        iterations: usize,
        residual: f64,
        cables: Vec<CableForce>,
        k: Matrix6<f64>,
    ) -> Equilibrium {
        Equilibrium {
            pose: pose_from_parts(&r, &rot),
            iterations,
            residual,
            cables,
            stiffness: (k + k.transpose()) * 0.5,
        }
    }

    fn no_equilibrium(&self, cables: &[CableForce], why: &str) -> Error {
        let slack: Vec<String> = cables
            .iter()
            .enumerate()
            .filter(|(_, c)| c.slack)
            .map(|(i, _)| i.to_string())
            .collect();
        let s = if slack.is_empty() {
            String::new()
        } else {
            format!(" (slack cables: {})", slack.join(", "))
        };
        Error::Kinematics(format!("statics: no equilibrium found: {why}{s}"))
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use crate::ik::tests::ipanema;

    fn prm(catenary: bool) -> StaticsParams {
        StaticsParams {
            ea: 2.0e5,
            weight_per_m: 0.095,
            catenary,
            mass: 30.0,
            com: Vector3::zeros(),
            gravity: 9.81,
        }
    }

    fn unstrained(r: &Robot, x: &Pose, pretension: f64, ea: f64) -> Vec<f64> {
        r.ik(x)
            .unwrap()
            .iter()
            .map(|l| l / (1.0 + pretension / ea))
            .collect()
    }

    #[test]
    fn catenary_horizontal_matches_the_exact_catenary() {
        // inextensible limit: L = (2H/w) sinh(w S / 2H), sag = (H/w)(cosh(w S / 2H) - 1)
        let (s, w, l) = (10.0, 1.0, 10.5);
        let c = solve_catenary(s, 0.0, l, 0.0, 1e15, w, None).unwrap();
        let h = c.h;
        assert!((2.0 * h / w * (w * s / (2.0 * h)).sinh() - l).abs() < 1e-9);
        let sag = span_sag(&c, s, 0.0, 1e15, w);
        assert!((sag - h / w * ((w * s / (2.0 * h)).cosh() - 1.0)).abs() < 1e-9);
        assert!((c.v - w * l / 2.0).abs() < 1e-9);
    }

    #[test]
    fn elastic_equilibrium_balances_and_is_stable() {
        let r = ipanema();
        let x = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        for cat in [false, true] {
            let p = prm(cat);
            let l0 = unstrained(&r, &x, 500.0, p.ea);
            let e = r
                .equilibrium(&l0, &x, &p, &StaticsOptions::default())
                .unwrap();
            assert!(e.residual < 1e-9, "{cat} {} {}", e.residual, e.iterations);
            assert!(e.pose[2] < 1.0); // sinks under its weight
            let k = e.stiffness;
            assert!((k - k.transpose()).amax() < 1e-3 * k.amax());
            assert!(k.symmetric_eigenvalues().min() > 0.0);
        }
    }

    #[test]
    fn rigid_limit() {
        let r = ipanema();
        let x = [0.1, -0.2, 1.1, 0.02, -0.01, 0.03];
        let mut p = prm(false);
        p.ea = 1e15;
        let l0 = unstrained(&r, &x, 500.0, p.ea);
        let e = r
            .equilibrium(&l0, &x, &p, &StaticsOptions::default())
            .unwrap();
        for k in 0..6 {
            assert!((e.pose[k] - x[k]).abs() < 1e-9, "{k}: {:?}", e.pose);
        }
    }

    #[test]
    fn stiffness_translation_block_of_point_anchors() {
        // point anchors, straight cables: K_tt = sum k u u^T + T / l (I - u u^T)
        let mut r = ipanema();
        for c in &mut r.cables {
            c.pulley_radius = 0.0;
        }
        let x = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        let p = prm(false);
        let l0 = unstrained(&r, &x, 800.0, p.ea);
        let k = r.statics_stiffness(&x, &l0, &p).unwrap();
        let d = r.ik_details(&x).unwrap();
        let mut kt = Matrix3::zeros();
        for i in 0..8 {
            let u = d.directions[i];
            let l = d.lengths[i];
            let t = p.ea * (l - l0[i]) / l0[i];
            kt += u * u.transpose() * (p.ea / l0[i])
                + (Matrix3::identity() - u * u.transpose()) * (t / l);
        }
        let got = k.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((got - kt).amax() < 1e-4 * kt.amax(), "{got} {kt}");
    }
}
