//! `fistd.objects.Mesh`: an object's mesh and mass properties, read-only.
use std::path::PathBuf;
use std::sync::Arc;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;

use super::arrays::rows_f64;
use crate::geometry::io;
use crate::objects::{MassSource, ObjectModel};

/// A rigid object's mesh in its object frame (origin at the volume centroid), metres and kg.
#[pyclass(name = "Mesh", module = "fistd._core", frozen)]
pub struct PyMesh {
    pub(crate) model: Arc<ObjectModel>,
}

#[pymethods]
impl PyMesh {
    /// `(V, 3)` float64 vertices in the object frame, metres.
    #[getter]
    fn vertices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows_f64(py, self.model.mesh.vertices().iter().map(|v| [v.x, v.y, v.z]))
    }

    /// `(F, 3)` int64 vertex indices, counter-clockwise seen from outside.
    #[getter]
    fn faces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let f = self.model.mesh.faces();
        let flat = f.iter().flat_map(|t| t.map(i64::from)).collect();
        Array2::from_shape_vec((f.len(), 3), flat).expect("F rows of 3").into_pyarray(py)
    }

    /// Mass in kg.
    #[getter]
    fn mass(&self) -> f64 {
        self.model.mass
    }

    /// `"published"` (the YCB table, or the mass you gave) or `"estimated"` (volume × density).
    #[getter]
    fn mass_source(&self) -> &'static str {
        match self.model.mass_source {
            MassSource::Published => "published",
            MassSource::Estimated => "estimated",
        }
    }

    /// The YCB id or the file stem.
    #[getter]
    fn name(&self) -> &str {
        &self.model.name
    }

    /// Surface area, m².
    #[getter]
    fn area(&self) -> f64 {
        self.model.area
    }

    /// Enclosed volume, m³.
    #[getter]
    fn volume(&self) -> f64 {
        self.model.volume
    }

    /// `(3, 3)` inertia about the centre of mass (the origin), kg·m².
    #[getter]
    fn inertia<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let m = self.model.inertia;
        rows_f64(py, (0..3).map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]))
    }

    /// Largest distance of a vertex from the centre of mass, m.
    #[getter]
    fn radius(&self) -> f64 {
        self.model.radius
    }

    /// Where the source file's origin lies in the object frame (undoes the recentring).
    #[getter]
    fn original_origin(&self) -> (f64, f64, f64) {
        let o = self.model.original_origin;
        (o.x, o.y, o.z)
    }

    /// Writes the mesh (object frame) as PLY, OBJ or STL, by the path's extension.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        Ok(io::save(&self.model.mesh, &path)?)
    }

    fn __repr__(&self) -> String {
        format!(
            "Mesh(name={:?}, vertices={}, faces={}, mass={:.4} kg)",
            self.model.name,
            self.model.mesh.vertices().len(),
            self.model.mesh.faces().len(),
            self.model.mass
        )
    }
}
