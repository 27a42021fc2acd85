//! Closed primitive meshes (box, cylinder, sphere) with outward faces, for tests, analytic
//! benchmarks and users who want a simple object in the world.
use std::f64::consts::TAU;

use nalgebra::{Point3, Vector3};

use super::TriMesh;
use crate::ensure_arg;
use crate::error::Result;

impl TriMesh {
    /// An axis-aligned box centred at the origin with the given half extents.
    pub fn cuboid(half: Vector3<f64>) -> TriMesh {
        let vertices: Vec<Point3<f64>> = (0..8)
            .map(|i| {
                let s = |bit: i32| if i & bit == 0 { -1.0 } else { 1.0 };
                Point3::new(half.x * s(1), half.y * s(2), half.z * s(4))
            })
            .collect();
        #[rustfmt::skip]
        let faces = vec![
            [0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], // -z, +z
            [0, 1, 4], [1, 5, 4], [2, 6, 3], [3, 6, 7], // -y, +y
            [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5], // -x, +x
        ];
        TriMesh::new(vertices, faces).expect("a box with positive extents is a valid mesh")
    }

    /// A closed cylinder along z, centred at the origin, with `segments` sides.
    pub fn cylinder(radius: f64, half_height: f64, segments: usize) -> Result<TriMesh> {
        ensure_arg!(
            radius > 0.0 && half_height > 0.0,
            "cylinder radius and half height must be positive, got {radius} and {half_height}"
        );
        ensure_arg!(segments >= 3, "a cylinder needs at least 3 segments, got {segments}");
        let n = segments as u32;
        let mut v = Vec::with_capacity(2 * segments + 2);
        for z in [-half_height, half_height] {
            for i in 0..segments {
                let a = TAU * i as f64 / segments as f64;
                v.push(Point3::new(radius * a.cos(), radius * a.sin(), z));
            }
        }
        v.push(Point3::new(0.0, 0.0, -half_height));
        v.push(Point3::new(0.0, 0.0, half_height));
        let (bottom, top) = (2 * n, 2 * n + 1);
        let mut f = Vec::with_capacity(4 * segments);
        for i in 0..n {
            let j = (i + 1) % n;
            f.push([i, j, n + j]);
            f.push([i, n + j, n + i]);
            f.push([bottom, j, i]);
            f.push([top, n + i, n + j]);
        }
        TriMesh::new(v, f)
    }

    /// A UV sphere of the given radius centred at the origin.
    pub fn uv_sphere(radius: f64, rings: usize, segments: usize) -> Result<TriMesh> {
        ensure_arg!(radius > 0.0, "sphere radius must be positive, got {radius}");
        ensure_arg!(
            rings >= 2 && segments >= 3,
            "a sphere needs rings >= 2 and segments >= 3, got {rings} and {segments}"
        );
        let mut v = vec![Point3::new(0.0, 0.0, -radius)];
        for r in 1..rings {
            let th = std::f64::consts::PI * r as f64 / rings as f64;
            for s in 0..segments {
                let ph = TAU * s as f64 / segments as f64;
                v.push(Point3::new(
                    radius * th.sin() * ph.cos(),
                    radius * th.sin() * ph.sin(),
                    -radius * th.cos(),
                ));
            }
        }
        v.push(Point3::new(0.0, 0.0, radius));
        let (seg, top) = (segments as u32, v.len() as u32 - 1);
        let ring = |r: u32, s: u32| 1 + r * seg + s % seg;
        let mut f = Vec::new();
        for s in 0..seg {
            f.push([0, ring(0, s + 1), ring(0, s)]);
            f.push([top, ring(rings as u32 - 2, s), ring(rings as u32 - 2, s + 1)]);
        }
        for r in 0..rings as u32 - 2 {
            for s in 0..seg {
                f.push([ring(r, s), ring(r, s + 1), ring(r + 1, s + 1)]);
                f.push([ring(r, s), ring(r + 1, s + 1), ring(r + 1, s)]);
            }
        }
        TriMesh::new(v, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_are_closed_and_outward() {
        let cyl = TriMesh::cylinder(0.03, 0.05, 64).unwrap();
        let p = cyl.mass_properties(1.0).unwrap();
        let exact = std::f64::consts::PI * 0.03f64.powi(2) * 0.1;
        // An inscribed 64-gon loses (1 - sin(2π/64)/(2π/64)) of the disc area.
        assert!((p.volume / exact - 1.0).abs() < 2e-3, "{}", p.volume / exact);
        let sph = TriMesh::uv_sphere(0.05, 32, 64).unwrap();
        let p = sph.mass_properties(1.0).unwrap();
        assert!((p.volume / (4.0 / 3.0 * std::f64::consts::PI * 0.05f64.powi(3)) - 1.0).abs() < 0.01);
        for m in [&cyl, &sph, &TriMesh::cuboid(Vector3::new(1.0, 2.0, 3.0))] {
            let c = m.mass_properties(1.0).unwrap().centroid;
            for f in 0..m.faces().len() {
                assert!(m.face_normal(f).dot(&(m.face_centroid(f) - c)) > 0.0, "face {f} points inwards");
            }
        }
        assert!(TriMesh::cylinder(0.0, 1.0, 8).is_err());
    }
}
