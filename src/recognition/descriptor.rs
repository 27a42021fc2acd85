//! Triangle-Net descriptors (Xiao and Wachs): every point is described through triplets — the
//! point and two others — by 24 numbers that rotations and translations leave unchanged.
//!
//! For a triplet `(p0, p1, p2)` with unit normals `(n0, n1, n2)`, centroid `c`, unit edges
//! `e01 = (p1 - p0)/|p1 - p0|`, `e12`, `e20`, and `u_i = (p_i - c)/|p_i - c|`, the descriptor is
//!
//! | index | quantity |
//! |-------|----------|
//! | 0–2   | side lengths `|p1-p0|, |p2-p1|, |p0-p2|` |
//! | 3–8   | `e01·n0, e01·n1, e12·n1, e12·n2, e20·n2, e20·n0` (side vs. the normals at its ends) |
//! | 9–11  | cosines of the inner angles at `p0, p1, p2` |
//! | 12–14 | distances `|p_i - c|` |
//! | 15–17 | `u_i·n_i` (centroid direction vs. normal) |
//! | 18–20 | cosines of the angles at `c`: `u0·u1, u1·u2, u2·u0` |
//! | 21–23 | normal–normal cosines `n0·n1, n1·n2, n2·n0` |
//!
//! Angles enter as cosines (bounded, smooth, no `acos`). With `scale_invariant`, the six
//! distances are divided by the largest side. A zero-length vector gives cosines of 0.
use nalgebra::{Point3, Vector3};

use crate::rng::Rng;
use crate::{ensure_arg, Result};

/// Numbers per triplet.
pub const DESCRIPTOR_LEN: usize = 24;

fn unit(v: Vector3<f64>) -> Vector3<f64> {
    let n = v.norm();
    if n > 1e-12 {
        v / n
    } else {
        Vector3::zeros()
    }
}

/// The 24 numbers of one triplet (f64; callers convert to f32 for the network).
pub fn triplet_descriptor(p: [Point3<f64>; 3], n: [Vector3<f64>; 3], scale_invariant: bool) -> [f64; 24] {
    let n = n.map(unit);
    let (d01, d12, d20) = (p[1] - p[0], p[2] - p[1], p[0] - p[2]);
    let (l01, l12, l20) = (d01.norm(), d12.norm(), d20.norm());
    let (e01, e12, e20) = (unit(d01), unit(d12), unit(d20));
    let c = Point3::from((p[0].coords + p[1].coords + p[2].coords) / 3.0);
    let r = [(p[0] - c).norm(), (p[1] - c).norm(), (p[2] - c).norm()];
    let u = [unit(p[0] - c), unit(p[1] - c), unit(p[2] - c)];
    let s = if scale_invariant {
        let m = l01.max(l12).max(l20);
        if m > 1e-12 {
            1.0 / m
        } else {
            0.0
        }
    } else {
        1.0
    };
    [
        l01 * s,
        l12 * s,
        l20 * s,
        e01.dot(&n[0]),
        e01.dot(&n[1]),
        e12.dot(&n[1]),
        e12.dot(&n[2]),
        e20.dot(&n[2]),
        e20.dot(&n[0]),
        // Inner angle at p0 is between p1 - p0 and p2 - p0 = -e20, and so on.
        -e01.dot(&e20),
        -e12.dot(&e01),
        -e20.dot(&e12),
        r[0] * s,
        r[1] * s,
        r[2] * s,
        u[0].dot(&n[0]),
        u[1].dot(&n[1]),
        u[2].dot(&n[2]),
        u[0].dot(&u[1]),
        u[1].dot(&u[2]),
        u[2].dot(&u[0]),
        n[0].dot(&n[1]),
        n[1].dot(&n[2]),
        n[2].dot(&n[0]),
    ]
}

/// Draws `per_point` triplets for each of the points `first..n`: the point and two distinct
/// others drawn uniformly among all `n` points. Needs `n ≥ 3`. Triplets come point by point.
pub fn sample_triplets(first: usize, n: usize, per_point: usize, rng: &mut Rng) -> Vec<[u32; 3]> {
    let mut out = Vec::with_capacity(n.saturating_sub(first) * per_point);
    if n < 3 {
        return out;
    }
    for i in first..n {
        for _ in 0..per_point {
            let mut a = rng.below(n - 1);
            if a >= i {
                a += 1;
            }
            let mut b = rng.below(n - 2);
            // Skip i and a in increasing order.
            let (lo, hi) = if i < a { (i, a) } else { (a, i) };
            if b >= lo {
                b += 1;
            }
            if b >= hi {
                b += 1;
            }
            out.push([i as u32, a as u32, b as u32]);
        }
    }
    out
}

/// Descriptors of the given triplets, row-major `(T, 24)` float32.
pub fn descriptors(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    triplets: &[[u32; 3]],
    scale_invariant: bool,
) -> Result<Vec<f32>> {
    ensure_arg!(
        points.len() == normals.len(),
        "points and normals must have the same length, got {} and {}",
        points.len(),
        normals.len()
    );
    let mut out = Vec::with_capacity(triplets.len() * DESCRIPTOR_LEN);
    for t in triplets {
        ensure_arg!(
            t.iter().all(|&i| (i as usize) < points.len()),
            "triplet {t:?} indexes past the {} points",
            points.len()
        );
        let p = t.map(|i| points[i as usize]);
        let n = t.map(|i| normals[i as usize]);
        out.extend(triplet_descriptor(p, n, scale_invariant).iter().map(|&x| x as f32));
    }
    Ok(out)
}

/// Triplets and their descriptors for a whole cloud: `(descriptors (T, 24), triplets)`.
pub fn cloud_descriptors(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    per_point: usize,
    scale_invariant: bool,
    rng: &mut Rng,
) -> Result<(Vec<f32>, Vec<[u32; 3]>)> {
    ensure_arg!(points.len() >= 3, "a cloud needs at least 3 points, got {}", points.len());
    ensure_arg!(per_point >= 1, "triplets per point must be at least 1");
    let t = sample_triplets(0, points.len(), per_point, rng);
    Ok((descriptors(points, normals, &t, scale_invariant)?, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triplets_are_distinct_and_anchored() {
        let t = sample_triplets(2, 7, 50, &mut Rng::new(9));
        assert_eq!(t.len(), 5 * 50);
        for (k, [i, a, b]) in t.iter().enumerate() {
            assert_eq!(*i as usize, 2 + k / 50);
            assert!(i != a && a != b && i != b && *a < 7 && *b < 7);
        }
    }

    #[test]
    fn right_triangle_values() {
        let p = [Point3::origin(), Point3::new(3.0, 0.0, 0.0), Point3::new(0.0, 4.0, 0.0)];
        let z = Vector3::z();
        let d = triplet_descriptor(p, [z, z, z], false);
        assert!((d[0] - 3.0).abs() < 1e-12 && (d[1] - 5.0).abs() < 1e-12 && (d[2] - 4.0).abs() < 1e-12);
        assert!(d[9].abs() < 1e-12); // right angle at p0
        assert!((d[10] - 0.6).abs() < 1e-12 && (d[11] - 0.8).abs() < 1e-12);
        assert!(d[3..9].iter().all(|x| x.abs() < 1e-12));
        assert!(d[21..24].iter().all(|x| (x - 1.0).abs() < 1e-12));
        let s = triplet_descriptor(p, [z, z, z], true);
        assert!((s[1] - 1.0).abs() < 1e-12);
    }
}
