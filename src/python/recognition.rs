//! Augmentation, classification and registration behind `fistd.Recognizer`.
use pyo3::prelude::*;

/// Adds the recognition classes and functions to the `_core` module.
pub fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
