//! Training clouds with the sparsity and the sampling of the env's own episodes: the classifier
//! that turns an episode into the recognition reward must be good on what an episode makes — one
//! contact per poke, a few to a few hundred contacts, concave and hidden parts missed as the
//! probe misses them — not only on Alg. 1's dense 512-point patches.
//!
//! A sample is a real episode of the env ([`ExploreEnv`]: the same probe, workspace and poses)
//! driven by one of the scripted sampling patterns below for a drawn touch budget. Its triplets
//! are drawn exactly as the env's incremental classifier draws them (each touch's new points
//! paired with points seen so far), so the pooled feature the network trains on is the one it
//! will see in the env. Episodes are simulated in parallel; a 64-touch episode costs ~2 ms.
use std::f64::consts::PI;

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use super::descriptor::{descriptors, sample_triplets, DESCRIPTOR_LEN};
use crate::env::{action::across, ExploreEnv, ObservationKey};
use crate::rng::Rng;
use crate::{ensure_arg, Result};

/// How an episode touches (mirrors the scripted policies of `fistd.policies`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pattern {
    /// Pokes from evenly spread sides (a Fibonacci lattice, randomly rotated) through the centre.
    Spread,
    /// Uniformly random poke actions (many miss).
    Random,
    /// Random sides, aim offsets small and normally spread: a poker that aims at the object.
    Aimed,
    /// Pokes from one half-space only (the side a person reaches from), aimed near the centre.
    OneSide,
    /// A few regions of interest touched repeatedly: sides drawn around 2–4 cluster directions.
    Clustered,
    /// Continuous strokes with the move primitive: pushed inwards while sliding along a tangent
    /// that turns every few steps (Fig. 1(c)).
    Strokes,
}

impl Pattern {
    /// Every pattern, in a fixed order.
    pub const ALL: [Pattern; 6] = [
        Pattern::Spread,
        Pattern::Random,
        Pattern::Aimed,
        Pattern::OneSide,
        Pattern::Clustered,
        Pattern::Strokes,
    ];

    /// The pattern's name.
    pub fn name(self) -> &'static str {
        match self {
            Pattern::Spread => "spread",
            Pattern::Random => "random",
            Pattern::Aimed => "aimed",
            Pattern::OneSide => "one_side",
            Pattern::Clustered => "clustered",
            Pattern::Strokes => "strokes",
        }
    }

    /// Parses a name.
    pub fn parse(s: &str) -> Result<Self> {
        Self::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| {
            crate::invalid_arg!(
                "unknown sampling pattern {s:?}; valid: {}",
                Self::ALL.map(|p| format!("{:?}", p.name())).join(", ")
            )
        })
    }
}

/// One simulated episode's contacts, in arrival order, and how many each touch brought.
#[derive(Clone, Debug, Default)]
pub struct EpisodeCloud {
    /// Contact points (world frame).
    pub points: Vec<Point3<f64>>,
    /// Their normals.
    pub normals: Vec<Vector3<f64>>,
    /// Contacts per touch.
    pub per_touch: Vec<usize>,
}

/// The unit vector of poke action components `(a0, a1)` (the approach side).
fn side_action(u: &Vector3<f64>) -> (f64, f64) {
    (u.y.atan2(u.x) / PI, u.z.clamp(-1.0, 1.0).asin() / (0.5 * PI))
}

/// A poke action from side `u` (unit) whose line passes `offset` (workspace units, across `u`).
fn poke_through(u: &Vector3<f64>, offset: &Vector3<f64>) -> [f64; 4] {
    let (a0, a1) = side_action(u);
    // The env decodes the side from (a0, a1); rebuild it so the aim frame is the env's.
    let side = crate::env::action::spherical(PI * a0, 0.5 * PI * a1);
    let (e1, e2) = across(&side);
    let s = crate::env::action::AIM_SHARE;
    [a0, a1, offset.dot(&e1) / s, offset.dot(&e2) / s]
}

fn fibonacci(n: usize) -> Vec<Vector3<f64>> {
    let golden = PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let az = i as f64 * golden;
            Vector3::new(r * az.cos(), r * az.sin(), z)
        })
        .collect()
}

/// Runs one episode of `budget` touches on the env's candidate `object` with `pattern`
/// (`poke` must be in poke mode, `stroke` in move mode).
pub fn simulate(
    poke: &mut ExploreEnv,
    stroke: &mut ExploreEnv,
    object: usize,
    pattern: Pattern,
    budget: usize,
    rng: &mut Rng,
) -> Result<EpisodeCloud> {
    ensure_arg!(budget >= 1, "the touch budget must be at least 1");
    let env = if pattern == Pattern::Strokes { stroke } else { poke };
    ensure_arg!(
        env.config().max_touches >= budget,
        "the env's max_touches ({}) is below the budget {budget}",
        env.config().max_touches
    );
    let mut obs = env.reset(object, rng.next_u64())?;
    let mut out = EpisodeCloud::default();
    let rotation = rng.rotation();
    let spread: Vec<Vector3<f64>> = fibonacci(budget).into_iter().map(|d| rotation * d).collect();
    let aim_sigma = rng.uniform_range(0.0, 0.25);
    let hemisphere = rng.on_sphere();
    let clusters: Vec<Vector3<f64>> = (0..2 + rng.below(3)).map(|_| rng.on_sphere()).collect();
    let mut tangent = rng.on_sphere();
    let mut order: Vec<usize> = (0..budget).collect();
    for i in (1..budget).rev() {
        order.swap(i, rng.below(i + 1));
    }
    let mut seen_before = 0;
    for t in 0..budget {
        let action: Vec<f64> = match pattern {
            Pattern::Spread => poke_through(&spread[order[t]], &Vector3::zeros()).to_vec(),
            Pattern::Random => (0..4).map(|_| rng.uniform_range(-1.0, 1.0)).collect(),
            Pattern::Aimed | Pattern::OneSide | Pattern::Clustered => {
                let u = match pattern {
                    Pattern::Aimed => rng.on_sphere(),
                    Pattern::OneSide => {
                        let u = rng.on_sphere();
                        if u.dot(&hemisphere) < 0.0 {
                            -u
                        } else {
                            u
                        }
                    }
                    _ => {
                        let c = clusters[rng.below(clusters.len())];
                        (c + rng.on_sphere() * 0.35).normalize()
                    }
                };
                let (e1, e2) = across(&u);
                let off = e1 * (rng.normal() * aim_sigma) + e2 * (rng.normal() * aim_sigma);
                poke_through(&u, &off).to_vec()
            }
            Pattern::Strokes => {
                let p = obs.get(ObservationKey::Probe).unwrap_or(&[0.0, 0.0, 1.0]);
                let p = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let inward = -p.try_normalize(1e-9).unwrap_or_else(Vector3::z);
                if t % 12 == 0 {
                    tangent = rng.on_sphere();
                }
                let tan = (tangent - inward * tangent.dot(&inward)).try_normalize(1e-9).unwrap_or(tangent);
                (inward * 0.6 + tan * 0.8).iter().copied().collect()
            }
        };
        let step = env.step(&action)?;
        obs = step.observation;
        let cloud = env.tactile_cloud()?;
        let new = &cloud.contacts[seen_before..];
        out.points.extend(new.iter().map(|c| c.point));
        out.normals.extend(new.iter().map(|c| c.normal));
        out.per_touch.push(new.len());
        seen_before = cloud.contacts.len();
        if step.truncated || step.terminated {
            break;
        }
    }
    Ok(out)
}

/// The triplets the env's incremental classifier draws for `cloud` (each touch's new points
/// paired with all points so far; nothing before the third point), from `seed`.
pub fn episode_triplets(cloud: &EpisodeCloud, per_point: usize, seed: u64) -> Vec<[u32; 3]> {
    let mut rng = Rng::new(seed);
    let (mut n, mut described) = (0, 0);
    let mut out = Vec::new();
    for &k in &cloud.per_touch {
        n += k;
        if n >= 3 && described < n {
            out.extend(sample_triplets(described, n, per_point, &mut rng));
            described = n;
        }
    }
    out
}

/// What a batch of training samples is made of.
#[derive(Clone, Debug)]
pub struct SampleSpec {
    /// Patterns to draw from (uniformly).
    pub patterns: Vec<Pattern>,
    /// Touch budgets are drawn log-uniformly in this inclusive range.
    pub budget: (usize, usize),
    /// Triplets per point (the network's).
    pub per_point: usize,
    /// Descriptors per sample: more are subsampled, fewer padded by repetition (max pooling is
    /// unchanged by repeats).
    pub max_triplets: usize,
    /// Whether distances are scale-normalised (the network's).
    pub scale_invariant: bool,
}

/// A batch: descriptors `(n, max_triplets, 24)` row-major, labels (candidate index), and each
/// sample's contact count, pattern and budget.
pub struct SampleBatch {
    /// Descriptors, `n · max_triplets · 24` floats.
    pub descriptors: Vec<f32>,
    /// The candidate object of each sample.
    pub labels: Vec<usize>,
    /// Contacts in each sample.
    pub contacts: Vec<usize>,
    /// Pattern of each sample.
    pub patterns: Vec<Pattern>,
    /// Touch budget of each sample.
    pub budgets: Vec<usize>,
}

/// `labels.len()` samples, sample `i` an episode on candidate `labels[i]`, simulated in parallel
/// on envs spawned from `poke` and `stroke` (the same candidates, poke and move mode). A sample
/// whose episode made fewer than 3 contacts is redrawn with another episode (up to 20 times,
/// then it is an error naming the object: the probe cannot find it).
pub fn sample_batch(
    poke: &ExploreEnv,
    stroke: &ExploreEnv,
    labels: &[usize],
    spec: &SampleSpec,
    seed: u64,
) -> Result<SampleBatch> {
    ensure_arg!(!spec.patterns.is_empty(), "at least one sampling pattern is needed");
    ensure_arg!(
        spec.budget.0 >= 1 && spec.budget.0 <= spec.budget.1,
        "the budget range must be 1 <= low <= high, got {:?}",
        spec.budget
    );
    ensure_arg!(spec.max_triplets >= 1 && spec.per_point >= 1, "max_triplets and per_point must be >= 1");
    let n_objects = poke.objects().len();
    ensure_arg!(labels.iter().all(|&l| l < n_objects), "labels must index the env's {n_objects} candidates");
    let t = spec.max_triplets;
    type One = (Vec<f32>, usize, Pattern, usize);
    let results: Vec<Result<One>> = crate::parallel::install(|| {
        labels
            .par_iter()
            .enumerate()
            .map_init(
                || (poke.spawn(), stroke.spawn()),
                |(pe, se), (i, &label)| {
                    let mut rng = Rng::new(seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(i as u64 + 1)));
                    for _ in 0..20 {
                        let pattern = spec.patterns[rng.below(spec.patterns.len())];
                        let (lo, hi) = (spec.budget.0 as f64, spec.budget.1 as f64);
                        let budget = (lo.ln() + rng.uniform() * (hi.ln() - lo.ln())).exp().round() as usize;
                        let budget = budget.clamp(spec.budget.0, spec.budget.1);
                        let cloud = simulate(pe, se, label, pattern, budget, &mut rng)?;
                        if cloud.points.len() < 3 {
                            continue;
                        }
                        let mut tri = episode_triplets(&cloud, spec.per_point, rng.next_u64());
                        // Keep at most t, chosen uniformly; pad by repetition to exactly t.
                        for j in 0..tri.len().min(t) {
                            let k = j + rng.below(tri.len() - j);
                            tri.swap(j, k);
                        }
                        tri.truncate(t);
                        let base = tri.len();
                        for j in 0..t - base {
                            tri.push(tri[j % base]);
                        }
                        let d = descriptors(&cloud.points, &cloud.normals, &tri, spec.scale_invariant)?;
                        return Ok((d, cloud.points.len(), pattern, budget));
                    }
                    Err(crate::invalid_arg!(
                        "20 episodes on {:?} made fewer than 3 contacts each; is the object in the workspace?",
                        pe.objects()[label].model.name
                    ))
                },
            )
            .collect()
    });
    let mut batch = SampleBatch {
        descriptors: Vec::with_capacity(labels.len() * t * DESCRIPTOR_LEN),
        labels: labels.to_vec(),
        contacts: Vec::with_capacity(labels.len()),
        patterns: Vec::with_capacity(labels.len()),
        budgets: Vec::with_capacity(labels.len()),
    };
    for r in results {
        let (d, c, p, b) = r?;
        batch.descriptors.extend_from_slice(&d);
        batch.contacts.push(c);
        batch.patterns.push(p);
        batch.budgets.push(b);
    }
    Ok(batch)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_triplets_follow_the_incremental_classifier() {
        // Touches of 1, 1, 2, 0, 3 points: nothing until the third point, then each touch's new
        // points, partners among everything so far.
        let cloud = EpisodeCloud { per_touch: vec![1, 1, 2, 0, 3], ..Default::default() };
        let t = episode_triplets(&cloud, 2, 7);
        let mut rng = Rng::new(7);
        let mut want = sample_triplets(0, 4, 2, &mut rng);
        want.extend(sample_triplets(4, 7, 2, &mut rng));
        assert_eq!(t, want);
        assert_eq!(t.len(), 14);
    }

    #[test]
    fn poke_through_inverts_the_action_decoding() {
        let mut rng = Rng::new(3);
        for _ in 0..100 {
            let u = rng.on_sphere();
            let (e1, e2) = across(&u);
            let off = e1 * rng.uniform_range(-0.5, 0.5) + e2 * rng.uniform_range(-0.5, 0.5);
            let a = poke_through(&u, &off);
            let m = crate::env::action::poke(&a, &Point3::origin(), 1.0);
            assert!((m.direction + u).norm() < 1e-9);
            // The poke line passes through the offset point.
            let q = Point3::from(off);
            let w = q - m.start;
            assert!((w - m.direction * w.dot(&m.direction)).norm() < 1e-9);
        }
    }
}
