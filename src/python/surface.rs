//! Gaussian processes, uGPIS and GPIS behind `fistd.GaussianProcess`, `fistd.UGPIS`, `fistd.GPIS`
//! (the documented Python classes live in `fistd/surface.py`; these are their cores).
use std::path::PathBuf;

use nalgebra::Point3;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;

use super::detached;

use super::arrays::{points_from, rows_f64};
use crate::geometry::{io, TriMesh as GeoMesh};
use crate::surface::{
    marching_cubes as mc, CachePrecision, ExactGp, ExtractOptions, GpHyper, Gpis, GpisParams, Grid3,
    ImplicitSurface, Sheet, TrainOptions, Ugpis, UgpisParams,
};
use crate::{ensure_arg, Result};

/// `(mean, variance)` arrays.
type MeanVar<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);
/// `(points, normals)` arrays.
type PointsNormals<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);
/// `(inputs, targets)` arrays.
type InputsTargets<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>);

/// The variance cache's storage from a numpy-style dtype name.
fn cache_precision(dtype: &str) -> Result<CachePrecision> {
    match dtype {
        "float64" => Ok(CachePrecision::Double),
        "float32" => Ok(CachePrecision::Single),
        other => Err(crate::invalid_arg!("dtype must be \"float64\" or \"float32\", got {other:?}")),
    }
}

fn pts(name: &str, a: &PyReadonlyArray2<'_, f64>) -> Result<Vec<[f64; 3]>> {
    Ok(points_from(name, a)?.into_iter().map(|p| [p.x, p.y, p.z]).collect())
}

fn opt_pts(name: &str, a: &Option<PyReadonlyArray2<'_, f64>>) -> Result<Vec<[f64; 3]>> {
    a.as_ref().map_or(Ok(Vec::new()), |a| pts(name, a))
}

fn vec1<'py>(py: Python<'py>, v: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_vec(py, v)
}

fn rows<'py>(py: Python<'py>, v: &[[f64; 3]]) -> Bound<'py, PyArray2<f64>> {
    rows_f64(py, v.iter().copied())
}

/// Exact GP regression: scaled RBF kernel, Gaussian noise, constant mean (GPyTorch's `ExactGP`
/// with `ScaleKernel(RBFKernel())`, `GaussianLikelihood()`, `ConstantMean()`).
#[pyclass(name = "GaussianProcess", module = "fistd._core")]
pub struct PyGp {
    gp: ExactGp,
}

#[pymethods]
impl PyGp {
    #[new]
    #[pyo3(signature = (x, y, lengthscale, outputscale, noise, mean))]
    fn new(
        py: Python<'_>,
        x: PyReadonlyArray2<'_, f64>,
        y: PyReadonlyArray1<'_, f64>,
        lengthscale: f64,
        outputscale: f64,
        noise: f64,
        mean: f64,
    ) -> PyResult<Self> {
        let x = pts("x", &x)?;
        let y = y.as_slice()?.to_vec();
        let h = GpHyper { lengthscale, outputscale, noise, mean };
        Ok(PyGp { gp: detached(py, || ExactGp::fit(&x, &y, h))? })
    }

    /// `(mean, latent variance)` at `(M, 3)` query points.
    fn predict<'py>(&self, py: Python<'py>, xq: PyReadonlyArray2<'py, f64>) -> PyResult<MeanVar<'py>> {
        let q = pts("xq", &xq)?;
        let (m, v) = detached(py, || self.gp.predict(&q))?;
        Ok((vec1(py, m), vec1(py, v)))
    }

    /// Gradient of the posterior mean, `(M, 3)`.
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        xq: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = pts("xq", &xq)?;
        let g = detached(py, || self.gp.mean_gradient(&q))?;
        Ok(rows(py, &g))
    }

    fn log_marginal_likelihood(&self, py: Python<'_>) -> f64 {
        detached(py, || self.gp.log_marginal_likelihood())
    }

    /// `(lml, gradient)` with the gradient w.r.t. `[raw_lengthscale, raw_outputscale,
    /// raw_noise, mean]` (GPyTorch's softplus parametrisation).
    fn lml_and_grad<'py>(&self, py: Python<'py>) -> (f64, Bound<'py, PyArray1<f64>>) {
        let (l, g) = detached(py, || self.gp.lml_and_grad());
        (l, vec1(py, g.to_vec()))
    }

    #[pyo3(signature = (epochs, lr, train_mean))]
    fn train<'py>(
        &mut self,
        py: Python<'py>,
        epochs: usize,
        lr: f64,
        train_mean: bool,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let opts = TrainOptions { epochs, lr, train_mean, ..Default::default() };
        let (x, y, h) = (self.gp.inputs().to_vec(), self.gp.targets().to_vec(), self.gp.hyper());
        let (gp, rep) = detached(py, || ExactGp::train(&x, &y, h, opts))?;
        self.gp = gp;
        Ok(vec1(py, rep.losses))
    }

    /// `[lengthscale, outputscale, noise, mean]`.
    fn hyper(&self) -> [f64; 4] {
        let h = self.gp.hyper();
        [h.lengthscale, h.outputscale, h.noise, h.mean]
    }

    fn set_hyper(
        &mut self,
        py: Python<'_>,
        lengthscale: f64,
        outputscale: f64,
        noise: f64,
        mean: f64,
    ) -> PyResult<()> {
        let h = GpHyper { lengthscale, outputscale, noise, mean };
        let gp = &mut self.gp;
        Ok(detached(py, || gp.set_hyper(h))?)
    }

    fn jitter(&self) -> f64 {
        self.gp.jitter()
    }

    fn __len__(&self) -> usize {
        self.gp.len()
    }

    fn inputs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows(py, self.gp.inputs())
    }

    fn targets<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.gp.targets().to_vec())
    }

    /// Removes the points at `remove` and appends `(x, y)` incrementally (no refit).
    fn update(
        &mut self,
        py: Python<'_>,
        remove: Vec<usize>,
        x: PyReadonlyArray2<'_, f64>,
        y: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<()> {
        let x = pts("x", &x)?;
        let y = y.as_slice()?.to_vec();
        let gp = &mut self.gp;
        Ok(detached(py, || gp.update(&remove, &x, &y))?)
    }

    #[pyo3(signature = (q, dtype="float64"))]
    fn set_variance_grid(
        &mut self,
        py: Python<'_>,
        q: PyReadonlyArray2<'_, f64>,
        dtype: &str,
    ) -> PyResult<()> {
        let (q, precision) = (pts("q", &q)?, cache_precision(dtype)?);
        let gp = &mut self.gp;
        Ok(detached(py, || gp.set_variance_grid_with(&q, precision))?)
    }

    fn grid_variance<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.gp.grid_variance().map(|v| vec1(py, v))
    }

    fn __repr__(&self) -> String {
        let h = self.gp.hyper();
        format!(
            "GaussianProcess(n={}, lengthscale={}, outputscale={}, noise={}, mean={})",
            self.gp.len(),
            h.lengthscale,
            h.outputscale,
            h.noise,
            h.mean
        )
    }
}

/// A reconstructed surface: welded triangle mesh, vertex normals `−∇f/|∇f|`, the extracted
/// level; `save(path)` writes PLY, OBJ or STL.
#[pyclass(name = "SurfaceMesh", module = "fistd._core", frozen)]
pub struct PySurfaceMesh {
    s: ImplicitSurface,
}

#[pymethods]
impl PySurfaceMesh {
    /// `(V, 3)` float64 vertices.
    #[getter]
    fn vertices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows(py, &self.s.mesh.vertices)
    }

    /// `(F, 3)` int64 faces, counter-clockwise seen from outside (lower field values).
    #[getter]
    fn faces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let f = &self.s.mesh.faces;
        let flat = f.iter().flat_map(|t| t.map(i64::from)).collect();
        Array2::from_shape_vec((f.len(), 3), flat).expect("F rows of 3").into_pyarray(py)
    }

    /// `(V, 3)` unit vertex normals.
    #[getter]
    fn normals<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows(py, &self.s.vertex_normals)
    }

    /// The iso level that was extracted.
    #[getter]
    fn level(&self) -> f64 {
        self.s.level
    }

    #[getter]
    fn area(&self) -> f64 {
        self.s.mesh.area()
    }

    /// Signed enclosed volume (positive for a closed, outward-oriented mesh).
    #[getter]
    fn volume(&self) -> f64 {
        self.s.mesh.signed_volume()
    }

    /// Writes the mesh as PLY, OBJ or STL, by the path's extension.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        let m = &self.s.mesh;
        let v = m.vertices.iter().map(|p| Point3::new(p[0], p[1], p[2])).collect();
        let mesh = GeoMesh::new(v, m.faces.clone())?;
        Ok(io::save(&mesh, &path)?)
    }

    fn __len__(&self) -> usize {
        self.s.mesh.faces.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "SurfaceMesh(vertices={}, faces={}, level={})",
            self.s.mesh.vertices.len(),
            self.s.mesh.faces.len(),
            self.s.level
        )
    }
}

fn extract_opts(resolution: usize, n_points: usize, seed: u64) -> Result<ExtractOptions> {
    ensure_arg!(resolution >= 2, "resolution must be >= 2, got {resolution}");
    ensure_arg!(resolution <= 1024, "resolution must be <= 1024, got {resolution}");
    Ok(ExtractOptions { resolution, n_points, project: true, seed })
}

/// The fitted uGPIS core (see `fistd.UGPIS`).
#[pyclass(name = "UgpisCore", module = "fistd._core")]
pub struct PyUgpis {
    m: Ugpis,
}

#[pymethods]
impl PyUgpis {
    #[new]
    #[pyo3(signature = (points, free, u, d, lengthscale, outputscale, noise, mean, alpha, grid_divisions,
        padding, bounds, min_extent, epochs, lr))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        points: PyReadonlyArray2<'_, f64>,
        free: Option<PyReadonlyArray2<'_, f64>>,
        u: f64,
        d: Option<f64>,
        lengthscale: Option<f64>,
        outputscale: f64,
        noise: f64,
        mean: f64,
        alpha: f64,
        grid_divisions: usize,
        padding: f64,
        bounds: Option<([f64; 3], [f64; 3])>,
        min_extent: f64,
        epochs: usize,
        lr: f64,
    ) -> PyResult<Self> {
        let c = pts("points", &points)?;
        let f = opt_pts("free", &free)?;
        let params = UgpisParams {
            u,
            d,
            lengthscale,
            outputscale,
            noise,
            mean,
            alpha,
            grid_divisions,
            padding,
            bounds,
            min_extent,
            train_epochs: epochs,
            lr,
            extract: ExtractOptions::default(),
            sheet: Sheet::Both,
        };
        Ok(PyUgpis { m: detached(py, || Ugpis::fit(&c, &f, params))? })
    }

    fn predict<'py>(&self, py: Python<'py>, xq: PyReadonlyArray2<'py, f64>) -> PyResult<MeanVar<'py>> {
        let q = pts("xq", &xq)?;
        let (m, v) = detached(py, || self.m.gp().predict(&q))?;
        Ok((vec1(py, m), vec1(py, v)))
    }

    fn normals<'py>(
        &self,
        py: Python<'py>,
        xq: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = pts("xq", &xq)?;
        let n = detached(py, || self.m.normals(&q))?;
        Ok(rows(py, &n))
    }

    fn reconstruct(
        &self,
        py: Python<'_>,
        resolution: usize,
        n_points: usize,
        seed: u64,
    ) -> PyResult<PySurfaceMesh> {
        let opts = extract_opts(resolution, n_points, seed)?;
        let s = detached(py, || self.m.reconstruct_with(&opts))?;
        Ok(PySurfaceMesh { s })
    }

    #[pyo3(signature = (n, resolution, seed, sheet="both"))]
    fn sample_surface<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        resolution: usize,
        seed: u64,
        sheet: &str,
    ) -> PyResult<PointsNormals<'py>> {
        let opts = extract_opts(resolution, n, seed)?;
        let sheet = Sheet::parse(sheet)?;
        let s = detached(py, || self.m.reconstruct_sheet(&opts, sheet))?;
        Ok((rows(py, &s.points), rows(py, &s.normals)))
    }

    /// Whether each point with its unit normal faces observed void (`Sheet::FacingVoid`'s test).
    fn faces_void<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        normals: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Vec<bool>> {
        let p = pts("points", &points)?;
        let n = pts("normals", &normals)?;
        Ok(detached(py, || self.m.faces_void(&p, &n))?)
    }

    #[pyo3(signature = (points, free=None))]
    fn add_observations(
        &mut self,
        py: Python<'_>,
        points: PyReadonlyArray2<'_, f64>,
        free: Option<PyReadonlyArray2<'_, f64>>,
    ) -> PyResult<()> {
        let c = pts("points", &points)?;
        let f = opt_pts("free", &free)?;
        let m = &mut self.m;
        Ok(detached(py, || m.add_observations(&c, &f))?)
    }

    #[pyo3(signature = (q, dtype="float64"))]
    fn set_variance_grid(
        &mut self,
        py: Python<'_>,
        q: PyReadonlyArray2<'_, f64>,
        dtype: &str,
    ) -> PyResult<()> {
        let (q, precision) = (pts("q", &q)?, cache_precision(dtype)?);
        let m = &mut self.m;
        Ok(detached(py, || m.gp_mut().set_variance_grid_with(&q, precision))?)
    }

    fn grid_variance<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.m.gp().grid_variance().map(|v| vec1(py, v))
    }

    fn iso_level(&self) -> f64 {
        self.m.iso_level()
    }

    /// `[lengthscale, outputscale, noise, mean]` in use.
    fn hyper(&self) -> [f64; 4] {
        let h = self.m.gp().hyper();
        [h.lengthscale, h.outputscale, h.noise, h.mean]
    }

    fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        self.m.bounds()
    }

    fn removal_distance(&self) -> f64 {
        self.m.removal_distance()
    }

    /// `(inputs, targets)` of the GP's live training set.
    fn training_set<'py>(&self, py: Python<'py>) -> InputsTargets<'py> {
        (rows(py, self.m.gp().inputs()), vec1(py, self.m.gp().targets().to_vec()))
    }
}

/// The fitted GPIS core (see `fistd.GPIS`).
#[pyclass(name = "GpisCore", module = "fistd._core")]
pub struct PyGpis {
    m: Gpis,
}

#[pymethods]
impl PyGpis {
    #[new]
    #[pyo3(signature = (points, normals, d_n, outward_anchors, lengthscale, outputscale, noise, mean,
        padding, min_extent, epochs, lr))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        points: PyReadonlyArray2<'_, f64>,
        normals: PyReadonlyArray2<'_, f64>,
        d_n: f64,
        outward_anchors: bool,
        lengthscale: Option<f64>,
        outputscale: f64,
        noise: f64,
        mean: Option<f64>,
        padding: f64,
        min_extent: f64,
        epochs: usize,
        lr: f64,
    ) -> PyResult<Self> {
        let p = pts("points", &points)?;
        let n = pts("normals", &normals)?;
        let params = GpisParams {
            d_n,
            outward_anchors,
            lengthscale,
            outputscale,
            noise,
            mean,
            padding,
            min_extent,
            train_epochs: epochs,
            lr,
            extract: ExtractOptions::default(),
        };
        Ok(PyGpis { m: detached(py, || Gpis::fit(&p, &n, params))? })
    }

    fn predict<'py>(&self, py: Python<'py>, xq: PyReadonlyArray2<'py, f64>) -> PyResult<MeanVar<'py>> {
        let q = pts("xq", &xq)?;
        let (m, v) = detached(py, || self.m.gp().predict(&q))?;
        Ok((vec1(py, m), vec1(py, v)))
    }

    fn reconstruct(
        &self,
        py: Python<'_>,
        resolution: usize,
        n_points: usize,
        seed: u64,
    ) -> PyResult<PySurfaceMesh> {
        let opts = extract_opts(resolution, n_points, seed)?;
        let s = detached(py, || self.m.reconstruct_with(&opts))?;
        Ok(PySurfaceMesh { s })
    }

    fn sample_surface<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        resolution: usize,
        seed: u64,
    ) -> PyResult<PointsNormals<'py>> {
        let opts = extract_opts(resolution, n, seed)?;
        let s = detached(py, || self.m.reconstruct_with(&opts))?;
        Ok((rows(py, &s.points), rows(py, &s.normals)))
    }

    fn hyper(&self) -> [f64; 4] {
        let h = self.m.gp().hyper();
        [h.lengthscale, h.outputscale, h.noise, h.mean]
    }
}

/// The `level` set of a `(nx, ny, nz)` volume (`volume[i, j, k]` at `origin + (i, j, k) *
/// spacing`) by marching tetrahedra; faces point towards lower values.
#[pyfunction]
fn marching_cubes(
    py: Python<'_>,
    volume: PyReadonlyArray3<'_, f64>,
    level: f64,
    spacing: [f64; 3],
    origin: [f64; 3],
) -> PyResult<PySurfaceMesh> {
    let a = volume.as_array();
    let [nx, ny, nz] = [a.shape()[0], a.shape()[1], a.shape()[2]];
    let mesh = if let Some(c_order) = a.as_slice() {
        // numpy's C order has the last axis fastest: as our i-fastest grid that is the volume
        // with axes reversed. Extract there without a copy, then swap x and z back; the swap is
        // a reflection, so each face's winding is reversed to keep it facing the low side.
        let r = |v: [f64; 3]| [v[2], v[1], v[0]];
        let grid = Grid3 { origin: r(origin), spacing: r(spacing), dims: [nz, ny, nx] };
        let mut m = detached(py, || mc(c_order, &grid, level))?;
        m.vertices.iter_mut().for_each(|v| *v = r(*v));
        m.faces.iter_mut().for_each(|f| f.swap(1, 2));
        m
    } else {
        let mut values = Vec::with_capacity(nx * ny * nz);
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    values.push(a[[i, j, k]]);
                }
            }
        }
        let grid = Grid3 { origin, spacing, dims: [nx, ny, nz] };
        detached(py, || mc(&values, &grid, level))?
    };
    let vertex_normals = mesh.vertex_normals();
    Ok(PySurfaceMesh { s: ImplicitSurface { level, mesh, vertex_normals, ..Default::default() } })
}

/// Adds the surface classes to the `_core` module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(marching_cubes, m)?)?;
    m.add_class::<PyGp>()?;
    m.add_class::<PySurfaceMesh>()?;
    m.add_class::<PyUgpis>()?;
    m.add_class::<PyGpis>()?;
    Ok(())
}
