//! `fistd._core.ProbePredictor`: the probe's predicted travel along poke lines for registered
//! support-set hypotheses (`crate::recognition::touch_prediction`), behind
//! `fistd.policies.Disambiguate`.
use std::sync::Arc;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use numpy::ndarray::{Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::prelude::*;

use super::arrays::{points_from, rows_f64, vectors_from};
use super::detached;
use super::mesh::PyMesh;
use crate::env::action;
use crate::recognition::registration::Similarity;
use crate::recognition::touch_prediction::{predicted_contacts, predicted_travel, Hypothesis, PokeLine};
use crate::sim::world::ObjectShape;
use crate::{ensure_arg, Result};

/// Reads a row-major `[[sR, t], [0, 1]]` similarity (what `RegistrationTargets.register` returns).
fn similarity_from(m: &numpy::ndarray::ArrayView2<'_, f64>, k: usize) -> Result<Similarity> {
    ensure_arg!(m.iter().all(|v| v.is_finite()), "transforms[{k}] must be finite");
    ensure_arg!(
        (m[[3, 0]], m[[3, 1]], m[[3, 2]], m[[3, 3]]) == (0.0, 0.0, 0.0, 1.0),
        "transforms[{k}] must end in the row [0, 0, 0, 1]"
    );
    let a = Matrix3::from_fn(|i, j| m[[i, j]]);
    let det = a.determinant();
    ensure_arg!(det > 0.0, "transforms[{k}] must be a similarity with a positive scale (det {det:.3e})");
    let s = det.cbrt();
    let r = a / s;
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    ensure_arg!(err < 1e-6, "transforms[{k}] must be s·R with R a rotation (R^T R off by {err:.1e})");
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = Translation3::new(m[[0, 3]], m[[1, 3]], m[[2, 3]]);
    Ok(Similarity { isometry: Isometry3::from_parts(t, rotation), scale: s })
}

/// The support set's collision shapes and the probe radius, built once (the BVH build dominates).
#[pyclass(name = "ProbePredictor", module = "fistd._core", frozen)]
pub struct PyProbePredictor {
    shapes: Arc<Vec<ObjectShape>>,
    probe_radius: f64,
}

#[pymethods]
impl PyProbePredictor {
    #[new]
    fn new(py: Python<'_>, meshes: Vec<PyRef<'_, PyMesh>>, probe_radius: f64) -> PyResult<Self> {
        ensure_arg!(
            probe_radius > 0.0 && probe_radius.is_finite(),
            "probe_radius must be positive, got {probe_radius}"
        );
        ensure_arg!(!meshes.is_empty(), "meshes must not be empty");
        let models: Vec<_> = meshes.iter().map(|m| Arc::clone(&m.model)).collect();
        let shapes =
            detached(py, || models.iter().map(|m| ObjectShape::new(&m.mesh)).collect::<Result<Vec<_>>>())?;
        Ok(Self { shapes: Arc::new(shapes), probe_radius })
    }

    fn __len__(&self) -> usize {
        self.shapes.len()
    }

    /// The probe radius, metres.
    #[getter]
    fn probe_radius(&self) -> f64 {
        self.probe_radius
    }

    /// `(K, M)` float64: how far the probe would travel along line `j` (`origins[j]`,
    /// `directions[j]`, at most `lengths[j]`) before touching model `models[i]` placed by
    /// `transforms[i]` (`(K, 4, 4)`, world → model similarities); inf where it would not touch.
    fn travel<'py>(
        &self,
        py: Python<'py>,
        models: Vec<usize>,
        transforms: PyReadonlyArray3<'py, f64>,
        origins: PyReadonlyArray2<'py, f64>,
        directions: PyReadonlyArray2<'py, f64>,
        lengths: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (hyps, lines) = hypotheses_and_lines(&models, &transforms, &origins, &directions, &lengths)?;
        let shapes = Arc::clone(&self.shapes);
        let r = self.probe_radius;
        let out = detached(py, || predicted_travel(&shapes, &hyps, &lines, r))?;
        let a = Array2::from_shape_vec((hyps.len(), lines.len()), out).expect("K × M travels");
        Ok(a.into_pyarray(py))
    }

    /// What the env would record if it poked along each line and the object were each
    /// hypothesis (same arguments as :meth:`travel`): `(travel (K, M), points (K, M, 3), normals
    /// (K, M, 3))`, float64, world frame; the contact is the hypothesised surface's point nearest
    /// the probe centre where it stops and the smooth normal there facing the probe, as the env's
    /// sensor computes it. Where the probe would not touch: travel inf, point and normal NaN.
    #[allow(clippy::type_complexity)]
    fn contacts<'py>(
        &self,
        py: Python<'py>,
        models: Vec<usize>,
        transforms: PyReadonlyArray3<'py, f64>,
        origins: PyReadonlyArray2<'py, f64>,
        directions: PyReadonlyArray2<'py, f64>,
        lengths: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>)> {
        let (hyps, lines) = hypotheses_and_lines(&models, &transforms, &origins, &directions, &lengths)?;
        let shapes = Arc::clone(&self.shapes);
        let r = self.probe_radius;
        let out = detached(py, || predicted_contacts(&shapes, &hyps, &lines, r))?;
        let (k, m) = (hyps.len(), lines.len());
        let nan = [f64::NAN; 3];
        let travel = out.iter().map(|c| c.map_or(f64::INFINITY, |c| c.travel)).collect();
        let points = out.iter().flat_map(|c| c.map_or(nan, |c| c.point.coords.into())).collect();
        let normals = out.iter().flat_map(|c| c.map_or(nan, |c| c.normal.into())).collect();
        Ok((
            Array2::from_shape_vec((k, m), travel).expect("K × M travels").into_pyarray(py),
            Array3::from_shape_vec((k, m, 3), points).expect("K × M × 3 points").into_pyarray(py),
            Array3::from_shape_vec((k, m, 3), normals).expect("K × M × 3 normals").into_pyarray(py),
        ))
    }
}

/// The hypotheses and poke lines of a `ProbePredictor` call, checked.
fn hypotheses_and_lines(
    models: &[usize],
    transforms: &PyReadonlyArray3<'_, f64>,
    origins: &PyReadonlyArray2<'_, f64>,
    directions: &PyReadonlyArray2<'_, f64>,
    lengths: &PyReadonlyArray1<'_, f64>,
) -> Result<(Vec<Hypothesis>, Vec<PokeLine>)> {
    let tr = transforms.as_array();
    ensure_arg!(
        tr.ndim() == 3 && tr.shape()[0] == models.len() && tr.shape()[1..] == [4, 4],
        "transforms must have shape ({}, 4, 4), one per model, got {:?}",
        models.len(),
        tr.shape()
    );
    let hyps = models
        .iter()
        .enumerate()
        .map(|(k, &model)| {
            Ok(Hypothesis {
                model,
                to_model: similarity_from(&tr.index_axis(numpy::ndarray::Axis(0), k), k)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let o = points_from("origins", origins)?;
    let d = vectors_from("directions", directions)?;
    let len = lengths.as_array();
    ensure_arg!(
        o.len() == d.len() && o.len() == len.len(),
        "origins, directions and lengths must have the same length, got {}, {} and {}",
        o.len(),
        d.len(),
        len.len()
    );
    let lines = o
        .iter()
        .zip(&d)
        .zip(len.iter())
        .enumerate()
        .map(|(j, ((o, d), &l))| {
            let u: Vector3<f64> = d.try_normalize(1e-12).ok_or_else(|| {
                crate::error::FistdError::InvalidArgument(format!("directions[{j}] must not be zero"))
            })?;
            Ok(PokeLine { start: *o, direction: u, length: l })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((hyps, lines))
}

/// `(starts, directions, lengths)` of [`poke_lines`].
type Lines<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>);

/// The probe paths of poke actions `(M, 4)` in a workspace of `radius` around the origin, exactly
/// as the env pokes (`crate::env::action::clipped`, then `poke`; no table): `(starts (M, 3), unit directions
/// (M, 3), lengths (M,))`.
#[pyfunction]
fn poke_lines<'py>(
    py: Python<'py>,
    actions: PyReadonlyArray2<'py, f64>,
    radius: f64,
) -> PyResult<Lines<'py>> {
    let a = actions.as_array();
    ensure_arg!(a.ncols() == 4, "actions must have shape (M, 4), got {:?}", a.shape());
    ensure_arg!(radius > 0.0 && radius.is_finite(), "radius must be positive, got {radius}");
    // Clipped to [-1, 1] and checked as the env's step does, then decoded by the env's poke.
    let lines = a
        .rows()
        .into_iter()
        .map(|r| {
            let c = action::clipped(&r.to_vec(), 4)?;
            Ok(action::poke(&c, &Point3::origin(), radius))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((
        rows_f64(py, lines.iter().map(|l| [l.start.x, l.start.y, l.start.z])),
        rows_f64(py, lines.iter().map(|l| [l.direction.x, l.direction.y, l.direction.z])),
        PyArray1::from_vec(py, lines.iter().map(|l| l.length).collect()),
    ))
}

/// Adds `ProbePredictor` and `poke_lines` to the `_core` module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyProbePredictor>()?;
    m.add_function(wrap_pyfunction!(poke_lines, m)?)
}
