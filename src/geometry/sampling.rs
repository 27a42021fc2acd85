//! Point sampling on surfaces and in clouds: area-weighted surface samples and farthest point
//! sampling (the interest points of Alg. 2, and spatially even subsets).
use nalgebra::{Point3, Vector3};

use super::TriMesh;
use crate::rng::Rng;

/// `n` points drawn uniformly by area from the mesh surface, each with its face normal.
pub fn sample_surface(mesh: &TriMesh, n: usize, rng: &mut Rng) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let mut cdf = Vec::with_capacity(mesh.faces().len());
    let mut acc = 0.0;
    for f in 0..mesh.faces().len() {
        acc += mesh.face_area(f);
        cdf.push(acc);
    }
    let (mut pts, mut nrm) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let r = rng.uniform() * acc;
        let f = cdf.partition_point(|&c| c < r).min(cdf.len() - 1);
        let [a, b, c] = mesh.triangle(f);
        let (mut u, mut v) = (rng.uniform(), rng.uniform());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        pts.push(a + (b - a) * u + (c - a) * v);
        nrm.push(mesh.face_normal(f));
    }
    (pts, nrm)
}

/// Indices of `k` points chosen by farthest point sampling, starting from `first`: each pick is
/// the point farthest from all picks so far. O(n k).
pub fn farthest_point_indices(points: &[Point3<f64>], k: usize, first: usize) -> Vec<usize> {
    let n = points.len();
    if n == 0 || k == 0 {
        return Vec::new();
    }
    let k = k.min(n);
    let mut picks = Vec::with_capacity(k);
    let mut dist = vec![f64::INFINITY; n];
    let mut cur = first.min(n - 1);
    for _ in 0..k {
        picks.push(cur);
        let c = points[cur];
        let mut best = (0.0, cur);
        for (i, p) in points.iter().enumerate() {
            let d = (p - c).norm_squared();
            if d < dist[i] {
                dist[i] = d;
            }
            if dist[i] > best.0 {
                best = (dist[i], i);
            }
        }
        cur = best.1;
    }
    picks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn surface_samples_lie_on_the_box_and_cover_faces_by_area() {
        let m = TriMesh::cuboid(Vector3::new(0.2, 0.1, 0.05));
        let (p, n) = sample_surface(&m, 20_000, &mut Rng::new(3));
        // The two ±z faces (0.4 × 0.2 each) take 0.16 of the 0.28 m² of area.
        let top = p.iter().filter(|q| (q.z.abs() - 0.05).abs() < 1e-12).count() as f64 / 20_000.0;
        assert!((top - 0.16 / 0.28).abs() < 0.015, "{top}");
        for (q, nn) in p.iter().zip(&n) {
            let on_face = (q.x.abs() - 0.2).abs() < 1e-9
                || (q.y.abs() - 0.1).abs() < 1e-9
                || (q.z.abs() - 0.05).abs() < 1e-9;
            assert!(on_face && q.x.abs() <= 0.2 + 1e-9 && q.y.abs() <= 0.1 + 1e-9);
            assert!((nn.norm() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn farthest_points_spread_out() {
        // Corners of a unit square plus a dense cluster at the origin: FPS must take the corners.
        let mut pts: Vec<Point3<f64>> = (0..100).map(|i| Point3::new(1e-3 * i as f64, 0.0, 0.0)).collect();
        pts.extend([
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(-1.0, 1.0, 0.0),
            Point3::new(1.0, -1.0, 0.0),
            Point3::new(-1.0, -1.0, 0.0),
        ]);
        let picks = farthest_point_indices(&pts, 5, 0);
        assert_eq!(picks[0], 0);
        let mut corners = picks[1..].to_vec();
        corners.sort();
        assert_eq!(corners, vec![100, 101, 102, 103]);
        assert!(farthest_point_indices(&[], 3, 0).is_empty());
    }
}
