//! `cableref._core`: pyo3 bindings of cableref-core. Conversions, GIL release around batch work
//! and error mapping only; every rule lives in the core crate. Shapes are checked by the Python
//! wrappers before they call in here (`cableref.robot`, `cableref.rotation`).

use std::sync::Arc;

use cableref_core as core;
use core::geometry::CableSpec;
use nalgebra::{Matrix3, Vector3};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

mod correction;
mod jpeg;
mod statics;
mod traj;

/// The module's Rust allocations (the arrays it hands to NumPy among them) come from mimalloc,
/// which keeps freed pages for the next call. With the system allocator, once the heap's layout
/// put these blocks at its top, every `Trajectory.sample` gave its 350 KB back to the kernel and
/// paid about 80 page faults to take it again: 0.31 instead of 0.24 ms for a 2 s move.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

pyo3::import_exception!(cableref.base.errors, InputError);
pyo3::import_exception!(cableref.base.errors, ConfigError);
pyo3::import_exception!(cableref.base.errors, KinematicsError);
pyo3::import_exception!(cableref.base.errors, TrajectoryError);

/// Map a core error onto the Python class of the same kind.
pub(crate) fn to_py(e: core::Error) -> PyErr {
    match e {
        core::Error::Config(m) => ConfigError::new_err(m),
        core::Error::Kinematics(m) => KinematicsError::new_err(m),
        core::Error::Trajectory(m) => TrajectoryError::new_err(m),
        core::Error::Input(m) => InputError::new_err(m),
    }
}

pub(crate) fn pose_of(name: &str, a: &PyReadonlyArray1<'_, f64>) -> PyResult<core::Pose> {
    let s = a.as_slice()?;
    <[f64; 6]>::try_from(s).map_err(|_| {
        crate::InputError::new_err(format!("{name}: expected 6 values, got {}", s.len()))
    })
}

pub(crate) fn poses_of(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<core::Pose>> {
    let v = a.as_array();
    if v.ncols() != 6 {
        return Err(crate::InputError::new_err(format!(
            "{name}: expected (N, 6), got {:?}",
            v.shape()
        )));
    }
    Ok(v.rows()
        .into_iter()
        .map(|r| [r[0], r[1], r[2], r[3], r[4], r[5]])
        .collect())
}

pub(crate) fn rows3(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<[f64; 3]>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(crate::InputError::new_err(format!(
            "{name}: expected (m, 3), got {:?}",
            v.shape()
        )));
    }
    Ok(v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

pub(crate) fn mat3(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Matrix3<f64>> {
    let v = a.as_array();
    if v.shape() != [3, 3] {
        return Err(crate::InputError::new_err(format!(
            "{name}: expected (3, 3), got {:?}",
            v.shape()
        )));
    }
    Ok(Matrix3::from_fn(|i, j| v[[i, j]]))
}

fn vec3(name: &str, a: &PyReadonlyArray1<'_, f64>) -> PyResult<Vector3<f64>> {
    let s = a.as_slice()?;
    <[f64; 3]>::try_from(s).map(Vector3::from).map_err(|_| {
        crate::InputError::new_err(format!("{name}: expected 3 values, got {}", s.len()))
    })
}

pub(crate) fn rot3<'py>(py: Python<'py>, m: &Matrix3<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((3, 3), |(i, j)| m[(i, j)]).into_pyarray(py)
}

fn vecs<'py>(py: Python<'py>, v: &[Vector3<f64>]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((v.len(), 3), |(i, j)| v[i][j]).into_pyarray(py)
}

/// A validated CDPR (the core's `Robot`).
#[pyclass(name = "Robot", module = "cableref._core", frozen)]
pub struct PyRobot {
    pub(crate) inner: Arc<core::Robot>,
}

#[pymethods]
impl PyRobot {
    /// Parse and validate a robot file's text.
    #[staticmethod]
    fn from_toml_str(text: &str) -> PyResult<PyRobot> {
        core::Robot::from_toml_str(text)
            .map(|r| PyRobot { inner: Arc::new(r) })
            .map_err(to_py)
    }

    /// Build a robot from per-cable arrays (m rows each).
    #[staticmethod]
    #[pyo3(signature = (name, base, platform, pulley_radius, pulley_axis, pulley_ref, length_limits, workspace_min=None, workspace_max=None, mass=None))]
    #[allow(clippy::too_many_arguments)]
    fn from_parts(
        name: &str,
        base: PyReadonlyArray2<'_, f64>,
        platform: PyReadonlyArray2<'_, f64>,
        pulley_radius: PyReadonlyArray1<'_, f64>,
        pulley_axis: PyReadonlyArray2<'_, f64>,
        pulley_ref: PyReadonlyArray2<'_, f64>,
        length_limits: PyReadonlyArray2<'_, f64>,
        workspace_min: Option<PyReadonlyArray1<'_, f64>>,
        workspace_max: Option<PyReadonlyArray1<'_, f64>>,
        mass: Option<f64>,
    ) -> PyResult<PyRobot> {
        let base = rows3("base", &base)?;
        let platform = rows3("platform", &platform)?;
        let axis = rows3("pulley_axis", &pulley_axis)?;
        let reference = rows3("pulley_ref", &pulley_ref)?;
        let radius = pulley_radius.as_slice()?;
        let limits = length_limits.as_array();
        let m = base.len();
        if [
            platform.len(),
            axis.len(),
            reference.len(),
            radius.len(),
            limits.nrows(),
        ]
        .iter()
        .any(|&k| k != m)
            || limits.ncols() != 2
        {
            return Err(crate::InputError::new_err(
                "from_parts: every per-cable array needs m rows",
            ));
        }
        let specs: Vec<CableSpec> = (0..m)
            .map(|i| CableSpec {
                base: base[i],
                platform: platform[i],
                pulley_radius: radius[i],
                pulley_axis: axis[i],
                pulley_ref: reference[i],
                length_limits: [limits[[i, 0]], limits[[i, 1]]],
            })
            .collect();
        let ws = match (workspace_min, workspace_max) {
            (Some(lo), Some(hi)) => Some((
                vec3("workspace_min", &lo)?.into(),
                vec3("workspace_max", &hi)?.into(),
            )),
            (None, None) => None,
            _ => {
                return Err(crate::InputError::new_err(
                    "workspace: give both min and max, or neither",
                ))
            }
        };
        core::Robot::new(name, &specs, ws, mass)
            .map(|r| PyRobot { inner: Arc::new(r) })
            .map_err(to_py)
    }

    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }

    #[getter]
    fn n_cables(&self) -> usize {
        self.inner.n_cables()
    }

    #[getter]
    fn mass(&self) -> Option<f64> {
        self.inner.mass
    }

    #[getter]
    fn base<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vecs(
            py,
            &self.inner.cables.iter().map(|c| c.base).collect::<Vec<_>>(),
        )
    }

    #[getter]
    fn platform<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vecs(
            py,
            &self
                .inner
                .cables
                .iter()
                .map(|c| c.platform)
                .collect::<Vec<_>>(),
        )
    }

    #[getter]
    fn pulley_axis<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vecs(
            py,
            &self
                .inner
                .cables
                .iter()
                .map(|c| c.pulley_axis())
                .collect::<Vec<_>>(),
        )
    }

    #[getter]
    fn pulley_ref<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vecs(
            py,
            &self
                .inner
                .cables
                .iter()
                .map(|c| c.pulley_ref())
                .collect::<Vec<_>>(),
        )
    }

    #[getter]
    fn pulley_radius<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner
            .cables
            .iter()
            .map(|c| c.pulley_radius)
            .collect::<Vec<_>>()
            .into_pyarray(py)
    }

    #[getter]
    fn length_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let c = &self.inner.cables;
        Array2::from_shape_fn((c.len(), 2), |(i, j)| c[i].length_limits[j]).into_pyarray(py)
    }

    /// `(min, max)` of the workspace box, or None.
    #[getter]
    fn workspace(&self) -> Option<([f64; 3], [f64; 3])> {
        self.inner.workspace.map(|w| (w.min.into(), w.max.into()))
    }

    /// Lengths of one pose `(6,)` -> `(m,)`.
    fn ik<'py>(
        &self,
        py: Python<'py>,
        pose: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = pose_of("pose", &pose)?;
        Ok(self.inner.ik(&x).map_err(to_py)?.into_pyarray(py))
    }

    /// The fast path of `Robot.ik`: lengths of a pose `(6,)` or poses `(N, 6)` given as a
    /// C-contiguous float64 array of finite values, else None (the Python wrapper then
    /// converts and checks, and names what is wrong). One call costs a type check, a read
    /// borrow and one allocation: no NumPy call on the way.
    fn ik_fast<'py>(
        &self,
        py: Python<'py>,
        poses: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        if let Ok(a) = poses.cast::<PyArray1<f64>>() {
            let Ok(a) = a.try_readonly() else {
                return Ok(None);
            };
            let Ok(s) = a.as_slice() else {
                return Ok(None);
            };
            let Ok(x) = <[f64; 6]>::try_from(s) else {
                return Ok(None);
            };
            if !x.iter().all(|v| v.is_finite()) {
                return Ok(None);
            }
            let mut out = vec![0.0; self.inner.n_cables()];
            self.inner.ik_into(&x, &mut out).map_err(to_py)?;
            return Ok(Some(PyArray1::from_slice(py, &out).into_any()));
        }
        if let Ok(a) = poses.cast::<PyArray2<f64>>() {
            let Ok(a) = a.try_readonly() else {
                return Ok(None);
            };
            let v = a.as_array();
            if v.ncols() != 6 || !v.iter().all(|x| x.is_finite()) {
                return Ok(None);
            }
            return Ok(Some(self.ik_batch(py, a)?.into_any()));
        }
        Ok(None)
    }

    /// Lengths of N poses `(N, 6)` -> `(N, m)`, with the GIL released.
    fn ik_batch<'py>(
        &self,
        py: Python<'py>,
        poses: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let xs = poses_of("poses", &poses)?;
        let m = self.inner.n_cables();
        let mut out = vec![0.0; xs.len() * m];
        py.detach(|| self.inner.ik_batch(&xs, &mut out))
            .map_err(to_py)?;
        let arr = Array2::from_shape_vec((xs.len(), m), out).expect("shape");
        Ok(arr.into_pyarray(py))
    }

    /// All IK quantities of one pose, as a dict of arrays.
    fn ik_details<'py>(
        &self,
        py: Python<'py>,
        pose: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let x = pose_of("pose", &pose)?;
        let d = self.inner.ik_details(&x).map_err(to_py)?;
        let out = pyo3::types::PyDict::new(py);
        out.set_item("lengths", d.lengths.into_pyarray(py))?;
        out.set_item("free_lengths", d.free_lengths.into_pyarray(py))?;
        out.set_item("swivel_angles", d.swivel_angles.into_pyarray(py))?;
        out.set_item("wrap_angles", d.wrap_angles.into_pyarray(py))?;
        out.set_item("leave_points", vecs(py, &d.leave_points))?;
        out.set_item("platform_points", vecs(py, &d.platform_points))?;
        out.set_item("directions", vecs(py, &d.directions))?;
        out.set_item("within_limits", d.within_limits)?;
        Ok(out)
    }

    /// The structure matrix `(6, m)` at a pose.
    fn structure_matrix<'py>(
        &self,
        py: Python<'py>,
        pose: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let x = pose_of("pose", &pose)?;
        let a = self.inner.structure_matrix(&x).map_err(to_py)?;
        Ok(Array2::from_shape_fn(a.shape(), |(i, j)| a[(i, j)]).into_pyarray(py))
    }

    /// Forward kinematics: `(pose (6,), iterations, residual_rms_m)`.
    #[pyo3(signature = (lengths, guess=None, max_iterations=100, step_tolerance=1e-12, max_residual=1e-6))]
    fn fk<'py>(
        &self,
        py: Python<'py>,
        lengths: PyReadonlyArray1<'py, f64>,
        guess: Option<PyReadonlyArray1<'py, f64>>,
        max_iterations: usize,
        step_tolerance: f64,
        max_residual: f64,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, usize, f64)> {
        let l = lengths.as_slice()?.to_vec();
        let g = guess.map(|g| pose_of("guess", &g)).transpose()?;
        let opt = core::FkOptions {
            max_iterations,
            step_tolerance,
            max_residual,
        };
        let s = py
            .detach(|| self.inner.fk(&l, g.as_ref(), &opt))
            .map_err(to_py)?;
        Ok((
            s.pose.to_vec().into_pyarray(py),
            s.iterations,
            s.residual_rms,
        ))
    }

    /// Which cable first leaves its limits for these lengths: `(cable, length)` or None.
    fn limit_violation(
        &self,
        lengths: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Option<(usize, f64)>> {
        Ok(self.inner.limit_violation(lengths.as_slice()?))
    }
}

/// `R = Rz(c) Ry(b) Rx(a)` from `[a, b, c]`.
#[pyfunction]
fn matrix_from_euler<'py>(
    py: Python<'py>,
    abc: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let v = vec3("abc", &abc)?;
    core::error::check_finite("abc", v.as_slice()).map_err(to_py)?;
    Ok(rot3(
        py,
        core::rotation::matrix_from_euler(v.into()).matrix(),
    ))
}

/// `[a, b, c]` of a rotation matrix (refused when not a rotation).
#[pyfunction]
fn euler_from_matrix<'py>(
    py: Python<'py>,
    r: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let m = mat3("R", &r)?;
    Ok(core::rotation::euler_from_matrix(&m)
        .map_err(to_py)?
        .to_vec()
        .into_pyarray(py))
}

/// Elementary rotation about axis 0, 1 or 2 (x, y, z) of H_O.
#[pyfunction]
fn elementary<'py>(
    py: Python<'py>,
    axis: usize,
    angle: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    Ok(rot3(
        py,
        core::rotation::elementary(axis, angle)
            .map_err(to_py)?
            .matrix(),
    ))
}

/// Quaternion `[w, x, y, z]` of a rotation matrix.
#[pyfunction]
fn quaternion_from_matrix<'py>(
    py: Python<'py>,
    r: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let rot = core::rotation::rotation_from_matrix("R", &mat3("R", &r)?, 1e-6).map_err(to_py)?;
    Ok(core::rotation::quaternion_from_rotation(&rot)
        .to_vec()
        .into_pyarray(py))
}

/// Rotation matrix of a quaternion `[w, x, y, z]`.
#[pyfunction]
fn matrix_from_quaternion<'py>(
    py: Python<'py>,
    q: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let s = q.as_slice()?;
    let q: [f64; 4] = s.try_into().map_err(|_| {
        crate::InputError::new_err(format!("q: expected 4 values, got {}", s.len()))
    })?;
    Ok(rot3(
        py,
        core::rotation::rotation_from_quaternion(q)
            .map_err(to_py)?
            .matrix(),
    ))
}

/// Rotation vector (log) of a rotation matrix.
#[pyfunction]
fn log_rotation<'py>(
    py: Python<'py>,
    r: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let rot = core::rotation::rotation_from_matrix("R", &mat3("R", &r)?, 1e-6).map_err(to_py)?;
    Ok(core::rotation::log(&rot)
        .as_slice()
        .to_vec()
        .into_pyarray(py))
}

/// Rotation matrix (exp) of a rotation vector.
#[pyfunction]
fn exp_rotation<'py>(
    py: Python<'py>,
    v: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let v = vec3("v", &v)?;
    core::error::check_finite("v", v.as_slice()).map_err(to_py)?;
    Ok(rot3(py, core::rotation::exp(&v).matrix()))
}

/// Eqs. 6 to 9: the `PoseError` (E, euler of E^T, dc_O) of a measurement.
#[pyfunction]
fn pose_error<'py>(
    r_og: PyReadonlyArray2<'py, f64>,
    r_gp: PyReadonlyArray2<'py, f64>,
    r_gp_star: PyReadonlyArray2<'py, f64>,
    c: PyReadonlyArray1<'py, f64>,
    c_star: PyReadonlyArray1<'py, f64>,
) -> PyResult<correction::PyPoseError> {
    let rot = |n: &str, a: &PyReadonlyArray2<'py, f64>| {
        core::rotation::rotation_from_matrix(n, &mat3(n, a)?, 1e-6).map_err(to_py)
    };
    let (c, c_star) = (vec3("c", &c)?, vec3("c_star", &c_star)?);
    core::error::check_finite("c", c.as_slice()).map_err(to_py)?;
    core::error::check_finite("c_star", c_star.as_slice()).map_err(to_py)?;
    Ok(correction::PyPoseError {
        inner: core::rotation::pose_error(
            &rot("R_og", &r_og)?,
            &rot("R_gp", &r_gp)?,
            &rot("R_gp_star", &r_gp_star)?,
            &c,
            &c_star,
        ),
    })
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRobot>()?;
    m.add_function(wrap_pyfunction!(matrix_from_euler, m)?)?;
    m.add_function(wrap_pyfunction!(euler_from_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(elementary, m)?)?;
    m.add_function(wrap_pyfunction!(quaternion_from_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(matrix_from_quaternion, m)?)?;
    m.add_function(wrap_pyfunction!(log_rotation, m)?)?;
    m.add_function(wrap_pyfunction!(exp_rotation, m)?)?;
    m.add_function(wrap_pyfunction!(pose_error, m)?)?;
    traj::register(m)?;
    correction::register(m)?;
    jpeg::register(m)?;
    statics::register(m)?;
    Ok(())
}
