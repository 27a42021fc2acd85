//! Indexed triangle meshes: validation, welding, and the mass properties of the solid they bound.
use std::collections::HashMap;

use nalgebra::{Matrix3, Point3, Vector3};

use crate::error::{FistdError, Result};

/// An indexed triangle mesh in metres. Built through [`TriMesh::new`], which validates it, so every
/// `TriMesh` in the crate is non-empty, finite and has at least one face of positive area.
#[derive(Clone, Debug, PartialEq)]
pub struct TriMesh {
    vertices: Vec<Point3<f64>>,
    faces: Vec<[u32; 3]>,
}

/// Volume, centroid and inertia of the solid a closed mesh bounds, at unit density unless scaled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassProperties {
    /// Enclosed volume (m³); the absolute value of the signed volume.
    pub volume: f64,
    /// Volume centroid (centre of mass at uniform density).
    pub centroid: Point3<f64>,
    /// Inertia tensor about the centroid for the given mass (kg·m²).
    pub inertia: Matrix3<f64>,
    /// The mass these properties were scaled to (kg).
    pub mass: f64,
}

impl TriMesh {
    /// Validates and builds a mesh: at least one face, finite coordinates, indices in range, and
    /// at least one face of positive area. Degenerate faces are kept (see [`TriMesh::welded`]).
    pub fn new(vertices: Vec<Point3<f64>>, faces: Vec<[u32; 3]>) -> Result<Self> {
        if vertices.is_empty() || faces.is_empty() {
            return Err(FistdError::InvalidMesh(format!(
                "the mesh is empty ({} vertices, {} faces); a mesh needs at least one triangle",
                vertices.len(),
                faces.len()
            )));
        }
        if let Some(i) = vertices.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(FistdError::InvalidMesh(format!(
                "vertex {i} is not finite ({:?}); every coordinate must be a finite number",
                vertices[i].coords.as_slice()
            )));
        }
        let n = vertices.len() as u32;
        if let Some(f) = faces.iter().position(|f| f.iter().any(|&i| i >= n)) {
            return Err(FistdError::InvalidMesh(format!(
                "face {f} has indices {:?} but there are only {n} vertices (valid: 0..{n})",
                faces[f]
            )));
        }
        let mesh = Self { vertices, faces };
        let scale = mesh.bounding_diagonal().max(f64::MIN_POSITIVE);
        if !(0..mesh.faces.len()).any(|f| mesh.face_area(f) > 1e-12 * scale * scale) {
            return Err(FistdError::InvalidMesh(
                "every face has zero area (all vertices coincide or are collinear)".into(),
            ));
        }
        Ok(mesh)
    }

    /// The vertices (object frame, metres).
    pub fn vertices(&self) -> &[Point3<f64>] {
        &self.vertices
    }

    /// The faces as vertex index triples, counter-clockwise seen from outside.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// The three corners of face `f`.
    pub fn triangle(&self, f: usize) -> [Point3<f64>; 3] {
        let [a, b, c] = self.faces[f];
        [self.vertices[a as usize], self.vertices[b as usize], self.vertices[c as usize]]
    }

    /// Area of face `f`.
    pub fn face_area(&self, f: usize) -> f64 {
        let [a, b, c] = self.triangle(f);
        0.5 * (b - a).cross(&(c - a)).norm()
    }

    /// Unit normal of face `f` by the right-hand rule (zero for a degenerate face).
    pub fn face_normal(&self, f: usize) -> Vector3<f64> {
        let [a, b, c] = self.triangle(f);
        (b - a).cross(&(c - a)).try_normalize(0.0).unwrap_or_else(Vector3::zeros)
    }

    /// Centroid of face `f`.
    pub fn face_centroid(&self, f: usize) -> Point3<f64> {
        let [a, b, c] = self.triangle(f);
        Point3::from((a.coords + b.coords + c.coords) / 3.0)
    }

    /// Area-weighted vertex normals (the smooth normals of a scanned surface); a vertex of only
    /// degenerate faces gets +z.
    pub fn vertex_normals(&self) -> Vec<Vector3<f64>> {
        let mut n = vec![Vector3::zeros(); self.vertices.len()];
        for (f, idx) in self.faces.iter().enumerate() {
            let [a, b, c] = self.triangle(f);
            let w = (b - a).cross(&(c - a));
            for &i in idx {
                n[i as usize] += w;
            }
        }
        n.into_iter().map(|v| v.try_normalize(1e-300).unwrap_or_else(Vector3::z)).collect()
    }

    /// Total surface area (m²).
    pub fn area(&self) -> f64 {
        (0..self.faces.len()).map(|f| self.face_area(f)).sum()
    }

    /// Axis-aligned bounds (min, max).
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        let mut lo = self.vertices[0];
        let mut hi = self.vertices[0];
        for v in &self.vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        (lo, hi)
    }

    fn bounding_diagonal(&self) -> f64 {
        let (lo, hi) = self.bounds();
        (hi - lo).norm()
    }

    /// Largest distance of a vertex from `centre`.
    pub fn radius_about(&self, centre: &Point3<f64>) -> f64 {
        self.vertices.iter().map(|v| (v - centre).norm()).fold(0.0, f64::max)
    }

    /// Merges vertices closer than `tolerance` (STL files arrive as triangle soup), then drops
    /// faces that became degenerate (two equal indices) and vertices no face uses.
    pub fn welded(&self, tolerance: f64) -> Result<Self> {
        let cell = tolerance.max(1e-12);
        let key = |p: &Point3<f64>| {
            [(p.x / cell).round() as i64, (p.y / cell).round() as i64, (p.z / cell).round() as i64]
        };
        let mut index_of: HashMap<[i64; 3], u32> = HashMap::with_capacity(self.vertices.len());
        let mut vertices = Vec::new();
        let remap: Vec<u32> = self
            .vertices
            .iter()
            .map(|v| {
                *index_of.entry(key(v)).or_insert_with(|| {
                    vertices.push(*v);
                    (vertices.len() - 1) as u32
                })
            })
            .collect();
        let faces: Vec<[u32; 3]> = self
            .faces
            .iter()
            .map(|f| f.map(|i| remap[i as usize]))
            .filter(|[a, b, c]| a != b && b != c && a != c)
            .collect();
        Self::new(vertices, faces).map(|m| m.without_unused_vertices())
    }

    fn without_unused_vertices(self) -> Self {
        let mut used = vec![u32::MAX; self.vertices.len()];
        let mut vertices = Vec::with_capacity(self.vertices.len());
        let faces = self
            .faces
            .iter()
            .map(|f| {
                f.map(|i| {
                    if used[i as usize] == u32::MAX {
                        used[i as usize] = vertices.len() as u32;
                        vertices.push(self.vertices[i as usize]);
                    }
                    used[i as usize]
                })
            })
            .collect();
        Self { vertices, faces }
    }

    /// The same mesh with every vertex mapped by `f`.
    pub fn map_vertices(&self, f: impl Fn(&Point3<f64>) -> Point3<f64>) -> Self {
        Self { vertices: self.vertices.iter().map(f).collect(), faces: self.faces.clone() }
    }

    /// Volume, centroid and inertia of the enclosed solid scaled to `mass`, by summing signed
    /// tetrahedra from the origin (exact for a closed, consistently oriented mesh). A mesh whose
    /// faces point inwards gets the same answer (the sign is taken out). Fails when the enclosed
    /// volume is negligible (an open sheet), where a solid's properties are meaningless.
    pub fn mass_properties(&self, mass: f64) -> Result<MassProperties> {
        // Second moments of a tetrahedron (0, a, b, c): det/120 * (Σ_i v_i v_iᵀ + (Σ v_i)(Σ v_i)ᵀ).
        // The tetrahedra fan from the bounds' centre, not the origin: a 5 cm box 100 km away would
        // otherwise lose its volume and inertia to cancellation between terms of order 1e15.
        let (lo, hi) = self.bounds();
        let reference = nalgebra::center(&lo, &hi);
        let mut volume = 0.0;
        let mut first = Vector3::zeros();
        let mut second = Matrix3::zeros();
        for f in 0..self.faces.len() {
            let [a, b, c] = self.triangle(f).map(|p| p - reference);
            let det = a.dot(&b.cross(&c));
            volume += det / 6.0;
            first += det / 24.0 * (a + b + c);
            let s = a + b + c;
            second +=
                det / 120.0 * (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose());
        }
        let box_volume = (hi - lo).iter().map(|e| e.max(1e-12)).product::<f64>();
        if volume.abs() < 1e-6 * box_volume {
            return Err(FistdError::InvalidMesh(format!(
                "the mesh encloses no volume ({volume:.3e} m³ in a {box_volume:.3e} m³ box); \
                 mass properties need a closed surface"
            )));
        }
        let sign = volume.signum();
        let (volume, first, second) = (volume * sign, first * sign, second * sign);
        let centroid = first / volume;
        // Covariance about the centroid (parallel axis), then inertia = tr(C) I − C.
        let cov = second - volume * centroid * centroid.transpose();
        let density = mass / volume;
        let inertia = density * (Matrix3::identity() * cov.trace() - cov);
        Ok(MassProperties { volume, centroid: reference + centroid, inertia, mass })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_mass_properties_match_closed_form() {
        let (a, b, c) = (0.1, 0.04, 0.02);
        let m = TriMesh::cuboid(Vector3::new(a / 2.0, b / 2.0, c / 2.0))
            .map_vertices(|v| v + Vector3::new(0.3, -0.2, 0.1));
        let p = m.mass_properties(2.0).unwrap();
        assert!((p.volume - a * b * c).abs() < 1e-12);
        assert!((p.centroid - Point3::new(0.3, -0.2, 0.1)).norm() < 1e-12);
        let expect = Matrix3::from_diagonal(&Vector3::new(
            2.0 / 12.0 * (b * b + c * c),
            2.0 / 12.0 * (a * a + c * c),
            2.0 / 12.0 * (a * a + b * b),
        ));
        assert!((p.inertia - expect).norm() < 1e-12, "{}", p.inertia);
        assert!((m.area() - 2.0 * (a * b + b * c + a * c)).abs() < 1e-12);
        // Every face normal points away from the centre.
        for f in 0..12 {
            assert!(m.face_normal(f).dot(&(m.face_centroid(f) - p.centroid)) > 0.0);
        }
    }

    #[test]
    fn mass_properties_hold_far_from_the_origin() {
        // The case: a 5 cm box 100 km away lost 6 % of its volume and gained 2,700× its
        // inertia when the tetrahedra fanned from the origin.
        let near = TriMesh::cuboid(Vector3::new(0.025, 0.025, 0.025));
        let offset = Vector3::new(1e5, -2e5, 3e4);
        let far = near.map_vertices(|v| v + offset);
        let (p, q) = (near.mass_properties(1.0).unwrap(), far.mass_properties(1.0).unwrap());
        assert!((q.volume / p.volume - 1.0).abs() < 1e-8, "{} vs {}", q.volume, p.volume);
        assert!((q.inertia - p.inertia).norm() < 1e-7 * p.inertia.norm(), "{}", q.inertia);
        assert!((q.centroid.coords - offset).norm() < 1e-9);
    }

    #[test]
    fn inward_faces_give_the_same_volume() {
        let m = TriMesh::cuboid(Vector3::new(1.0, 2.0, 3.0));
        let flipped =
            TriMesh::new(m.vertices().to_vec(), m.faces().iter().map(|[a, b, c]| [*a, *c, *b]).collect())
                .unwrap();
        assert!((flipped.mass_properties(1.0).unwrap().volume - 48.0).abs() < 1e-9);
    }

    #[test]
    fn welding_a_soup_restores_shared_vertices() {
        let m = TriMesh::cuboid(Vector3::new(1.0, 1.0, 1.0));
        let soup_v: Vec<Point3<f64>> = (0..12).flat_map(|f| m.triangle(f)).collect();
        let soup_f: Vec<[u32; 3]> = (0..12u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
        let w = TriMesh::new(soup_v, soup_f).unwrap().welded(1e-9).unwrap();
        assert_eq!(w.vertices().len(), 8);
        assert_eq!(w.faces().len(), 12);
        assert!((w.mass_properties(1.0).unwrap().volume - 8.0).abs() < 1e-12);
    }

    #[test]
    fn bad_meshes_are_rejected_with_reasons() {
        let p = |x: f64| Point3::new(x, 0.0, 0.0);
        let e = TriMesh::new(vec![], vec![]).unwrap_err();
        assert!(e.to_string().contains("empty"));
        let e = TriMesh::new(vec![p(0.0), p(1.0), p(2.0)], vec![[0, 1, 2]]).unwrap_err();
        assert!(e.to_string().contains("collinear"), "{e}");
        let e = TriMesh::new(vec![p(0.0), p(f64::NAN), p(2.0)], vec![[0, 1, 2]]).unwrap_err();
        assert!(e.to_string().contains("not finite"));
        let e = TriMesh::new(vec![p(0.0), p(1.0)], vec![[0, 1, 5]]).unwrap_err();
        assert!(e.to_string().contains("only 2 vertices"));
        let sheet = TriMesh::new(
            vec![p(0.0), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0)],
            vec![[0, 1, 2]],
        )
        .unwrap();
        assert!(sheet.mass_properties(1.0).unwrap_err().to_string().contains("no volume"));
    }
}
