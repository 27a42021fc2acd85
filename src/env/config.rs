//! Configuration of the exploration env, with the paper's setting as the defaults.
use super::sensor_noise::SensorNoise;
use crate::error::Result;
use crate::{ensure_arg, invalid_arg};

use super::reward::{RewardKind, RewardSpec};
use crate::pipeline::GraspPlanParams;
use crate::surface::UgpisParams;

/// The largest workspace radius, metres: a poke records a free-space point every probe diameter
/// along its path, so a kilometre-wide workspace would fill gigabytes in a few pokes; tabletop
/// objects need well under a metre.
pub const MAX_WORKSPACE_RADIUS: f64 = 5.0;

/// How an action moves the probe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionMode {
    /// Discrete pokes from the workspace sphere (the paper's discrete contacts, Fig. 1(b)).
    Poke,
    /// Teleoperation: a bounded displacement per step with move-and-slide (Fig. 1(c)).
    Move,
}

impl ActionMode {
    /// Parses `"poke"` or `"move"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "poke" => Ok(Self::Poke),
            "move" => Ok(Self::Move),
            _ => Err(invalid_arg!("unknown action_mode {s:?}; valid: \"poke\", \"move\"")),
        }
    }

    /// The action's length: azimuth, elevation and two aim offsets for a poke; a 3-D step for a move.
    pub fn action_dim(self) -> usize {
        match self {
            Self::Poke => 4,
            Self::Move => 3,
        }
    }
}

/// An object resting on a table instead of fixed in space (issue 16; the paper's future work,
/// Section V).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TableOptions {
    /// Friction coefficient of table and object (0.5: wood or plastic on laminate).
    pub friction: f64,
    /// `Some`: the object is a dynamic body that a touch pushes (it may slide or topple); `None`:
    /// it stays where it settled.
    pub push: Option<TouchPush>,
}

impl Default for TableOptions {
    fn default() -> Self {
        Self { friction: 0.5, push: None }
    }
}

/// How hard a touch presses on a movable object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TouchPush {
    /// The probe's largest contact force along the surface normal, N. 0.5 N is a firm fingertip
    /// tap; light-touch skins such as the paper's triboelectric sensor register well below it.
    pub force: f64,
    /// How far the probe travels past first contact while it presses (m): an object that gives
    /// way moves this far under the force, then coasts to rest against friction.
    pub depth: f64,
}

/// The longest a press lasts (s), however little the object gives way.
pub const MAX_PRESS_TIME: f64 = 0.2;

impl Default for TouchPush {
    fn default() -> Self {
        Self { force: 0.5, depth: 0.002 }
    }
}

/// Everything that shapes an episode.
#[derive(Clone, Debug)]
pub struct ExploreConfig {
    /// How actions move the probe.
    pub action_mode: ActionMode,
    /// What the reward measures: a weighted sum of terms.
    pub reward: RewardSpec,
    /// Probe sphere radius, metres (5 mm).
    pub probe_radius: f64,
    /// Actions per episode before truncation (the touch budget).
    pub max_touches: usize,
    /// Size of the observed contact buffer.
    pub n_max: usize,
    /// Largest offset of the object's centre from the workspace centre, metres.
    pub max_offset: f64,
    /// Whether the object's orientation is drawn uniformly from SO(3) at each reset.
    pub random_rotation: bool,
    /// Workspace sphere radius; `None` sizes it to the env's largest object (see `workspace_for`).
    pub workspace_radius: Option<f64>,
    /// Largest probe displacement per step in move mode, metres.
    pub max_step: f64,
    /// A surface point counts as covered within this distance of a contact (coverage reward).
    pub coverage_radius: f64,
    /// Whether the observation holds the uGPIS posterior variance grid (`variance`).
    pub observe_variance: bool,
    /// Cells per axis of the variance grid over the workspace cube.
    pub variance_grid: usize,
    /// Whether the observation holds the classifier's probabilities (`probabilities`); needs the
    /// classifier, which is then run every touch whatever the reward.
    pub observe_probabilities: bool,
    /// uGPIS parameters of the env's variance field (bounds and training are fixed by the env).
    pub ugpis: UgpisParams,
    /// The model-free grasp path of `reward = Grasp`.
    pub grasp: GraspPlanParams,
    /// With a classifier (a recognition term in the reward): the episode terminates once the
    /// classifier's probability of the true object reaches this (in (0, 1]); `None` never ends it
    /// early.
    pub confidence_threshold: Option<f64>,
    /// The tactile sensor's noise (exact by default).
    pub sensor_noise: SensorNoise,
    /// A table under the object (`None`: the object is fixed in space, the paper's setting).
    pub table: Option<TableOptions>,
}

impl Default for ExploreConfig {
    fn default() -> Self {
        Self {
            action_mode: ActionMode::Poke,
            reward: RewardSpec::single(RewardKind::Coverage),
            probe_radius: 0.005,
            max_touches: 32,
            n_max: 256,
            max_offset: 0.02,
            random_rotation: true,
            workspace_radius: None,
            max_step: 0.01,
            coverage_radius: 0.01,
            observe_variance: true,
            variance_grid: 16,
            observe_probabilities: false,
            ugpis: UgpisParams::default(),
            grasp: GraspPlanParams::default(),
            confidence_threshold: None,
            sensor_noise: SensorNoise::default(),
            table: None,
        }
    }
}

impl ExploreConfig {
    /// Checks every field, naming the valid range of the first that is wrong.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        ensure_arg!(
            pos(self.probe_radius),
            "probe_radius must be a positive number of metres, got {}",
            self.probe_radius
        );
        ensure_arg!(self.max_touches >= 1, "max_touches must be at least 1, got {}", self.max_touches);
        ensure_arg!((1..=65_536).contains(&self.n_max), "n_max must be in 1..=65536, got {}", self.n_max);
        ensure_arg!(
            self.max_offset.is_finite() && self.max_offset >= 0.0,
            "max_offset must be finite and >= 0, got {}",
            self.max_offset
        );
        ensure_arg!(
            pos(self.max_step),
            "max_step must be a positive number of metres, got {}",
            self.max_step
        );
        ensure_arg!(
            pos(self.coverage_radius),
            "coverage_radius must be positive, got {}",
            self.coverage_radius
        );
        ensure_arg!(
            (2..=64).contains(&self.variance_grid),
            "variance_grid must be in 2..=64, got {}",
            self.variance_grid
        );
        if let Some(r) = self.workspace_radius {
            ensure_arg!(
                pos(r) && r > 2.0 * self.probe_radius && r <= MAX_WORKSPACE_RADIUS,
                "workspace_radius must exceed the probe diameter and be at most {MAX_WORKSPACE_RADIUS} m, got {r}"
            );
        }
        if let Some(c) = self.confidence_threshold {
            ensure_arg!(c > 0.0 && c <= 1.0, "confidence_threshold must be in (0, 1], got {c}");
            ensure_arg!(
                self.reward.needs_classifier(),
                "confidence_threshold needs the classifier: add a \"recognition\", \"log_recognition\" \
                 or \"correct\" term to the reward (weight 0 keeps it out of the sum)"
            );
        }
        self.sensor_noise.validate()?;
        if let Some(t) = &self.table {
            ensure_arg!(
                t.friction.is_finite() && t.friction >= 0.0,
                "table_friction must be finite and >= 0, got {}",
                t.friction
            );
            if let Some(p) = &t.push {
                ensure_arg!(
                    p.force.is_finite() && p.force >= 0.0,
                    "touch_force must be a finite number of newtons >= 0, got {}",
                    p.force
                );
                ensure_arg!(
                    p.depth.is_finite() && (0.0..=0.05).contains(&p.depth),
                    "touch_depth must be in [0, 0.05] m, got {}",
                    p.depth
                );
            }
        }
        self.grasp.validate()
    }

    /// Whether the env needs the classifier (a recognition term in the reward, or observed
    /// probabilities).
    pub fn needs_classifier(&self) -> bool {
        self.reward.needs_classifier() || self.observe_probabilities
    }

    /// Whether episodes need the variance field (observed, or rewarded).
    pub fn needs_variance(&self) -> bool {
        self.observe_variance || self.reward.has(RewardKind::Variance)
    }

    /// The workspace radius for objects whose largest radius (about the centre of mass) is
    /// `object_radius`: room for the object, its offset, and a probe diameter plus 1 cm outside.
    pub fn workspace_for(&self, object_radius: f64) -> f64 {
        self.workspace_radius.unwrap_or(object_radius + self.max_offset + 2.0 * self.probe_radius + 0.01)
    }
}
