//! The FIST-D pipeline (Fig. 2) from what was touched to a grasp tried in physics.
//!
//! Model-free path (Sections III-B and III-C): the tactile cloud, or the uGPIS surface fitted to
//! it and upsampled to 16,384 points (Section IV-D), goes to grasp detection (Alg. 2, no centre of
//! mass: the object is unknown); the top-ranked grasp is tried on the true object in a rapier
//! trial. The open gripper at that pose is first checked against the true object: a real gripper
//! would strike it, so a colliding grasp fails without a trial (Table II's column ② makes the same
//! test).
//!
//! Framework path (Fig. 2): with [`GraspSource::Model`] the contacts are first recognised against
//! the support set (Section III-A); a recognised object's CAD model, mapped into the world by the
//! registration, is what grasps are detected on (with its centre of mass, Section III-C); an
//! unrecognised one goes the uGPIS way.
use nalgebra::{Point3, Vector3};

use crate::error::Result;
use crate::geometry::sampling::sample_surface;
use crate::geometry::Pose;
use crate::grasp::{detect, DetectParams, Grasp, GraspCloud, MIN_POINTS};
use crate::invalid_arg;
use crate::objects::ObjectModel;
use crate::recognition::support::{model_to_world, Selection, SupportSet};
use crate::rng::Rng;
use crate::sim::table::Table;
use crate::sim::table_trial::{
    approach_collision, closing_below_table, run_table_trial, TableTrialFailure, TableTrialParams,
    TableTrialResult,
};
use crate::sim::trial::{
    convex_decomposition, diverged, gripper_collides, run_trial, TrialParams, TrialResult, DIVERGED,
};
use crate::sim::Contact;
use crate::surface::{Sheet, Ugpis, UgpisParams};

/// Which cloud the model-free path plans on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraspSource {
    /// The contacts and their normals as sensed (Table II row 1).
    Raw,
    /// The uGPIS surface of contacts and free space, upsampled (Table II row 2).
    Ugpis,
    /// The framework of Fig. 2: the recognised object's registered CAD model, or the uGPIS
    /// surface when recognition fails (Table III). Needs a [`SupportSet`].
    Model,
}

impl GraspSource {
    /// Every source's name, as `parse` accepts it.
    pub const NAMES: [&'static str; 3] = ["raw", "ugpis", "model"];

    /// Parses `"raw"`, `"ugpis"` or `"model"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "raw" => Ok(Self::Raw),
            "ugpis" => Ok(Self::Ugpis),
            "model" => Ok(Self::Model),
            _ => Err(invalid_arg!("unknown grasp source {s:?}; valid: \"raw\", \"ugpis\", \"model\"")),
        }
    }

    /// The name `parse` maps to this source.
    pub fn name(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Ugpis => "ugpis",
            Self::Model => "model",
        }
    }
}

/// Points sampled on a recognised model for detection (as on the uGPIS surface, Section IV-D).
pub const MODEL_POINTS: usize = 16_384;

/// Settings of the model-free grasp path.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspPlanParams {
    /// The cloud grasps are detected on.
    pub source: GraspSource,
    /// Alg. 2 and its criteria (the paper's search grid by default).
    pub detect: DetectParams,
    /// The physics trial.
    pub trial: TrialParams,
    /// uGPIS for [`GraspSource::Ugpis`]; hyper-parameters fixed (no Adam epochs), the unified
    /// parameter set of the reconstruction table, because an episode's end must stay cheap; the
    /// upsampled cloud from the sheet facing the void ([`Sheet::FacingVoid`], docs/DEVIATIONS.md).
    pub ugpis: UgpisParams,
    /// How [`GraspSource::Model`] picks the recognised candidate (the paper's lowest loss).
    pub selection: Selection,
}

impl Default for GraspPlanParams {
    fn default() -> Self {
        Self {
            source: GraspSource::Ugpis,
            detect: DetectParams::default(),
            trial: TrialParams::default(),
            ugpis: UgpisParams { train_epochs: 0, sheet: Sheet::FacingVoid, ..UgpisParams::default() },
            selection: Selection::LowestLoss,
        }
    }
}

impl GraspPlanParams {
    /// Checks the detection and trial settings.
    pub fn validate(&self) -> Result<()> {
        self.detect.validate()?;
        self.trial.validate()?;
        if self.detect.gripper != self.trial.gripper {
            return Err(invalid_arg!("detection and trial must use the same gripper"));
        }
        Ok(())
    }
}

/// What the model-free path did with one episode's observation.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspAttempt {
    /// The cloud planned on.
    pub source: GraspSource,
    /// Number of points of that cloud.
    pub cloud_points: usize,
    /// Grasps that passed Alg. 2 and the criteria.
    pub candidates: usize,
    /// The top-ranked one, if any.
    pub grasp: Option<Grasp>,
    /// Whether the open gripper at `grasp` intersects the true object.
    pub collides: bool,
    /// The physics trial, when a collision-free grasp was found (an object fixed in space).
    pub trial: Option<TrialResult>,
    /// The table trial, when the object rests on a table: a grasp reachable from above was found
    /// (then `collides` reports its approach striking the object).
    pub table_trial: Option<TableTrialResult>,
    /// Why there is no trial, when there is none.
    pub failure: Option<String>,
    /// With [`GraspSource::Model`]: the support-set object the contacts were recognised as
    /// (its model was planned on), or `None` when recognition failed and uGPIS was used.
    pub recognised: Option<String>,
}

impl GraspAttempt {
    /// Whether the planned grasp held the object.
    pub fn success(&self) -> bool {
        self.trial.as_ref().is_some_and(|t| t.success) || self.table_trial.as_ref().is_some_and(|t| t.success)
    }

    /// An attempt that stopped at an error, kept with its message.
    pub fn planning_failed(source: GraspSource, error: String) -> Self {
        Self::failed(source, 0, format!("planning failed: {error}"))
    }

    fn failed(source: GraspSource, cloud_points: usize, why: String) -> Self {
        Self {
            source,
            cloud_points,
            candidates: 0,
            grasp: None,
            collides: false,
            trial: None,
            table_trial: None,
            failure: Some(why),
            recognised: None,
        }
    }
}

/// The cloud the model-free path detects on (world frame), or why there is none. Too few
/// contacts is an outcome, not an error; a failing GP fit is an error.
pub fn model_free_cloud(
    contacts: &[Contact],
    free: &[Point3<f64>],
    params: &GraspPlanParams,
) -> Result<std::result::Result<GraspCloud, String>> {
    let (points, normals) = match params.source {
        GraspSource::Raw => (
            contacts.iter().map(|c| c.point).collect::<Vec<_>>(),
            contacts.iter().map(|c| c.normal).collect::<Vec<_>>(),
        ),
        GraspSource::Ugpis | GraspSource::Model => {
            if contacts.is_empty() {
                return Ok(Err("no contacts to fit uGPIS to".into()));
            }
            let o: Vec<[f64; 3]> = contacts.iter().map(|c| c.point.into()).collect();
            let v: Vec<[f64; 3]> = free.iter().map(|p| (*p).into()).collect();
            let surface = Ugpis::fit(&o, &v, params.ugpis)?.reconstruct()?;
            (
                surface.points.iter().map(|p| Point3::from(*p)).collect(),
                surface.normals.iter().map(|n| (*n).into()).collect(),
            )
        }
    };
    if points.len() < MIN_POINTS {
        // Model falls back to the uGPIS surface here: name the cloud that was short.
        let cloud = if params.source == GraspSource::Raw { "raw" } else { "ugpis" };
        return Ok(Err(format!(
            "{cloud} cloud has {} points; grasp detection needs {MIN_POINTS}",
            points.len()
        )));
    }
    Ok(Ok(GraspCloud::new(points, normals)?))
}

/// The recognised model's surface in the world and its centre of mass there, or `None` when the
/// contacts are not recognised (too few of them, or no registration below the threshold).
pub fn recognised_model_cloud(
    contacts: &[Contact],
    support: &SupportSet,
    selection: Selection,
) -> Result<Option<(String, GraspCloud, Point3<f64>)>> {
    if contacts.len() < 3 {
        return Ok(None);
    }
    let p: Vec<Point3<f64>> = contacts.iter().map(|c| c.point).collect();
    let n: Vec<Vector3<f64>> = contacts.iter().map(|c| c.normal).collect();
    let rec = support.recognize_by(&p, &n, 0, selection)?;
    if !rec.accepted {
        return Ok(None);
    }
    let model = support.model(rec.class);
    let (mp, mn) = sample_surface(&model.mesh, MODEL_POINTS, &mut Rng::new(0x6d6f));
    let (wp, wn) = model_to_world(&rec.transform, &mp, &mn);
    // The object frame's origin is the model's centre of mass.
    let com = model_to_world(&rec.transform, &[Point3::origin()], &[]).0[0];
    Ok(Some((rec.object_id, GraspCloud::new(wp, wn)?, com)))
}

/// Depths (m) a planner that knows its support plane falls back on when no grasp at the paper's
/// depths D = {0.02, 0.04} (Alg. 2) stays above the table: fingertips 5 or 10 mm past the interest
/// point, where a flat object lying on the table (scissors, cutlery, a marker) can still be
/// pinched from above (docs/DEVIATIONS.md).
pub const TABLE_DEPTHS: [f64; 2] = [0.005, 0.01];

/// Alg. 2's grasps on `cloud` (best first) whose open gripper stays above `table` all the way in
/// (the approach sweep of `p`, the table only: the object's hidden side is not known) and whose
/// fingers stay above it while closing onto their contacts. If none does at `detect`'s depths,
/// detection runs again at `fallback_depths` (none: no second pass).
pub fn detect_above_table(
    cloud: &GraspCloud,
    com: Option<&Point3<f64>>,
    detect_params: &DetectParams,
    fallback_depths: &[f64],
    table: &Table,
    p: &TableTrialParams,
) -> Result<Vec<Grasp>> {
    let g = &p.trial.gripper;
    let reachable = |grasps: Vec<Grasp>| -> Vec<Grasp> {
        grasps
            .into_iter()
            .filter(|c| {
                approach_collision(g, &c.pose, c.opening, None, table, p.approach_distance, p.approach_step)
                    .is_none()
                    && !closing_below_table(g, &c.pose, c.opening, &c.contacts, table)
            })
            .collect()
    };
    let grasps = reachable(detect(cloud, com, detect_params)?);
    if !grasps.is_empty() || fallback_depths.is_empty() {
        return Ok(grasps);
    }
    let shallow = DetectParams { depths: fallback_depths.to_vec(), ..detect_params.clone() };
    Ok(reachable(detect(cloud, com, &shallow)?))
}

/// Plans a grasp from an episode's observation and tries it on `object` at `object_pose`.
/// `support` is needed by [`GraspSource::Model`] (and ignored otherwise). With a `table` under the
/// object the planner knows its support plane — grasps whose open gripper would dip below it on
/// the way in, or whose fingers would while closing, are dropped — and the best remaining grasp is
/// tried with the table trial (approach, close with the object free, lift, hold; Section IV-D's
/// test as a pick).
pub fn attempt_grasp(
    contacts: &[Contact],
    free: &[Point3<f64>],
    object: &ObjectModel,
    object_pose: &Pose,
    params: &GraspPlanParams,
    support: Option<&SupportSet>,
    table: Option<&Table>,
) -> Result<GraspAttempt> {
    let source = params.source;
    let model = match source {
        GraspSource::Model => {
            let s = support.ok_or_else(|| invalid_arg!("grasp source \"model\" needs a support set"))?;
            recognised_model_cloud(contacts, s, params.selection)?
        }
        _ => None,
    };
    let (cloud, com, recognised) = match model {
        Some((id, cloud, com)) => (cloud, Some(com), Some(id)),
        None => match model_free_cloud(contacts, free, params)? {
            Ok(c) => (c, None, None),
            Err(why) => return Ok(GraspAttempt::failed(source, contacts.len(), why)),
        },
    };
    let mut attempt = GraspAttempt::failed(source, cloud.len(), "no grasp passed the criteria".into());
    attempt.recognised = recognised;
    if let Some(table) = table {
        let trial = TrialParams { fix_while_closing: false, ..params.trial.clone() };
        let p = TableTrialParams { trial, ..Default::default() };
        let grasps = detect_above_table(&cloud, com.as_ref(), &params.detect, &TABLE_DEPTHS, table, &p)?;
        attempt.candidates = grasps.len();
        let Some(best) = grasps.into_iter().next() else {
            attempt.failure = Some("no grasp reachable from above the table".into());
            return Ok(attempt);
        };
        match run_table_trial(object, object_pose, table, &best.pose, best.opening, &p) {
            Ok(result) => {
                attempt.collides = result.failure == Some(TableTrialFailure::ApproachHitsObject);
                attempt.failure = result.failure.map(|f| f.reason().to_string());
                attempt.table_trial = Some(result);
            }
            // a physics blow-up fails the grasp, not the episode
            Err(e) if diverged(&e) => attempt.failure = Some(DIVERGED.into()),
            Err(e) => return Err(e),
        }
        attempt.grasp = Some(best);
        return Ok(attempt);
    }
    let grasps = detect(&cloud, com.as_ref(), &params.detect)?;
    attempt.candidates = grasps.len();
    let Some(best) = grasps.into_iter().next() else { return Ok(attempt) };
    let shape = convex_decomposition(&object.mesh);
    attempt.collides = gripper_collides(&params.trial.gripper, &best.pose, best.opening, &shape, object_pose);
    if attempt.collides {
        attempt.failure = Some("the open gripper collides with the object".into());
    } else {
        match run_trial(object, object_pose, &best.pose, best.opening, &params.trial) {
            Ok(trial) => {
                attempt.trial = Some(trial);
                attempt.failure = None;
            }
            Err(e) if diverged(&e) => attempt.failure = Some(DIVERGED.into()),
            Err(e) => return Err(e),
        }
    }
    attempt.grasp = Some(best);
    Ok(attempt)
}
