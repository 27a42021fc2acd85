//! The FIST-D pipeline (Fig. 2) from what was touched to a grasp tried in physics.
//!
//! Model-free path (Sections III-B and III-C): the tactile cloud, or the uGPIS surface fitted to
//! it and upsampled to 16,384 points (Section IV-D), goes to grasp detection (Alg. 2, no centre of
//! mass: the object is unknown); the top-ranked grasp is tried on the true object in a rapier
//! trial. The open gripper at that pose is first checked against the true object: a real gripper
//! would strike it, so a colliding grasp fails without a trial (Table II's column ② makes the same
//! test).
use nalgebra::Point3;

use crate::error::Result;
use crate::geometry::Pose;
use crate::grasp::{detect, DetectParams, Grasp, GraspCloud, MIN_POINTS};
use crate::invalid_arg;
use crate::objects::ObjectModel;
use crate::sim::trial::{convex_decomposition, gripper_collides, run_trial, TrialParams, TrialResult};
use crate::sim::Contact;
use crate::surface::{Ugpis, UgpisParams};

/// Which cloud the model-free path plans on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraspSource {
    /// The contacts and their normals as sensed (Table II row 1).
    Raw,
    /// The uGPIS surface of contacts and free space, upsampled (Table II row 2).
    Ugpis,
}

impl GraspSource {
    /// Every source's name, as `parse` accepts it.
    pub const NAMES: [&'static str; 2] = ["raw", "ugpis"];

    /// Parses `"raw"` or `"ugpis"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "raw" => Ok(Self::Raw),
            "ugpis" => Ok(Self::Ugpis),
            _ => Err(invalid_arg!("unknown grasp source {s:?}; valid: \"raw\", \"ugpis\"")),
        }
    }

    /// The name `parse` maps to this source.
    pub fn name(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Ugpis => "ugpis",
        }
    }
}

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
    /// parameter set of the reconstruction table, because an episode's end must stay cheap.
    pub ugpis: UgpisParams,
}

impl Default for GraspPlanParams {
    fn default() -> Self {
        Self {
            source: GraspSource::Ugpis,
            detect: DetectParams::default(),
            trial: TrialParams::default(),
            ugpis: UgpisParams { train_epochs: 0, ..UgpisParams::default() },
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
    /// The physics trial, when a collision-free grasp was found.
    pub trial: Option<TrialResult>,
    /// Why there is no trial, when there is none.
    pub failure: Option<String>,
}

impl GraspAttempt {
    /// Whether the planned grasp held the object.
    pub fn success(&self) -> bool {
        self.trial.as_ref().is_some_and(|t| t.success)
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
            failure: Some(why),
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
        GraspSource::Ugpis => {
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
        return Ok(Err(format!(
            "{} cloud has {} points; grasp detection needs {MIN_POINTS}",
            params.source.name(),
            points.len()
        )));
    }
    Ok(Ok(GraspCloud::new(points, normals)?))
}

/// Plans a grasp from an episode's observation and tries it on `object` at `object_pose`.
pub fn attempt_grasp(
    contacts: &[Contact],
    free: &[Point3<f64>],
    object: &ObjectModel,
    object_pose: &Pose,
    params: &GraspPlanParams,
) -> Result<GraspAttempt> {
    let source = params.source;
    let cloud = match model_free_cloud(contacts, free, params)? {
        Ok(c) => c,
        Err(why) => return Ok(GraspAttempt::failed(source, contacts.len(), why)),
    };
    let grasps = detect(&cloud, None, &params.detect)?;
    let mut attempt = GraspAttempt::failed(source, cloud.len(), "no grasp passed the criteria".into());
    attempt.candidates = grasps.len();
    let Some(best) = grasps.into_iter().next() else { return Ok(attempt) };
    let shape = convex_decomposition(&object.mesh);
    attempt.collides = gripper_collides(&params.trial.gripper, &best.pose, best.opening, &shape, object_pose);
    if attempt.collides {
        attempt.failure = Some("the open gripper collides with the object".into());
    } else {
        attempt.trial = Some(run_trial(object, object_pose, &best.pose, best.opening, &params.trial)?);
        attempt.failure = None;
    }
    attempt.grasp = Some(best);
    Ok(attempt)
}
