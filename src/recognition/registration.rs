//! Rigid registration with scale (Section III-A): the tactile cloud (source) is aligned to a
//! support-set model (target) by ICP whose M-step is Umeyama's similarity estimate, restarted
//! from many initial rotations; the best restart by the Eq. 1 loss wins.
//!
//! Eq. 1: `L = (1/N) Σ_i min_j |s R x_i + t - y_j|²`, the mean squared nearest-neighbour distance
//! from the transformed tactile points `x_i` to the model points `y_j` (metres²).
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::geometry::sampling::sample_surface;
use crate::geometry::TriMesh;
use crate::rng::Rng;
use crate::{ensure_arg, FistdError, Result};

/// A registration target: model points in the object frame behind a k-d tree.
pub struct ModelCloud {
    points: Vec<[f64; 3]>,
    tree: ImmutableKdTree<f64, 3>,
    centroid: Point3<f64>,
    radius: f64,
}

impl std::fmt::Debug for ModelCloud {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelCloud").field("points", &self.points.len()).finish()
    }
}

impl ModelCloud {
    /// A target from explicit points (at least one, finite).
    pub fn from_points(points: Vec<[f64; 3]>) -> Result<Self> {
        ensure_arg!(!points.is_empty(), "a registration target needs at least one point");
        ensure_arg!(points.iter().flatten().all(|x| x.is_finite()), "target points must be finite");
        let tree = ImmutableKdTree::<f64, 3>::new_from_slice(&points)
            .map_err(|e| FistdError::Numerical(format!("k-d tree construction failed: {e:?}")))?;
        let mut c = Vector3::zeros();
        for p in &points {
            c += Vector3::from(*p);
        }
        let centroid = Point3::from(c / points.len() as f64);
        let radius = points.iter().map(|p| (Vector3::from(*p) - centroid.coords).norm()).fold(0.0, f64::max);
        Ok(Self { points, tree, centroid, radius })
    }

    /// A target from a mesh: its vertices plus `extra_samples` area-uniform surface points
    /// (which fill large triangles), drawn with a fixed seed.
    pub fn from_mesh(mesh: &TriMesh, extra_samples: usize) -> Result<Self> {
        let mut pts: Vec<[f64; 3]> = mesh.vertices().iter().map(|v| [v.x, v.y, v.z]).collect();
        let (s, _) = sample_surface(mesh, extra_samples, &mut Rng::new(0x5eed));
        pts.extend(s.iter().map(|v| [v.x, v.y, v.z]));
        Self::from_points(pts)
    }

    /// The model points.
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points
    }

    /// Nearest model point to `q` and the squared distance.
    pub fn nearest(&self, q: &Point3<f64>) -> (Point3<f64>, f64) {
        let nn = self.tree.query(&[q.x, q.y, q.z]).nearest_one::<SquaredEuclidean<f64>>().execute();
        let p = self.points[nn.item as usize];
        (Point3::new(p[0], p[1], p[2]), nn.distance)
    }

    /// Eq. 1 for `source` mapped by `x -> s R x + t`.
    pub fn loss(&self, source: &[Point3<f64>], sim: &Similarity) -> f64 {
        source.iter().map(|p| self.nearest(&sim.apply(p)).1).sum::<f64>() / source.len().max(1) as f64
    }
}

/// `x -> scale · (rotation x) + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    /// The rigid part (rotation, translation).
    pub isometry: Isometry3<f64>,
    /// The uniform scale.
    pub scale: f64,
}

impl Similarity {
    /// Applies the map to a point.
    pub fn apply(&self, p: &Point3<f64>) -> Point3<f64> {
        let r = self.isometry.rotation * (p.coords * self.scale);
        Point3::from(r + self.isometry.translation.vector)
    }

    /// Row-major 4×4 matrix `[[sR, t], [0, 1]]`.
    pub fn matrix(&self) -> [[f64; 4]; 4] {
        let r = self.isometry.rotation.to_rotation_matrix().into_inner() * self.scale;
        let t = self.isometry.translation.vector;
        [
            [r[(0, 0)], r[(0, 1)], r[(0, 2)], t.x],
            [r[(1, 0)], r[(1, 1)], r[(1, 2)], t.y],
            [r[(2, 0)], r[(2, 1)], r[(2, 2)], t.z],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

/// Umeyama (1991): the similarity minimising `Σ |s R p_i + t - q_i|²`, with `s` clamped to
/// `scale_range` (the rotation does not depend on `s`; the translation is recomputed).
pub fn umeyama(p: &[Point3<f64>], q: &[Point3<f64>], scale_range: (f64, f64)) -> Similarity {
    let n = p.len().max(1) as f64;
    let mp = p.iter().fold(Vector3::zeros(), |a, x| a + x.coords) / n;
    let mq = q.iter().fold(Vector3::zeros(), |a, x| a + x.coords) / n;
    let mut cov = Matrix3::zeros();
    let mut var = 0.0;
    for (a, b) in p.iter().zip(q) {
        let (da, db) = (a.coords - mp, b.coords - mq);
        cov += db * da.transpose();
        var += da.norm_squared();
    }
    cov /= n;
    var /= n;
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (u.determinant() * vt.determinant()) < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let trace: f64 = (0..3).map(|i| svd.singular_values[i] * d[(i, i)]).sum();
    let s = if var > 1e-300 { trace / var } else { 1.0 };
    let s = s.clamp(scale_range.0, scale_range.1);
    let rot = UnitQuaternion::from_matrix(&r);
    let t = mq - (rot * mp) * s;
    Similarity { isometry: Isometry3::from_parts(Translation3::from(t), rot), scale: s }
}

/// Restarts, iterations and bounds of [`register`].
#[derive(Clone, Debug, PartialEq)]
pub struct RegistrationParams {
    /// Initial rotations (the first is the identity; the rest are uniform draws from `seed`).
    pub restarts: usize,
    /// Source points used in the restart stage (an even stride through the cloud).
    pub coarse_points: usize,
    /// ICP iterations per restart.
    pub coarse_iterations: usize,
    /// Best restarts carried on to refinement.
    pub refine: usize,
    /// Source points used in refinement.
    pub refine_points: usize,
    /// ICP iterations in refinement.
    pub refine_iterations: usize,
    /// Bounds on the scale (the Eq. 1 loss alone would shrink the source onto a patch).
    pub scale_range: (f64, f64),
    /// Seed of the initial rotations.
    pub seed: u64,
    /// Initial translations per rotation: the first aligns the centroids; the others shift the
    /// cloud's centroid by a random offset of up to half the model's radius.
    pub translations: usize,
}

impl Default for RegistrationParams {
    fn default() -> Self {
        Self {
            restarts: 24,
            coarse_points: 32,
            coarse_iterations: 15,
            refine: 4,
            refine_points: 192,
            refine_iterations: 25,
            scale_range: (0.8, 1.25),
            seed: 7,
            translations: 3,
        }
    }
}

/// The result of [`register`]: the map from the tactile frame to the model's object frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Registration {
    /// Tactile → model map.
    pub transform: Similarity,
    /// Eq. 1 on all source points (metres²).
    pub loss: f64,
}

fn stride_subset(src: &[Point3<f64>], k: usize) -> Vec<Point3<f64>> {
    if src.len() <= k {
        return src.to_vec();
    }
    (0..k).map(|i| src[i * src.len() / k]).collect()
}

fn icp(
    src: &[Point3<f64>],
    target: &ModelCloud,
    mut sim: Similarity,
    iters: usize,
    sr: (f64, f64),
) -> (Similarity, f64) {
    let mut matched = vec![Point3::origin(); src.len()];
    let mut last = f64::INFINITY;
    for _ in 0..iters {
        let mut loss = 0.0;
        for (m, p) in matched.iter_mut().zip(src) {
            let (q, d) = target.nearest(&sim.apply(p));
            *m = q;
            loss += d;
        }
        loss /= src.len() as f64;
        let converged = last.is_finite() && last - loss <= 1e-6 * last;
        last = loss;
        if converged {
            break;
        }
        sim = umeyama(src, &matched, sr);
    }
    (sim, last)
}

/// Registers `source` (the tactile cloud, any frame) to `target` with scale, from
/// `params.restarts` initial rotations (each starting with the centroids aligned). The restarts
/// run rigid ICP (scale 1: a free scale lets bad starts shrink onto a patch); the best
/// `params.refine` of them are refined with the scale free within `params.scale_range`.
pub fn register(
    source: &[Point3<f64>],
    target: &ModelCloud,
    params: &RegistrationParams,
) -> Result<Registration> {
    ensure_arg!(source.len() >= 3, "registration needs at least 3 source points, got {}", source.len());
    ensure_arg!(params.restarts >= 1 && params.refine >= 1, "restarts and refine must be at least 1");
    ensure_arg!(
        params.scale_range.0 > 0.0 && params.scale_range.0 <= params.scale_range.1,
        "scale_range must satisfy 0 < lo <= hi, got {:?}",
        params.scale_range
    );
    let sr = params.scale_range;
    let coarse = stride_subset(source, params.coarse_points);
    let fine = stride_subset(source, params.refine_points);
    let c = Point3::from(source.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / source.len() as f64);
    let mut rng = Rng::new(params.seed);
    let mut starts: Vec<Similarity> = Vec::with_capacity(params.restarts * params.translations.max(1));
    for k in 0..params.restarts {
        let rot = if k == 0 { UnitQuaternion::identity() } else { rng.rotation() };
        for j in 0..params.translations.max(1) {
            let shift = if j == 0 { Vector3::zeros() } else { rng.in_ball(0.5 * target.radius) };
            let t = target.centroid.coords + shift - rot * c.coords;
            starts
                .push(Similarity { isometry: Isometry3::from_parts(Translation3::from(t), rot), scale: 1.0 });
        }
    }
    let mut scored: Vec<(Similarity, f64)> =
        starts.drain(..).map(|s| icp(&coarse, target, s, params.coarse_iterations, (1.0, 1.0))).collect();
    scored.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut best: Option<Registration> = None;
    for (s, _) in scored.into_iter().take(params.refine) {
        let (s, _) = icp(&fine, target, s, params.refine_iterations, sr);
        let loss = target.loss(source, &s);
        if best.is_none_or(|b| loss < b.loss) {
            best = Some(Registration { transform: s, loss });
        }
    }
    Ok(best.expect("refine >= 1"))
}

/// [`register`] against several targets in parallel.
pub fn register_all(
    source: &[Point3<f64>],
    targets: &[&ModelCloud],
    params: &RegistrationParams,
) -> Result<Vec<Registration>> {
    targets.par_iter().map(|t| register(source, t, params)).collect()
}
