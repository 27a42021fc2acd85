//! Grasp detection and trials behind `fistd.grasp`.
use pyo3::prelude::*;

/// Adds the grasp classes and functions to the `_core` module.
pub fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
