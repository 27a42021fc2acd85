//! Object library functions behind `fistd.objects`.
use std::path::PathBuf;
use std::sync::Arc;

use pyo3::prelude::*;

use super::detached;

use super::mesh::PyMesh;
use crate::objects::{catalog, ObjectModel, YcbLibrary};

/// The YCB ids whose mesh is in `ycb_dir`, in id order.
#[pyfunction]
pub fn ycb_available(ycb_dir: PathBuf) -> PyResult<Vec<&'static str>> {
    Ok(YcbLibrary::new(ycb_dir)?.available())
}

/// Every id of the catalogue with its mass (kg) and whether that mass is published.
#[pyfunction]
pub fn ycb_catalog(ycb_dir: PathBuf) -> PyResult<Vec<(&'static str, f64, bool)>> {
    let lib = YcbLibrary::new(ycb_dir)?;
    lib.available()
        .into_iter()
        .map(|id| {
            let e = catalog::entry(id).expect("available ids are catalogue ids");
            let m = match e.source {
                catalog::MassSource::Published => e.value,
                catalog::MassSource::Estimated => lib.load(id)?.mass,
            };
            Ok((id, m, e.source == catalog::MassSource::Published))
        })
        .collect()
}

/// Loads YCB object `object_id` from `ycb_dir`.
#[pyfunction]
pub fn ycb_load(py: Python<'_>, ycb_dir: PathBuf, object_id: &str) -> PyResult<PyMesh> {
    let lib = YcbLibrary::new(ycb_dir)?;
    let model = detached(py, || lib.load(object_id))?;
    Ok(PyMesh { model: Arc::new(model) })
}

/// Loads any STL/OBJ/PLY file as an object of `mass` kg.
#[pyfunction]
pub fn load_file(py: Python<'_>, path: PathBuf, mass: f64) -> PyResult<PyMesh> {
    let model = detached(py, || ObjectModel::from_file(&path, mass))?;
    Ok(PyMesh { model: Arc::new(model) })
}
