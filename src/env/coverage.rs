//! The coverage reward's measure: the share of the object's true surface area that lies within
//! `radius` of some contact. The surface is discretised by the mesh's own faces (a face counts
//! when its centroid is within reach, weighted by its area); YCB faces are a few millimetres
//! across, far below the 1 cm radius.
use nalgebra::Point3;

use crate::geometry::grid_index::GridIndex;
use crate::geometry::TriMesh;

/// The per-object part, built once: face centroids in a spatial hash and face areas.
#[derive(Clone, Debug)]
pub struct CoverageMap {
    index: GridIndex,
    areas: Vec<f64>,
    total: f64,
    radius: f64,
}

impl CoverageMap {
    /// Indexes `mesh` (object frame) for coverage within `radius`.
    pub fn new(mesh: &TriMesh, radius: f64) -> Self {
        let centroids = (0..mesh.faces().len()).map(|f| mesh.face_centroid(f)).collect();
        let areas: Vec<f64> = (0..mesh.faces().len()).map(|f| mesh.face_area(f)).collect();
        let total = areas.iter().sum();
        Self { index: GridIndex::new(centroids, radius), areas, total, radius }
    }

    /// A fresh, uncovered state for one episode.
    pub fn state(&self) -> CoverageState {
        CoverageState { covered: vec![false; self.areas.len()], area: 0.0 }
    }

    /// Marks the faces within reach of `contact` (object frame); returns the covered share after.
    pub fn cover(&self, state: &mut CoverageState, contact: &Point3<f64>) -> f64 {
        self.index.for_each_within(contact, self.radius, |f| {
            let f = f as usize;
            if !state.covered[f] {
                state.covered[f] = true;
                state.area += self.areas[f];
            }
        });
        self.share(state)
    }

    /// The covered share of the surface, in [0, 1].
    pub fn share(&self, state: &CoverageState) -> f64 {
        (state.area / self.total).min(1.0)
    }
}

/// Which faces an episode has covered.
#[derive(Clone, Debug)]
pub struct CoverageState {
    covered: Vec<bool>,
    area: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn a_contact_on_a_sphere_covers_its_spherical_cap() {
        // The area of a sphere within chord distance ρ of a surface point is π ρ²: share ρ²/(4R²).
        let r = 0.05;
        let m = TriMesh::uv_sphere(r, 200, 400).unwrap();
        let map = CoverageMap::new(&m, 0.01);
        let mut s = map.state();
        let share = map.cover(&mut s, &Point3::new(r * 0.6, 0.0, r * 0.8));
        let exact = 0.01f64.powi(2) / (4.0 * r * r);
        assert!((share / exact - 1.0).abs() < 0.05, "{share} vs {exact}");
        // Covering the same place again adds nothing; the antipode doubles it.
        assert_eq!(map.cover(&mut s, &Point3::new(r * 0.6, 0.0, r * 0.8)), share);
        let twice = map.cover(&mut s, &Point3::from(-Vector3::new(r * 0.6, 0.0, r * 0.8)));
        assert!((twice / (2.0 * exact) - 1.0).abs() < 0.05);
    }
}
