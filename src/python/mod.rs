//! The PyO3 bindings: thin wrappers that convert arrays and errors; no logic lives here.
mod arrays;
mod errors;
mod explore;
mod grasp;
mod mesh;
mod objects;
mod recognition;
mod surface;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<mesh::PyMesh>()?;
    m.add_class::<explore::ExploreCore>()?;
    m.add_function(wrap_pyfunction!(objects::ycb_available, m)?)?;
    m.add_function(wrap_pyfunction!(objects::ycb_catalog, m)?)?;
    m.add_function(wrap_pyfunction!(objects::ycb_load, m)?)?;
    m.add_function(wrap_pyfunction!(objects::load_file, m)?)?;
    grasp::register(m)?;
    surface::register(m)?;
    recognition::register(m)?;
    Ok(())
}
