//! Marching cubes (tetrahedra) on analytic fields: closed, consistently oriented meshes whose
//! vertices lie on the true surface.
use _core::surface::marching_cubes::{marching_cubes, Grid3, TriMesh};
use std::collections::HashMap;

fn sample(grid: &Grid3, f: impl Fn([f64; 3]) -> f64) -> Vec<f64> {
    grid.points().into_iter().map(f).collect()
}

/// Every undirected edge is used by exactly two faces, once in each direction; returns the
/// Euler characteristic V - E + F.
fn check_closed_oriented(m: &TriMesh) -> i64 {
    let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
    for f in &m.faces {
        assert!(f[0] != f[1] && f[1] != f[2] && f[0] != f[2], "face repeats a vertex: {f:?}");
        for e in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
            *directed.entry(e).or_default() += 1;
        }
    }
    for (&(a, b), &c) in &directed {
        assert_eq!(c, 1, "directed edge ({a},{b}) used {c} times: inconsistent orientation");
        assert_eq!(directed.get(&(b, a)), Some(&1), "edge ({a},{b}) is a boundary edge");
    }
    m.vertices.len() as i64 - (directed.len() / 2) as i64 + m.faces.len() as i64
}

#[test]
fn sphere_is_closed_oriented_and_on_radius() {
    let r = 0.3;
    let h = 0.04;
    let grid = Grid3 { origin: [-0.42, -0.41, -0.43], spacing: [h, h * 1.1, h * 0.9], dims: [22, 20, 24] };
    let vals = sample(&grid, |p| r - (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt());
    let m = marching_cubes(&vals, &grid, 0.0).unwrap();
    assert_eq!(check_closed_oriented(&m), 2);
    for v in &m.vertices {
        let rad = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        assert!((rad - r).abs() < 0.05 * h, "vertex at radius {rad}");
    }
    // Outward orientation (normals towards decreasing value) gives the positive volume.
    let vol = m.signed_volume();
    let exact = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    assert!((vol - exact).abs() / exact < 0.03, "volume {vol} vs {exact}");
    // The opposite field flips the orientation.
    let neg: Vec<f64> = vals.iter().map(|v| -v).collect();
    let m2 = marching_cubes(&neg, &grid, 0.0).unwrap();
    assert!((m2.signed_volume() + vol).abs() < 1e-9);
}

#[test]
fn torus_is_closed_with_genus_one() {
    let (big, small) = (0.3, 0.1);
    let h = 0.025;
    let grid = Grid3 { origin: [-0.45, -0.45, -0.16], spacing: [h; 3], dims: [37, 37, 14] };
    let vals = sample(&grid, |p| {
        let q = (p[0] * p[0] + p[1] * p[1]).sqrt() - big;
        small - (q * q + p[2] * p[2]).sqrt()
    });
    let m = marching_cubes(&vals, &grid, 0.0).unwrap();
    assert_eq!(check_closed_oriented(&m), 0);
    for v in &m.vertices {
        let q = (v[0] * v[0] + v[1] * v[1]).sqrt() - big;
        let d = (q * q + v[2] * v[2]).sqrt();
        assert!((d - small).abs() < 0.1 * h, "vertex at tube radius {d}");
    }
    let exact = 2.0 * std::f64::consts::PI.powi(2) * big * small * small;
    assert!((m.signed_volume() - exact).abs() / exact < 0.05);
}

#[test]
fn ambiguous_saddles_stay_watertight() {
    // Random-sign fields are full of ambiguous faces; with values 0 on the boundary layer the
    // surface is closed, so every edge must still be shared by exactly two faces.
    let n = 12;
    let grid = Grid3 { origin: [0.0; 3], spacing: [1.0; 3], dims: [n, n, n] };
    let mut s = 12345u64;
    let vals: Vec<f64> = grid
        .points()
        .into_iter()
        .map(|p| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let border = p.iter().any(|c| *c == 0.0 || *c == (n - 1) as f64);
            if border {
                -1.0
            } else {
                (s % 1000) as f64 / 500.0 - 1.0
            }
        })
        .collect();
    let m = marching_cubes(&vals, &grid, 0.0).unwrap();
    assert!(!m.faces.is_empty());
    check_closed_oriented(&m);
}

#[test]
fn invalid_grids_are_rejected() {
    let g = Grid3 { origin: [0.0; 3], spacing: [1.0; 3], dims: [2, 2, 2] };
    assert!(marching_cubes(&[0.0; 7], &g, 0.0).is_err());
    assert!(marching_cubes(&[f64::NAN; 8], &g, 0.0).is_err());
    assert!(marching_cubes(&[0.0; 8], &g, f64::NAN).is_err());
    assert!(marching_cubes(&[0.0; 8], &Grid3 { spacing: [0.0, 1.0, 1.0], ..g }, 0.0).is_err());
    assert!(marching_cubes(&[0.0; 4], &Grid3 { dims: [1, 2, 2], ..g }, 0.0).is_err());
    // No crossing: an empty mesh.
    assert!(marching_cubes(&[1.0; 8], &g, 0.0).unwrap().faces.is_empty());
}
