//! Inverse kinematics (paper eq. 2) of eight poses at a time, for the batch paths: a sampled move
//! and `Robot::ik_batch`.
//!
//! Lanes are poses. Each cable runs `ik::cable_length` (the scalar path's arithmetic, to the last
//! bit) over the eight lanes in a loop without branches, which the compiler turns into SIMD
//! instructions: one division, square root or select for all eight. The kernel is compiled for
//! AVX-512, for AVX2 and for the baseline target, and the CPU picks one at run time, so one wheel
//! runs everywhere and uses the widest registers it finds.
//!
//! The kernel only says whether every lane was fine. A caller that gets `false` runs its scalar
//! path over the block, which names the cable and the reason.

use crate::geometry::Robot;
use crate::ik::cable_length;

/// Poses per block.
pub const LANES: usize = 8;

/// One value per lane.
pub type Lane = [f64; LANES];

/// Positions `r` (x, y, z) and rotation matrices `R` (row-major, 9 entries) of a block of poses.
#[derive(Debug, Clone, Copy, Default)]
pub struct PoseLanes {
    pub r: [Lane; 3],
    pub rot: [Lane; 9],
}

/// The twist of P in H_O per lane: linear velocity `v` and angular velocity `omega`.
#[derive(Debug, Clone, Copy, Default)]
pub struct TwistLanes {
    pub v: [Lane; 3],
    pub omega: [Lane; 3],
}

/// Lengths of every cable (`lengths[i][j]`: cable i, pose j) and, with a twist, their rates into
/// `rates`. `lengths` and `rates` hold one `Lane` per cable. False when any pose of any lane was
/// refused (on the pulley's axis, inside the pulley, out of range, not finite).
pub fn lengths_lanes(
    robot: &Robot,
    poses: &PoseLanes,
    twist: Option<&TwistLanes>,
    lengths: &mut [Lane],
    rates: &mut [Lane],
) -> bool {
    let m = robot.cables.len();
    assert!(lengths.len() == m && rates.len() == m, "one lane per cable");
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, which is all this instantiation assumes.
            return unsafe { kernel_avx512(robot, poses, twist, lengths, rates) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, which is all this instantiation assumes.
            return unsafe { kernel_avx2(robot, poses, twist, lengths, rates) };
        }
    }
    kernel(robot, poses, twist, lengths, rates)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn kernel_avx512(
    robot: &Robot,
    poses: &PoseLanes,
    twist: Option<&TwistLanes>,
    lengths: &mut [Lane],
    rates: &mut [Lane],
) -> bool {
    kernel(robot, poses, twist, lengths, rates)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn kernel_avx2(
    robot: &Robot,
    poses: &PoseLanes,
    twist: Option<&TwistLanes>,
    lengths: &mut [Lane],
    rates: &mut [Lane],
) -> bool {
    kernel(robot, poses, twist, lengths, rates)
}

#[inline(always)]
fn kernel(
    robot: &Robot,
    poses: &PoseLanes,
    twist: Option<&TwistLanes>,
    lengths: &mut [Lane],
    rates: &mut [Lane],
) -> bool {
    match twist {
        None => cables::<false>(robot, poses, &TwistLanes::default(), lengths, rates),
        Some(tw) => cables::<true>(robot, poses, tw, lengths, rates),
    }
}

#[inline(always)]
fn cables<const RATES: bool>(
    robot: &Robot,
    p: &PoseLanes,
    tw: &TwistLanes,
    lengths: &mut [Lane],
    rates: &mut [Lane],
) -> bool {
    let mut ok = true;
    for ((c, len), rate) in robot.cables.iter().zip(lengths).zip(rates) {
        for j in 0..LANES {
            let r = [p.r[0][j], p.r[1][j], p.r[2][j]];
            let rot = [
                p.rot[0][j],
                p.rot[1][j],
                p.rot[2][j],
                p.rot[3][j],
                p.rot[4][j],
                p.rot[5][j],
                p.rot[6][j],
                p.rot[7][j],
                p.rot[8][j],
            ];
            let v = [tw.v[0][j], tw.v[1][j], tw.v[2][j]];
            let w = [tw.omega[0][j], tw.omega[1][j], tw.omega[2][j]];
            let (l, ld, good) = cable_length::<RATES>(c, &r, &rot, &v, &w);
            len[j] = l;
            rate[j] = ld;
            ok &= good;
        }
    }
    ok
}

/// Fill lane `j` of `lanes` from a position and a rotation matrix (`nalgebra`, column-major).
#[inline]
pub fn set_pose(
    lanes: &mut PoseLanes,
    j: usize,
    r: &nalgebra::Vector3<f64>,
    rot: &nalgebra::Matrix3<f64>,
) {
    for k in 0..3 {
        lanes.r[k][j] = r[k];
        for col in 0..3 {
            lanes.rot[3 * k + col][j] = rot[(k, col)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::tests::ipanema;
    use crate::rotation::matrix_from_euler;
    use nalgebra::Vector3;

    fn block(seed: f64) -> (Vec<[f64; 6]>, PoseLanes, TwistLanes) {
        let mut poses = Vec::new();
        let mut lanes = PoseLanes::default();
        let mut tw = TwistLanes::default();
        for j in 0..LANES {
            let k = seed + j as f64;
            let pose = [
                (k * 0.37).sin() * 2.0,
                (k * 0.71).cos() * 1.5,
                1.0 + (k * 0.13).sin(),
                (k * 0.5).sin() * 0.3,
                (k * 0.9).cos() * 0.2,
                (k * 1.3).sin() * 0.4,
            ];
            let rot = matrix_from_euler([pose[3], pose[4], pose[5]]);
            set_pose(
                &mut lanes,
                j,
                &Vector3::new(pose[0], pose[1], pose[2]),
                rot.matrix(),
            );
            for a in 0..3 {
                tw.v[a][j] = (k + a as f64).cos() * 0.1;
                tw.omega[a][j] = (k * 2.0 + a as f64).sin() * 0.05;
            }
            poses.push(pose);
        }
        (poses, lanes, tw)
    }

    #[test]
    fn lanes_equal_the_scalar_path_bit_for_bit() {
        let robot = ipanema();
        let m = robot.n_cables();
        for seed in 0..50 {
            let (poses, lanes, tw) = block(seed as f64 * 8.0);
            let (mut l, mut ld) = (vec![[0.0; LANES]; m], vec![[0.0; LANES]; m]);
            assert!(lengths_lanes(&robot, &lanes, Some(&tw), &mut l, &mut ld));
            let (mut l2, mut ld2) = (vec![[0.0; LANES]; m], vec![[0.0; LANES]; m]);
            assert!(lengths_lanes(&robot, &lanes, None, &mut l2, &mut ld2));
            for (j, pose) in poses.iter().enumerate() {
                let (r, rot) = crate::rotation::pose_parts(pose);
                let v = Vector3::new(tw.v[0][j], tw.v[1][j], tw.v[2][j]);
                let w = Vector3::new(tw.omega[0][j], tw.omega[1][j], tw.omega[2][j]);
                let (mut want, mut want_d) = (vec![0.0; m], vec![0.0; m]);
                robot
                    .lengths_rt(&r, rot.matrix(), &mut want, Some((&v, &w, &mut want_d)))
                    .unwrap();
                for i in 0..m {
                    assert_eq!(l[i][j].to_bits(), want[i].to_bits(), "cable {i} lane {j}");
                    assert_eq!(ld[i][j].to_bits(), want_d[i].to_bits(), "rate {i} lane {j}");
                    assert_eq!(l2[i][j].to_bits(), want[i].to_bits());
                }
            }
        }
    }

    #[test]
    fn one_bad_lane_fails_the_block() {
        let robot = ipanema();
        let m = robot.n_cables();
        let (_, mut lanes, _) = block(3.0);
        let (mut l, mut ld) = (vec![[0.0; LANES]; m], vec![[0.0; LANES]; m]);
        assert!(lengths_lanes(&robot, &lanes, None, &mut l, &mut ld));
        // lane 5 on cable 0's pulley: inside its radius
        let c = &robot.cables[0];
        let inside = c.base + c.pulley_frame * Vector3::new(c.pulley_radius, 0.0, 0.0);
        let b = c.platform;
        for k in 0..3 {
            let rb = lanes.rot[3 * k][5] * b.x
                + lanes.rot[3 * k + 1][5] * b.y
                + lanes.rot[3 * k + 2][5] * b.z;
            lanes.r[k][5] = inside[k] - rb;
        }
        assert!(!lengths_lanes(&robot, &lanes, None, &mut l, &mut ld));
        lanes.r[0][2] = f64::NAN;
        lanes.r[0][5] = 0.0;
        assert!(!lengths_lanes(&robot, &lanes, None, &mut l, &mut ld));
    }

    #[test]
    fn every_instantiation_agrees() {
        let robot = ipanema();
        let m = robot.n_cables();
        let (_, lanes, tw) = block(11.0);
        let (mut a, mut ad) = (vec![[0.0; LANES]; m], vec![[0.0; LANES]; m]);
        let (mut b, mut bd) = (a.clone(), ad.clone());
        assert!(kernel(&robot, &lanes, Some(&tw), &mut a, &mut ad));
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: checked just above.
                assert!(unsafe { kernel_avx2(&robot, &lanes, Some(&tw), &mut b, &mut bd) });
                assert_eq!((&a, &ad), (&b, &bd));
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: checked just above.
                assert!(unsafe { kernel_avx512(&robot, &lanes, Some(&tw), &mut b, &mut bd) });
                assert_eq!((&a, &ad), (&b, &bd));
            }
        }
    }
}
