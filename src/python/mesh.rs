//! `fistd.objects.Mesh`: an object's mesh and mass properties, read-only.
use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::{Matrix3, Point3};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use super::arrays::{points_from, rows_f64};
use crate::geometry::{io, RepairReport, TriMesh};
use crate::objects::{MassSource, ObjectModel};
use crate::{ensure_arg, Result};

/// A repair report's counts in a fixed order (for pickling) and their names (for `repairs`).
const REPAIR_FIELDS: [&str; 10] = [
    "degenerate_faces",
    "duplicate_faces",
    "cancelling_faces",
    "flipped_faces",
    "filled_holes",
    "added_faces",
    "open_edges",
    "nonmanifold_edges",
    "unorientable_components",
    "components",
];

fn report_counts(r: &RepairReport) -> [usize; 10] {
    [
        r.degenerate_faces,
        r.duplicate_faces,
        r.cancelling_faces,
        r.flipped_faces,
        r.filled_holes,
        r.added_faces,
        r.open_edges,
        r.nonmanifold_edges,
        r.unorientable_components,
        r.components,
    ]
}

fn report_from(c: [usize; 10], storage_rounding: f64) -> RepairReport {
    RepairReport {
        degenerate_faces: c[0],
        duplicate_faces: c[1],
        cancelling_faces: c[2],
        flipped_faces: c[3],
        filled_holes: c[4],
        added_faces: c[5],
        open_edges: c[6],
        nonmanifold_edges: c[7],
        unorientable_components: c[8],
        components: c[9],
        storage_rounding,
    }
}

/// Reads `(F, 3)` vertex indices.
fn faces_from(a: &PyReadonlyArray2<'_, i64>) -> Result<Vec<[u32; 3]>> {
    let v = a.as_array();
    ensure_arg!(v.ncols() == 3, "faces must have shape (F, 3), got {:?}", v.shape());
    ensure_arg!(
        v.iter().all(|&i| (0..=u32::MAX as i64).contains(&i)),
        "faces must hold non-negative vertex indices"
    );
    Ok(v.rows().into_iter().map(|r| [r[0] as u32, r[1] as u32, r[2] as u32]).collect())
}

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

    /// What loading repaired and left (see `fistd.objects.load_file`): counts of dropped degenerate,
    /// duplicated and cancelling faces, faces turned outward, holes closed (and faces added),
    /// edges left open or non-manifold, components, and `storage_rounding` (m), the rounding of
    /// the file's coordinates; `summary` says it in words ("" when nothing was repaired).
    #[getter]
    fn repairs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = &self.model.repairs;
        let d = PyDict::new(py);
        for (k, v) in REPAIR_FIELDS.iter().zip(report_counts(r)) {
            d.set_item(k, v)?;
        }
        d.set_item("storage_rounding", r.storage_rounding)?;
        d.set_item("summary", r.summary())?;
        Ok(d)
    }

    /// Pickles as its parts (mesh, mass and mass properties as computed), so a worker process
    /// gets the same object bit for bit, without re-reading a file.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let m = &self.model;
        let inertia: Vec<f64> = m.inertia.as_slice().to_vec(); // column-major
        let o = m.original_origin;
        let state = (
            m.name.clone(),
            self.vertices(py),
            self.faces(py),
            m.mass,
            self.mass_source(),
            (m.volume, m.area, m.radius),
            inertia,
            (o.x, o.y, o.z),
            report_counts(&m.repairs).to_vec(),
            m.repairs.storage_rounding,
        );
        let restore = py.import("fistd._core")?.getattr("_mesh_from_state")?;
        Ok((restore, (state,).into_pyobject(py)?))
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

/// The inverse of `Mesh.__reduce__`.
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn _mesh_from_state(
    state: (
        String,
        PyReadonlyArray2<'_, f64>,
        PyReadonlyArray2<'_, i64>,
        f64,
        String,
        (f64, f64, f64),
        Vec<f64>,
        (f64, f64, f64),
        Vec<usize>,
        f64,
    ),
) -> PyResult<PyMesh> {
    let (name, v, f, mass, source, (volume, area, radius), inertia, o, counts, rounding) = state;
    let mesh = TriMesh::new(points_from("vertices", &v)?, faces_from(&f)?)?;
    let mass_source = match source.as_str() {
        "published" => MassSource::Published,
        "estimated" => MassSource::Estimated,
        other => return Err(crate::invalid_arg!("unknown mass source {other:?} in a pickled Mesh").into()),
    };
    ensure_arg!(
        inertia.len() == 9 && counts.len() == REPAIR_FIELDS.len(),
        "a pickled Mesh has 9 inertia entries and {} repair counts",
        REPAIR_FIELDS.len()
    );
    let counts: [usize; 10] = counts.try_into().expect("length checked");
    let model = ObjectModel {
        name,
        mesh,
        mass,
        mass_source,
        volume,
        area,
        inertia: Matrix3::from_column_slice(&inertia),
        radius,
        original_origin: Point3::new(o.0, o.1, o.2),
        repairs: report_from(counts, rounding),
    };
    Ok(PyMesh { model: Arc::new(model) })
}

/// An object from `(V, 3)` vertices (metres) and `(F, 3)` faces, repaired as a loaded file is.
#[pyfunction]
pub fn mesh_from_arrays(
    py: Python<'_>,
    name: &str,
    vertices: PyReadonlyArray2<'_, f64>,
    faces: PyReadonlyArray2<'_, i64>,
    mass: f64,
) -> PyResult<PyMesh> {
    let mesh = TriMesh::new(points_from("vertices", &vertices)?, faces_from(&faces)?)?;
    let model = super::detached(py, || {
        mesh.welded(io::WELD_TOLERANCE).and_then(|m| ObjectModel::from_mesh(name, m, mass))
    })?;
    Ok(PyMesh { model: Arc::new(model) })
}
