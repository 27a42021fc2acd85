//! Every crate error becomes the Python exception whose meaning matches: bad input is a
//! `ValueError`, an unknown id a `KeyError`, a file problem an `OSError`.
use pyo3::exceptions::{PyKeyError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::PyErr;

use crate::FistdError;

impl From<FistdError> for PyErr {
    fn from(e: FistdError) -> PyErr {
        let msg = e.to_string();
        match e {
            FistdError::InvalidArgument(_) | FistdError::InvalidMesh(_) => PyValueError::new_err(msg),
            FistdError::UnknownKey(_) => PyKeyError::new_err(msg),
            FistdError::Io(_) => PyOSError::new_err(msg),
            FistdError::Numerical(_) | FistdError::InvalidState(_) => PyRuntimeError::new_err(msg),
        }
    }
}
