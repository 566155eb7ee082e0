//! Errors of the core. Each message names the field, cable or input at fault; the bindings map the
//! variants onto `cableref.ConfigError`, `KinematicsError`, `TrajectoryError` and `CablerefError`.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// An invalid robot description (file or parts); the message starts with the field path.
    #[error("{0}")]
    Config(String),
    /// A pose or lengths without a valid kinematic solution.
    #[error("{0}")]
    Kinematics(String),
    /// A trajectory that cannot be planned or leaves the limits.
    #[error("{0}")]
    Trajectory(String),
    /// Any other bad input (shape, NaN, out-of-range parameter).
    #[error("{0}")]
    Input(String),
}

pub type Result<T> = std::result::Result<T, Error>;

/// Refuse non-finite values, naming the input and the component.
pub fn check_finite(what: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::Input(format!(
            "{what}[{i}] is not finite ({})",
            values[i]
        ))),
    }
}
