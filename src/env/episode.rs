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
use super::reward::RewardKind;
use super::reward::StepDelta;
use super::variance::{VarianceField, VarianceState};
use crate::error::{FistdError, Result};
use crate::geometry::Pose;
use crate::pipeline::{attempt_grasp, GraspAttempt, GraspSource};
use crate::recognition::classifier::{IncrementalClassifier, TriangleNet};
use crate::recognition::support::SupportSet;
use crate::render::{draw, Frame, RenderOptions, SceneView};
use crate::rng::Rng;
use crate::sim::table::{SettleParams, Table, TableScene};
use crate::sim::{Contact, Probe, TactileWorld};

/// The variance grid size (cells) from which a variance step runs split over the thread pool:
/// measured on 2 cores, a 20³ grid's step is about as fast either way, a 24³ grid's ~1.2× faster
/// on the pool, and a 16³ grid's (the default) ~1.4× faster sequentially, without the hand-off.
pub const PARALLEL_VARIANCE_CELLS: usize = 8_000;

/// The result of one step.
#[derive(Clone, Debug)]
pub struct StepOutcome {
    /// The observation after the step.
    pub observation: Observation,
    /// The reward for the step.
    pub reward: f64,
    /// Whether the episode reached a terminal state (only with a `confidence_threshold`).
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
    /// The classifier's state and its class probabilities after the last step.
    recognition: Option<(IncrementalClassifier, Vec<f32>)>,
    grasp: Option<GraspAttempt>,
    /// The segments the probe centre travelled, one per step: a poke's from where it entered to
    /// where it stopped, a move's from where it was to where it is (for pictures of the episode).
    path: Vec<[Point3<f64>; 2]>,
    touches: usize,
    over: bool,
    /// The sensor noise's own stream (drawn only by a noisy sensor).
    noise_rng: Rng,
    /// The table and the dynamic object on it, when touches push the object.
    scene: Option<TableScene>,
    /// The object's centre of mass at reset (world).
    start_centre: Point3<f64>,
}

/// The classifier of the recognition terms and each candidate's class index in it.
#[derive(Clone)]
struct Recognition {
    net: Arc<TriangleNet>,
    class_of: Vec<usize>,
}

/// The classifier's view of an episode (with a recognition term in the reward).
#[derive(Clone, Debug, PartialEq)]
pub struct RecognitionView {
    /// Probability of the true object.
    pub confidence: f64,
    /// The five most probable classes (id, probability), most probable first.
    pub top5: Vec<(String, f64)>,
    /// How many other classes are at least as probable as the true object: 0 means recognised
    /// (top-1), below 5 means top-5; ties count against (the uniform start ranks K − 1).
    pub rank: usize,
}

/// The exploration env over a fixed set of candidate objects.
pub struct ExploreEnv {
    config: ExploreConfig,
    objects: Vec<Arc<ObjectAssets>>,
    layout: ObservationLayout,
    workspace_radius: f64,
    probe: Probe,
    variance: Option<VarianceField>,
    recognition: Option<Recognition>,
    /// The support set of `grasp_source = Model` (recognise, then plan on the CAD model).
    support: Option<Arc<SupportSet>>,
    episode: Option<Episode>,
}

/// The workspace centre: the nominal object position, the world origin.
const CENTRE: Point3<f64> = Point3::new(0.0, 0.0, 0.0);

impl ExploreEnv {
    /// An env over `objects` (at least one) with `config`; `reward = Recognition` needs
    /// [`with_classifier`](Self::with_classifier).
    pub fn new(config: ExploreConfig, objects: Vec<Arc<ObjectAssets>>) -> Result<Self> {
        Self::with_classifier(config, objects, None)
    }

    /// An env whose recognition reward uses `classifier`, whose classes must include every
    /// candidate object (by name).
    pub fn with_classifier(
        config: ExploreConfig,
        objects: Vec<Arc<ObjectAssets>>,
        classifier: Option<Arc<TriangleNet>>,
    ) -> Result<Self> {
        config.validate()?;
        if objects.is_empty() {
            return Err(crate::invalid_arg!("the env needs at least one object"));
        }
        let largest = objects.iter().map(|o| o.model.radius).fold(0.0, f64::max);
        let workspace_radius = config.workspace_for(largest);
        // A workspace the object can reach out of would clip its contacts to [-1, 1] in the
        // observation and start pokes inside it: a silent wrong answer, so refused.
        let needed = largest + config.max_offset + 2.0 * config.probe_radius;
        crate::ensure_arg!(
            workspace_radius >= needed,
            "workspace_radius = {workspace_radius:.4} m is too small: the largest candidate reaches \
             {largest:.4} m from its centre of mass, offset by up to max_offset = {} m, and the probe \
             needs its diameter outside it; valid: >= {needed:.4} m (None picks {:.4} m)",
            config.max_offset,
            needed + 0.01
        );
        crate::ensure_arg!(
            workspace_radius <= super::config::MAX_WORKSPACE_RADIUS,
            "the largest candidate reaches {largest:.3} m from its centre of mass, which needs a workspace of \
             {workspace_radius:.3} m; the limit is {} m (is the mesh in millimetres? meshes are in metres)",
            super::config::MAX_WORKSPACE_RADIUS
        );
        let variance = if config.needs_variance() {
            Some(VarianceField::new(workspace_radius, config.variance_grid, config.ugpis)?)
        } else {
            None
        };
        let recognition = match (config.needs_classifier(), classifier) {
            (true, None) => {
                return Err(crate::invalid_arg!(
                    "reward {:?}{} needs a classifier (ExploreEnv::with_classifier)",
                    config.reward.describe(),
                    if config.observe_probabilities { " with observe_probabilities" } else { "" }
                ))
            }
            (true, Some(net)) => {
                let class_of = objects
                    .iter()
                    .map(|o| {
                        net.classes().iter().position(|c| *c == o.model.name).ok_or_else(|| {
                            crate::invalid_arg!(
                                "object {:?} is not in the classifier's support set; valid: {}",
                                o.model.name,
                                net.classes().join(", ")
                            )
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                Some(Recognition { net, class_of })
            }
            _ => None,
        };
        let observed_grid = config.observe_variance.then_some(config.variance_grid);
        let observed_classes = recognition
            .as_ref()
            .filter(|_| config.observe_probabilities)
            .map(|r: &Recognition| r.net.classes().len());
        let layout = ObservationLayout::new(config.n_max, observed_grid, observed_classes);
        Ok(Self {
            config,
            objects,
            layout,
            workspace_radius,
            probe: Probe::default(),
            variance,
            recognition,
            support: None,
            episode: None,
        })
    }

    /// The same env planning its grasp reward with the framework of Fig. 2 (`GraspSource::Model`)
    /// on `support`; required for that source (`reset` refuses to start without it).
    pub fn with_support_set(mut self, support: Arc<SupportSet>) -> Self {
        self.support = Some(support);
        self
    }

    /// A new env with the same configuration, objects, classifier and support set (shared, not
    /// copied), and no episode: what a vectorised env makes its slots of, and what an explicit
    /// copy of an env is.
    pub fn spawn(&self) -> Self {
        Self {
            config: self.config.clone(),
            objects: self.objects.clone(),
            layout: self.layout.clone(),
            workspace_radius: self.workspace_radius,
            probe: self.probe,
            variance: self.variance.clone(),
            recognition: self.recognition.clone(),
            support: self.support.clone(),
            episode: None,
        }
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
        if self.config.reward.has(RewardKind::Grasp)
            && self.config.grasp.source == GraspSource::Model
            && self.support.is_none()
        {
            return Err(crate::invalid_arg!(
                "grasp source \"model\" needs a support set (ExploreEnv::with_support_set)"
            ));
        }
        let assets = self.objects.get(object).ok_or_else(|| {
            crate::invalid_arg!("object index {object} is out of range; valid: 0..{}", self.objects.len())
        })?;
        let mut rng = Rng::new(seed);
        let rotation = if self.config.random_rotation { rng.rotation() } else { UnitQuaternion::identity() };
        let mut offset = rng.in_ball(self.config.max_offset);
        let mut pose: Pose = Isometry3::from_parts(Translation3::from(CENTRE.coords + offset), rotation);
        let mut scene = None;
        let mut table_height = None;
        if let Some(t) = &self.config.table {
            // Dropped in the drawn orientation, the object settles on a face; then the scene moves so
            // that its centre of mass is at the drawn horizontal offset, level with the workspace
            // centre (the workspace is sized about the centre of mass), the table top below it.
            offset.z = 0.0;
            let table = Table { height: 0.0, friction: t.friction };
            let mut s = TableScene::drop(&assets.model, &pose, &table, SettleParams::default())?;
            s.settle().map_err(|e| {
                FistdError::Numerical(format!(
                    "{e}: {} dropped on the table at reset (seed {seed}); reset with another seed",
                    assets.model.name
                ))
            })?;
            let rest = s.object_pose().translation.vector;
            s.translate(&(CENTRE.coords + offset - rest));
            pose = s.object_pose();
            table_height = Some(s.table_height());
            scene = t.push.is_some().then_some(s);
        }
        let floor = table_height.map(|h| h + self.config.probe_radius);
        let probe_at = match self.config.action_mode {
            ActionMode::Poke => CENTRE + nalgebra::Vector3::z() * self.workspace_radius,
            ActionMode::Move => loop {
                // on the sphere, above the table (the table top is below the centre, so this ends)
                let p = CENTRE + rng.on_sphere() * self.workspace_radius;
                if floor.is_none_or(|f| p.z >= f) {
                    break p;
                }
            },
        };
        let mut world = TactileWorld::new(assets.shape.clone(), pose, self.config.probe_radius, probe_at);
        if let Some(h) = table_height {
            world = world.with_table(h);
        }
        // The finished episode's variance state lends its memory to the new one.
        let old_variance = self.episode.take().and_then(|e| e.variance);
        let variance = self.variance.as_ref().map(|f| match old_variance {
            Some(old) => f.restart(old),
            None => f.state(),
        });
        self.episode = Some(Episode {
            object,
            world,
            buffer: ContactBuffer::new(self.config.n_max),
            cloud: TactileCloud::default(),
            coverage: assets.coverage.state(),
            variance,
            // its own stream: the triplet draws must not shift with the pose draws
            recognition: self.recognition.as_ref().map(|r| {
                let clf = IncrementalClassifier::new(r.net.clone(), seed ^ 0x7269);
                let p = clf.probabilities();
                (clf, p)
            }),
            grasp: None,
            path: Vec::new(),
            touches: 0,
            over: false,
            noise_rng: Rng::new(seed ^ 0x006e_6f69_7365),
            scene,
            start_centre: Point3::from(pose.translation.vector),
        });
        Ok(self.observe())
    }

    fn episode(&self) -> Result<&Episode> {
        self.episode
            .as_ref()
            .ok_or_else(|| FistdError::InvalidState("no episode yet: call reset() first".into()))
    }

    /// Whether the next [`step`](Self::step) may run parallel code that pays for the hand-off to
    /// the process's thread pool ([`crate::parallel`]): the grasp reward's planning on a step that
    /// can end the episode (0.2-1.5 s), or the variance update on a grid of at least
    /// [`PARALLEL_VARIANCE_CELLS`] cells. The bindings run such steps on the pool and every other
    /// step sequentially where it is called: on the default 16³ grid a variance step is ~1.4×
    /// faster that way than split over two cores (docs/PERFORMANCE.md).
    pub fn next_step_may_run_parallel(&self) -> bool {
        let ends = self.episode.as_ref().is_none_or(|e| e.touches + 1 >= self.config.max_touches)
            || self.config.confidence_threshold.is_some();
        let big_variance = self.variance.as_ref().is_some_and(|f| f.side().pow(3) >= PARALLEL_VARIANCE_CELLS);
        big_variance || (self.config.reward.has(RewardKind::Grasp) && ends)
    }

    /// Whether an episode is under way (reset and not over), so that [`step`](Self::step) can run.
    pub fn is_running(&self) -> bool {
        self.episode.as_ref().is_some_and(|e| !e.over)
    }

    /// Applies one action (see [`action`] for its meaning). A rejected action changes nothing.
    pub fn step(&mut self, raw_action: &[f64]) -> Result<StepOutcome> {
        self.step_as(self.config.action_mode, raw_action)
    }

    /// [`step`](Self::step) with the action read in `mode`, whatever the env's own action mode:
    /// a person sampling by hand mixes discrete pokes and continuous strokes in one episode, as
    /// in the paper's interactive environment (Section IV-A). The episode starts with the probe
    /// where the env's own mode puts it.
    pub fn step_as(&mut self, mode: ActionMode, raw_action: &[f64]) -> Result<StepOutcome> {
        let a = action::clipped(raw_action, mode.action_dim())?;
        if self.episode()?.over {
            return Err(FistdError::InvalidState(
                "the episode is over (touch budget spent or confidence reached); call reset()".into(),
            ));
        }
        let (r, max_step) = (self.workspace_radius, self.config.max_step);
        let ep = self.episode.as_mut().expect("checked above");
        let assets = &self.objects[ep.object];
        let mut from = ep.world.probe_position();
        let floor = ep.world.probe_floor();
        let (touched, mut free) = match mode {
            ActionMode::Poke => {
                let m = match floor {
                    Some(f) => action::poke_above(&a, &CENTRE, r, f),
                    None => action::poke(&a, &CENTRE, r),
                };
                from = m.start;
                let res = self.probe.poke(&mut ep.world, &m.start, &m.direction, m.length)?;
                (res.contact.into_iter().collect::<Vec<_>>(), res.free)
            }
            ActionMode::Move => {
                let probe = ep.world.probe_position();
                let mut d = action::displacement(&a, max_step, &probe, &CENTRE, r);
                if let Some(f) = floor {
                    d.z = d.z.max(f - probe.z); // not into the table
                }
                let res = self.probe.move_and_slide(&mut ep.world, &d)?;
                (res.contacts, res.free)
            }
        };
        // What the sensor reports: exact by default; a noisy sensor moves and tilts contacts and
        // reports missed ones as free space. Coverage counts what was truly touched.
        let noise = self.config.sensor_noise;
        let (contacts, touched) = if noise.is_exact() {
            (touched, None)
        } else {
            let (sensed, false_free) = noise.sense(&mut ep.noise_rng, &touched);
            free.extend(false_free);
            (sensed, Some(touched))
        };
        // The GP and classifier updates are the steps that can fail: do them before anything else.
        // Only the GP and the classifier read the points; a plain coverage step allocates nothing.
        let points: Vec<_> = if ep.variance.is_some() || ep.recognition.is_some() {
            contacts.iter().map(|c| c.point).collect()
        } else {
            Vec::new()
        };
        let mut variance = (0.0, 0.0);
        if let (Some(field), Some(state)) = (&self.variance, &mut ep.variance) {
            variance.0 = field.remaining_share(state);
            state.add(&points, &free)?;
            variance.1 = field.remaining_share(state);
        }
        let mut confidence = (0.0, 0.0);
        let mut correct = false;
        let mut terminated = false;
        if let (Some(r), Some((clf, probs))) = (&self.recognition, &mut ep.recognition) {
            let class = r.class_of[ep.object];
            confidence.0 = f64::from(probs[class]);
            if !contacts.is_empty() {
                let normals: Vec<_> = contacts.iter().map(|c| c.normal).collect();
                clf.add(&points, &normals)?;
                *probs = clf.probabilities();
            }
            confidence.1 = f64::from(probs[class]);
            correct = is_strict_argmax(probs, class);
            terminated = self.config.confidence_threshold.is_some_and(|c| confidence.1 >= c);
        }
        // A movable object is pushed where the probe last truly touched it, along the normal.
        let pushed_at = touched.as_ref().unwrap_or(&contacts).last().copied();
        let before = assets.coverage.share(&ep.coverage);
        let to_object = ep.world.object_pose().inverse();
        for c in touched.as_ref().unwrap_or(&contacts) {
            assets.coverage.cover(&mut ep.coverage, &(to_object * c.point));
        }
        for c in &contacts {
            ep.buffer.push(*c);
        }
        let after = assets.coverage.share(&ep.coverage);
        ep.cloud.contacts.extend(contacts);
        ep.cloud.free.extend(free);
        ep.path.push([from, ep.world.probe_position()]);
        if let (Some(scene), Some(c), Some(push)) =
            (&mut ep.scene, pushed_at, self.config.table.and_then(|t| t.push))
        {
            // force and depth were validated with the config: only the physics can fail here
            scene
                .press(&c.point, &(-c.normal * push.force), push.depth, super::config::MAX_PRESS_TIME)
                .map_err(|e| {
                    FistdError::Numerical(format!(
                        "{e} when touch {} pressed {}; reset the env to go on",
                        ep.touches + 1,
                        assets.model.name
                    ))
                })?;
            ep.world.set_object_pose(scene.object_pose());
        }
        ep.touches += 1;
        let truncated = ep.touches >= self.config.max_touches;
        ep.over = truncated || terminated;
        let mut grasp_success = None;
        if ep.over && self.config.reward.has(RewardKind::Grasp) {
            let table = (self.config.table.zip(ep.world.table_height()))
                .map(|(t, height)| Table { height, friction: t.friction });
            // The touch has happened: a planning failure (a degenerate GP fit, say) is this
            // episode's outcome, reported in the attempt, not an error that would lose the step.
            let attempt = attempt_grasp(
                &ep.cloud.contacts,
                &ep.cloud.free,
                &assets.model,
                ep.world.object_pose(),
                &self.config.grasp,
                self.support.as_deref(),
                table.as_ref(),
            )
            .unwrap_or_else(|e| GraspAttempt::planning_failed(self.config.grasp.source, e.to_string()));
            grasp_success = Some(attempt.success());
            ep.grasp = Some(attempt);
        }
        let delta = StepDelta {
            coverage: (before, after),
            variance,
            confidence,
            grasp_success,
            correct,
            last: ep.over,
        };
        let reward = self.config.reward.reward(&delta);
        Ok(StepOutcome {
            observation: self.observe(),
            reward,
            terminated,
            truncated: truncated && !terminated,
        })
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
            probabilities: ep
                .recognition
                .as_ref()
                .filter(|_| self.config.observe_probabilities)
                .map(|(_, p)| p.as_slice()),
        })
    }

    /// The current episode's object index and pose.
    pub fn object(&self) -> Result<(usize, Pose)> {
        let ep = self.episode()?;
        Ok((ep.object, *ep.world.object_pose()))
    }

    /// How far (m) the object's centre of mass has moved since reset (0 unless it is movable).
    pub fn object_displacement(&self) -> Result<f64> {
        let ep = self.episode()?;
        Ok((Point3::from(ep.world.object_pose().translation.vector) - ep.start_centre).norm())
    }

    /// The table top's height (world z) when the object rests on a table.
    pub fn table_height(&self) -> Result<Option<f64>> {
        Ok(self.episode()?.world.table_height())
    }

    /// Everything sensed this episode (world metres).
    pub fn tactile_cloud(&self) -> Result<&TactileCloud> {
        Ok(&self.episode()?.cloud)
    }

    /// Touches (steps) taken this episode.
    pub fn touches(&self) -> Result<usize> {
        Ok(self.episode()?.touches)
    }

    /// The covered share of the object's surface so far.
    pub fn coverage(&self) -> Result<f64> {
        let ep = self.episode()?;
        Ok(self.objects[ep.object].coverage.share(&ep.coverage))
    }

    /// The current episode's occupancy GP behind the variance observation, when the env keeps one
    /// (variance observed or rewarded).
    pub fn variance_state(&self) -> Result<Option<&VarianceState>> {
        Ok(self.episode()?.variance.as_ref())
    }

    /// The grasp the model-free path planned and tried at the end of the episode
    /// (`reward = Grasp`; `None` before the last step).
    pub fn grasp_attempt(&self) -> Result<Option<&GraspAttempt>> {
        Ok(self.episode()?.grasp.as_ref())
    }

    /// The classifier's confidence in the true object and its top 5 (`reward = Recognition`).
    pub fn recognition(&self) -> Result<Option<RecognitionView>> {
        let ep = self.episode()?;
        let (Some(r), Some((_, p))) = (&self.recognition, &ep.recognition) else { return Ok(None) };
        let mut order: Vec<usize> = (0..p.len()).collect();
        order.sort_by(|&a, &b| p[b].total_cmp(&p[a]));
        let classes = r.net.classes();
        let truth = r.class_of[ep.object];
        Ok(Some(RecognitionView {
            confidence: f64::from(p[truth]),
            top5: order.iter().take(5).map(|&i| (classes[i].clone(), f64::from(p[i]))).collect(),
            rank: p.iter().enumerate().filter(|&(i, &q)| i != truth && q >= p[truth]).count(),
        }))
    }

    /// A picture of the current episode (see [`crate::render::scene`]).
    pub fn render(&self, opts: &RenderOptions) -> Result<Frame> {
        let ep = self.episode()?;
        let variance = match (&self.variance, &ep.variance) {
            (Some(field), Some(state)) => Some((field.observe(state), field.side())),
            _ => None,
        };
        let view = SceneView {
            object: (&self.objects[ep.object].model.mesh, ep.world.object_pose()),
            contacts: &ep.cloud.contacts,
            free: &ep.cloud.free,
            probe: ep.world.probe_position(),
            probe_radius: self.config.probe_radius,
            path: &ep.path,
            workspace: self.workspace_radius,
            variance: variance.as_ref().map(|(v, g)| (v.as_slice(), *g)),
            touches: ep.touches,
            table: ep.world.table_height(),
        };
        draw(&view, opts)
    }

    /// The world of the current episode.
    pub fn world(&self) -> Result<&TactileWorld> {
        Ok(&self.episode()?.world)
    }
}

/// Whether `p[class]` exceeds every other entry (a tie, such as the uniform start, is not).
fn is_strict_argmax(p: &[f32], class: usize) -> bool {
    p.iter().enumerate().all(|(i, &q)| i == class || q < p[class])
}
