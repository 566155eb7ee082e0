//! Bindings of the correction laws (`paper_step`, `geodesic_step`, `Broyden`, `apply_step`).

use cableref_core::correction::{
    apply_step as core_apply, geodesic_step as core_geodesic, paper_step as core_step, Broyden,
    CorrectionParams, Step,
};
use cableref_core::rotation::{rotation_from_matrix, PoseError};
use nalgebra::{Matrix3, Rotation3, Vector3};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::{pose_of, to_py, InputError};

/// `(kind, axis, angle, delta, rotvec)`; kind is converged, rotate, translate or twist.
type StepTuple = (String, usize, f64, [f64; 3], [f64; 3]);

fn step_tuple(s: Step) -> StepTuple {
    match s {
        Step::Converged => ("converged".into(), 0, 0.0, [0.0; 3], [0.0; 3]),
        Step::Rotate { axis, angle } => ("rotate".into(), axis, angle, [0.0; 3], [0.0; 3]),
        Step::Translate { delta } => ("translate".into(), 0, 0.0, delta.into(), [0.0; 3]),
        Step::Twist { delta, rotvec } => ("twist".into(), 0, 0.0, delta.into(), rotvec.into()),
    }
}

fn params(t: [f64; 4]) -> CorrectionParams {
    CorrectionParams {
        threshold_angle: t[0],
        threshold_position: t[1],
        saturation_angle: t[2],
        saturation_position: t[3],
    }
}

fn error_of(
    e: Option<PyReadonlyArray2<'_, f64>>,
    euler_et: [f64; 3],
    dc_o: [f64; 3],
) -> PyResult<PoseError> {
    let e = match e {
        None => Rotation3::identity(),
        Some(m) => {
            let v = m.as_array();
            if v.shape() != [3, 3] {
                return Err(InputError::new_err(format!(
                    "E: expected (3, 3), got {:?}",
                    v.shape()
                )));
            }
            rotation_from_matrix("E", &Matrix3::from_fn(|i, j| v[[i, j]]), 1e-6).map_err(to_py)?
        }
    };
    Ok(PoseError {
        e,
        euler_et,
        dc_o: Vector3::from(dc_o),
    })
}

/// The paper's decision from the Euler triplet of E^T and dc_O; params are
/// `[threshold_angle, threshold_position, saturation_angle, saturation_position]` (rad, m).
#[pyfunction]
fn paper_step(euler_et: [f64; 3], dc_o: [f64; 3], params_si: [f64; 4]) -> PyResult<StepTuple> {
    let err = error_of(None, euler_et, dc_o)?;
    core_step(&err, &params(params_si))
        .map(step_tuple)
        .map_err(to_py)
}

/// Strategy geodesic: the whole E^T in one rotation, then position.
#[pyfunction]
fn geodesic_step(
    e: PyReadonlyArray2<'_, f64>,
    euler_et: [f64; 3],
    dc_o: [f64; 3],
    params_si: [f64; 4],
) -> PyResult<StepTuple> {
    let err = error_of(Some(e), euler_et, dc_o)?;
    core_geodesic(&err, &params(params_si))
        .map(step_tuple)
        .map_err(to_py)
}

/// The commanded pose after a step (eq. 12, eq. 14, or a twist).
#[pyfunction]
fn apply_step<'py>(
    py: Python<'py>,
    commanded: PyReadonlyArray1<'py, f64>,
    kind: &str,
    axis: usize,
    angle: f64,
    delta: [f64; 3],
    rotvec: [f64; 3],
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let step = match kind {
        "converged" => Step::Converged,
        "rotate" => Step::Rotate { axis, angle },
        "translate" => Step::Translate {
            delta: Vector3::from(delta),
        },
        "twist" => Step::Twist {
            delta: Vector3::from(delta),
            rotvec: Vector3::from(rotvec),
        },
        other => {
            return Err(InputError::new_err(format!(
                "kind: must be converged, rotate, translate or twist, got {other:?}"
            )))
        }
    };
    let c = pose_of("commanded", &commanded)?;
    Ok(core_apply(&c, &step)
        .map_err(to_py)?
        .to_vec()
        .into_pyarray(py))
}

/// Strategy jacobian: a Broyden-type sensitivity learned from each observed response.
#[pyclass(name = "Broyden", module = "cableref._core")]
pub struct PyBroyden {
    inner: Broyden,
}

#[pymethods]
impl PyBroyden {
    #[new]
    #[pyo3(signature = (lever, scale=0.5, radius=0.02))]
    fn new(lever: [f64; 3], scale: f64, radius: f64) -> PyResult<PyBroyden> {
        Broyden::new(Vector3::from(lever), scale, radius)
            .map(|inner| PyBroyden { inner })
            .map_err(to_py)
    }

    /// Learn from the last move, then decide the next step; `noise` is the measurement's
    /// standard error `[position (m), rotation (rad)]`.
    #[pyo3(signature = (e, euler_et, dc_o, params_si, noise=None))]
    fn step(
        &mut self,
        e: PyReadonlyArray2<'_, f64>,
        euler_et: [f64; 3],
        dc_o: [f64; 3],
        params_si: [f64; 4],
        noise: Option<[f64; 2]>,
    ) -> PyResult<StepTuple> {
        let err = error_of(Some(e), euler_et, dc_o)?;
        self.inner
            .step(&err, &params(params_si), noise)
            .map(step_tuple)
            .map_err(to_py)
    }

    /// Forget the last step (it was not executed).
    fn cancel(&mut self) {
        self.inner.cancel();
    }

    #[getter]
    fn jacobian<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let j = &self.inner.jacobian;
        Array2::from_shape_fn((6, 6), |(i, k)| j[(i, k)]).into_pyarray(py)
    }

    #[getter]
    fn lever(&self) -> [f64; 3] {
        self.inner.lever().into()
    }

    /// The fitted error `Q` of the given R_og (identity when it is right).
    #[getter]
    fn rog_error<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let q = self.inner.rog_error();
        Array2::from_shape_fn((3, 3), |(i, k)| q[(i, k)]).into_pyarray(py)
    }

    #[getter]
    fn radius(&self) -> f64 {
        self.inner.radius
    }

    #[getter]
    fn updates(&self) -> usize {
        self.inner.updates
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(paper_step, m)?)?;
    m.add_function(wrap_pyfunction!(geodesic_step, m)?)?;
    m.add_function(wrap_pyfunction!(apply_step, m)?)?;
    m.add_class::<PyBroyden>()?;
    Ok(())
}
