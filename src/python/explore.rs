//! `fistd._core.ExploreCore`: the Rust half of `TactileExploreEnv`. Python does seeding, spaces
//! and the Gymnasium protocol; this does everything per step.
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock, Weak};

use numpy::{PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;

use super::detached;
use pyo3::types::{PyDict, PyList};

use super::arrays::{f32_array, points_from, rows_f64, vectors_from};
use super::batch::ExploreBatchCore;
use super::grasp::{PyGrasp, PyTableTrialResult, PyTrialResult};
use super::mesh::PyMesh;
use crate::env::assets::{ycb_assets, ObjectAssets};
use crate::env::config::{TableOptions, TouchPush};
use crate::env::{
    ActionMode, ExploreBatch, ExploreConfig, ExploreEnv, Observation, RewardKind, RewardSpec, SensorNoise,
};
use crate::geometry::pose;
use crate::invalid_arg;
use crate::objects::YcbLibrary;
use crate::pipeline::{GraspAttempt, GraspPlanParams, GraspSource};
use crate::recognition::classifier::TriangleNet;
use crate::recognition::support::{Selection, SupportSet};
use crate::surface::{Sheet, UgpisParams};

/// The classifier's confidence in the true object, its top 5 `(id, probability)`, and the true
/// object's rank (how many others are at least as probable).
type RecognitionInfo = (f64, Vec<(String, f64)>, usize);

/// A reward given as a name (`"grasp"`) or as weighted terms (`{"recognition": 1.0, ...}`).
fn reward_spec(reward: &Bound<'_, PyAny>) -> PyResult<RewardSpec> {
    if let Ok(name) = reward.extract::<String>() {
        return Ok(RewardSpec::single(RewardKind::parse(&name)?));
    }
    if let Ok(d) = reward.cast::<PyDict>() {
        let mut terms = Vec::with_capacity(d.len());
        for (k, v) in d.iter() {
            let name: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "reward terms must be named by str, got {}",
                    k.get_type().name().map(|n| n.to_string()).unwrap_or_default()
                ))
            })?;
            let w: f64 = v.extract().map_err(|_| {
                PyTypeError::new_err(format!("the weight of reward {name:?} must be a number"))
            })?;
            terms.push((name, w));
        }
        let refs: Vec<(&str, f64)> = terms.iter().map(|(n, w)| (n.as_str(), *w)).collect();
        return Ok(RewardSpec::weighted(&refs)?);
    }
    Err(PyTypeError::new_err(format!(
        "reward must be a name ({}) or a dict of names to weights, got {}",
        RewardKind::NAMES.join(", "),
        reward.get_type().name()?
    )))
}

/// Ray-cast answers: distances and normals.
type RayHits<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

/// One exploration env: candidate objects, world, probe, observation and reward.
#[pyclass(module = "fistd._core")]
pub struct ExploreCore {
    env: ExploreEnv,
    ids: Vec<String>,
}

fn observation_dict<'py>(
    py: Python<'py>,
    env: &ExploreEnv,
    obs: Observation,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (spec, (key, data)) in env.observation_specs().iter().zip(obs.entries) {
        debug_assert_eq!(spec.key, key);
        d.set_item(key.name(), f32_array(py, data, &spec.shape)?)?;
    }
    Ok(d)
}

/// The support set for `weights`, shared by every env of the process that uses the same weights
/// and YCB folder while one of them lives: its registration grids (0.5–1.5 s per model) are then
/// built once, not once per env of a vectorised env.
fn shared_support_set(weights: &Path, lib: &YcbLibrary) -> crate::Result<Arc<SupportSet>> {
    type Cache = Mutex<Vec<((PathBuf, PathBuf), Weak<SupportSet>)>>;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let key =
        (std::fs::canonicalize(weights).unwrap_or_else(|_| weights.to_path_buf()), lib.dir().to_path_buf());
    let mut cache = CACHE.get_or_init(Default::default).lock().unwrap_or_else(|e| e.into_inner());
    cache.retain(|(_, w)| w.strong_count() > 0);
    if let Some(s) = cache.iter().find(|(k, _)| *k == key).and_then(|(_, w)| w.upgrade()) {
        return Ok(s);
    }
    let net = Arc::new(TriangleNet::load(weights)?);
    let models = net.classes().iter().map(|id| lib.load(id).map(Arc::new)).collect::<crate::Result<_>>()?;
    let support = Arc::new(SupportSet::new(net, models)?);
    cache.push((key, Arc::downgrade(&support)));
    Ok(support)
}

/// The grasp attempt as the dict `info["grasp_attempt"]` holds.
pub(super) fn grasp_attempt_dict<'py>(py: Python<'py>, a: &GraspAttempt) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("source", a.source.name())?;
    d.set_item("cloud_points", a.cloud_points)?;
    d.set_item("candidates", a.candidates)?;
    d.set_item("grasp", a.grasp.clone().map(|inner| PyGrasp { inner }))?;
    d.set_item("collides", a.collides)?;
    d.set_item("trial", a.trial.clone().map(|inner| PyTrialResult { inner }))?;
    d.set_item("table_trial", a.table_trial.clone().map(|inner| PyTableTrialResult { inner }))?;
    d.set_item("failure", a.failure.clone())?;
    d.set_item("success", a.success())?;
    d.set_item("recognised", a.recognised.clone())?;
    Ok(d)
}

impl ExploreCore {
    /// The Rust env.
    pub(super) fn env(&self) -> &ExploreEnv {
        &self.env
    }
}

#[pymethods]
impl ExploreCore {
    /// `objects` holds YCB ids (looked up in `ycb_dir`) and/or `Mesh` objects;
    /// `classifier_weights` (a Triangle-Net safetensors file) is needed by `reward="recognition"`.
    #[new]
    #[pyo3(signature = (objects, ycb_dir=None, action_mode="poke", reward=None, probe_radius=0.005,
        max_touches=32, n_max=256, max_offset=0.02, random_rotation=true, workspace_radius=None,
        max_step=0.01, coverage_radius=0.01, observe_variance=true, variance_grid=16,
        observe_probabilities=false, grasp_source="ugpis", classifier_weights=None, confidence_threshold=None, contact_noise=None,
        table=false, movable=false, table_friction=0.5, touch_force=0.5, touch_depth=0.002,
        recognition_rule="lowest_loss", ugpis_sheet="void"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        objects: &Bound<'_, PyList>,
        ycb_dir: Option<PathBuf>,
        action_mode: &str,
        reward: Option<&Bound<'_, PyAny>>,
        probe_radius: f64,
        max_touches: usize,
        n_max: usize,
        max_offset: f64,
        random_rotation: bool,
        workspace_radius: Option<f64>,
        max_step: f64,
        coverage_radius: f64,
        observe_variance: bool,
        variance_grid: usize,
        observe_probabilities: bool,
        grasp_source: &str,
        classifier_weights: Option<PathBuf>,
        confidence_threshold: Option<f64>,
        contact_noise: Option<(f64, f64, f64)>,
        table: bool,
        movable: bool,
        table_friction: f64,
        touch_force: f64,
        touch_depth: f64,
        recognition_rule: &str,
        ugpis_sheet: &str,
    ) -> PyResult<Self> {
        if movable && !table {
            return Err(invalid_arg!(
                "movable=True needs table=True: the object rests on the table it slides on"
            )
            .into());
        }
        let table = table.then_some(TableOptions {
            friction: table_friction,
            push: movable.then_some(TouchPush { force: touch_force, depth: touch_depth }),
        });
        let sensor_noise =
            contact_noise.map_or_else(SensorNoise::default, |(position, degrees, miss_rate)| SensorNoise {
                position,
                normal: degrees.to_radians(),
                miss_rate,
            });
        let config = ExploreConfig {
            action_mode: ActionMode::parse(action_mode)?,
            reward: match reward {
                Some(r) => reward_spec(r)?,
                None => RewardSpec::single(RewardKind::Coverage),
            },
            probe_radius,
            max_touches,
            n_max,
            max_offset,
            random_rotation,
            workspace_radius,
            max_step,
            coverage_radius,
            observe_variance,
            variance_grid,
            observe_probabilities,
            grasp: GraspPlanParams {
                source: GraspSource::parse(grasp_source)?,
                selection: Selection::parse(recognition_rule)?,
                ugpis: UgpisParams { sheet: Sheet::parse(ugpis_sheet)?, ..GraspPlanParams::default().ugpis },
                ..Default::default()
            },
            confidence_threshold,
            sensor_noise,
            table,
            ..Default::default()
        };
        config.validate()?;
        let plans_on_models =
            config.reward.has(RewardKind::Grasp) && config.grasp.source == GraspSource::Model;
        let library = ycb_dir.map(YcbLibrary::new).transpose()?;
        let classifier = match (config.needs_classifier(), &classifier_weights) {
            (true, Some(path)) => Some(Arc::new(TriangleNet::load(path)?)),
            _ => None,
        };
        // grasp_source="model": one CAD model per class of the classifier, from the YCB library.
        let support = match (plans_on_models, &classifier_weights, &library) {
            (false, _, _) => None,
            (true, None, _) => {
                return Err(invalid_arg!("grasp_source=\"model\" needs classifier_weights").into())
            }
            (true, _, None) => return Err(invalid_arg!("grasp_source=\"model\" needs ycb_dir").into()),
            (true, Some(path), Some(lib)) => Some(detached(py, || shared_support_set(path, lib))?),
        };
        let mut assets: Vec<Arc<ObjectAssets>> = Vec::new();
        let mut ids = Vec::new();
        for item in objects.iter() {
            if let Ok(id) = item.extract::<String>() {
                let lib = library.as_ref().ok_or_else(|| {
                    PyTypeError::new_err("YCB ids need ycb_dir (fistd.objects finds it for you)")
                })?;
                assets.push(detached(py, || ycb_assets(lib, &id, coverage_radius))?);
                ids.push(id);
            } else if let Ok(mesh) = item.cast::<PyMesh>() {
                let m = mesh.get();
                assets.push(Arc::new(ObjectAssets::new((*m.model).clone(), coverage_radius)?));
                ids.push(m.model.name.clone());
            } else {
                return Err(PyTypeError::new_err(format!(
                    "objects must be YCB ids (str) or fistd.objects.Mesh, got {}",
                    item.get_type().name()?
                )));
            }
        }
        let mut env = ExploreEnv::with_classifier(config, assets, classifier)?;
        if let Some(s) = support {
            env = env.with_support_set(s);
        }
        Ok(Self { env, ids })
    }

    /// The candidate object ids, in index order.
    #[getter]
    fn object_ids(&self) -> Vec<String> {
        self.ids.clone()
    }

    /// The action length.
    #[getter]
    fn action_dim(&self) -> usize {
        self.env.config().action_mode.action_dim()
    }

    /// The workspace sphere radius (m); it is centred at the world origin.
    #[getter]
    fn workspace_radius(&self) -> f64 {
        self.env.workspace_radius()
    }

    /// `[(key, shape, low, high)]` of the observation dictionary.
    fn observation_specs(&self) -> Vec<(&'static str, Vec<usize>, f32, f32)> {
        self.env.observation_specs().iter().map(|s| (s.key.name(), s.shape.clone(), s.low, s.high)).collect()
    }

    /// Starts an episode with candidate `object` and pose seed `seed`; returns the observation.
    fn reset<'py>(&mut self, py: Python<'py>, object: usize, seed: u64) -> PyResult<Bound<'py, PyDict>> {
        let env = &mut self.env;
        // A reset runs no parallel code: no hand-off to the thread pool needed.
        let obs = py.detach(|| env.reset(object, seed))?;
        observation_dict(py, &self.env, obs)
    }

    /// One step: `(observation, reward, terminated, truncated)`.
    /// One step; `mode` (`"poke"` or `"move"`) reads the action in that mode instead of the
    /// env's own (mixed episodes: `TactileExploreEnv.step_as`).
    #[pyo3(signature = (action, mode=None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: Vec<f64>,
        mode: Option<&str>,
    ) -> PyResult<(Bound<'py, PyDict>, f64, bool, bool)> {
        let mode = match mode {
            Some(m) => ActionMode::parse(m)?,
            None => self.env.config().action_mode,
        };
        let env = &mut self.env;
        // The GIL is released: a step with the grasp reward's trial takes up to a second or so.
        let out = if env.next_step_may_run_parallel() {
            detached(py, || env.step_as(mode, &action))
        } else {
            // Sequential where it is called: an inner parallel region here would reach for
            // rayon's global pool, which a forked child cannot use.
            py.detach(|| crate::parallel::sequential(|| env.step_as(mode, &action)))
        }?;
        Ok((observation_dict(py, &self.env, out.observation)?, out.reward, out.terminated, out.truncated))
    }

    /// `(object_id, object_pose[7], n_contacts, coverage)` of the current episode.
    fn info(&self) -> PyResult<(String, [f64; 7], usize, f64)> {
        let (i, p) = self.env.object()?;
        let n = self.env.tactile_cloud()?.contacts.len();
        Ok((self.ids[i].clone(), pose::to_array(&p), n, self.env.coverage()?))
    }

    /// `(table_height, object_displacement)`: the table top's height (m, world z; None without a
    /// table) and how far the object's centre has moved since reset (m).
    fn table_state(&self) -> PyResult<(Option<f64>, f64)> {
        Ok((self.env.table_height()?, self.env.object_displacement()?))
    }

    /// After the last step with `reward="grasp"`: a dict with `source`, `cloud_points`,
    /// `candidates`, `grasp` (a `Grasp` or None), `collides`, `trial` (a `TrialResult` or None),
    /// `failure` (why there was no trial, or None) and `recognised` (with `grasp_source="model"`:
    /// the support-set object planned on, None when uGPIS was); None before.
    fn grasp_attempt<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        match self.env.grasp_attempt()? {
            Some(a) => Ok(Some(grasp_attempt_dict(py, a)?)),
            None => Ok(None),
        }
    }

    /// The current episode as an `(H, W, 3)` uint8 image; `options` as `render_options`.
    #[pyo3(signature = (options=None))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        options: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        let opts = super::render::render_options(options)?;
        super::render::frame(py, &self.env, &opts)
    }

    /// Touches (steps) taken this episode.
    fn touches(&self) -> PyResult<usize> {
        Ok(self.env.touches()?)
    }

    /// With a classifier (a recognition term in the reward): `(confidence in the true object,
    /// [(id, probability)] top 5, rank of the true object: 0 = recognised, < 5 = in the top 5;
    /// ties count against it)`.
    fn recognition(&self) -> PyResult<Option<RecognitionInfo>> {
        Ok(self.env.recognition()?.map(|v| (v.confidence, v.top5, v.rank)))
    }

    /// The reward as the env computes it: `[(term, weight)]`.
    fn reward_terms(&self) -> Vec<(&'static str, f64)> {
        self.env.config().reward.terms().iter().map(|(k, w)| (k.name(), *w)).collect()
    }

    /// `n` new envs with this one's configuration, objects, classifier and support set (shared),
    /// stepped together: the native half of `TactileExploreVectorEnv`.
    fn batch(&self, n: usize) -> PyResult<ExploreBatchCore> {
        crate::ensure_arg!((1..=4096).contains(&n), "num_envs must be in 1..=4096, got {n}");
        let batch = ExploreBatch::new((0..n).map(|_| self.env.spawn()).collect())?;
        Ok(ExploreBatchCore { batch, ids: self.ids.clone() })
    }

    /// A new env with the same configuration and shared assets, and no episode (what
    /// `copy.copy(env)` makes).
    fn spawn(&self) -> Self {
        Self { env: self.env.spawn(), ids: self.ids.clone() }
    }

    /// Everything sensed so far, world metres: `points`, `normals` (N, 3) and `free` (M, 3).
    fn tactile_cloud<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.env.tactile_cloud()?;
        let d = PyDict::new(py);
        d.set_item("points", rows_f64(py, c.contacts.iter().map(|k| k.point.into())))?;
        d.set_item("normals", rows_f64(py, c.contacts.iter().map(|k| k.normal.into())))?;
        d.set_item("free", rows_f64(py, c.free.iter().map(|p| (*p).into())))?;
        Ok(d)
    }

    /// The points the variance observation is conditioned on, world metres: `contacts` (N, 3)
    /// and `free` (M, 3), the free-space points kept after thinning; None without the variance.
    fn variance_points<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(v) = self.env.variance_state()? else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("contacts", rows_f64(py, v.contacts().iter().copied()))?;
        d.set_item("free", rows_f64(py, v.free_points().iter().copied()))?;
        Ok(Some(d))
    }

    /// Casts rays against the current object: distances (inf on a miss) and unit normals facing
    /// the ray origins (zero on a miss). `directions` need not be unit.
    fn cast_rays<'py>(
        &self,
        py: Python<'py>,
        origins: PyReadonlyArray2<'py, f64>,
        directions: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
    ) -> PyResult<RayHits<'py>> {
        let (o, d) = (points_from("origins", &origins)?, vectors_from("directions", &directions)?);
        crate::ensure_arg!(
            o.len() == d.len(),
            "origins and directions must have the same length, got {} and {}",
            o.len(),
            d.len()
        );
        let world = self.env.world()?;
        let (dist, normals): (Vec<f64>, Vec<[f64; 3]>) = detached(py, || {
            o.iter()
                .zip(&d)
                .map(|(o, d)| {
                    let u = d.try_normalize(1e-12).unwrap_or_else(nalgebra::Vector3::zeros);
                    match world.cast_ray(o, &u, max_distance) {
                        Some((t, n)) => (t, n.into()),
                        None => (f64::INFINITY, [0.0; 3]),
                    }
                })
                .unzip()
        });
        Ok((PyArray1::from_vec(py, dist), rows_f64(py, normals.into_iter())))
    }

    /// Casts the probe sphere along rays: the travelled distance to first touch (inf on a miss).
    fn cast_spheres<'py>(
        &self,
        py: Python<'py>,
        origins: PyReadonlyArray2<'py, f64>,
        directions: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (o, d) = (points_from("origins", &origins)?, vectors_from("directions", &directions)?);
        crate::ensure_arg!(
            o.len() == d.len(),
            "origins and directions must have the same length, got {} and {}",
            o.len(),
            d.len()
        );
        let world = self.env.world()?;
        let dist: Vec<f64> = detached(py, || {
            o.iter()
                .zip(&d)
                .map(|(o, d)| {
                    let u = d.try_normalize(1e-12).unwrap_or_else(nalgebra::Vector3::zeros);
                    world.cast_probe(o, &u, max_distance).unwrap_or(f64::INFINITY)
                })
                .collect()
        });
        Ok(PyArray1::from_vec(py, dist))
    }
}
