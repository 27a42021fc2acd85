//! Recognition against the support set (Section III-A, the left branch of Fig. 2): Triangle-Net
//! ranks the support set's objects, the top `k` are registered to the tactile cloud with scale
//! (Eq. 1), and the lowest loss is accepted when it is below a calibrated threshold — the
//! object is then known, with its pose, and grasps can be planned on its CAD model.
use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use super::classifier::TriangleNet;
use super::registration::{register, ModelCloud, RegistrationParams, Similarity};
use crate::error::Result;
use crate::objects::ObjectModel;
use crate::rng::Rng;
use crate::{ensure_arg, invalid_arg};

/// Loss below which a registration counts as a recognition, calibrated on 216 fresh tactile
/// observations (docs/recognition.md; `fistd.recognition.DEFAULT_LOSS_THRESHOLD`).
pub const DEFAULT_LOSS_THRESHOLD: f64 = 4.7e-6;
/// Points the classifier sees (Section IV-B: 512, drawn uniformly without replacement).
pub const CLASSIFIER_POINTS: usize = 512;
/// Candidates registered per recognition (Section III-A: the top 5).
pub const DEFAULT_TOP_K: usize = 5;
/// Surface samples added to each model's vertices for registration (as `fistd.Recognizer`).
const TARGET_SAMPLES: usize = 4000;

/// How [`SupportSet::recognize_by`] picks among the registered candidates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Selection {
    /// The lowest Eq. 1 loss (Section III-A).
    LowestLoss,
    /// The highest posterior `ln p_i - n L_i / (2σ²)`: the classifier's probability as the prior,
    /// the registration residuals of the `n` registered points as a Gaussian likelihood of
    /// standard deviation `sigma` (m); as `fistd.Recognizer.hypotheses` (docs/DEVIATIONS.md).
    Posterior { sigma: f64 },
}

impl Selection {
    /// The posterior rule at the residual scale `fistd.Recognizer.hypotheses` uses (3 mm).
    pub const POSTERIOR: Self = Self::Posterior { sigma: 0.003 };

    /// `"lowest_loss"` or `"posterior"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "lowest_loss" => Ok(Self::LowestLoss),
            "posterior" => Ok(Self::POSTERIOR),
            _ => {
                Err(invalid_arg!("unknown recognition rule {name:?}; valid: \"lowest_loss\", \"posterior\""))
            }
        }
    }

    /// The name [`parse`](Self::parse) takes.
    pub fn name(&self) -> &'static str {
        match self {
            Self::LowestLoss => "lowest_loss",
            Self::Posterior { .. } => "posterior",
        }
    }
}

/// The support set: a classifier and one CAD model (with its registration target) per class.
pub struct SupportSet {
    net: Arc<TriangleNet>,
    models: Vec<Arc<ObjectModel>>,
    targets: Vec<ModelCloud>,
    /// Registration settings (the calibrated defaults of `RegistrationParams`).
    pub params: RegistrationParams,
    /// Candidates registered per recognition.
    pub top_k: usize,
    /// Largest Eq. 1 loss accepted as a recognition.
    pub loss_threshold: f64,
}

impl std::fmt::Debug for SupportSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SupportSet").field("classes", &self.net.classes()).finish()
    }
}

/// What [`SupportSet::recognize`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct Recognition {
    /// Index (into the classifier's classes) of the best-registered candidate.
    pub class: usize,
    /// Its id.
    pub object_id: String,
    /// The map from the tactile (world) frame to that model's object frame.
    pub transform: Similarity,
    /// Its Eq. 1 loss.
    pub loss: f64,
    /// Whether the loss is below the threshold (the object counts as recognised).
    pub accepted: bool,
    /// The registered candidates `(class, probability)`, most probable first.
    pub candidates: Vec<(usize, f32)>,
}

impl SupportSet {
    /// `models` must hold one model per class of `net`, named by the class id (any order).
    pub fn new(net: Arc<TriangleNet>, models: Vec<Arc<ObjectModel>>) -> Result<Self> {
        let mut ordered = Vec::with_capacity(net.classes().len());
        for id in net.classes() {
            let m = models.iter().find(|m| &m.name == id).ok_or_else(|| {
                invalid_arg!("the support set has no model for the classifier's class {id:?}")
            })?;
            ordered.push(m.clone());
        }
        let targets = ordered
            .par_iter()
            .map(|m| ModelCloud::from_mesh(&m.mesh, TARGET_SAMPLES))
            .collect::<Result<_>>()?;
        Ok(Self {
            net,
            models: ordered,
            targets,
            params: RegistrationParams::default(),
            top_k: DEFAULT_TOP_K,
            loss_threshold: DEFAULT_LOSS_THRESHOLD,
        })
    }

    /// The classifier.
    pub fn net(&self) -> &Arc<TriangleNet> {
        &self.net
    }

    /// The model of class `class`.
    pub fn model(&self, class: usize) -> &Arc<ObjectModel> {
        &self.models[class]
    }

    /// Classifies the cloud (at most [`CLASSIFIER_POINTS`] of it), registers the `top_k` most
    /// probable models in parallel and returns the lowest loss. Needs at least 3 points.
    pub fn recognize(
        &self,
        points: &[Point3<f64>],
        normals: &[Vector3<f64>],
        seed: u64,
    ) -> Result<Recognition> {
        self.recognize_by(points, normals, seed, Selection::LowestLoss)
    }

    /// [`recognize`](Self::recognize) with the candidate picked by `selection`; the picked
    /// candidate's loss still decides acceptance.
    pub fn recognize_by(
        &self,
        points: &[Point3<f64>],
        normals: &[Vector3<f64>],
        seed: u64,
        selection: Selection,
    ) -> Result<Recognition> {
        ensure_arg!(points.len() == normals.len(), "one normal per point");
        ensure_arg!(points.len() >= 3, "recognition needs at least 3 points, got {}", points.len());
        let keep = subset(points.len(), CLASSIFIER_POINTS, seed);
        let (p, n): (Vec<_>, Vec<_>) = keep.iter().map(|&i| (points[i], normals[i])).unzip();
        let prob = self.net.classify(&p, &n, seed)?;
        let mut order: Vec<usize> = (0..prob.len()).collect();
        order.sort_by(|a, b| prob[*b].total_cmp(&prob[*a]));
        order.truncate(self.top_k.max(1));
        let regs = crate::parallel::install(|| {
            order
                .par_iter()
                .map(|&c| register(&p, &self.targets[c], &self.params))
                .collect::<Result<Vec<_>>>()
        })?;
        let score = |k: usize| match selection {
            Selection::LowestLoss => -regs[k].loss,
            Selection::Posterior { sigma } => {
                (prob[order[k]].max(1e-12) as f64).ln()
                    - p.len() as f64 * regs[k].loss / (2.0 * sigma * sigma)
            }
        };
        let best = (0..regs.len()).max_by(|&a, &b| score(a).total_cmp(&score(b))).expect("top_k >= 1");
        let reg = &regs[best];
        let class = order[best];
        Ok(Recognition {
            class,
            object_id: self.net.classes()[class].clone(),
            transform: reg.transform,
            loss: reg.loss,
            accepted: reg.loss < self.loss_threshold,
            candidates: order.iter().map(|&c| (c, prob[c])).collect(),
        })
    }
}

/// At most `n` of `0..len`, uniform without replacement, in increasing order.
fn subset(len: usize, n: usize, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..len).collect();
    if len > n {
        // Partial Fisher-Yates: the first n places get a uniform n-subset.
        let mut rng = Rng::new(seed);
        for i in 0..n {
            let j = i + rng.below(len - i);
            idx.swap(i, j);
        }
        idx.truncate(n);
        idx.sort_unstable();
    }
    idx
}

/// Maps a model's surface (object frame) into the world through the inverse of a tactile →
/// model similarity `y = s R x + t`: `x = Rᵀ (y − t) / s`, normals `Rᵀ n`.
pub fn model_to_world(
    sim: &Similarity,
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let r = sim.isometry.rotation.inverse();
    let t = sim.isometry.translation.vector;
    let p = points.iter().map(|y| Point3::from(r * (y.coords - t) / sim.scale)).collect();
    let n = normals.iter().map(|v| r * v).collect();
    (p, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, UnitQuaternion};

    #[test]
    fn subset_is_uniform_sorted_and_complete_when_small() {
        assert_eq!(subset(5, 512, 1), vec![0, 1, 2, 3, 4]);
        let s = subset(2000, 512, 3);
        assert_eq!(s.len(), 512);
        assert!(s.windows(2).all(|w| w[0] < w[1]));
        // Uniform: about a quarter of the picks fall in each quarter of the range.
        for q in 0..4 {
            let c = s.iter().filter(|&&i| i / 500 == q).count();
            assert!((96..=160).contains(&c), "quarter {q}: {c}");
        }
    }

    #[test]
    fn model_to_world_inverts_the_similarity() {
        let sim = Similarity {
            isometry: Isometry3::from_parts(
                Vector3::new(0.1, -0.2, 0.05).into(),
                UnitQuaternion::from_euler_angles(0.3, -1.1, 2.0),
            ),
            scale: 1.07,
        };
        let x = [Point3::new(0.01, 0.02, -0.03), Point3::new(-0.05, 0.0, 0.04)];
        let y: Vec<_> = x.iter().map(|p| sim.apply(p)).collect();
        let nrm = [Vector3::new(0.0, 0.6, 0.8), Vector3::new(1.0, 0.0, 0.0)];
        let rn: Vec<_> = nrm.iter().map(|v| sim.isometry.rotation * v).collect();
        let (back, bn) = model_to_world(&sim, &y, &rn);
        for (a, b) in back.iter().zip(&x) {
            assert!((a - b).norm() < 1e-12);
        }
        for (a, b) in bn.iter().zip(&nrm) {
            assert!((a - b).norm() < 1e-12);
        }
    }
}
