//! Gaussian processes, uGPIS and GPIS behind `fistd.GaussianProcess`, `fistd.UGPIS`, `fistd.GPIS`.
use pyo3::prelude::*;

/// Adds the surface classes to the `_core` module.
pub fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
