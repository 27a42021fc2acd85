//! Conversions between numpy arrays and the core's point types. Every array handed to Python is
//! freshly allocated.
use nalgebra::{Point3, Vector3};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::ensure_arg;
use crate::error::Result;

/// Reads an `(N, 3)` float64 array of points, rejecting other shapes and non-finite values.
pub fn points_from(name: &str, a: &PyReadonlyArray2<'_, f64>) -> Result<Vec<Point3<f64>>> {
    let v = a.as_array();
    ensure_arg!(v.ncols() == 3, "{name} must have shape (N, 3), got {:?}", v.shape());
    ensure_arg!(v.iter().all(|x| x.is_finite()), "{name} must be finite (no NaN or infinity)");
    Ok(v.rows().into_iter().map(|r| Point3::new(r[0], r[1], r[2])).collect())
}

/// Reads an `(N, 3)` float64 array as vectors.
pub fn vectors_from(name: &str, a: &PyReadonlyArray2<'_, f64>) -> Result<Vec<Vector3<f64>>> {
    Ok(points_from(name, a)?.into_iter().map(|p| p.coords).collect())
}

/// `(N, 3)` float64 array of `rows`.
pub fn rows_f64<'py>(
    py: Python<'py>,
    rows: impl ExactSizeIterator<Item = [f64; 3]>,
) -> Bound<'py, PyArray2<f64>> {
    let n = rows.len();
    let flat: Vec<f64> = rows.flatten().collect();
    Array2::from_shape_vec((n, 3), flat).expect("n rows of 3").into_pyarray(py)
}

/// A float32 array of the given shape from flat row-major data.
pub fn f32_array<'py>(py: Python<'py>, data: Vec<f32>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    let a = PyArray1::from_vec(py, data);
    Ok(a.reshape(shape.to_vec())?.into_any())
}
