//! A validated point cloud with normals, its spatial index and the Darboux frames of Alg. 2.
use nalgebra::{Matrix3, Point3, Rotation3, SymmetricEigen, Vector3};

use crate::ensure_arg;
use crate::error::Result;
use crate::geometry::grid_index::GridIndex;

/// The fewest points a cloud may have for grasp detection.
pub const MIN_POINTS: usize = 10;

/// Points with unit outward normals, indexed for radius queries.
#[derive(Clone)]
pub struct GraspCloud {
    index: GridIndex,
    normals: Vec<Vector3<f64>>,
}

impl GraspCloud {
    /// Validates and indexes a cloud: equal lengths, at least [`MIN_POINTS`] points, finite values,
    /// non-zero normals (they are normalised; they must point out of the object).
    pub fn new(points: Vec<Point3<f64>>, normals: Vec<Vector3<f64>>) -> Result<Self> {
        ensure_arg!(
            !normals.is_empty() || points.is_empty(),
            "grasp detection needs a normal for every point, got {} points and no normals",
            points.len()
        );
        ensure_arg!(
            points.len() == normals.len(),
            "points and normals must have the same length, got {} points and {} normals",
            points.len(),
            normals.len()
        );
        ensure_arg!(
            points.len() >= MIN_POINTS,
            "grasp detection needs at least {MIN_POINTS} points with normals, got {}",
            points.len()
        );
        if let Some(i) = points.iter().position(|p| !p.coords.iter().all(|v| v.is_finite())) {
            return Err(crate::invalid_arg!("point {i} is not finite: {:?}", points[i]));
        }
        let mut unit = Vec::with_capacity(normals.len());
        for (i, n) in normals.iter().enumerate() {
            ensure_arg!(n.iter().all(|v| v.is_finite()), "normal {i} is not finite: {n:?}");
            let u = n.try_normalize(1e-9);
            ensure_arg!(u.is_some(), "normal {i} is zero: every point needs a unit outward normal");
            unit.push(u.unwrap());
        }
        Ok(Self { index: GridIndex::new(points, 0.02), normals: unit })
    }

    /// The points.
    pub fn points(&self) -> &[Point3<f64>] {
        self.index.points()
    }

    /// The unit normals.
    pub fn normals(&self) -> &[Vector3<f64>] {
        &self.normals
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.normals.len()
    }

    /// Always false: a valid cloud has at least [`MIN_POINTS`] points.
    pub fn is_empty(&self) -> bool {
        self.normals.is_empty()
    }

    /// Indices of the points within `radius` of `q`, ascending.
    pub fn within(&self, q: &Point3<f64>, radius: f64) -> Vec<u32> {
        let mut out = Vec::new();
        self.index.for_each_within(q, radius, |i| out.push(i));
        out.sort_unstable();
        out
    }

    /// The Darboux frame at point `i` (Alg. 2 line 2) as a rotation whose columns are the outward
    /// normal `n` (the gripper's x axis at roll 0), the first tangent axis `t1` (the gripper's y at
    /// roll 0) and `t2 = n × t1`.
    ///
    /// `t1` is the axis of least normal variation among the neighbours within `radius` (the
    /// smallest eigenvector of their normals' scatter, projected on the tangent plane, as in GPD's
    /// curvature axis); on a flat patch, where it is undefined, it is the world axis least aligned
    /// with `n` made perpendicular to `n`.
    pub fn darboux_frame(&self, i: usize, radius: f64) -> Rotation3<f64> {
        let n = self.normals[i];
        let p = self.points()[i];
        let mut scatter = Matrix3::zeros();
        let mut count = 0;
        self.index.for_each_within(&p, radius, |j| {
            let m = self.normals[j as usize];
            scatter += m * m.transpose();
            count += 1;
        });
        let mut t1 = None;
        if count >= 3 {
            let eig = SymmetricEigen::new(scatter / count as f64);
            let mut order = [0usize, 1, 2];
            order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
            // a curved patch has a clear second eigenvalue; a flat one has only the first
            if eig.eigenvalues[order[1]] > 1e-3 {
                let e = eig.eigenvectors.column(order[0]).into_owned();
                t1 = (e - n * n.dot(&e)).try_normalize(1e-6);
            }
        }
        let t1 = t1.unwrap_or_else(|| {
            let k = (0..3).min_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs())).unwrap_or(0);
            let e = Vector3::ith(k, 1.0);
            (e - n * n.dot(&e)).normalize()
        });
        let t1 = canonical_sign(t1);
        Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[n, t1, n.cross(&t1)]))
    }
}

/// The first point (by index) in each cubic cell of edge `voxel` (> 0), ascending.
pub(crate) fn voxel_subset(points: &[Point3<f64>], voxel: f64) -> Vec<u32> {
    let mut seen = std::collections::HashSet::with_capacity(points.len());
    (0..points.len() as u32)
        .filter(|&i| {
            let p = points[i as usize];
            seen.insert([
                (p.x / voxel).floor() as i64,
                (p.y / voxel).floor() as i64,
                (p.z / voxel).floor() as i64,
            ])
        })
        .collect()
}

/// Farthest point sampling of `k` indices starting from index 0 — the same picks, in the same order,
/// as [`crate::geometry::sampling::farthest_point_indices`] (same arithmetic, earliest index among
/// equally far points), on coordinate arrays with a branch-free inner loop: this pass over the whole
/// cloud per pick runs before the parallel search, so its time counts in full.
pub(crate) fn farthest_points(points: &[Point3<f64>], k: usize) -> Vec<usize> {
    let n = points.len();
    let k = k.min(n);
    if k == 0 {
        return Vec::new();
    }
    let [xs, ys, zs] = [0, 1, 2].map(|a| points.iter().map(|p| p[a]).collect::<Vec<f64>>());
    let mut dist = vec![f64::INFINITY; n];
    let mut picks = Vec::with_capacity(k);
    let mut cur = 0;
    for _ in 0..k {
        picks.push(cur);
        let (cx, cy, cz) = (xs[cur], ys[cur], zs[cur]);
        let mut best = (0.0, cur);
        for (i, (((d, &x), &y), &z)) in dist.iter_mut().zip(&xs).zip(&ys).zip(&zs).enumerate() {
            let (dx, dy, dz) = (x - cx, y - cy, z - cz);
            let e = dx * dx + dy * dy + dz * dz;
            *d = if e < *d { e } else { *d };
            best = if *d > best.0 { (*d, i) } else { best };
        }
        cur = best.1;
    }
    picks
}

/// Flips `v` so that its largest component is positive (eigenvectors have arbitrary signs; this
/// keeps frames deterministic and comparable between neighbours).
fn canonical_sign(v: Vector3<f64>) -> Vector3<f64> {
    let k = v.iamax();
    if v[k] < 0.0 {
        -v
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::sampling::farthest_point_indices;
    use crate::rng::Rng;

    #[test]
    fn farthest_points_match_the_reference_sampler() {
        let mut rng = Rng::new(4);
        let mut pts: Vec<Point3<f64>> = (0..3000).map(|_| Point3::from(rng.in_ball(0.1))).collect();
        // duplicates and a lattice give exact ties in distance, broken by the earliest index
        pts.extend(pts[..200].to_vec());
        pts.extend((0..216).map(|i| Point3::new((i % 6) as f64, ((i / 6) % 6) as f64, (i / 36) as f64)));
        for k in [0, 1, 2, 64, 500, pts.len(), pts.len() + 5] {
            assert_eq!(farthest_points(&pts, k), farthest_point_indices(&pts, k, 0), "k = {k}");
        }
        let lattice = &pts[pts.len() - 216..];
        assert_eq!(farthest_points(lattice, 216), farthest_point_indices(lattice, 216, 0));
        assert!(farthest_points(&[], 3).is_empty());
    }
}
