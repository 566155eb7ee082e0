//! Bindings of the statics module: the equilibrium of the platform on elastic or sagging cables,
//! one catenary span, the stiffness matrix (`cableref.sim.statics` wraps them).

use cableref_core::statics::{solve_catenary, span_sag, StaticsOptions, StaticsParams};
use cableref_core::Robot;
use nalgebra::{Matrix6, Vector3};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{pose_of, to_py, PyRobot};

#[allow(clippy::too_many_arguments)]
fn params(
    ea_n: f64,
    weight_n_per_m: f64,
    catenary: bool,
    mass_kg: f64,
    com_m: [f64; 3],
    gravity_m_s2: f64,
) -> StaticsParams {
    StaticsParams {
        ea: ea_n,
        weight_per_m: weight_n_per_m,
        catenary,
        mass: mass_kg,
        com: Vector3::from(com_m),
        gravity: gravity_m_s2,
    }
}

/// The robot, its frame scaled by `frame_scale` about `frame_centre` when that is not 1.
fn scaled(robot: &PyRobot, frame_scale: f64, frame_centre: [f64; 3]) -> PyResult<Robot> {
    if !frame_scale.is_finite() || frame_scale <= 0.0 {
        return Err(crate::InputError::new_err(format!(
            "frame_scale: must be a finite number > 0, got {frame_scale}"
        )));
    }
    Ok(if frame_scale == 1.0 {
        (*robot.inner).clone()
    } else {
        robot
            .inner
            .with_frame_scale(frame_scale, &Vector3::from(frame_centre))
    })
}

fn mat6<'py>(py: Python<'py>, k: &Matrix6<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((6, 6), |(i, j)| k[(i, j)]).into_pyarray(py)
}

/// The static equilibrium for unstrained lengths: a dict with `pose` (6,), `iterations`,
/// `residual_n`, per cable `tension_platform_n`, `tension_pulley_n`, `sag_m`, `length_m`,
/// `slack`, `force_n` (m, 3), and `stiffness` (6, 6).
#[pyfunction]
#[pyo3(signature = (robot, unstrained_m, guess, ea_n, weight_n_per_m, catenary, mass_kg, com_m, gravity_m_s2=9.81, frame_scale=1.0, frame_centre_m=[0.0, 0.0, 0.0], max_iterations=60, tolerance_n=1e-10))]
#[allow(clippy::too_many_arguments)]
fn equilibrium<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    unstrained_m: PyReadonlyArray1<'py, f64>,
    guess: PyReadonlyArray1<'py, f64>,
    ea_n: f64,
    weight_n_per_m: f64,
    catenary: bool,
    mass_kg: f64,
    com_m: [f64; 3],
    gravity_m_s2: f64,
    frame_scale: f64,
    frame_centre_m: [f64; 3],
    max_iterations: usize,
    tolerance_n: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let l0 = unstrained_m.as_slice()?.to_vec();
    let g = pose_of("guess", &guess)?;
    let prm = params(ea_n, weight_n_per_m, catenary, mass_kg, com_m, gravity_m_s2);
    let opt = StaticsOptions {
        max_iterations,
        tolerance_n,
    };
    let r = scaled(robot, frame_scale, frame_centre_m)?;
    let e = py
        .detach(|| r.equilibrium(&l0, &g, &prm, &opt))
        .map_err(to_py)?;
    let out = PyDict::new(py);
    out.set_item("pose", e.pose.to_vec().into_pyarray(py))?;
    out.set_item("iterations", e.iterations)?;
    out.set_item("residual_n", e.residual)?;
    let c = &e.cables;
    let col = |f: fn(&cableref_core::CableForce) -> f64| c.iter().map(f).collect::<Vec<_>>();
    out.set_item(
        "tension_platform_n",
        col(|f| f.tension_platform).into_pyarray(py),
    )?;
    out.set_item(
        "tension_pulley_n",
        col(|f| f.tension_pulley).into_pyarray(py),
    )?;
    out.set_item("sag_m", col(|f| f.sag).into_pyarray(py))?;
    out.set_item("length_m", col(|f| f.length).into_pyarray(py))?;
    out.set_item("slack", c.iter().map(|f| f.slack).collect::<Vec<_>>())?;
    out.set_item(
        "force_n",
        Array2::from_shape_fn((c.len(), 3), |(i, j)| c[i].force[j]).into_pyarray(py),
    )?;
    out.set_item("stiffness", mat6(py, &e.stiffness))?;
    Ok(out)
}

/// The wrench on the platform at a pose (not necessarily an equilibrium) and the stiffness
/// there: `(wrench (6,), stiffness (6, 6))`.
#[pyfunction]
#[pyo3(signature = (robot, pose, unstrained_m, ea_n, weight_n_per_m, catenary, mass_kg, com_m, gravity_m_s2=9.81))]
#[allow(clippy::too_many_arguments)]
fn platform_wrench<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    pose: PyReadonlyArray1<'py, f64>,
    unstrained_m: PyReadonlyArray1<'py, f64>,
    ea_n: f64,
    weight_n_per_m: f64,
    catenary: bool,
    mass_kg: f64,
    com_m: [f64; 3],
    gravity_m_s2: f64,
) -> PyResult<(Vec<f64>, Bound<'py, PyArray2<f64>>)> {
    let l0 = unstrained_m.as_slice()?.to_vec();
    let x = pose_of("pose", &pose)?;
    let prm = params(ea_n, weight_n_per_m, catenary, mass_kg, com_m, gravity_m_s2);
    let (w, _) = robot.inner.platform_wrench(&x, &l0, &prm).map_err(to_py)?;
    let k = robot
        .inner
        .statics_stiffness(&x, &l0, &prm)
        .map_err(to_py)?;
    Ok((w.as_slice().to_vec(), mat6(py, &k)))
}

/// One span of Irvine's elastic catenary: `(h_n, v_n, s0_m, sag_m)` for a horizontal span
/// `span_m` and rise `rise_m` of the far end, unstrained length `unstrained_m` (of which
/// `wrapped_m` lies on a pulley at the far end).
#[pyfunction]
#[pyo3(signature = (span_m, rise_m, unstrained_m, ea_n, weight_n_per_m, wrapped_m=0.0))]
fn catenary_span(
    span_m: f64,
    rise_m: f64,
    unstrained_m: f64,
    ea_n: f64,
    weight_n_per_m: f64,
    wrapped_m: f64,
) -> PyResult<(f64, f64, f64, f64)> {
    let c = solve_catenary(
        span_m,
        rise_m,
        unstrained_m,
        wrapped_m,
        ea_n,
        weight_n_per_m,
        None,
    )
    .map_err(to_py)?;
    let sag = span_sag(&c, span_m, rise_m, ea_n, weight_n_per_m);
    Ok((c.h, c.v, c.s0, sag))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(equilibrium, m)?)?;
    m.add_function(wrap_pyfunction!(platform_wrench, m)?)?;
    m.add_function(wrap_pyfunction!(catenary_span, m)?)?;
    Ok(())
}
