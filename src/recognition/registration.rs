//! Rigid registration with scale (Section III-A): the tactile cloud (source) is aligned to a
//! support-set model (target) by ICP whose M-step is Umeyama's similarity estimate, restarted
//! from many initial poses; the best restart by the Eq. 1 loss wins.
//!
//! Eq. 1 of the paper, `L = (1/n) Σ |p - T q|²` over nearest-neighbour pairs, measures the
//! residual in the frame of the tactile cloud `p` (the model `q` is mapped onto it). Here `T⁻¹`
//! is estimated (tactile → model, `x -> s R x + t`), so the loss is computed in the model frame and
//! divided by `s²`: `L = (1/N) Σ_i min_j |s R x_i + t - y_j|² / s²` (metres², tactile frame). In
//! the model frame alone a scale below 1 would shrink the residuals by `s²`, and a large object's
//! cloud shrunk onto a smaller model would win.
//!
//! Speed comes from three things (docs/recognition.md): the restart stage looks nearest model
//! points up in a grid precomputed once per model (an upper bound on the true distance, exact to
//! within the cell's diagonal), starts are pruned by successive halving (hopeless ones stop after
//! a few iterations), and only the few survivors are refined against the exact k-d tree.
use std::sync::OnceLock;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Matrix3, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::geometry::sampling::sample_surface;
use crate::geometry::TriMesh;
use crate::rng::Rng;
use crate::{ensure_arg, FistdError, Result};

/// Cells of a model's nearest-point grid (at most; 2^19 cells of 4 bytes = 2 MiB).
pub const GRID_CELLS: usize = 1 << 19;

/// A box of cubic cells around a model, padded so that clouds hanging over the model's edge
/// still look up their own cell; shared by the nearest-point grids here and in
/// `oriented_registration.rs`. Cells are numbered x fastest, then y, then z.
pub(crate) struct CellBox {
    pub(crate) lo: Vector3<f64>,
    pub(crate) h: f64,
    pub(crate) inv_h: f64,
    pub(crate) dims: [usize; 3],
}

impl CellBox {
    /// The box around `points` (object frame), padded by 15 % of `radius` plus 1 mm, cut into at
    /// most about `max_cells` cells.
    pub(crate) fn around<'a>(
        points: impl Iterator<Item = &'a Vector3<f64>>,
        radius: f64,
        max_cells: usize,
    ) -> Self {
        let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let pad = 0.15 * radius + 1e-3;
        lo -= Vector3::repeat(pad);
        hi += Vector3::repeat(pad);
        let ext = hi - lo;
        let h = (ext.x * ext.y * ext.z / max_cells as f64).cbrt().max(1e-9);
        let dims = [0, 1, 2].map(|a| ((ext[a] / h).ceil() as usize).max(1));
        Self { lo, h, inv_h: 1.0 / h, dims }
    }

    /// Number of cells.
    pub(crate) fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// The centre of cell `k`.
    pub(crate) fn centre(&self, k: usize) -> Point3<f64> {
        let (x, y, z) =
            (k % self.dims[0], (k / self.dims[0]) % self.dims[1], k / (self.dims[0] * self.dims[1]));
        Point3::from(self.lo + Vector3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * self.h)
    }

    /// The cell holding `q` (clamped into the box).
    #[inline]
    pub(crate) fn cell(&self, q: &Point3<f64>) -> usize {
        let c = |a: usize| {
            (((q[a] - self.lo[a]) * self.inv_h) as isize).clamp(0, self.dims[a] as isize - 1) as usize
        };
        (c(2) * self.dims[1] + c(1)) * self.dims[0] + c(0)
    }
}

/// Nearest model point of every cell centre of a box around the model.
struct NearestGrid {
    cells: CellBox,
    nearest: Vec<u32>,
}

impl NearestGrid {
    fn build(points: &[[f64; 3]], tree: &ImmutableKdTree<f64, 3>, radius: f64, max_cells: usize) -> Self {
        let coords: Vec<Vector3<f64>> = points.iter().map(|p| Vector3::from(*p)).collect();
        let cells = CellBox::around(coords.iter(), radius, max_cells);
        let nearest: Vec<u32> = crate::parallel::install(|| {
            (0..cells.len())
                .into_par_iter()
                .map(|k| {
                    let c = cells.centre(k);
                    tree.query(&[c.x, c.y, c.z]).nearest_one::<SquaredEuclidean<f64>>().execute().item
                })
                .collect()
        });
        Self { cells, nearest }
    }

    /// The model point stored for the cell holding `q` (clamped into the box).
    #[inline]
    fn lookup(&self, q: &Point3<f64>) -> u32 {
        self.nearest[self.cells.cell(q)]
    }
}

/// A registration target: model points in the object frame behind a k-d tree, and (built on
/// first use, then kept) a nearest-point grid for the restart stage.
pub struct ModelCloud {
    points: Vec<[f64; 3]>,
    tree: ImmutableKdTree<f64, 3>,
    centroid: Point3<f64>,
    radius: f64,
    grid: OnceLock<NearestGrid>,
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
        Ok(Self { points, tree, centroid, radius, grid: OnceLock::new() })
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

    /// Largest distance of a model point from the model's centroid.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Builds the nearest-point grid now (otherwise the first registration does; 0.5-1.5 s on the
    /// shared 2-core machine).
    pub fn prepare(&self) {
        self.grid();
    }

    fn grid(&self) -> &NearestGrid {
        self.grid.get_or_init(|| NearestGrid::build(&self.points, &self.tree, self.radius, GRID_CELLS))
    }

    fn point(&self, i: u32) -> Point3<f64> {
        let p = self.points[i as usize];
        Point3::new(p[0], p[1], p[2])
    }

    /// Nearest model point to `q` and the squared distance (exact, k-d tree).
    pub fn nearest(&self, q: &Point3<f64>) -> (Point3<f64>, f64) {
        let nn = self.tree.query(&[q.x, q.y, q.z]).nearest_one::<SquaredEuclidean<f64>>().execute();
        (self.point(nn.item), nn.distance)
    }

    /// A model point near `q` from the grid and its squared distance: never closer than the true
    /// nearest, and farther by at most about one cell diagonal.
    pub fn nearest_approx(&self, q: &Point3<f64>) -> (Point3<f64>, f64) {
        let p = self.point(self.grid().lookup(q));
        (p, (p - q).norm_squared())
    }

    /// Eq. 1 for `source` mapped by `sim` (tactile-frame metres², see the module docs).
    pub fn loss(&self, source: &[Point3<f64>], sim: &Similarity) -> f64 {
        let (m, t) = sim.linear();
        let sum: f64 = source.iter().map(|p| self.nearest(&Point3::from(m * p.coords + t)).1).sum();
        sum / source.len().max(1) as f64 / (sim.scale * sim.scale)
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

    /// `(sR, t)`: the map as a matrix and a vector (cheaper per point than the quaternion).
    pub fn linear(&self) -> (Matrix3<f64>, Vector3<f64>) {
        (
            self.isometry.rotation.to_rotation_matrix().into_inner() * self.scale,
            self.isometry.translation.vector,
        )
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
    // `r` is orthonormal already (U D Vᵀ); `from_matrix` would run an iterative projection.
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = mq - (rot * mp) * s;
    Similarity { isometry: Isometry3::from_parts(Translation3::from(t), rot), scale: s }
}

/// `n` rotations spread evenly over SO(3) (super-Fibonacci spirals, Alexa 2022): a deterministic
/// cover with no clusters and no holes, unlike `n` random draws.
pub fn spread_rotations(n: usize) -> Vec<UnitQuaternion<f64>> {
    let phi = std::f64::consts::SQRT_2;
    let psi = 1.533_751_168_755_204_3;
    (0..n)
        .map(|i| {
            let s = i as f64 + 0.5;
            let t = s / n as f64;
            let (r, rr) = (t.sqrt(), (1.0 - t).sqrt());
            let (a, b) = (std::f64::consts::TAU * s / phi, std::f64::consts::TAU * s / psi);
            UnitQuaternion::new_normalize(Quaternion::new(
                rr * b.cos(),
                r * a.sin(),
                r * a.cos(),
                rr * b.sin(),
            ))
        })
        .collect()
}

/// Restarts, pruning and refinement of [`register`].
#[derive(Clone, Debug, PartialEq)]
pub struct RegistrationParams {
    /// Initial rotations, spread evenly over SO(3) ([`spread_rotations`]).
    pub restarts: usize,
    /// Initial translations per rotation: the first aligns the centroids; the others shift the
    /// cloud's centroid by a seeded random offset of up to half the model's radius (a partial
    /// cloud's centroid is not the model's).
    pub translations: usize,
    /// Source points used while pruning (an even stride through the cloud).
    pub coarse_points: usize,
    /// Rigid ICP iterations (grid look-ups) every start runs before the first pruning.
    pub coarse_iterations: usize,
    /// Starts that survive the first pruning and run `2 · coarse_iterations` more iterations on
    /// `2 · coarse_points` points.
    pub keep: usize,
    /// Best starts carried on to refinement.
    pub refine: usize,
    /// Source points used in refinement (exact nearest neighbours, free scale).
    pub refine_points: usize,
    /// ICP iterations in refinement (it stops earlier once the loss no longer falls).
    pub refine_iterations: usize,
    /// Bounds on the scale.
    pub scale_range: (f64, f64),
    /// Seed of the translation offsets.
    pub seed: u64,
}

impl Default for RegistrationParams {
    fn default() -> Self {
        Self {
            restarts: 64,
            translations: 3,
            coarse_points: 32,
            coarse_iterations: 8,
            keep: 16,
            refine: 3,
            refine_points: 160,
            refine_iterations: 12,
            scale_range: (0.8, 1.25),
            seed: 7,
        }
    }
}

impl RegistrationParams {
    /// Checks the ranges; the error names the valid ones.
    pub fn validate(&self) -> Result<()> {
        ensure_arg!(
            self.restarts >= 1 && self.translations >= 1 && self.keep >= 1 && self.refine >= 1,
            "restarts, translations, keep and refine must be at least 1, got {}, {}, {}, {}",
            self.restarts,
            self.translations,
            self.keep,
            self.refine
        );
        ensure_arg!(
            self.coarse_points >= 3 && self.refine_points >= 3,
            "coarse_points and refine_points must be at least 3, got {} and {}",
            self.coarse_points,
            self.refine_points
        );
        ensure_arg!(
            self.scale_range.0 > 0.0 && self.scale_range.0 <= self.scale_range.1,
            "scale_range must satisfy 0 < lo <= hi, got {:?}",
            self.scale_range
        );
        Ok(())
    }
}

/// The result of [`register`]: the map from the tactile frame to the model's object frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Registration {
    /// Tactile → model map.
    pub transform: Similarity,
    /// Eq. 1 on all source points (tactile-frame metres²).
    pub loss: f64,
}

fn stride_subset(src: &[Point3<f64>], k: usize) -> Vec<Point3<f64>> {
    if src.len() <= k {
        return src.to_vec();
    }
    (0..k).map(|i| src[i * src.len() / k]).collect()
}

/// ICP from `sim`: up to `iters` rounds of nearest neighbours (grid or exact) and Umeyama;
/// returns the last estimate and the mean squared distance it was matched with (model frame).
fn icp(
    src: &[Point3<f64>],
    target: &ModelCloud,
    mut sim: Similarity,
    iters: usize,
    sr: (f64, f64),
    exact: bool,
) -> (Similarity, f64) {
    let mut matched = vec![Point3::origin(); src.len()];
    let mut last = f64::INFINITY;
    for _ in 0..iters {
        let mut loss = 0.0;
        let (sr_m, t) = sim.linear();
        for (m, p) in matched.iter_mut().zip(src) {
            let q = Point3::from(sr_m * p.coords + t);
            let (y, d) = if exact { target.nearest(&q) } else { target.nearest_approx(&q) };
            *m = y;
            loss += d;
        }
        loss /= src.len() as f64;
        let converged = last.is_finite() && last - loss <= 1e-4 * last;
        last = loss;
        if converged {
            break;
        }
        sim = umeyama(src, &matched, sr);
    }
    (sim, last)
}

/// Runs every start for `iters` iterations and keeps the `keep` lowest losses, best first.
fn prune(
    starts: Vec<Similarity>,
    src: &[Point3<f64>],
    target: &ModelCloud,
    iters: usize,
    keep: usize,
) -> Vec<Similarity> {
    let mut scored: Vec<(Similarity, f64)> =
        starts.into_iter().map(|s| icp(src, target, s, iters, (1.0, 1.0), false)).collect();
    scored.sort_by(|a, b| a.1.total_cmp(&b.1));
    scored.truncate(keep);
    scored.into_iter().map(|s| s.0).collect()
}

/// The `restarts × translations` initial poses of [`register`] (scale 1): every rotation of
/// [`spread_rotations`], each with the cloud's centroid on the model's and then shifted by
/// `translations - 1` seeded offsets of up to half the model's radius.
pub fn initial_starts(
    source: &[Point3<f64>],
    target: &ModelCloud,
    params: &RegistrationParams,
) -> Vec<Similarity> {
    starts_about(source, target.centroid, target.radius, params)
}

/// [`initial_starts`] for a model of centroid `centroid` and radius `radius` (any target kind).
pub(crate) fn starts_about(
    source: &[Point3<f64>],
    centroid: Point3<f64>,
    radius: f64,
    params: &RegistrationParams,
) -> Vec<Similarity> {
    let c = source.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / source.len().max(1) as f64;
    let mut rng = Rng::new(params.seed);
    let mut starts = Vec::with_capacity(params.restarts * params.translations);
    for rot in spread_rotations(params.restarts) {
        for j in 0..params.translations {
            let shift = if j == 0 { Vector3::zeros() } else { rng.in_ball(0.5 * radius) };
            let t = centroid.coords + shift - rot * c;
            starts
                .push(Similarity { isometry: Isometry3::from_parts(Translation3::from(t), rot), scale: 1.0 });
        }
    }
    starts
}

/// Registers `source` (the tactile cloud, any frame) to `target` with scale.
///
/// `restarts × translations` starts run rigid ICP on `coarse_points` points with grid look-ups
/// for `coarse_iterations` iterations (scale 1: tactile clouds come at the true size, and a free
/// scale lets bad starts shrink onto a patch); the best `keep` run twice as long on twice the
/// points; the best `refine` are refined on `refine_points` points against the exact k-d tree
/// with the scale free within `scale_range`. The lowest Eq. 1 loss on all points wins.
pub fn register(
    source: &[Point3<f64>],
    target: &ModelCloud,
    params: &RegistrationParams,
) -> Result<Registration> {
    let mut all = register_candidates(source, target, params)?;
    Ok(all.swap_remove(0))
}

/// Every one of [`register`]'s `refine` refined candidates, lowest Eq. 1 loss first (the first
/// is [`register`]'s answer). A few contacts fit several poses about equally well; the others
/// are the poses a poke can tell apart (`fistd.recognition.Recognizer.hypotheses(poses=...)`).
pub fn register_candidates(
    source: &[Point3<f64>],
    target: &ModelCloud,
    params: &RegistrationParams,
) -> Result<Vec<Registration>> {
    ensure_arg!(source.len() >= 3, "registration needs at least 3 source points, got {}", source.len());
    ensure_arg!(
        source.iter().all(|p| p.coords.iter().all(|x| x.is_finite())),
        "registration source points must be finite"
    );
    params.validate()?;
    let sr = params.scale_range;
    let starts = initial_starts(source, target, params);
    let it = params.coarse_iterations;
    let starts = prune(starts, &stride_subset(source, params.coarse_points), target, it, params.keep);
    let starts =
        prune(starts, &stride_subset(source, 2 * params.coarse_points), target, 2 * it, params.refine);
    let fine = stride_subset(source, params.refine_points);
    let mut all: Vec<Registration> = starts
        .into_iter()
        .map(|s| {
            let (s, _) = icp(&fine, target, s, params.refine_iterations, sr, true);
            Registration { transform: s, loss: target.loss(source, &s) }
        })
        .collect();
    // stable, so equal losses keep the order in which `register` met them (it keeps the first)
    all.sort_by(|a, b| a.loss.total_cmp(&b.loss));
    if all.is_empty() {
        return Err(FistdError::Numerical("registration produced no candidate".into()));
    }
    Ok(all)
}

/// [`register`] against several targets in parallel.
pub fn register_all(
    source: &[Point3<f64>],
    targets: &[&ModelCloud],
    params: &RegistrationParams,
) -> Result<Vec<Registration>> {
    crate::parallel::install(|| targets.par_iter().map(|t| register(source, t, params)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_rotations_cover_so3_without_clusters() {
        let r = spread_rotations(64);
        // Measured with 20,000 probes: every rotation lies within 57.6° of one of the 64, and no
        // two are closer than 37.6°; 64 uniform draws leave holes of 68-71° and pairs 10-14° apart.
        let mut rng = Rng::new(3);
        for _ in 0..2000 {
            let q = rng.rotation();
            let best = r.iter().map(|p| p.angle_to(&q)).fold(f64::MAX, f64::min);
            assert!(best < 60f64.to_radians(), "a hole of {:.1}°", best.to_degrees());
        }
        for (i, a) in r.iter().enumerate() {
            for b in &r[i + 1..] {
                assert!(a.angle_to(b) > 30f64.to_radians(), "{:.1}°", a.angle_to(b).to_degrees());
            }
        }
    }

    #[test]
    fn grid_lookup_is_an_upper_bound_within_a_cell_diagonal() {
        let mut rng = Rng::new(5);
        let pts: Vec<[f64; 3]> = (0..3000)
            .map(|_| {
                let v = rng.on_sphere() * 0.05;
                [v.x, v.y * 2.0, v.z]
            })
            .collect();
        let m = ModelCloud::from_points(pts).unwrap();
        let g = m.grid();
        let diag = 3f64.sqrt() * g.cells.h;
        for _ in 0..2000 {
            let q = Point3::from(rng.in_ball(0.12));
            let (_, exact) = m.nearest(&q);
            let (_, approx) = m.nearest_approx(&q);
            assert!(approx >= exact - 1e-15);
            // Inside the box the error is at most one cell diagonal; outside, the clamped cell's
            // point is still returned with its true distance.
            let b = &g.cells;
            let inside = (0..3).all(|a| q[a] >= b.lo[a] && q[a] <= b.lo[a] + b.dims[a] as f64 * b.h);
            if inside {
                assert!(approx.sqrt() <= exact.sqrt() + diag + 1e-12);
            }
        }
    }
}
