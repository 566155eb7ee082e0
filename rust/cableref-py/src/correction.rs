//! Bindings of the correction law (`paper_step`, `apply_step`).

use cableref_core::correction::{
    apply_step as core_apply, paper_step as core_step, CorrectionParams, Step,
};
use cableref_core::rotation::PoseError;
use nalgebra::{Rotation3, Vector3};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;

use crate::{pose_of, to_py, CablerefError};

type StepTuple = (String, usize, f64, [f64; 3]);

fn step_tuple(s: Step) -> StepTuple {
    match s {
        Step::Converged => ("converged".into(), 0, 0.0, [0.0; 3]),
        Step::Rotate { axis, angle } => ("rotate".into(), axis, angle, [0.0; 3]),
        Step::Translate { delta } => ("translate".into(), 0, 0.0, delta.into()),
    }
}

/// The paper's decision: `(kind, axis, angle, delta)` with kind converged / rotate / translate.
#[pyfunction]
#[pyo3(signature = (euler_et, dc_o, threshold_angle, threshold_position, saturation_angle, saturation_position))]
fn paper_step(
    euler_et: [f64; 3],
    dc_o: [f64; 3],
    threshold_angle: f64,
    threshold_position: f64,
    saturation_angle: f64,
    saturation_position: f64,
) -> PyResult<StepTuple> {
    let p = CorrectionParams {
        threshold_angle,
        threshold_position,
        saturation_angle,
        saturation_position,
    };
    let err = PoseError {
        e: Rotation3::identity(),
        euler_et,
        dc_o: Vector3::from(dc_o),
    };
    core_step(&err, &p).map(step_tuple).map_err(to_py)
}

/// The commanded pose after a step (eq. 12 for a rotation, eq. 14 for a translation).
#[pyfunction]
fn apply_step<'py>(
    py: Python<'py>,
    commanded: PyReadonlyArray1<'py, f64>,
    kind: &str,
    axis: usize,
    angle: f64,
    delta: [f64; 3],
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let step = match kind {
        "converged" => Step::Converged,
        "rotate" => Step::Rotate { axis, angle },
        "translate" => Step::Translate {
            delta: Vector3::from(delta),
        },
        other => {
            return Err(CablerefError::new_err(format!(
                "kind: must be converged, rotate or translate, got {other:?}"
            )))
        }
    };
    let c = pose_of("commanded", &commanded)?;
    Ok(core_apply(&c, &step)
        .map_err(to_py)?
        .to_vec()
        .into_pyarray(py))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(paper_step, m)?)?;
    m.add_function(wrap_pyfunction!(apply_step, m)?)?;
    Ok(())
}
