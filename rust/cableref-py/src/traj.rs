//! Bindings of the trajectory module: `Trajectory`, its cycle `Sampler`, the septic law.

use std::sync::Arc;

use cableref_core::trajectory::{
    septic as core_septic, Limits, Sampler, Space, Timing, Trajectory,
};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1, PyReadwriteArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{pose_of, to_py, PyRobot};

/// A septic rest-to-rest move (core `Trajectory`).
#[pyclass(name = "Trajectory", module = "cableref._core", frozen)]
pub struct PyTrajectory {
    inner: Arc<Trajectory>,
}

#[pymethods]
impl PyTrajectory {
    #[new]
    #[pyo3(signature = (robot, start, end, duration=None, limits=None, min_duration=0.2, cycle=0.001, space="operational"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        robot: &PyRobot,
        start: PyReadonlyArray1<'_, f64>,
        end: PyReadonlyArray1<'_, f64>,
        duration: Option<f64>,
        limits: Option<[f64; 6]>,
        min_duration: f64,
        cycle: f64,
        space: &str,
    ) -> PyResult<PyTrajectory> {
        let space = match space {
            "operational" => Space::Operational,
            "joint" => Space::Joint,
            other => {
                return Err(crate::InputError::new_err(format!(
                    "space: must be 'operational' or 'joint', got {other:?}"
                )))
            }
        };
        let timing = match duration {
            Some(d) => Timing::Duration(d),
            None => Timing::Limits {
                limits: limits.map_or_else(Limits::default, |l| Limits {
                    linear: [l[0], l[1], l[2]],
                    angular: [l[3], l[4], l[5]],
                }),
                min_duration,
                cycle,
            },
        };
        let (s, e) = (pose_of("start", &start)?, pose_of("end", &end)?);
        Trajectory::new(Arc::clone(&robot.inner), &s, &e, timing, space)
            .map(|t| PyTrajectory { inner: Arc::new(t) })
            .map_err(to_py)
    }

    #[getter]
    fn duration(&self) -> f64 {
        self.inner.duration()
    }

    #[getter]
    fn space(&self) -> &'static str {
        match self.inner.space() {
            Space::Operational => "operational",
            Space::Joint => "joint",
        }
    }

    #[getter]
    fn start<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.start().to_vec().into_pyarray(py)
    }

    #[getter]
    fn end<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.end().to_vec().into_pyarray(py)
    }

    /// `[s, ds/dt, d2s/dt2, d3s/dt3]` at time t.
    fn profile(&self, t: f64) -> [f64; 4] {
        self.inner.profile(t)
    }

    /// `(pose, lengths, cable_velocities)` at time t.
    #[pyo3(signature = (t, guess=None))]
    #[allow(clippy::type_complexity)]
    fn at<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        guess: Option<PyReadonlyArray1<'py, f64>>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<f64>>,
    )> {
        let g = guess.map(|g| pose_of("guess", &g)).transpose()?;
        let (p, l, v) = self.inner.at(t, g.as_ref()).map_err(to_py)?;
        Ok((
            p.to_vec().into_pyarray(py),
            l.into_pyarray(py),
            v.into_pyarray(py),
        ))
    }

    /// Check every sample at cycle dt against the limits.
    fn check(&self, py: Python<'_>, dt: f64) -> PyResult<()> {
        py.detach(|| self.inner.check(dt)).map_err(to_py)
    }

    /// All samples at dt: dict of `t (N,)`, `poses (N, 6)`, `lengths (N, m)`, `velocities (N, m)`.
    fn sample<'py>(&self, py: Python<'py>, dt: f64) -> PyResult<Bound<'py, PyDict>> {
        let s = py.detach(|| self.inner.sample(dt)).map_err(to_py)?;
        let n = s.t.len();
        let m = self.inner.robot().n_cables();
        let poses = Array2::from_shape_fn((n, 6), |(i, j)| s.poses[i][j]);
        let d = PyDict::new(py);
        d.set_item("t", s.t.into_pyarray(py))?;
        d.set_item("poses", poses.into_pyarray(py))?;
        d.set_item(
            "lengths",
            Array2::from_shape_vec((n, m), s.lengths)
                .expect("shape")
                .into_pyarray(py),
        )?;
        d.set_item(
            "velocities",
            Array2::from_shape_vec((n, m), s.velocities)
                .expect("shape")
                .into_pyarray(py),
        )?;
        Ok(d)
    }

    /// A cycle-by-cycle sampler at dt (every sample is checked first).
    fn sampler(&self, py: Python<'_>, dt: f64) -> PyResult<PySampler> {
        let s = py.detach(|| self.inner.sampler(dt)).map_err(to_py)?;
        let m = self.inner.robot().n_cables();
        Ok(PySampler { inner: s, m })
    }
}

/// Iterator of `(t, lengths)` per cycle; `next_into(out)` writes into a preallocated array.
#[pyclass(name = "Sampler", module = "cableref._core")]
pub struct PySampler {
    inner: Sampler,
    m: usize,
}

#[pymethods]
impl PySampler {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(
        &mut self,
        py: Python<'py>,
    ) -> PyResult<Option<(f64, Bound<'py, PyArray1<f64>>)>> {
        let mut out = vec![0.0; self.m];
        match self.inner.next_into(&mut out).map_err(to_py)? {
            None => Ok(None),
            Some(t) => Ok(Some((t, out.into_pyarray(py)))),
        }
    }

    /// Write the next lengths into `out` (float64, m entries); the sample time, or None at the end.
    fn next_into(&mut self, mut out: PyReadwriteArray1<'_, f64>) -> PyResult<Option<f64>> {
        let o = out.as_slice_mut()?;
        if o.len() != self.m {
            return Err(crate::InputError::new_err(format!(
                "out: expected {} entries, got {}",
                self.m,
                o.len()
            )));
        }
        self.inner.next_into(o).map_err(to_py)
    }

    /// `(given, total)` samples.
    #[getter]
    fn progress(&self) -> (usize, usize) {
        self.inner.progress()
    }

    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
}

/// `[s, s', s'', s''']` of the septic law at tau (derivatives with respect to tau).
#[pyfunction]
fn septic(tau: f64) -> [f64; 4] {
    core_septic(tau)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTrajectory>()?;
    m.add_class::<PySampler>()?;
    m.add_function(wrap_pyfunction!(septic, m)?)?;
    Ok(())
}
