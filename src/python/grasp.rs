//! Grasp detection and trials behind `fistd.grasp`.
use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};
use numpy::{PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;

use super::detached;
use pyo3::types::{PyDict, PyTuple};

use super::arrays::{points_from, rows_f64, vectors_from};
use super::mesh::PyMesh;
use crate::error::Result;
use crate::geometry::pose::{from_array, to_array};
use crate::geometry::sampling::sample_surface;
use crate::grasp::{detect, DetectParams, Grasp, GraspCloud, MIN_POINTS};
use crate::invalid_arg;
use crate::pipeline::{detect_above_table, TABLE_DEPTHS};
use crate::rng::Rng;
use crate::sim::gripper::GripperParams;
use crate::sim::table::{lowest_point, SettleParams, Table, TableScene};
use crate::sim::table_trial::{
    approach_collision, closing_below_table, gripper_below_table, run_table_trial, TableTrialFailure,
    TableTrialParams, TableTrialResult, MAX_APPROACH_STEP,
};
use crate::sim::trial::{convex_decomposition, gripper_collides, run_trial, TrialParams, TrialResult};

/// A grasp of the Taurus gripper: the grasp frame's world pose and the search parameters.
#[pyclass(name = "Grasp", module = "fistd._core", frozen)]
#[derive(Clone)]
pub struct PyGrasp {
    pub(crate) inner: Grasp,
}

#[pymethods]
impl PyGrasp {
    /// A grasp given by hand: `pose` (x, y, z, qx, qy, qz, qw) of the grasp frame and `opening`.
    #[new]
    #[pyo3(signature = (pose, opening, depth = 0.0, roll = 0.0))]
    fn new(pose: Vec<f64>, opening: f64, depth: f64, roll: f64) -> PyResult<Self> {
        let pose = from_array(&pose)?;
        let nan = Point3::new(f64::NAN, f64::NAN, f64::NAN);
        let inner = Grasp {
            pose,
            opening,
            depth,
            roll,
            offset: 0.0,
            score: f64::NAN,
            alpha: f64::NAN,
            beta: f64::NAN,
            contacts: [nan; 2],
            contact_normals: [nan.coords; 2],
            interest_point: usize::MAX,
        };
        Ok(Self { inner })
    }

    /// Grasp frame to world: (x, y, z, qx, qy, qz, qw).
    #[getter]
    fn pose(&self) -> Vec<f64> {
        to_array(&self.inner.pose).to_vec()
    }
    /// Opening λ (rad).
    #[getter]
    fn opening(&self) -> f64 {
        self.inner.opening
    }
    /// Depth d (m).
    #[getter]
    fn depth(&self) -> f64 {
        self.inner.depth
    }
    /// Roll ψ (rad).
    #[getter]
    fn roll(&self) -> f64 {
        self.inner.roll
    }
    /// Shift (m) of the grasp centre along the closing axis by GraspRefine's centring.
    #[getter]
    fn offset(&self) -> f64 {
        self.inner.offset
    }
    /// Antipodal score cos α · cos β (Eq. 7); NaN for a hand-made grasp.
    #[getter]
    fn score(&self) -> f64 {
        self.inner.score
    }
    /// α (rad).
    #[getter]
    fn alpha(&self) -> f64 {
        self.inner.alpha
    }
    /// β (rad).
    #[getter]
    fn beta(&self) -> f64 {
        self.inner.beta
    }
    /// `(2, 3)` contact points E1 (+y finger), E2 (-y finger), world.
    #[getter]
    fn contacts<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows_f64(py, self.inner.contacts.iter().map(|p| [p.x, p.y, p.z]))
    }
    /// `(2, 3)` unit outward normals at the contacts, world.
    #[getter]
    fn contact_normals<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows_f64(py, self.inner.contact_normals.iter().map(|n| [n.x, n.y, n.z]))
    }
    /// Index of the interest point in the input cloud (-1 for a hand-made grasp).
    #[getter]
    fn interest_point(&self) -> i64 {
        if self.inner.interest_point == usize::MAX {
            -1
        } else {
            self.inner.interest_point as i64
        }
    }

    /// Pickles every field, so a copy in another process is the same grasp bit for bit.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let g = &self.inner;
        let mut state = to_array(&g.pose).to_vec();
        state.extend([g.opening, g.depth, g.roll, g.offset, g.score, g.alpha, g.beta]);
        state.extend(g.contacts.iter().flat_map(|p| [p.x, p.y, p.z]));
        state.extend(g.contact_normals.iter().flat_map(|n| [n.x, n.y, n.z]));
        let restore = py.import("fistd._core")?.getattr("_grasp_from_state")?;
        Ok((restore, (state, self.interest_point()).into_pyobject(py)?))
    }

    fn __repr__(&self) -> String {
        let t = self.inner.pose.translation.vector;
        format!(
            "Grasp(score={:.3}, opening={:.3}, depth={:.3}, roll={:.3}, centre=({:.4}, {:.4}, {:.4}))",
            self.inner.score, self.inner.opening, self.inner.depth, self.inner.roll, t.x, t.y, t.z
        )
    }
}

/// The outcome of a grasp trial.
#[pyclass(name = "TrialResult", module = "fistd._core", frozen)]
pub struct PyTrialResult {
    pub(crate) inner: TrialResult,
}

#[pymethods]
impl PyTrialResult {
    /// Whether the object was still held after the gravity phase.
    #[getter]
    fn success(&self) -> bool {
        self.inner.success
    }
    /// Displacement (m) of the object's centre of mass during the gravity phase.
    #[getter]
    fn displacement(&self) -> f64 {
        self.inner.displacement
    }
    /// Displacement (m) of the centre of mass over the whole trial.
    #[getter]
    fn total_displacement(&self) -> f64 {
        self.inner.total_displacement
    }
    /// Rotation (rad) of the object over the whole trial.
    #[getter]
    fn rotation(&self) -> f64 {
        self.inner.rotation
    }
    /// Where each finger (+y, -y) touched the object at the end (world), or None.
    #[getter]
    fn contacts(&self) -> Vec<Option<(f64, f64, f64)>> {
        finger_contacts(&self.inner.contacts)
    }
    /// Each finger's angle (rad) when closing ended.
    #[getter]
    fn closed_angles(&self) -> (f64, f64) {
        (self.inner.closed_angles[0], self.inner.closed_angles[1])
    }
    /// The object's final pose (x, y, z, qx, qy, qz, qw).
    #[getter]
    fn final_pose(&self) -> Vec<f64> {
        to_array(&self.inner.final_pose).to_vec()
    }
    /// `(T, 7)` object poses every 0.02 s of simulated time through the trial (its replay).
    #[getter]
    fn trajectory<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        pose_rows(py, &self.inner.trajectory)
    }

    /// Pickles every field.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let r = &self.inner;
        let mut state =
            vec![r.displacement, r.total_displacement, r.rotation, r.closed_angles[0], r.closed_angles[1]];
        state.extend(to_array(&r.final_pose));
        state.extend(contacts_state(&r.contacts));
        state.extend(r.trajectory.iter().flat_map(to_array));
        let touched = r.contacts.map(|c| c.is_some());
        let restore = py.import("fistd._core")?.getattr("_trial_result_from_state")?;
        Ok((restore, (r.success, state, touched).into_pyobject(py)?))
    }

    fn __repr__(&self) -> String {
        format!(
            "TrialResult(success={}, displacement={:.4} m, contacts={})",
            if self.inner.success { "True" } else { "False" },
            self.inner.displacement,
            self.inner.contacts.iter().filter(|c| c.is_some()).count()
        )
    }
}

/// Both trials' finger contacts as Python sees them: a point or None per finger.
fn finger_contacts(contacts: &[Option<Point3<f64>>; 2]) -> Vec<Option<(f64, f64, f64)>> {
    contacts.iter().map(|c| c.map(|p| (p.x, p.y, p.z))).collect()
}

/// Finger contacts flattened for pickling (NaN for a finger that touched nothing).
fn contacts_state(contacts: &[Option<Point3<f64>>; 2]) -> impl Iterator<Item = f64> + '_ {
    contacts.iter().flat_map(|c| c.map_or([f64::NAN; 3], |p| [p.x, p.y, p.z]))
}

/// Poses as a `(T, 7)` array of (x, y, z, qx, qy, qz, qw) rows.
fn pose_rows<'py>(py: Python<'py>, poses: &[crate::geometry::Pose]) -> Bound<'py, PyArray2<f64>> {
    let rows: Vec<Vec<f64>> = poses.iter().map(|p| to_array(p).to_vec()).collect();
    PyArray2::from_vec2(py, &rows).expect("rows of 7")
}

/// The outcome of a table trial (settle, approach, close, lift, hold).
#[pyclass(name = "TableTrialResult", module = "fistd._core", frozen)]
pub struct PyTableTrialResult {
    pub(crate) inner: TableTrialResult,
}

#[pymethods]
impl PyTableTrialResult {
    /// Whether the object rose with the gripper and stayed there for the hold.
    #[getter]
    fn success(&self) -> bool {
        self.inner.success
    }
    /// Why the trial failed ("approach collides with the table", ...), or None.
    #[getter]
    fn failure(&self) -> Option<&'static str> {
        self.inner.failure.map(TableTrialFailure::reason)
    }
    /// Displacement (m) of the object's centre relative to the palm during the hold.
    #[getter]
    fn displacement(&self) -> f64 {
        self.inner.displacement
    }
    /// How far (m) the object's centre rose from its rest (0 if the approach failed).
    #[getter]
    fn rise(&self) -> f64 {
        self.inner.rise
    }
    /// The object's pose once settled on the table (x, y, z, qx, qy, qz, qw).
    #[getter]
    fn rest_pose(&self) -> Vec<f64> {
        to_array(&self.inner.rest_pose).to_vec()
    }
    /// The grasp pose carried along with the object's settling (x, y, z, qx, qy, qz, qw).
    #[getter]
    fn grasp_pose(&self) -> Vec<f64> {
        to_array(&self.inner.grasp_pose).to_vec()
    }
    /// Where each finger (+y, -y) touched the object at the end (world), or None.
    #[getter]
    fn contacts(&self) -> Vec<Option<(f64, f64, f64)>> {
        finger_contacts(&self.inner.contacts)
    }
    /// Each finger's angle (rad) when closing ended (the opening if the approach failed).
    #[getter]
    fn closed_angles(&self) -> (f64, f64) {
        (self.inner.closed_angles[0], self.inner.closed_angles[1])
    }
    /// The object's final pose (x, y, z, qx, qy, qz, qw).
    #[getter]
    fn final_pose(&self) -> Vec<f64> {
        to_array(&self.inner.final_pose).to_vec()
    }
    /// `(T, 7)` object poses every 0.02 s from its rest through closing, lifting and holding (one
    /// row, the rest pose, if the approach failed).
    #[getter]
    fn trajectory<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        pose_rows(py, &self.inner.trajectory)
    }

    /// Pickles every field.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let r = &self.inner;
        let mut state = vec![r.displacement, r.rise, r.closed_angles[0], r.closed_angles[1]];
        for pose in [&r.rest_pose, &r.grasp_pose, &r.final_pose] {
            state.extend(to_array(pose));
        }
        state.extend(contacts_state(&r.contacts));
        state.extend(r.trajectory.iter().flat_map(to_array));
        let touched = r.contacts.map(|c| c.is_some());
        let failure = r.failure.and_then(|f| TableTrialFailure::ALL.iter().position(|g| *g == f));
        let restore = py.import("fistd._core")?.getattr("_table_trial_result_from_state")?;
        Ok((restore, (failure, state, touched).into_pyobject(py)?))
    }

    fn __repr__(&self) -> String {
        let r = &self.inner;
        match r.failure {
            None => format!(
                "TableTrialResult(success=True, rise={:.4} m, displacement={:.4} m)",
                r.rise, r.displacement
            ),
            Some(f) => {
                format!("TableTrialResult(success=False, failure={:?}, rise={:.4} m)", f.reason(), r.rise)
            }
        }
    }
}

const GRIPPER_KEYS: [&str; 6] = [
    "palm_half",
    "finger_length",
    "finger_thickness",
    "finger_width",
    "pivot_half_separation",
    "max_opening",
];
const DETECT_KEYS: [&str; 16] = [
    "n_interest",
    "rolls",
    "openings",
    "depths",
    "min_score",
    "max_angle",
    "collision_margin",
    "contact_patch",
    "voxel",
    "frame_radius",
    "min_normal_agreement",
    "centring_tolerance",
    "soft_contact_distance",
    "soft_contact_angle",
    "max_volume_ratio",
    "gravity",
];
const TRIAL_KEYS: [&str; 12] = [
    "dt",
    "close_time",
    "hold_time",
    "gravity",
    "close_speed",
    "max_torque",
    "finger_mass",
    "friction",
    "max_displacement",
    "fix_while_closing",
    "hold_stiffness",
    "hold_max_torque",
];

/// The table trial's own keys (beside [`TRIAL_KEYS`] without `fix_while_closing`).
const TABLE_KEYS: [&str; 7] = [
    "settle_time",
    "approach_distance",
    "approach_step",
    "lift_height",
    "lift_speed",
    "lift_acceleration",
    "table_friction",
];

fn vec3(v: &Bound<'_, PyAny>, key: &str) -> PyResult<Vector3<f64>> {
    let a: Vec<f64> = v.extract()?;
    if a.len() != 3 {
        return Err(invalid_arg!("{key} must have 3 numbers, got {}", a.len()).into());
    }
    Ok(Vector3::new(a[0], a[1], a[2]))
}

/// Applies a gripper key; false if `key` is not one.
fn gripper_key(g: &mut GripperParams, key: &str, v: &Bound<'_, PyAny>) -> PyResult<bool> {
    match key {
        "palm_half" => g.palm_half = vec3(v, key)?,
        "finger_length" => g.finger_length = v.extract()?,
        "finger_thickness" => g.finger_thickness = v.extract()?,
        "finger_width" => g.finger_width = v.extract()?,
        "pivot_half_separation" => g.pivot_half_separation = v.extract()?,
        "max_opening" => g.max_opening = v.extract()?,
        _ => return Ok(false),
    }
    Ok(true)
}

fn unknown(key: &str, valid: &[&str]) -> PyErr {
    invalid_arg!("unknown parameter {key:?}; valid: {}", valid.join(", ")).into()
}

fn detect_params(kw: Option<&Bound<'_, PyDict>>) -> PyResult<DetectParams> {
    let mut p = DetectParams::default();
    for (k, v) in kw.into_iter().flat_map(|d| d.iter()) {
        let key: String = k.extract()?;
        if gripper_key(&mut p.gripper, &key, &v)? {
            continue;
        }
        match key.as_str() {
            "n_interest" => p.n_interest = v.extract()?,
            "rolls" => p.rolls = v.extract()?,
            "openings" => p.openings = v.extract()?,
            "depths" => p.depths = v.extract()?,
            "min_score" => p.min_score = v.extract()?,
            "max_angle" => p.max_angle = v.extract()?,
            "collision_margin" => p.collision_margin = v.extract()?,
            "contact_patch" => p.contact_patch = v.extract()?,
            "voxel" => p.voxel = v.extract()?,
            "frame_radius" => p.frame_radius = v.extract()?,
            "min_normal_agreement" => p.min_normal_agreement = v.extract()?,
            "centring_tolerance" => p.centring_tolerance = v.extract()?,
            "soft_contact_distance" => p.soft_contact_distance = v.extract()?,
            "soft_contact_angle" => p.soft_contact_angle = v.extract()?,
            "max_volume_ratio" => p.max_volume_ratio = v.extract()?,
            "gravity" => p.gravity = vec3(&v, &key)?,
            _ => return Err(unknown(&key, &[&DETECT_KEYS[..], &GRIPPER_KEYS[..]].concat())),
        }
    }
    p.validate()?;
    Ok(p)
}

fn trial_params(kw: Option<&Bound<'_, PyDict>>) -> PyResult<TrialParams> {
    let mut p = TrialParams::default();
    for (k, v) in kw.into_iter().flat_map(|d| d.iter()) {
        let key: String = k.extract()?;
        if gripper_key(&mut p.gripper, &key, &v)? {
            continue;
        }
        match key.as_str() {
            "dt" => p.dt = v.extract()?,
            "close_time" => p.close_time = v.extract()?,
            "hold_time" => p.hold_time = v.extract()?,
            "gravity" => p.gravity = vec3(&v, &key)?,
            "close_speed" => p.close_speed = v.extract()?,
            "max_torque" => p.max_torque = v.extract()?,
            "finger_mass" => p.finger_mass = v.extract()?,
            "friction" => p.friction = v.extract()?,
            "max_displacement" => p.max_displacement = v.extract()?,
            "fix_while_closing" => p.fix_while_closing = v.extract()?,
            "hold_stiffness" => p.hold_stiffness = v.extract()?,
            "hold_max_torque" => p.hold_max_torque = v.extract()?,
            _ => return Err(unknown(&key, &[&TRIAL_KEYS[..], &GRIPPER_KEYS[..]].concat())),
        }
    }
    p.validate()?;
    Ok(p)
}

/// Table trial parameters and the table's friction (0.5 unless `table_friction` is given).
fn table_trial_params(py: Python<'_>, kw: Option<&Bound<'_, PyDict>>) -> PyResult<(TableTrialParams, f64)> {
    let mut p = TableTrialParams::default();
    let mut friction = 0.5;
    let valid = || {
        let trial = TRIAL_KEYS.iter().filter(|k| **k != "fix_while_closing");
        trial.chain(&TABLE_KEYS).chain(&GRIPPER_KEYS).copied().collect::<Vec<_>>()
    };
    let mut rest = Vec::new();
    for (k, v) in kw.into_iter().flat_map(|d| d.iter()) {
        let key: String = k.extract()?;
        match key.as_str() {
            "settle_time" => p.settle_time = v.extract()?,
            "approach_distance" => p.approach_distance = v.extract()?,
            "approach_step" => p.approach_step = v.extract()?,
            "lift_height" => p.lift_height = v.extract()?,
            "lift_speed" => p.lift_speed = v.extract()?,
            "lift_acceleration" => p.lift_acceleration = v.extract()?,
            "table_friction" => friction = v.extract()?,
            "fix_while_closing" => {
                return Err(invalid_arg!(
                    "fix_while_closing does not apply with a table: the object rests free on it; valid: {}",
                    valid().join(", ")
                )
                .into())
            }
            _ if TRIAL_KEYS.contains(&key.as_str()) || GRIPPER_KEYS.contains(&key.as_str()) => {
                rest.push((k, v))
            }
            _ => return Err(unknown(&key, &valid())),
        }
    }
    // the shared keys go through the plain trial's parser, so both check them alike
    let trial_kw = PyDict::new(py);
    for (k, v) in rest {
        trial_kw.set_item(k, v)?;
    }
    trial_kw.set_item("fix_while_closing", false)?;
    p.trial = trial_params(Some(&trial_kw))?;
    p.validate()?;
    Ok((p, friction))
}

fn gripper_params(kw: Option<&Bound<'_, PyDict>>) -> PyResult<GripperParams> {
    let mut g = GripperParams::default();
    for (k, v) in kw.into_iter().flat_map(|d| d.iter()) {
        let key: String = k.extract()?;
        if !gripper_key(&mut g, &key, &v)? {
            return Err(unknown(&key, &GRIPPER_KEYS));
        }
    }
    g.validate()?;
    Ok(g)
}

/// The points, normals and optional centre of mass of a detection call, checked.
type DetectionInput = (Vec<Point3<f64>>, Vec<Vector3<f64>>, Option<Point3<f64>>);

fn detection_input(
    points: &PyReadonlyArray2<'_, f64>,
    normals: &PyReadonlyArray2<'_, f64>,
    com: Option<Vec<f64>>,
) -> PyResult<DetectionInput> {
    let pts = points_from("points", points)?;
    let nrm = vectors_from("normals", normals)?;
    let com = match com {
        None => None,
        Some(c) if c.len() == 3 => Some(Point3::new(c[0], c[1], c[2])),
        Some(c) => return Err(invalid_arg!("com must have 3 numbers (x, y, z), got {}", c.len()).into()),
    };
    Ok((pts, nrm, com))
}

/// Grasp detection (Alg. 2) on `(N, 3)` points and outward normals, best first.
#[pyfunction]
#[pyo3(signature = (points, normals, com = None, **params))]
fn grasp_detect(
    py: Python<'_>,
    points: PyReadonlyArray2<'_, f64>,
    normals: PyReadonlyArray2<'_, f64>,
    com: Option<Vec<f64>>,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<PyGrasp>> {
    let params = detect_params(params)?;
    let (pts, nrm, com) = detection_input(&points, &normals, com)?;
    let grasps = detached(py, || -> Result<Vec<Grasp>> {
        let cloud = GraspCloud::new(pts, nrm)?;
        detect(&cloud, com.as_ref(), &params)
    })?;
    Ok(grasps.into_iter().map(|inner| PyGrasp { inner }).collect())
}

/// Grasp detection for a pick from a table at `table_height`: Alg. 2's grasps (best first) whose
/// open gripper stays above the table on the way in and whose fingers stay above it while closing;
/// if none does at the detection's depths, a second pass at `fallback_depths` (None: the shallow
/// `TABLE_DEPTHS`, 5 and 10 mm; empty: no second pass).
#[pyfunction]
#[pyo3(signature = (points, normals, table_height, com = None, fallback_depths = None, **params))]
#[allow(clippy::too_many_arguments)]
fn grasp_detect_above_table(
    py: Python<'_>,
    points: PyReadonlyArray2<'_, f64>,
    normals: PyReadonlyArray2<'_, f64>,
    table_height: f64,
    com: Option<Vec<f64>>,
    fallback_depths: Option<Vec<f64>>,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<PyGrasp>> {
    let params = detect_params(params)?;
    let fallback = fallback_depths.unwrap_or_else(|| TABLE_DEPTHS.to_vec());
    let f = params.gripper.finger_length;
    crate::ensure_arg!(
        fallback.iter().all(|d| d.is_finite() && *d >= 0.0 && *d < f),
        "fallback_depths must lie in [0, finger_length = {f}) m, got {fallback:?}"
    );
    let table = Table { height: table_height, friction: 0.5 };
    table.validate()?;
    let (pts, nrm, com) = detection_input(&points, &normals, com)?;
    let check = TableTrialParams {
        trial: TrialParams {
            gripper: params.gripper.clone(),
            fix_while_closing: false,
            ..Default::default()
        },
        ..Default::default()
    };
    let grasps = detached(py, || -> Result<Vec<Grasp>> {
        let cloud = GraspCloud::new(pts, nrm)?;
        detect_above_table(&cloud, com.as_ref(), &params, &fallback, &table, &check)
    })?;
    Ok(grasps.into_iter().map(|inner| PyGrasp { inner }).collect())
}

/// One grasp trial of `mesh` at `object_pose` with `grasp` (pose and opening).
#[pyfunction]
#[pyo3(signature = (mesh, object_pose, grasp, **params))]
fn grasp_trial(
    py: Python<'_>,
    mesh: &PyMesh,
    object_pose: Vec<f64>,
    grasp: &PyGrasp,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyTrialResult> {
    let params = trial_params(params)?;
    let object_pose = from_array(&object_pose)?;
    let model = mesh.model.clone();
    let g = grasp.inner.clone();
    let inner = detached(py, || run_trial(&model, &object_pose, &g.pose, g.opening, &params))?;
    Ok(PyTrialResult { inner })
}

/// Checks trial parameters as [`grasp_trial`] (`table=False`) or [`grasp_table_trial`] would read
/// them, without running a trial: a `ValueError` names what is valid.
#[pyfunction]
#[pyo3(signature = (table = false, **params))]
fn check_trial_params(py: Python<'_>, table: bool, params: Option<&Bound<'_, PyDict>>) -> PyResult<()> {
    if table {
        table_trial_params(py, params)?;
    } else {
        trial_params(params)?;
    }
    Ok(())
}

/// The table plane at `height`, or at the lowest point of `mesh` at `pose` when None.
fn table_at(
    mesh: &PyMesh,
    pose: &crate::geometry::Pose,
    height: Option<f64>,
    friction: f64,
) -> Result<Table> {
    let table = Table { height: height.unwrap_or_else(|| lowest_point(&mesh.model.mesh, pose)), friction };
    table.validate()?;
    Ok(table)
}

/// A table trial (Section IV-D's test as a pick) of `mesh` resting at `object_pose` on a table at
/// `table_height` (None: at the object's lowest point there) with `grasp`.
#[pyfunction]
#[pyo3(signature = (mesh, object_pose, grasp, table_height = None, **params))]
fn grasp_table_trial(
    py: Python<'_>,
    mesh: &PyMesh,
    object_pose: Vec<f64>,
    grasp: &PyGrasp,
    table_height: Option<f64>,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyTableTrialResult> {
    let (params, friction) = table_trial_params(py, params)?;
    let object_pose = from_array(&object_pose)?;
    let table = table_at(mesh, &object_pose, table_height, friction)?;
    let model = mesh.model.clone();
    let g = grasp.inner.clone();
    let inner = detached(py, || run_table_trial(&model, &object_pose, &table, &g.pose, g.opening, &params))?;
    Ok(PyTableTrialResult { inner })
}

/// Why the open gripper of `grasp` could not come in along its approach axis from `approach_distance`
/// back (swept in `approach_step` steps, the grasp pose included) to `mesh` at `object_pose` on a
/// table at `table_height` (None: at its lowest point there): the table, the object (only if
/// `with_object`), or None when the way is clear.
#[pyfunction]
#[pyo3(signature = (mesh, object_pose, grasp, table_height = None, with_object = true, approach_distance = 0.1, approach_step = MAX_APPROACH_STEP, **params))]
#[allow(clippy::too_many_arguments)]
fn grasp_approach_collision(
    py: Python<'_>,
    mesh: &PyMesh,
    object_pose: Vec<f64>,
    grasp: &PyGrasp,
    table_height: Option<f64>,
    with_object: bool,
    approach_distance: f64,
    approach_step: f64,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<Option<&'static str>> {
    let g = gripper_params(params)?;
    // the trial's own checks of the two approach settings
    let check = TableTrialParams { approach_distance, approach_step, ..Default::default() };
    check.validate()?;
    let object_pose = from_array(&object_pose)?;
    let table = table_at(mesh, &object_pose, table_height, 0.5)?;
    let model = mesh.model.clone();
    let gr = grasp.inner.clone();
    Ok(detached(py, || {
        let shape = with_object.then(|| convex_decomposition(&model.mesh));
        let object = shape.as_ref().map(|s| (s, &object_pose));
        approach_collision(&g, &gr.pose, gr.opening, object, &table, approach_distance, approach_step)
            .map(TableTrialFailure::reason)
    }))
}

/// Whether a finger of `grasp`, closing from its opening towards its contact (all the way to closed
/// for a hand-made grasp), dips below a table at `table_height`.
#[pyfunction]
#[pyo3(signature = (grasp, table_height, **params))]
fn grasp_closing_below_table(
    grasp: &PyGrasp,
    table_height: f64,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<bool> {
    let g = gripper_params(params)?;
    let table = Table { height: table_height, friction: 0.5 };
    table.validate()?;
    let gr = &grasp.inner;
    crate::ensure_arg!(
        gr.opening.is_finite() && gr.opening > g.closed_angle() && gr.opening <= g.max_opening,
        "the grasp's opening must lie in ({:.3}, {:.3}] rad, got {}",
        g.closed_angle(),
        g.max_opening,
        gr.opening
    );
    Ok(closing_below_table(&g, &gr.pose, gr.opening, &gr.contacts, &table))
}

/// `mesh` dropped at `object_pose` onto a table at `table_height` (None: at its lowest point there)
/// and settled: its resting pose (x, y, z, qx, qy, qz, qw).
#[pyfunction]
#[pyo3(signature = (mesh, object_pose, table_height = None, friction = 0.5, max_time = 5.0, rest_time = 0.5))]
#[allow(clippy::too_many_arguments)]
fn grasp_rest_on_table(
    py: Python<'_>,
    mesh: &PyMesh,
    object_pose: Vec<f64>,
    table_height: Option<f64>,
    friction: f64,
    max_time: f64,
    rest_time: f64,
) -> PyResult<Vec<f64>> {
    let pose = from_array(&object_pose)?;
    let table = table_at(mesh, &pose, table_height, friction)?;
    let model = mesh.model.clone();
    // a rocking object is still for a moment at each turn: ask for half a second of stillness
    let settle = SettleParams { max_time, rest_time, ..Default::default() };
    let rest = detached(py, || -> Result<_> {
        let mut scene = TableScene::drop(&model, &pose, &table, settle)?;
        scene.settle()?;
        Ok(scene.object_pose())
    })?;
    Ok(to_array(&rest).to_vec())
}

/// Whether the open gripper of `grasp` intersects the true surface of `mesh` at `object_pose`, or
/// dips below a table at `table_height` if one is given.
#[pyfunction]
#[pyo3(signature = (mesh, object_pose, grasp, table_height = None, **params))]
fn grasp_collides(
    py: Python<'_>,
    mesh: &PyMesh,
    object_pose: Vec<f64>,
    grasp: &PyGrasp,
    table_height: Option<f64>,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<bool> {
    let g = gripper_params(params)?;
    let object_pose = from_array(&object_pose)?;
    let table = match table_height {
        Some(h) => Some(table_at(mesh, &object_pose, Some(h), 0.5)?),
        None => None,
    };
    let model = mesh.model.clone();
    let gr = grasp.inner.clone();
    Ok(detached(py, || {
        let below = table.is_some_and(|t| gripper_below_table(&g, &gr.pose, gr.opening, &t));
        below || gripper_collides(&g, &gr.pose, gr.opening, &convex_decomposition(&model.mesh), &object_pose)
    }))
}

/// `(N, 3)` points and their `(N, 3)` normals.
type PointsAndNormals<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// `n` points and outward normals sampled uniformly by area on `mesh` at `object_pose` (world).
#[pyfunction]
fn grasp_model_cloud<'py>(
    py: Python<'py>,
    mesh: &PyMesh,
    object_pose: Vec<f64>,
    n: usize,
    seed: u64,
) -> PyResult<PointsAndNormals<'py>> {
    let pose = from_array(&object_pose)?;
    if n == 0 {
        return Err(invalid_arg!("n must be at least 1").into());
    }
    let (p, nn) = sample_surface(&mesh.model.mesh, n, &mut Rng::new(seed));
    let p = rows_f64(
        py,
        p.iter().map(|q| {
            let w = pose * q;
            [w.x, w.y, w.z]
        }),
    );
    let nn = rows_f64(
        py,
        nn.iter().map(|v| {
            let w = pose.rotation * v;
            [w.x, w.y, w.z]
        }),
    );
    Ok((p, nn))
}

/// Adds the grasp classes and functions to the `_core` module.
/// The inverse of `Grasp.__reduce__`.
#[pyfunction]
fn _grasp_from_state(state: Vec<f64>, interest_point: i64) -> PyResult<PyGrasp> {
    crate::ensure_arg!(state.len() == 26, "a pickled Grasp has 26 numbers, got {}", state.len());
    let p = |k: usize| Point3::new(state[k], state[k + 1], state[k + 2]);
    // from_array validates and normalises; the stored quaternion is already unit, and is kept
    // exactly as it was so the copy is bit-identical.
    let mut pose = from_array(&state[..7])?;
    pose.rotation = UnitQuaternion::new_unchecked(Quaternion::new(state[6], state[3], state[4], state[5]));
    let inner = Grasp {
        pose,
        opening: state[7],
        depth: state[8],
        roll: state[9],
        offset: state[10],
        score: state[11],
        alpha: state[12],
        beta: state[13],
        contacts: [p(14), p(17)],
        contact_normals: [p(20).coords, p(23).coords],
        interest_point: usize::try_from(interest_point).unwrap_or(usize::MAX),
    };
    Ok(PyGrasp { inner })
}

/// The inverse of `TrialResult.__reduce__`.
#[pyfunction]
fn _trial_result_from_state(success: bool, state: Vec<f64>, touched: [bool; 2]) -> PyResult<PyTrialResult> {
    crate::ensure_arg!(
        state.len() >= 18 && (state.len() - 18).is_multiple_of(7),
        "a pickled TrialResult has 18 numbers and 7 per trajectory pose, got {}",
        state.len()
    );
    let exact_pose = |a: &[f64]| -> Result<crate::geometry::Pose> {
        let mut pose = from_array(a)?;
        pose.rotation = UnitQuaternion::new_unchecked(Quaternion::new(a[6], a[3], a[4], a[5]));
        Ok(pose)
    };
    let contact =
        |i: usize| touched[i].then(|| Point3::new(state[12 + 3 * i], state[13 + 3 * i], state[14 + 3 * i]));
    let inner = TrialResult {
        success,
        displacement: state[0],
        total_displacement: state[1],
        rotation: state[2],
        closed_angles: [state[3], state[4]],
        final_pose: exact_pose(&state[5..12])?,
        trajectory: state[18..].chunks_exact(7).map(exact_pose).collect::<Result<_>>()?,
        contacts: [contact(0), contact(1)],
    };
    Ok(PyTrialResult { inner })
}

/// The inverse of `TableTrialResult.__reduce__`.
#[pyfunction]
fn _table_trial_result_from_state(
    failure: Option<usize>,
    state: Vec<f64>,
    touched: [bool; 2],
) -> PyResult<PyTableTrialResult> {
    crate::ensure_arg!(
        state.len() >= 31 && (state.len() - 31).is_multiple_of(7),
        "a pickled TableTrialResult has 31 numbers and 7 per trajectory pose, got {}",
        state.len()
    );
    let failure = match failure {
        None => None,
        Some(i) => Some(*TableTrialFailure::ALL.get(i).ok_or_else(|| invalid_arg!("no failure number {i}"))?),
    };
    let exact_pose = |a: &[f64]| -> Result<crate::geometry::Pose> {
        let mut pose = from_array(a)?;
        pose.rotation = UnitQuaternion::new_unchecked(Quaternion::new(a[6], a[3], a[4], a[5]));
        Ok(pose)
    };
    let contact =
        |i: usize| touched[i].then(|| Point3::new(state[25 + 3 * i], state[26 + 3 * i], state[27 + 3 * i]));
    let inner = TableTrialResult {
        success: failure.is_none(),
        failure,
        displacement: state[0],
        rise: state[1],
        closed_angles: [state[2], state[3]],
        rest_pose: exact_pose(&state[4..11])?,
        grasp_pose: exact_pose(&state[11..18])?,
        final_pose: exact_pose(&state[18..25])?,
        contacts: [contact(0), contact(1)],
        trajectory: state[31..].chunks_exact(7).map(exact_pose).collect::<Result<_>>()?,
    };
    Ok(PyTableTrialResult { inner })
}

/// The Taurus gripper's default dimensions (metres; `max_opening` in radians), keyed as the
/// detection and trial calls take them (`palm_half` a 3-tuple of half-extents).
#[pyfunction]
fn gripper_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let g = GripperParams::default();
    let d = PyDict::new(py);
    d.set_item("palm_half", (g.palm_half.x, g.palm_half.y, g.palm_half.z))?;
    d.set_item("finger_length", g.finger_length)?;
    d.set_item("finger_thickness", g.finger_thickness)?;
    d.set_item("finger_width", g.finger_width)?;
    d.set_item("pivot_half_separation", g.pivot_half_separation)?;
    d.set_item("max_opening", g.max_opening)?;
    debug_assert_eq!(d.len(), GRIPPER_KEYS.len());
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_table_trial_result_from_state, m)?)?;
    m.add_class::<PyTableTrialResult>()?;
    m.add_function(wrap_pyfunction!(grasp_table_trial, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_rest_on_table, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_approach_collision, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_closing_below_table, m)?)?;
    m.add_function(wrap_pyfunction!(_grasp_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(_trial_result_from_state, m)?)?;
    m.add_class::<PyGrasp>()?;
    m.add_class::<PyTrialResult>()?;
    m.add_function(wrap_pyfunction!(grasp_detect, m)?)?;
    m.add_function(wrap_pyfunction!(gripper_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_detect_above_table, m)?)?;
    m.add("TABLE_DEPTHS", TABLE_DEPTHS.to_vec())?;
    m.add("GRASP_MIN_POINTS", MIN_POINTS)?;
    m.add_function(wrap_pyfunction!(grasp_trial, m)?)?;
    m.add_function(wrap_pyfunction!(check_trial_params, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_collides, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_model_cloud, m)?)?;
    Ok(())
}
