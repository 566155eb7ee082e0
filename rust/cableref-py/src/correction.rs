//! Bindings of the correction laws and the stop/go decision: typed classes (`Strategy`,
//! `CorrectionParams`, `PoseError`, `StepKind`, `Step`, `Broyden`, `RunStatus`, `Incident`,
//! `Verdict`, `EnvelopeBreach`, `Supervisor`) and the functions `paper_step`, `geodesic_step`, `apply_step`, `kabsch`.
//! Conversions and error mapping only: every rule and every default lives in the core crate.

use cableref_core::correction::{
    self as corr, apply_step as core_apply, geodesic_step as core_geodesic,
    paper_step as core_step, Broyden, CorrectionParams, Step, StepKind, Strategy,
};
use cableref_core::rotation::{kabsch as core_kabsch, rotation_from_matrix, PoseError};
use cableref_core::supervisor::{
    EnvelopeBreach, Incident, RunStatus, StopRules, Supervisor, Verdict, DIVERGENCE_FLOOR,
};
use nalgebra::{Matrix3, Vector3};
use numpy::ndarray::Array2;
use numpy::{
    AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2, PyReadonlyArray1,
    PyReadonlyArray2,
};
use pyo3::prelude::*;

use crate::{pose_of, rot3, rows3, to_py, InputError};

type V3 = (f64, f64, f64);

fn v3(v: Vector3<f64>) -> V3 {
    (v.x, v.y, v.z)
}

/// The correction strategies (the core's `Strategy`).
#[pyclass(
    name = "Strategy",
    module = "cableref._core",
    eq,
    eq_int,
    frozen,
    from_py_object
)]
#[derive(Clone, Copy, PartialEq)]
pub enum PyStrategy {
    Paper,
    Geodesic,
    Jacobian,
}

impl From<PyStrategy> for Strategy {
    fn from(s: PyStrategy) -> Strategy {
        match s {
            PyStrategy::Paper => Strategy::Paper,
            PyStrategy::Geodesic => Strategy::Geodesic,
            PyStrategy::Jacobian => Strategy::Jacobian,
        }
    }
}

impl From<Strategy> for PyStrategy {
    fn from(s: Strategy) -> PyStrategy {
        match s {
            Strategy::Paper => PyStrategy::Paper,
            Strategy::Geodesic => PyStrategy::Geodesic,
            Strategy::Jacobian => PyStrategy::Jacobian,
        }
    }
}

#[pymethods]
impl PyStrategy {
    /// The name in cell files and on the command line (`paper`, `geodesic`, `jacobian`).
    #[getter]
    fn label(&self) -> &'static str {
        Strategy::from(*self).name()
    }

    /// Every strategy, in the documented order.
    #[staticmethod]
    fn variants() -> Vec<PyStrategy> {
        Strategy::ALL.into_iter().map(PyStrategy::from).collect()
    }
}

/// Thresholds and saturations (rad, m) and the strategies' tuning; every default is the core's.
#[pyclass(
    name = "CorrectionParams",
    module = "cableref._core",
    frozen,
    from_py_object
)]
#[derive(Clone)]
pub struct PyCorrectionParams {
    inner: CorrectionParams,
}

#[pymethods]
impl PyCorrectionParams {
    #[new]
    #[pyo3(signature = (*, threshold_angle=None, threshold_position=None, saturation_angle=None,
        saturation_position=None, jacobian_scale=None, jacobian_radius=None, noise_floor=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        threshold_angle: Option<f64>,
        threshold_position: Option<f64>,
        saturation_angle: Option<f64>,
        saturation_position: Option<f64>,
        jacobian_scale: Option<f64>,
        jacobian_radius: Option<f64>,
        noise_floor: Option<f64>,
    ) -> PyResult<PyCorrectionParams> {
        let d = CorrectionParams::default();
        let inner = CorrectionParams {
            threshold_angle: threshold_angle.unwrap_or(d.threshold_angle),
            threshold_position: threshold_position.unwrap_or(d.threshold_position),
            saturation_angle: saturation_angle.unwrap_or(d.saturation_angle),
            saturation_position: saturation_position.unwrap_or(d.saturation_position),
            jacobian_scale: jacobian_scale.unwrap_or(d.jacobian_scale),
            jacobian_radius: jacobian_radius.unwrap_or(d.jacobian_radius),
            noise_floor: noise_floor.unwrap_or(d.noise_floor),
        };
        inner.validate().map_err(to_py)?;
        Ok(PyCorrectionParams { inner })
    }

    /// Defaults in the units a person types (deg, mm), as the paper states them.
    #[classattr]
    const THRESHOLD_ANGLE_DEG: f64 = corr::THRESHOLD_ANGLE_DEG;
    #[classattr]
    const THRESHOLD_POSITION_MM: f64 = corr::THRESHOLD_POSITION_MM;
    #[classattr]
    const SATURATION_ANGLE_DEG: f64 = corr::SATURATION_ANGLE_DEG;
    #[classattr]
    const SATURATION_POSITION_MM: f64 = corr::SATURATION_POSITION_MM;
    #[classattr]
    const WEIGHT_NOISE_FLOOR: f64 = corr::WEIGHT_NOISE_FLOOR;

    #[getter]
    fn threshold_angle(&self) -> f64 {
        self.inner.threshold_angle
    }
    #[getter]
    fn threshold_position(&self) -> f64 {
        self.inner.threshold_position
    }
    #[getter]
    fn saturation_angle(&self) -> f64 {
        self.inner.saturation_angle
    }
    #[getter]
    fn saturation_position(&self) -> f64 {
        self.inner.saturation_position
    }
    #[getter]
    fn jacobian_scale(&self) -> f64 {
        self.inner.jacobian_scale
    }
    #[getter]
    fn jacobian_radius(&self) -> f64 {
        self.inner.jacobian_radius
    }
    #[getter]
    fn noise_floor(&self) -> f64 {
        self.inner.noise_floor
    }

    /// The floor `(position m, rotation rad)` under a measurement's standard errors.
    fn noise_floor_si(&self) -> (f64, f64) {
        let [p, a] = self.inner.noise_floor_si();
        (p, a)
    }

    fn __repr__(&self) -> String {
        format!("{:?}", self.inner)
    }
}

/// Eqs. 6 to 9: `E` (3 x 3), the Euler triplet of `E^T` (rad), `dc_O` (m).
#[pyclass(name = "PoseError", module = "cableref._core", frozen)]
pub struct PyPoseError {
    pub(crate) inner: PoseError,
}

#[pymethods]
impl PyPoseError {
    #[new]
    #[allow(non_snake_case)]
    #[pyo3(signature = (E, euler_et, dc_o))]
    fn new(
        E: PyArrayLike2<'_, f64, AllowTypeChange>,
        euler_et: PyArrayLike1<'_, f64, AllowTypeChange>,
        dc_o: PyArrayLike1<'_, f64, AllowTypeChange>,
    ) -> PyResult<PyPoseError> {
        let m = E.as_array();
        if m.shape() != [3, 3] {
            return Err(InputError::new_err(format!(
                "E: expected (3, 3), got {:?}",
                m.shape()
            )));
        }
        let e =
            rotation_from_matrix("E", &Matrix3::from_fn(|i, j| m[[i, j]]), 1e-6).map_err(to_py)?;
        let three = |name: &str, a: &PyArrayLike1<'_, f64, AllowTypeChange>| {
            let v = a.as_array();
            if v.len() != 3 {
                return Err(InputError::new_err(format!(
                    "{name}: expected 3 values, got {}",
                    v.len()
                )));
            }
            Ok([v[0], v[1], v[2]])
        };
        Ok(PyPoseError {
            inner: PoseError {
                e,
                euler_et: three("euler_et", &euler_et)?,
                dc_o: Vector3::from(three("dc_o", &dc_o)?),
            },
        })
    }

    #[getter(E)]
    fn e<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rot3(py, self.inner.e.matrix())
    }

    #[getter]
    fn euler_et<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.euler_et.to_vec().into_pyarray(py)
    }

    #[getter]
    fn dc_o<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.dc_o.as_slice().to_vec().into_pyarray(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "PoseError(euler_et={:?}, dc_o={:?})",
            self.inner.euler_et,
            self.inner.dc_o.as_slice()
        )
    }
}

/// The kind of a `Step`.
#[pyclass(
    name = "StepKind",
    module = "cableref._core",
    eq,
    eq_int,
    frozen,
    from_py_object
)]
#[derive(Clone, Copy, PartialEq)]
pub enum PyStepKind {
    Converged,
    Rotate,
    Translate,
    Twist,
}

impl From<PyStepKind> for StepKind {
    fn from(k: PyStepKind) -> StepKind {
        match k {
            PyStepKind::Converged => StepKind::Converged,
            PyStepKind::Rotate => StepKind::Rotate,
            PyStepKind::Translate => StepKind::Translate,
            PyStepKind::Twist => StepKind::Twist,
        }
    }
}

impl From<StepKind> for PyStepKind {
    fn from(k: StepKind) -> PyStepKind {
        match k {
            StepKind::Converged => PyStepKind::Converged,
            StepKind::Rotate => PyStepKind::Rotate,
            StepKind::Translate => PyStepKind::Translate,
            StepKind::Twist => PyStepKind::Twist,
        }
    }
}

#[pymethods]
impl PyStepKind {
    /// The name in logs and reports (`converged`, `rotate`, `translate`, `twist`).
    #[getter]
    fn label(&self) -> &'static str {
        StepKind::from(*self).name()
    }

    #[staticmethod]
    fn variants() -> Vec<PyStepKind> {
        StepKind::ALL.into_iter().map(PyStepKind::from).collect()
    }
}

/// One decision of a strategy (the core's `Step`); values a kind has no use for read as zero.
#[pyclass(name = "Step", module = "cableref._core", frozen, eq)]
#[derive(PartialEq)]
pub struct PyStep {
    inner: Step,
}

#[pymethods]
impl PyStep {
    #[new]
    #[pyo3(signature = (kind, axis=0, angle_rad=0.0, delta_m=[0.0, 0.0, 0.0], rotvec_rad=[0.0, 0.0, 0.0]))]
    fn new(
        kind: PyStepKind,
        axis: usize,
        angle_rad: f64,
        delta_m: [f64; 3],
        rotvec_rad: [f64; 3],
    ) -> PyStep {
        PyStep {
            inner: Step::from_parts(
                kind.into(),
                axis,
                angle_rad,
                Vector3::from(delta_m),
                Vector3::from(rotvec_rad),
            ),
        }
    }

    #[getter]
    fn kind(&self) -> PyStepKind {
        self.inner.kind().into()
    }
    #[getter]
    fn axis(&self) -> usize {
        self.inner.axis()
    }
    #[getter]
    fn angle_rad(&self) -> f64 {
        self.inner.angle()
    }
    #[getter]
    fn delta_m(&self) -> V3 {
        v3(self.inner.delta())
    }
    #[getter]
    fn rotvec_rad(&self) -> V3 {
        v3(self.inner.rotvec())
    }

    fn __repr__(&self) -> String {
        format!("{:?}", self.inner)
    }
}

fn step_out(s: Step) -> PyStep {
    PyStep { inner: s }
}

/// The paper's decision (eqs. 10 to 15).
#[pyfunction]
fn paper_step(
    err: PyRef<'_, PyPoseError>,
    params: PyRef<'_, PyCorrectionParams>,
) -> PyResult<PyStep> {
    core_step(&err.inner, &params.inner)
        .map(step_out)
        .map_err(to_py)
}

/// Strategy geodesic: the whole E^T in one rotation, then position.
#[pyfunction]
fn geodesic_step(
    err: PyRef<'_, PyPoseError>,
    params: PyRef<'_, PyCorrectionParams>,
) -> PyResult<PyStep> {
    core_geodesic(&err.inner, &params.inner)
        .map(step_out)
        .map_err(to_py)
}

/// The commanded pose after a step (eq. 12, eq. 14, or a twist).
#[pyfunction]
fn apply_step<'py>(
    py: Python<'py>,
    commanded: PyReadonlyArray1<'py, f64>,
    step: PyRef<'py, PyStep>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let c = pose_of("commanded", &commanded)?;
    Ok(core_apply(&c, &step.inner)
        .map_err(to_py)?
        .to_vec()
        .into_pyarray(py))
}

/// Weighted Kabsch fit: the rotation (det +1) minimising `sum w |R observed_i - commanded_i|^2`.
#[pyfunction]
#[pyo3(signature = (observed, commanded, weights=None))]
fn kabsch<'py>(
    py: Python<'py>,
    observed: PyReadonlyArray2<'py, f64>,
    commanded: PyReadonlyArray2<'py, f64>,
    weights: Option<PyReadonlyArray1<'py, f64>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let b: Vec<Vector3<f64>> = rows3("observed", &observed)?
        .into_iter()
        .map(Vector3::from)
        .collect();
    let a: Vec<Vector3<f64>> = rows3("commanded", &commanded)?
        .into_iter()
        .map(Vector3::from)
        .collect();
    let w = weights.as_ref().map(|w| w.as_slice()).transpose()?;
    let r = py.detach(|| core_kabsch(&b, &a, w)).map_err(to_py)?;
    Ok(rot3(py, r.matrix()))
}

/// Strategy jacobian: a Broyden-type sensitivity learned from each observed response.
#[pyclass(name = "Broyden", module = "cableref._core")]
pub struct PyBroyden {
    inner: Broyden,
}

#[pymethods]
impl PyBroyden {
    /// `params`: its `jacobian_scale` and `jacobian_radius` (the core's defaults when None).
    #[new]
    #[pyo3(signature = (lever, params=None))]
    fn new(lever: [f64; 3], params: Option<PyRef<'_, PyCorrectionParams>>) -> PyResult<PyBroyden> {
        let p = params.map_or_else(CorrectionParams::default, |p| p.inner);
        Broyden::new(Vector3::from(lever), &p)
            .map(|inner| PyBroyden { inner })
            .map_err(to_py)
    }

    /// Learn from the last move, then decide the next step; `noise` is the measurement's
    /// standard error `(position m, rotation rad)`.
    #[pyo3(signature = (err, params, noise=None))]
    fn step(
        &mut self,
        err: PyRef<'_, PyPoseError>,
        params: PyRef<'_, PyCorrectionParams>,
        noise: Option<[f64; 2]>,
    ) -> PyResult<PyStep> {
        self.inner
            .step(&err.inner, &params.inner, noise)
            .map(step_out)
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
        rot3(py, &self.inner.rog_error())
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

/// How a referencing run ended (the core's `RunStatus`; `label` as the log spells it).
#[pyclass(
    name = "RunStatus",
    module = "cableref._core",
    eq,
    eq_int,
    hash,
    frozen,
    from_py_object
)]
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub enum PyRunStatus {
    Converged,
    MaxIterations,
    Stalled,
    Diverged,
    Timeout,
    PatternLost,
    Limits,
    Envelope,
    LinkLost,
    Interrupted,
    Error,
    Halted,
    DryRun,
    Declined,
    NotStill,
}

impl From<RunStatus> for PyRunStatus {
    fn from(s: RunStatus) -> Self {
        match s {
            RunStatus::Converged => PyRunStatus::Converged,
            RunStatus::MaxIterations => PyRunStatus::MaxIterations,
            RunStatus::Stalled => PyRunStatus::Stalled,
            RunStatus::Diverged => PyRunStatus::Diverged,
            RunStatus::Timeout => PyRunStatus::Timeout,
            RunStatus::PatternLost => PyRunStatus::PatternLost,
            RunStatus::Limits => PyRunStatus::Limits,
            RunStatus::Envelope => PyRunStatus::Envelope,
            RunStatus::LinkLost => PyRunStatus::LinkLost,
            RunStatus::Interrupted => PyRunStatus::Interrupted,
            RunStatus::Error => PyRunStatus::Error,
            RunStatus::Halted => PyRunStatus::Halted,
            RunStatus::DryRun => PyRunStatus::DryRun,
            RunStatus::Declined => PyRunStatus::Declined,
            RunStatus::NotStill => PyRunStatus::NotStill,
        }
    }
}

impl From<PyRunStatus> for RunStatus {
    fn from(s: PyRunStatus) -> Self {
        match s {
            PyRunStatus::Converged => RunStatus::Converged,
            PyRunStatus::MaxIterations => RunStatus::MaxIterations,
            PyRunStatus::Stalled => RunStatus::Stalled,
            PyRunStatus::Diverged => RunStatus::Diverged,
            PyRunStatus::Timeout => RunStatus::Timeout,
            PyRunStatus::PatternLost => RunStatus::PatternLost,
            PyRunStatus::Limits => RunStatus::Limits,
            PyRunStatus::Envelope => RunStatus::Envelope,
            PyRunStatus::LinkLost => RunStatus::LinkLost,
            PyRunStatus::Interrupted => RunStatus::Interrupted,
            PyRunStatus::Error => RunStatus::Error,
            PyRunStatus::Halted => RunStatus::Halted,
            PyRunStatus::DryRun => RunStatus::DryRun,
            PyRunStatus::Declined => RunStatus::Declined,
            PyRunStatus::NotStill => RunStatus::NotStill,
        }
    }
}

#[pymethods]
impl PyRunStatus {
    /// The status as the log, the JSON and the reports spell it.
    #[getter]
    fn label(&self) -> &'static str {
        RunStatus::from(*self).label()
    }

    /// Whether the run converged.
    #[getter]
    fn converged(&self) -> bool {
        *self == PyRunStatus::Converged
    }

    /// Every status, in the core's order.
    #[staticmethod]
    fn all() -> Vec<PyRunStatus> {
        RunStatus::ALL.into_iter().map(PyRunStatus::from).collect()
    }

    /// The status of a label (as read back from a log); an InputError naming the known ones.
    #[staticmethod]
    fn from_label(label: &str) -> PyResult<PyRunStatus> {
        RunStatus::from_label(label)
            .map(PyRunStatus::from)
            .ok_or_else(|| {
                let known: Vec<_> = RunStatus::ALL.iter().map(|s| s.label()).collect();
                InputError::new_err(format!(
                    "unknown run status {label:?} (known: {})",
                    known.join(", ")
                ))
            })
    }

    fn __str__(&self) -> &'static str {
        self.label()
    }
}

/// What the orchestration reports to the supervisor (the core's `Incident`).
#[pyclass(
    name = "Incident",
    module = "cableref._core",
    eq,
    eq_int,
    frozen,
    from_py_object
)]
#[derive(Clone, Copy, PartialEq)]
pub enum PyIncident {
    StopRequested,
    PatternLost,
    NotStill,
    PlanRefused,
    DryRunPlanned,
    Declined,
    LinkLost,
    Interrupted,
    Error,
}

impl From<PyIncident> for Incident {
    fn from(i: PyIncident) -> Self {
        match i {
            PyIncident::StopRequested => Incident::StopRequested,
            PyIncident::PatternLost => Incident::PatternLost,
            PyIncident::NotStill => Incident::NotStill,
            PyIncident::PlanRefused => Incident::PlanRefused,
            PyIncident::DryRunPlanned => Incident::DryRunPlanned,
            PyIncident::Declined => Incident::Declined,
            PyIncident::LinkLost => Incident::LinkLost,
            PyIncident::Interrupted => Incident::Interrupted,
            PyIncident::Error => Incident::Error,
        }
    }
}

#[pymethods]
impl PyIncident {
    /// The status this incident ends a run with (the same as `Supervisor.on_incident`).
    #[getter]
    fn status(&self) -> PyRunStatus {
        Incident::from(*self).status().into()
    }
}

/// A correction past the envelope: `quantity` ("position" or "orientation"), the distance from
/// the start pose and the bound, in m or rad.
#[pyclass(name = "EnvelopeBreach", module = "cableref._core", frozen)]
pub struct PyEnvelopeBreach {
    inner: EnvelopeBreach,
}

#[pymethods]
impl PyEnvelopeBreach {
    #[getter]
    fn quantity(&self) -> &'static str {
        match self.inner {
            EnvelopeBreach::Position { .. } => "position",
            EnvelopeBreach::Orientation { .. } => "orientation",
        }
    }

    /// How far the pose is from the start pose (m for position, rad for orientation).
    #[getter]
    fn distance(&self) -> f64 {
        match self.inner {
            EnvelopeBreach::Position { distance_m, .. } => distance_m,
            EnvelopeBreach::Orientation { angle_rad, .. } => angle_rad,
        }
    }

    /// The bound it is past (same unit).
    #[getter]
    fn limit(&self) -> f64 {
        match self.inner {
            EnvelopeBreach::Position { limit_m, .. } => limit_m,
            EnvelopeBreach::Orientation { limit_rad, .. } => limit_rad,
        }
    }

    fn __repr__(&self) -> String {
        format!("{:?}", self.inner)
    }
}

/// One decision of the `Supervisor`: the outcome, and for `Stalled` the best errors
/// (orientation, position; thresholds), for `Diverged` the growths in a row.
#[pyclass(name = "Verdict", module = "cableref._core", frozen)]
pub struct PyVerdict {
    inner: Verdict,
}

#[pymethods]
impl PyVerdict {
    /// The status the run ends with; None: make the move.
    #[getter]
    fn status(&self) -> Option<PyRunStatus> {
        self.inner.status().map(PyRunStatus::from)
    }

    #[getter]
    fn best(&self) -> Option<(f64, f64)> {
        match self.inner {
            Verdict::Stalled {
                best_orientation,
                best_position,
            } => Some((best_orientation, best_position)),
            _ => None,
        }
    }

    #[getter]
    fn growing(&self) -> Option<usize> {
        match self.inner {
            Verdict::Diverged { growing } => Some(growing),
            _ => None,
        }
    }

    fn __repr__(&self) -> String {
        format!("{:?}", self.inner)
    }
}

/// The stop/go decision of the loop (the core's `Supervisor`).
#[pyclass(name = "Supervisor", module = "cableref._core")]
pub struct PySupervisor {
    inner: Supervisor,
}

#[pymethods]
impl PySupervisor {
    /// The budgets, and the bounds in the cell's units: `timeout_s`, `max_total_correction_mm`
    /// and `_deg` (unbounded when not given).
    #[new]
    #[pyo3(signature = (
        *,
        max_iterations,
        divergence_iterations,
        stall_iterations,
        timeout_s = f64::INFINITY,
        max_total_correction_mm = f64::INFINITY,
        max_total_correction_deg = f64::INFINITY
    ))]
    fn new(
        max_iterations: usize,
        divergence_iterations: usize,
        stall_iterations: usize,
        timeout_s: f64,
        max_total_correction_mm: f64,
        max_total_correction_deg: f64,
    ) -> Self {
        PySupervisor {
            inner: Supervisor::new(StopRules {
                max_iterations,
                divergence_iterations,
                stall_iterations,
                timeout_s,
                max_total_correction_m: max_total_correction_mm / 1000.0,
                max_total_correction_rad: max_total_correction_deg.to_radians(),
            }),
        }
    }

    /// Whether `elapsed_s` since the run started is past its timeout.
    fn timed_out(&self, elapsed_s: f64) -> bool {
        self.inner.timed_out(elapsed_s)
    }

    /// The status that `incident` ends the run with.
    fn on_incident(&self, incident: PyIncident) -> PyRunStatus {
        self.inner.on_incident(incident.into()).into()
    }

    /// None when the commanded `pose` is within the envelope around `start`; else the breach
    /// (the run's status is then `Envelope`).
    fn check_envelope(
        &self,
        start: PyReadonlyArray1<'_, f64>,
        pose: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Option<PyEnvelopeBreach>> {
        let s = pose_of("start", &start)?;
        let p = pose_of("pose", &pose)?;
        Ok(self
            .inner
            .check_envelope(&s, &p)
            .map(|inner| PyEnvelopeBreach { inner }))
    }

    /// Errors below this many thresholds never count as growing.
    #[classattr]
    const DIVERGENCE_FLOOR: f64 = DIVERGENCE_FLOOR;

    /// Decide on iteration `iteration` with the strategy's `step` and the largest orientation
    /// and position errors in units of their thresholds.
    fn decide(
        &mut self,
        iteration: usize,
        step: PyRef<'_, PyStep>,
        orientation: f64,
        position: f64,
    ) -> PyVerdict {
        PyVerdict {
            inner: self
                .inner
                .decide(iteration, &step.inner, orientation, position),
        }
    }

    /// Growths in a row of the watched error, as of the last decision.
    #[getter]
    fn growing(&self) -> usize {
        self.inner.growing()
    }

    /// The best (orientation, position) errors seen, in thresholds.
    #[getter]
    fn best(&self) -> (f64, f64) {
        self.inner.best()
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyStrategy>()?;
    m.add_class::<PyCorrectionParams>()?;
    m.add_class::<PyPoseError>()?;
    m.add_class::<PyStepKind>()?;
    m.add_class::<PyStep>()?;
    m.add_class::<PyBroyden>()?;
    m.add_class::<PyRunStatus>()?;
    m.add_class::<PyIncident>()?;
    m.add_class::<PyEnvelopeBreach>()?;
    m.add_class::<PyVerdict>()?;
    m.add_class::<PySupervisor>()?;
    m.add_function(wrap_pyfunction!(paper_step, m)?)?;
    m.add_function(wrap_pyfunction!(geodesic_step, m)?)?;
    m.add_function(wrap_pyfunction!(apply_step, m)?)?;
    m.add_function(wrap_pyfunction!(kabsch, m)?)?;
    Ok(())
}
