//! Episodes of tactile exploration: reset draws the object's pose, step moves the probe, senses,
//! updates the observation and computes the reward (Section IV-A's sampling configuration).
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

use super::action;
use super::assets::ObjectAssets;
use super::config::{ActionMode, ExploreConfig};
use super::contact_buffer::ContactBuffer;
use super::coverage::CoverageState;
use super::observation::{KeySpec, Observation, ObservationInput, ObservationLayout};
use super::reward::StepDelta;
use super::variance::{VarianceField, VarianceState};
use crate::error::{FistdError, Result};
use crate::geometry::Pose;
use crate::rng::Rng;
use crate::sim::{Contact, Probe, TactileWorld};

/// The result of one step.
#[derive(Clone, Debug)]
pub struct StepOutcome {
    /// The observation after the step.
    pub observation: Observation,
    /// The reward for the step.
    pub reward: f64,
    /// Whether the episode reached a terminal state (never, for coverage alone).
    pub terminated: bool,
    /// Whether the touch budget ran out.
    pub truncated: bool,
}

/// Everything sensed in an episode, in world metres.
#[derive(Clone, Debug, Default)]
pub struct TactileCloud {
    /// Every contact, in order.
    pub contacts: Vec<Contact>,
    /// Free-space probe centres.
    pub free: Vec<Point3<f64>>,
}

struct Episode {
    object: usize,
    world: TactileWorld,
    buffer: ContactBuffer,
    cloud: TactileCloud,
    coverage: CoverageState,
    variance: Option<VarianceState>,
    touches: usize,
    over: bool,
}

/// The exploration env over a fixed set of candidate objects.
pub struct ExploreEnv {
    config: ExploreConfig,
    objects: Vec<Arc<ObjectAssets>>,
    layout: ObservationLayout,
    workspace_radius: f64,
    probe: Probe,
    variance: Option<VarianceField>,
    episode: Option<Episode>,
}

/// The workspace centre: the nominal object position, the world origin.
const CENTRE: Point3<f64> = Point3::new(0.0, 0.0, 0.0);

impl ExploreEnv {
    /// An env over `objects` (at least one) with `config`.
    pub fn new(config: ExploreConfig, objects: Vec<Arc<ObjectAssets>>) -> Result<Self> {
        config.validate()?;
        if objects.is_empty() {
            return Err(crate::invalid_arg!("the env needs at least one object"));
        }
        let largest = objects.iter().map(|o| o.model.radius).fold(0.0, f64::max);
        let workspace_radius = config.workspace_for(largest);
        let variance = if config.needs_variance() {
            Some(VarianceField::new(workspace_radius, config.variance_grid, config.ugpis)?)
        } else {
            None
        };
        let observed_grid = config.observe_variance.then_some(config.variance_grid);
        let layout = ObservationLayout::new(config.n_max, observed_grid);
        Ok(Self {
            config,
            objects,
            layout,
            workspace_radius,
            probe: Probe::default(),
            variance,
            episode: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ExploreConfig {
        &self.config
    }

    /// The observation spaces, in order.
    pub fn observation_specs(&self) -> &[KeySpec] {
        self.layout.specs()
    }

    /// The workspace sphere's radius (metres); its centre is the world origin.
    pub fn workspace_radius(&self) -> f64 {
        self.workspace_radius
    }

    /// The candidate objects.
    pub fn objects(&self) -> &[Arc<ObjectAssets>] {
        &self.objects
    }

    /// Starts an episode with candidate `object` in a pose drawn from `seed`: a uniform SO(3)
    /// rotation (when `random_rotation`) and an offset uniform in the ball of `max_offset`.
    pub fn reset(&mut self, object: usize, seed: u64) -> Result<Observation> {
        let assets = self.objects.get(object).ok_or_else(|| {
            crate::invalid_arg!("object index {object} is out of range; valid: 0..{}", self.objects.len())
        })?;
        let mut rng = Rng::new(seed);
        let rotation = if self.config.random_rotation { rng.rotation() } else { UnitQuaternion::identity() };
        let offset = rng.in_ball(self.config.max_offset);
        let pose: Pose = Isometry3::from_parts(Translation3::from(CENTRE.coords + offset), rotation);
        let probe_at = match self.config.action_mode {
            ActionMode::Poke => CENTRE + nalgebra::Vector3::z() * self.workspace_radius,
            ActionMode::Move => CENTRE + rng.on_sphere() * self.workspace_radius,
        };
        let world = TactileWorld::new(assets.shape.clone(), pose, self.config.probe_radius, probe_at);
        self.episode = Some(Episode {
            object,
            world,
            buffer: ContactBuffer::new(self.config.n_max),
            cloud: TactileCloud::default(),
            coverage: assets.coverage.state(),
            variance: self.variance.as_ref().map(VarianceField::state),
            touches: 0,
            over: false,
        });
        Ok(self.observe())
    }

    fn episode(&self) -> Result<&Episode> {
        self.episode.as_ref().ok_or_else(|| FistdError::InvalidState("call reset() before step()".into()))
    }

    /// Applies one action (see [`action`] for its meaning). A rejected action changes nothing.
    pub fn step(&mut self, raw_action: &[f64]) -> Result<StepOutcome> {
        let mode = self.config.action_mode;
        let a = action::clipped(raw_action, mode.action_dim())?;
        if self.episode()?.over {
            return Err(FistdError::InvalidState(
                "the episode is over (touch budget spent); call reset()".into(),
            ));
        }
        let (r, max_step) = (self.workspace_radius, self.config.max_step);
        let ep = self.episode.as_mut().expect("checked above");
        let assets = &self.objects[ep.object];
        let (contacts, free) = match mode {
            ActionMode::Poke => {
                let m = action::poke(&a, &CENTRE, r);
                let res = self.probe.poke(&mut ep.world, &m.start, &m.direction, m.length)?;
                (res.contact.into_iter().collect::<Vec<_>>(), res.free)
            }
            ActionMode::Move => {
                let d = action::displacement(&a, max_step, &ep.world.probe_position(), &CENTRE, r);
                let res = self.probe.move_and_slide(&mut ep.world, &d)?;
                (res.contacts, res.free)
            }
        };
        // The GP update is the one step that can fail (numerically): do it before anything else.
        let mut variance = (0.0, 0.0);
        if let (Some(field), Some(state)) = (&self.variance, &mut ep.variance) {
            variance.0 = field.remaining_share(state);
            let points: Vec<_> = contacts.iter().map(|c| c.point).collect();
            state.add(&points, &free)?;
            variance.1 = field.remaining_share(state);
        }
        let before = assets.coverage.share(&ep.coverage);
        let to_object = ep.world.object_pose().inverse();
        for c in &contacts {
            assets.coverage.cover(&mut ep.coverage, &(to_object * c.point));
            ep.buffer.push(*c);
        }
        let after = assets.coverage.share(&ep.coverage);
        ep.cloud.contacts.extend(contacts);
        ep.cloud.free.extend(free);
        ep.touches += 1;
        ep.over = ep.touches >= self.config.max_touches;
        let reward = self.config.reward.reward(&StepDelta { coverage: (before, after), variance });
        let truncated = ep.over;
        Ok(StepOutcome { observation: self.observe(), reward, terminated: false, truncated })
    }

    fn observe(&self) -> Observation {
        let ep = self.episode.as_ref().expect("observe follows reset");
        self.layout.build(&ObservationInput {
            contacts: ep.buffer.contacts(),
            probe: ep.world.probe_position(),
            touches: (ep.touches, self.config.max_touches),
            workspace: (CENTRE, self.workspace_radius),
            variance: match (&self.variance, &ep.variance, self.config.observe_variance) {
                (Some(field), Some(state), true) => Some(field.observe(state)),
                _ => None,
            },
        })
    }

    /// The current episode's object index and pose.
    pub fn object(&self) -> Result<(usize, Pose)> {
        let ep = self.episode()?;
        Ok((ep.object, *ep.world.object_pose()))
    }

    /// Everything sensed this episode (world metres).
    pub fn tactile_cloud(&self) -> Result<&TactileCloud> {
        Ok(&self.episode()?.cloud)
    }

    /// The covered share of the object's surface so far.
    pub fn coverage(&self) -> Result<f64> {
        let ep = self.episode()?;
        Ok(self.objects[ep.object].coverage.share(&ep.coverage))
    }

    /// The current episode's uGPIS, when the env keeps one (variance observed or rewarded).
    pub fn ugpis(&self) -> Result<Option<&crate::surface::Ugpis>> {
        Ok(self.episode()?.variance.as_ref().map(VarianceState::ugpis))
    }

    /// The world of the current episode.
    pub fn world(&self) -> Result<&TactileWorld> {
        Ok(&self.episode()?.world)
    }
}
