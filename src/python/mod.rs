//! The PyO3 bindings: thin wrappers that convert arrays and errors; no logic lives here.
mod arrays;
mod batch;
mod errors;
mod explore;
mod grasp;
mod mesh;
mod objects;
mod recognition;
mod render;
mod surface;
mod touch;

use pyo3::prelude::*;

/// Runs `f` without the GIL, on the process's own thread pool: every long call releases the GIL,
/// and every parallel region runs where a `fork`ed child can run it too (see [`crate::parallel`]).
pub(crate) fn detached<T: Send>(py: Python<'_>, f: impl FnOnce() -> T + Send) -> T {
    py.detach(|| crate::parallel::install(f))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<mesh::PyMesh>()?;
    m.add_class::<explore::ExploreCore>()?;
    m.add_class::<batch::ExploreBatchCore>()?;
    m.add_function(wrap_pyfunction!(objects::ycb_available, m)?)?;
    m.add_function(wrap_pyfunction!(objects::ycb_catalog, m)?)?;
    m.add_function(wrap_pyfunction!(objects::ycb_load, m)?)?;
    m.add_function(wrap_pyfunction!(objects::load_file, m)?)?;
    m.add_function(wrap_pyfunction!(mesh::mesh_from_arrays, m)?)?;
    m.add_function(wrap_pyfunction!(mesh::_mesh_from_state, m)?)?;
    grasp::register(m)?;
    surface::register(m)?;
    recognition::register(m)?;
    touch::register(m)?;
    Ok(())
}
