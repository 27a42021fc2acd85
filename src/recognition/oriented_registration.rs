//! Rigid registration on contacts *and* their normals: the pose a belief over touches needs.
//!
//! Section III-A's registration ([`super::registration`]) matches points alone. On the dozen
//! contacts of a few pokes, a point-only fit has many minima of about the same loss in which
//! the contacts lie on the model's surface but on the wrong faces (the far side of a blade, a
//! clamp's jaw turned over), and its scale can shrink onto a patch: on 48 states of the thin
//! objects after 12 planner touches, its lowest-loss pose put the cloud within 5 mm of where
//! the true pose puts it in 15 (docs/recognition.md). A sensed contact also carries the surface
//! normal, which those minima contradict. Here each point and its normal form one 6-D point
//! `(x, w·n)`, nearest neighbours are taken in that space, and the M-step aligns the points and
//! their normals together (Kabsch on the pairs `p ↔ q` and `p + w·n ↔ q + w·m`): the classic
//! point-and-normal ICP of tactile localisation (Petrovskaya and Khatib, IEEE T-RO 2011; Bimbo
//! et al., IROS 2016). The scale stays 1, as a support-set model is at the object's size.
//! The loss is the mean 6-D squared distance, `|Rx + t - y|² + w²|Rn - m|²` (metres²).
//!
//! Every look-up is an exact 6-D k-d tree query by default. With `grid_pruning` the pruning
//! stages read a grid built once per model instead, as the points-only registration does (the
//! nearest model point in 6-D for each cell centre and each of 26 normal directions; 2-5 s per
//! model on the 2 cores): about 7× faster, but on 48 states of 12 spread pokes it lands within
//! 5 mm of the true pose in 14 where the exact look-ups do in 22 (28 against 29 on the planner's
//! states of the thin objects), so it is not the default (docs/PERFORMANCE.md).
//!
//! The normals of a closed mesh face outwards, as the env's contact normals do (they face the
//! probe); a mesh with inverted faces would be matched on the wrong side.
use std::sync::OnceLock;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Point3, Vector3};

use super::registration::{starts_about, umeyama, CellBox, Registration, RegistrationParams, Similarity};
use crate::geometry::sampling::sample_surface;
use crate::geometry::TriMesh;
use crate::rng::Rng;
use crate::{ensure_arg, FistdError, Result};

/// The default weight `w` of a normal against a position (metres per unit of normal difference):
/// a 6° tilt (0.1) costs as much as 1 mm. 5 mm and 20 mm gave the same accuracy on the states
/// above (docs/recognition.md).
pub const DEFAULT_NORMAL_WEIGHT: f64 = 0.01;

/// A registration target with normals: model points and unit outward normals (object frame)
/// behind a 6-D k-d tree of `(x, w·n)`.
pub struct OrientedTarget {
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    tree: ImmutableKdTree<f64, 6>,
    centroid: Point3<f64>,
    radius: f64,
    weight: f64,
    grid: OnceLock<BinnedGrid>,
}

/// Cells (at most) of an oriented target's look-up grid.
pub const ORIENTED_GRID_CELLS: usize = 1 << 15;

/// The pruning stages' look-up: for every cell centre of a box around the model and every one of
/// the 26 unit directions of [`normal_bins`], the model point nearest in 6-D. Like the points-only
/// grid of `registration.rs` it trades exactness (to about a cell and a bin) for a table read.
struct BinnedGrid {
    cells: CellBox,
    bins: Vec<Vector3<f64>>,
    nearest: Vec<u32>,
}

/// The 26 directions from a cube's centre to its face centres, edge midpoints and corners: every
/// unit vector lies within 28° of one (a chord of at most 0.48).
fn normal_bins() -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(26);
    for x in -1..=1 {
        for y in -1..=1 {
            for z in -1..=1 {
                if (x, y, z) != (0, 0, 0) {
                    out.push(Vector3::new(x as f64, y as f64, z as f64).normalize());
                }
            }
        }
    }
    out
}

impl BinnedGrid {
    fn build(target: &OrientedTarget, max_cells: usize) -> Self {
        let cells = CellBox::around(target.points.iter().map(|p| &p.coords), target.radius, max_cells);
        let bins = normal_bins();
        let nearest: Vec<u32> = crate::parallel::install(|| {
            use rayon::prelude::*;
            (0..cells.len())
                .into_par_iter()
                .flat_map_iter(|k| {
                    let c = cells.centre(k);
                    bins.iter().map(move |b| target.nearest(&c, b).0 as u32)
                })
                .collect()
        });
        Self { cells, bins, nearest }
    }

    fn lookup(&self, q: &Point3<f64>, n: &Vector3<f64>) -> u32 {
        let bin = (0..self.bins.len())
            .max_by(|&a, &b| self.bins[a].dot(n).total_cmp(&self.bins[b].dot(n)))
            .unwrap_or(0);
        self.nearest[self.cells.cell(q) * self.bins.len() + bin]
    }
}

impl std::fmt::Debug for OrientedTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrientedTarget")
            .field("points", &self.points.len())
            .field("weight", &self.weight)
            .finish()
    }
}

impl OrientedTarget {
    /// A target from points and their normals (as many, finite; normals are normalised, and a
    /// zero normal is refused), with normal weight `weight` (m, positive).
    pub fn from_parts(points: Vec<Point3<f64>>, normals: Vec<Vector3<f64>>, weight: f64) -> Result<Self> {
        ensure_arg!(!points.is_empty(), "an oriented target needs at least one point");
        ensure_arg!(
            points.len() == normals.len(),
            "an oriented target needs one normal per point, got {} points and {} normals",
            points.len(),
            normals.len()
        );
        ensure_arg!(weight > 0.0 && weight.is_finite(), "normal weight must be a positive number of metres");
        ensure_arg!(
            points.iter().all(|p| p.coords.iter().all(|x| x.is_finite())),
            "target points must be finite"
        );
        let normals = unit_normals(normals, "target")?;
        let rows: Vec<[f64; 6]> = points.iter().zip(&normals).map(|(p, n)| row(p, n, weight)).collect();
        let tree = ImmutableKdTree::<f64, 6>::new_from_slice(&rows)
            .map_err(|e| FistdError::Numerical(format!("k-d tree construction failed: {e:?}")))?;
        let centroid =
            Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64);
        let radius = points.iter().map(|p| (p - centroid).norm()).fold(0.0, f64::max);
        Ok(Self { points, normals, tree, centroid, radius, weight, grid: OnceLock::new() })
    }

    /// A target from a mesh: its vertices with their area-weighted normals, plus `extra_samples`
    /// area-uniform surface points with their face normals (the same points, drawn with the
    /// same seed, as [`super::registration::ModelCloud::from_mesh`]).
    pub fn from_mesh(mesh: &TriMesh, extra_samples: usize, weight: f64) -> Result<Self> {
        let mut pts: Vec<Point3<f64>> = mesh.vertices().to_vec();
        let mut nrm = mesh.vertex_normals();
        let (s, n) = sample_surface(mesh, extra_samples, &mut Rng::new(0x5eed));
        pts.extend(s);
        nrm.extend(n);
        // a vertex no face touches has no normal; it cannot be matched on one, so it goes
        let (pts, nrm) = pts.into_iter().zip(nrm).filter(|(_, n)| n.norm() > 1e-12).unzip();
        Self::from_parts(pts, nrm, weight)
    }

    /// The model points (object frame).
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// The model points' unit normals (object frame).
    pub fn normals(&self) -> &[Vector3<f64>] {
        &self.normals
    }

    /// The normal weight `w`, metres.
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// Nearest model point in the 6-D metric to the point `q` with unit normal `n` (both in the
    /// object frame): its index and the squared 6-D distance.
    pub fn nearest(&self, q: &Point3<f64>, n: &Vector3<f64>) -> (usize, f64) {
        let nn = self.tree.query(&row(q, n, self.weight)).nearest_one::<SquaredEuclidean<f64>>().execute();
        (nn.item as usize, nn.distance)
    }

    /// A model point near `(q, n)` in 6-D from the binned grid (built on first use) and its
    /// squared 6-D distance: never closer than [`Self::nearest`]'s.
    pub fn nearest_approx(&self, q: &Point3<f64>, n: &Vector3<f64>) -> (usize, f64) {
        let j = self.grid.get_or_init(|| BinnedGrid::build(self, ORIENTED_GRID_CELLS)).lookup(q, n) as usize;
        let d =
            (self.points[j] - q).norm_squared() + self.weight.powi(2) * (self.normals[j] - n).norm_squared();
        (j, d)
    }

    /// Builds the binned grid now (otherwise the first registration does).
    pub fn prepare(&self) {
        self.grid.get_or_init(|| BinnedGrid::build(self, ORIENTED_GRID_CELLS));
    }

    /// The mean 6-D squared distance of the cloud mapped by `iso` (metres²): the module's loss.
    pub fn loss(&self, points: &[Point3<f64>], normals: &[Vector3<f64>], iso: &Isometry3<f64>) -> f64 {
        let sum: f64 = points.iter().zip(normals).map(|(p, n)| self.nearest(&(iso * p), &(iso * n)).1).sum();
        sum / points.len().max(1) as f64
    }
}

fn row(p: &Point3<f64>, n: &Vector3<f64>, w: f64) -> [f64; 6] {
    [p.x, p.y, p.z, w * n.x, w * n.y, w * n.z]
}

fn unit_normals(normals: Vec<Vector3<f64>>, what: &str) -> Result<Vec<Vector3<f64>>> {
    normals
        .into_iter()
        .map(|n| {
            n.try_normalize(1e-12).filter(|u| u.iter().all(|x| x.is_finite())).ok_or_else(|| {
                FistdError::InvalidArgument(format!("{what} normals must be finite and non-zero"))
            })
        })
        .collect()
}

/// Point-and-normal ICP from `iso`: up to `iters` rounds of 6-D nearest neighbours and Kabsch on
/// the point pairs and the normal-tip pairs; the last estimate and the loss it was matched with.
fn icp(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    target: &OrientedTarget,
    mut iso: Isometry3<f64>,
    iters: usize,
    exact: bool,
) -> (Isometry3<f64>, f64) {
    let n = points.len();
    let w = target.weight;
    // source side of the M-step: the points, then the tips of their normals
    let src: Vec<Point3<f64>> =
        points.iter().copied().chain(points.iter().zip(normals).map(|(p, m)| p + m * w)).collect();
    let mut dst = vec![Point3::origin(); 2 * n];
    let mut last = f64::INFINITY;
    for _ in 0..iters {
        let mut loss = 0.0;
        for (i, (p, m)) in points.iter().zip(normals).enumerate() {
            let (q, m) = (iso * p, iso * m);
            let (j, d) = if exact { target.nearest(&q, &m) } else { target.nearest_approx(&q, &m) };
            dst[i] = target.points[j];
            dst[n + i] = target.points[j] + target.normals[j] * w;
            loss += d;
        }
        loss /= n as f64;
        let converged = last.is_finite() && last - loss <= 1e-4 * last;
        last = loss;
        if converged {
            break;
        }
        iso = umeyama(&src, &dst, (1.0, 1.0)).isometry;
    }
    (iso, last)
}

/// Runs every start for `iters` rounds on `(points, normals)` and keeps the `keep` lowest losses.
fn prune(
    starts: Vec<Isometry3<f64>>,
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    target: &OrientedTarget,
    iters: usize,
    keep: usize,
    exact: bool,
) -> Vec<Isometry3<f64>> {
    let mut scored: Vec<(Isometry3<f64>, f64)> =
        starts.into_iter().map(|s| icp(points, normals, target, s, iters, exact)).collect();
    scored.sort_by(|a, b| a.1.total_cmp(&b.1));
    scored.truncate(keep);
    scored.into_iter().map(|s| s.0).collect()
}

/// Every refined candidate pose of the contacts `points` with normals `normals` (tactile frame)
/// on `target`, lowest loss first; each a [`Registration`] with scale 1 and the 6-D loss.
///
/// The schedule is [`super::registration::register_candidates`']: the same
/// `restarts × translations` starts, `coarse_iterations` rounds on `coarse_points` contacts,
/// the best `keep` twice as long on twice as many, and the best `refine` refined on
/// `refine_points` for `refine_iterations`, every look-up against the exact 6-D k-d tree; with
/// `grid_pruning` the two pruning stages read the binned grid instead (faster, less accurate:
/// the module docs). `scale_range` is not used.
pub fn register_oriented(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    target: &OrientedTarget,
    params: &RegistrationParams,
    grid_pruning: bool,
) -> Result<Vec<Registration>> {
    ensure_arg!(points.len() >= 3, "registration needs at least 3 source points, got {}", points.len());
    ensure_arg!(
        points.len() == normals.len(),
        "registration needs one normal per point, got {} points and {} normals",
        points.len(),
        normals.len()
    );
    ensure_arg!(
        points.iter().all(|p| p.coords.iter().all(|x| x.is_finite())),
        "registration source points must be finite"
    );
    params.validate()?;
    let normals = unit_normals(normals.to_vec(), "source")?;
    let stride = |k: usize| -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
        let m = points.len().min(k);
        (0..m).map(|i| (points[i * points.len() / m], normals[i * points.len() / m])).unzip()
    };
    let starts: Vec<Isometry3<f64>> = starts_about(points, target.centroid, target.radius, params)
        .into_iter()
        .map(|s| s.isometry)
        .collect();
    let it = params.coarse_iterations;
    let (p1, n1) = stride(params.coarse_points);
    let starts = prune(starts, &p1, &n1, target, it, params.keep, !grid_pruning);
    let (p2, n2) = stride(2 * params.coarse_points);
    let starts = prune(starts, &p2, &n2, target, 2 * it, params.refine, !grid_pruning);
    let (p3, n3) = stride(params.refine_points);
    let mut all: Vec<Registration> = starts
        .into_iter()
        .map(|s| {
            let (iso, _) = icp(&p3, &n3, target, s, params.refine_iterations, true);
            Registration {
                transform: Similarity { isometry: iso, scale: 1.0 },
                loss: target.loss(points, &normals, &iso),
            }
        })
        .collect();
    all.sort_by(|a, b| a.loss.total_cmp(&b.loss));
    if all.is_empty() {
        return Err(FistdError::Numerical("registration produced no candidate".into()));
    }
    Ok(all)
}
