//! cableref-core: the pure-Rust core of cableref.
//!
//! Geometry of a cable-driven parallel robot (CDPR), inverse kinematics with swivelling pulleys
//! (paper eq. 2), forward kinematics by Levenberg-Marquardt, the rotation and pose-error algebra of
//! the referencing procedure (paper eqs. 6 to 9) with the Kabsch fit, the correction law (eqs. 10
//! to 15) and the strategies beyond it, the loop's stop/go decision (`supervisor`) and septic
//! operational-space trajectories with a 1 ms sampler (paper section 3.3).
//!
//! Pose convention (docs/DESIGN.md): `x = [x, y, z, a, b, c]`, position of P in H_O and
//! `R = Rz(c) Ry(b) Rx(a)` (fixed axes x, then y, then z). SI units throughout.

mod atan;
pub mod correction;
pub mod error;
pub mod fk;
pub mod geometry;
pub mod ik;
pub mod lanes;
pub mod rotation;
pub mod statics;
pub mod supervisor;
pub mod trajectory;

pub use error::{Error, Result};
pub use fk::{FkOptions, FkSolution};
pub use geometry::{Cable, Robot, Workspace};
pub use ik::IkDetails;
pub use rotation::Pose;
pub use statics::{CableForce, Equilibrium, StaticsOptions, StaticsParams};
pub use supervisor::{StopRules, Supervisor, Verdict};
