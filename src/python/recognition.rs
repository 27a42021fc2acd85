//! Augmentation, classification and registration behind `fistd.Recognizer` (the documented
//! Python classes live in `fistd/recognition/`; these are their cores).
use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;

use super::detached;

use super::arrays::{f32_array, points_from, vectors_from};
use super::mesh::PyMesh;
use crate::recognition::augment::{AugmentParams, Augmenter};
use crate::recognition::classifier::{IncrementalClassifier, TriangleNet};
use crate::recognition::descriptor::{cloud_descriptors, descriptors, sample_triplets, DESCRIPTOR_LEN};
use crate::recognition::oriented_registration::{register_oriented, OrientedTarget, DEFAULT_NORMAL_WEIGHT};
use crate::recognition::registration::{
    initial_starts, register_candidates, ModelCloud, Registration, RegistrationParams,
};
use crate::rng::Rng;
use crate::{ensure_arg, Result};

type Cloud = (Vec<Point3<f64>>, Vec<Vector3<f64>>);
type IndexPair<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<i64>>);
type RegTuple<'py> = (Bound<'py, PyArray2<f64>>, f64, f64);
type ArrayPair<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

fn cloud(points: &PyReadonlyArray2<'_, f64>, normals: &PyReadonlyArray2<'_, f64>) -> Result<Cloud> {
    let p = points_from("points", points)?;
    let n = vectors_from("normals", normals)?;
    ensure_arg!(
        p.len() == n.len(),
        "points and normals must have the same length, got {} and {}",
        p.len(),
        n.len()
    );
    Ok((p, n))
}

/// Alg. 1 samples of a mesh: `(points, normals)`, each `(n, n_points, 3)` float32.
#[pyfunction]
#[pyo3(signature = (mesh, n, seed, partial=true, rotate=true, n_points=512, expand_ratio=0.6, erode_ratio=0.4))]
#[allow(clippy::too_many_arguments)]
fn augment_samples<'py>(
    py: Python<'py>,
    mesh: &Bound<'py, PyMesh>,
    n: usize,
    seed: u64,
    partial: bool,
    rotate: bool,
    n_points: usize,
    expand_ratio: f64,
    erode_ratio: f64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let model = mesh.get().model.clone();
    let params =
        AugmentParams { partial, rotate, n_points, expand_ratio, erode_ratio, ..AugmentParams::default() };
    let (p, nn) = detached(py, || -> Result<(Vec<f32>, Vec<f32>)> {
        params.validate()?;
        let aug = Augmenter::new(&model.mesh)?;
        let mut rng = Rng::new(seed);
        let (mut p, mut nn) = (Vec::with_capacity(n * n_points * 3), Vec::with_capacity(n * n_points * 3));
        for _ in 0..n {
            let c = aug.sample(&params, &mut rng)?;
            p.extend(c.points.iter().flat_map(|q| [q.x as f32, q.y as f32, q.z as f32]));
            nn.extend(c.normals.iter().flat_map(|q| [q.x as f32, q.y as f32, q.z as f32]));
        }
        Ok((p, nn))
    })?;
    Ok((f32_array(py, p, &[n, n_points, 3])?, f32_array(py, nn, &[n, n_points, 3])?))
}

/// Expand then erode one mesh's vertices: `(expanded, kept)` int64 vertex indices.
#[pyfunction]
#[pyo3(signature = (mesh, anchors, erosion_anchors, expand_ratio=0.6, erode_ratio=0.4, seed=0))]
fn expand_erode<'py>(
    py: Python<'py>,
    mesh: &Bound<'py, PyMesh>,
    anchors: Vec<u32>,
    erosion_anchors: Vec<u32>,
    expand_ratio: f64,
    erode_ratio: f64,
    seed: u64,
) -> PyResult<IndexPair<'py>> {
    let model = mesh.get().model.clone();
    let aug = Augmenter::new(&model.mesh)?;
    let v = aug.graph().len() as u32;
    ensure_arg!(
        anchors.iter().chain(&erosion_anchors).all(|&a| a < v),
        "anchors must be vertex indices below {v}"
    );
    let mut rng = Rng::new(seed);
    let s = aug.graph().expand(&anchors, expand_ratio, &mut rng);
    let k = aug.graph().erode(&s, &erosion_anchors, erode_ratio, &mut rng);
    let f = |x: Vec<u32>| PyArray1::from_vec(py, x.into_iter().map(i64::from).collect());
    Ok((f(s), f(k)))
}

/// Triangle-Net descriptors of one cloud: `(descriptors (T, 24) float32, triplets (T, 3) int64)`.
#[pyfunction]
#[pyo3(signature = (points, normals, triplets_per_point=2, scale_invariant=false, seed=0))]
fn triangle_descriptors<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    normals: PyReadonlyArray2<'py, f64>,
    triplets_per_point: usize,
    scale_invariant: bool,
    seed: u64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyArray2<i64>>)> {
    let (p, n) = cloud(&points, &normals)?;
    let (d, t) = cloud_descriptors(&p, &n, triplets_per_point, scale_invariant, &mut Rng::new(seed))?;
    let rows = t.len();
    let tri =
        Array2::from_shape_vec((rows, 3), t.iter().flat_map(|x| x.map(i64::from)).collect()).expect("T rows");
    Ok((f32_array(py, d, &[rows, DESCRIPTOR_LEN])?, tri.into_pyarray(py)))
}

/// Triangle-Net descriptors of given triplets `(T, 3)` (indices into `points`): `(T, 24)` float32.
#[pyfunction]
#[pyo3(signature = (points, normals, triplets, scale_invariant=false))]
fn triplet_descriptors<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    normals: PyReadonlyArray2<'py, f64>,
    triplets: PyReadonlyArray2<'py, i64>,
    scale_invariant: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let (p, n) = cloud(&points, &normals)?;
    let t = triplets.as_array();
    ensure_arg!(t.ncols() == 3, "triplets must be (T, 3), got {:?}", t.shape());
    ensure_arg!(
        t.iter().all(|&i| i >= 0 && (i as usize) < p.len()),
        "triplet indices must lie in [0, {})",
        p.len()
    );
    let tri: Vec<[u32; 3]> = t.rows().into_iter().map(|r| [r[0] as u32, r[1] as u32, r[2] as u32]).collect();
    let d = descriptors(&p, &n, &tri, scale_invariant)?;
    f32_array(py, d, &[tri.len(), DESCRIPTOR_LEN])
}

/// Descriptors of a batch `(B, P, 3)` of clouds (float32 in): `(B, P·triplets_per_point, 24)`.
#[pyfunction]
#[pyo3(signature = (points, normals, triplets_per_point=2, scale_invariant=false, seed=0))]
fn batch_descriptors<'py>(
    py: Python<'py>,
    points: PyReadonlyArray3<'py, f32>,
    normals: PyReadonlyArray3<'py, f32>,
    triplets_per_point: usize,
    scale_invariant: bool,
    seed: u64,
) -> PyResult<Bound<'py, PyAny>> {
    let (p, n) = (points.as_array(), normals.as_array());
    ensure_arg!(p.shape() == n.shape() && p.shape()[2] == 3, "points and normals must both be (B, P, 3)");
    ensure_arg!(p.shape()[1] >= 3, "clouds need at least 3 points");
    let (b, np) = (p.shape()[0], p.shape()[1]);
    let pv: Vec<Vec<Point3<f64>>> = (0..b)
        .map(|i| {
            (0..np)
                .map(|j| Point3::new(p[[i, j, 0]] as f64, p[[i, j, 1]] as f64, p[[i, j, 2]] as f64))
                .collect()
        })
        .collect();
    let nv: Vec<Vec<Vector3<f64>>> = (0..b)
        .map(|i| {
            (0..np)
                .map(|j| Vector3::new(n[[i, j, 0]] as f64, n[[i, j, 1]] as f64, n[[i, j, 2]] as f64))
                .collect()
        })
        .collect();
    let out = detached(py, || -> Result<Vec<f32>> {
        let mut rng = Rng::new(seed);
        let mut out = Vec::with_capacity(b * np * triplets_per_point * DESCRIPTOR_LEN);
        for (pp, nn) in pv.iter().zip(&nv) {
            let t = sample_triplets(0, np, triplets_per_point, &mut rng);
            out.extend(descriptors(pp, nn, &t, scale_invariant)?);
        }
        Ok(out)
    })?;
    f32_array(py, out, &[b, np * triplets_per_point, DESCRIPTOR_LEN])
}

/// A Triangle-Net loaded from folded safetensors weights.
#[pyclass(name = "TriangleNet", module = "fistd._core", frozen)]
pub struct PyTriangleNet {
    net: Arc<TriangleNet>,
}

#[pymethods]
impl PyTriangleNet {
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        Ok(Self { net: Arc::new(TriangleNet::load(&path)?) })
    }

    #[getter]
    fn classes(&self) -> Vec<String> {
        self.net.classes().to_vec()
    }

    #[getter]
    fn triplets_per_point(&self) -> usize {
        self.net.triplets_per_point()
    }

    #[getter]
    fn scale_invariant(&self) -> bool {
        self.net.scale_invariant()
    }

    /// Logits from `(T, 24)` float32 descriptors.
    fn logits_from_descriptors<'py>(
        &self,
        py: Python<'py>,
        desc: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let d = desc.as_array();
        ensure_arg!(d.ncols() == DESCRIPTOR_LEN, "descriptors must be (T, {DESCRIPTOR_LEN})");
        let flat: Vec<f32> = d.iter().copied().collect();
        let l = detached(py, || self.net.logits_from_descriptors(&flat))?;
        Ok(PyArray1::from_vec(py, l))
    }

    /// Class probabilities of a cloud (triplets drawn from `seed`).
    #[pyo3(signature = (points, normals, seed=0))]
    fn classify<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        normals: PyReadonlyArray2<'py, f64>,
        seed: u64,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let (p, n) = cloud(&points, &normals)?;
        let pr = detached(py, || self.net.classify(&p, &n, seed))?;
        Ok(PyArray1::from_vec(py, pr))
    }

    /// A per-episode incremental classifier sharing these weights.
    #[pyo3(signature = (seed=0))]
    fn incremental(&self, seed: u64) -> PyIncremental {
        PyIncremental { inner: IncrementalClassifier::new(self.net.clone(), seed) }
    }
}

/// Incremental classifier (one per episode): `add(points, normals)` after each touch, then
/// `probabilities()`; only the new points' triplets run through the shared MLP, the max pooling
/// keeps the rest (Section III-A).
#[pyclass(name = "IncrementalClassifier", module = "fistd._core")]
pub struct PyIncremental {
    inner: IncrementalClassifier,
}

#[pymethods]
impl PyIncremental {
    /// `net` is a `TriangleNet` (its weights are shared, not copied) or a path to its
    /// safetensors file; `seed` drives the triplet draws.
    #[new]
    #[pyo3(signature = (net, seed=0))]
    fn new(net: &Bound<'_, PyAny>, seed: u64) -> PyResult<Self> {
        let net = if let Ok(n) = net.cast::<PyTriangleNet>() {
            n.get().net.clone()
        } else if let Ok(path) = net.extract::<PathBuf>() {
            Arc::new(TriangleNet::load(&path)?)
        } else {
            return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                "IncrementalClassifier takes a TriangleNet or a path to its weights, got {}",
                net.get_type().name()?
            )));
        };
        Ok(Self { inner: IncrementalClassifier::new(net, seed) })
    }

    /// Adds a touch's contacts `(k, 3)` and their normals `(k, 3)` (float64, any `k >= 0`).
    fn add(&mut self, points: PyReadonlyArray2<'_, f64>, normals: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        let (p, n) = cloud(&points, &normals)?;
        Ok(self.inner.add(&p, &n)?)
    }

    /// Class probabilities, float32, aligned with `TriangleNet.classes` (uniform below 3 points).
    fn probabilities<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_vec(py, self.inner.probabilities())
    }

    /// `(M, classes)` float32: the probabilities after adding each candidate contact
    /// (`points (M, 3)`, `normals (M, 3)`, one contact per row) alone, the state unchanged; all
    /// rows draw from the same RNG state (common random numbers), threaded over the rows.
    fn probabilities_if_added<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'_, f64>,
        normals: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (p, n) = cloud(&points, &normals)?;
        let k = self.inner.net().classes().len();
        let candidates: Vec<_> = p.into_iter().zip(n).collect();
        let rows = detached(py, || self.inner.probabilities_if_added(&candidates))?;
        let m = rows.len();
        Ok(Array2::from_shape_vec((m, k), rows.concat()).expect("M × classes").into_pyarray(py))
    }

    /// Forgets every point (a new episode) and reseeds the triplet draws.
    #[pyo3(signature = (seed=0))]
    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed)
    }

    /// Every triplet drawn so far, `(T, 3)` int64 indices into the points in the order added.
    fn triplets<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let t = self.inner.triplets();
        Array2::from_shape_vec((t.len(), 3), t.iter().flat_map(|x| x.map(i64::from)).collect())
            .expect("T rows")
            .into_pyarray(py)
    }

    /// The class ids, in the order of `probabilities()`.
    #[getter]
    fn classes(&self) -> Vec<String> {
        self.inner.net().classes().to_vec()
    }

    /// Points added so far.
    fn __len__(&self) -> usize {
        self.inner.len()
    }
}

fn reg_tuple<'py>(py: Python<'py>, r: &Registration) -> RegTuple<'py> {
    let m = r.transform.matrix();
    let a = Array2::from_shape_vec((4, 4), m.iter().flatten().copied().collect()).expect("4x4");
    (a.into_pyarray(py), r.transform.scale, r.loss)
}

/// Registration targets (the support set's models) for scaled registration.
#[pyclass(name = "RegistrationTargets", module = "fistd._core", frozen)]
pub struct PyTargets {
    targets: Arc<Vec<ModelCloud>>,
    /// The same models with normals, for `register_oriented`.
    oriented: Arc<Vec<OrientedTarget>>,
    params: RegistrationParams,
    /// Whether `register_oriented` prunes on the binned grid instead of the exact tree.
    oriented_grid: bool,
}

#[allow(clippy::too_many_arguments)]
fn params_from(
    d: &RegistrationParams,
    restarts: Option<usize>,
    scale_range: Option<(f64, f64)>,
    seed: Option<u64>,
    coarse_points: Option<usize>,
    coarse_iterations: Option<usize>,
    keep: Option<usize>,
    refine: Option<usize>,
    refine_points: Option<usize>,
    refine_iterations: Option<usize>,
    translations: Option<usize>,
) -> Result<RegistrationParams> {
    let params = RegistrationParams {
        restarts: restarts.unwrap_or(d.restarts),
        translations: translations.unwrap_or(d.translations),
        coarse_points: coarse_points.unwrap_or(d.coarse_points),
        coarse_iterations: coarse_iterations.unwrap_or(d.coarse_iterations),
        keep: keep.unwrap_or(d.keep),
        refine: refine.unwrap_or(d.refine),
        refine_points: refine_points.unwrap_or(d.refine_points),
        refine_iterations: refine_iterations.unwrap_or(d.refine_iterations),
        scale_range: scale_range.unwrap_or(d.scale_range),
        seed: seed.unwrap_or(d.seed),
    };
    params.validate()?;
    Ok(params)
}

#[pymethods]
impl PyTargets {
    /// One target per mesh (vertices plus `extra_samples` surface points each, with their
    /// normals for `register_oriented`, weighted by `normal_weight` metres; `oriented_grid`:
    /// its pruning reads a binned grid, faster and less accurate); the other arguments are the
    /// fields of `RegistrationParams` (docs/recognition.md).
    #[new]
    #[pyo3(signature = (meshes, extra_samples=4000, restarts=None, scale_range=None, seed=None,
                        coarse_points=None, coarse_iterations=None, keep=None, refine=None,
                        refine_points=None, refine_iterations=None, translations=None,
                        normal_weight=DEFAULT_NORMAL_WEIGHT, oriented_grid=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        meshes: Vec<PyRef<'_, PyMesh>>,
        extra_samples: usize,
        restarts: Option<usize>,
        scale_range: Option<(f64, f64)>,
        seed: Option<u64>,
        coarse_points: Option<usize>,
        coarse_iterations: Option<usize>,
        keep: Option<usize>,
        refine: Option<usize>,
        refine_points: Option<usize>,
        refine_iterations: Option<usize>,
        translations: Option<usize>,
        normal_weight: f64,
        oriented_grid: bool,
    ) -> PyResult<Self> {
        let params = params_from(
            &RegistrationParams::default(),
            restarts,
            scale_range,
            seed,
            coarse_points,
            coarse_iterations,
            keep,
            refine,
            refine_points,
            refine_iterations,
            translations,
        )?;
        let targets = meshes
            .iter()
            .map(|m| ModelCloud::from_mesh(&m.model.mesh, extra_samples))
            .collect::<Result<Vec<_>>>()?;
        let mesh_refs: Vec<_> = meshes.iter().map(|m| &m.model.mesh).collect();
        let oriented = detached(py, || {
            use rayon::prelude::*;
            mesh_refs
                .par_iter()
                .map(|m| OrientedTarget::from_mesh(m, extra_samples, normal_weight))
                .collect::<Result<Vec<_>>>()
        })?;
        Ok(Self { targets: Arc::new(targets), oriented: Arc::new(oriented), params, oriented_grid })
    }

    fn __len__(&self) -> usize {
        self.targets.len()
    }

    /// The same targets (their points and grids shared, not copied) with some registration
    /// parameters changed.
    #[pyo3(signature = (restarts=None, scale_range=None, seed=None, coarse_points=None,
                        coarse_iterations=None, keep=None, refine=None, refine_points=None,
                        refine_iterations=None, translations=None, oriented_grid=None))]
    #[allow(clippy::too_many_arguments)]
    fn configure(
        &self,
        restarts: Option<usize>,
        scale_range: Option<(f64, f64)>,
        seed: Option<u64>,
        coarse_points: Option<usize>,
        coarse_iterations: Option<usize>,
        keep: Option<usize>,
        refine: Option<usize>,
        refine_points: Option<usize>,
        refine_iterations: Option<usize>,
        translations: Option<usize>,
        oriented_grid: Option<bool>,
    ) -> PyResult<Self> {
        let params = params_from(
            &self.params,
            restarts,
            scale_range,
            seed,
            coarse_points,
            coarse_iterations,
            keep,
            refine,
            refine_points,
            refine_iterations,
            translations,
        )?;
        Ok(Self {
            targets: self.targets.clone(),
            oriented: self.oriented.clone(),
            params,
            oriented_grid: oriented_grid.unwrap_or(self.oriented_grid),
        })
    }

    /// The registration parameters, as a dict.
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let p = &self.params;
        let d = pyo3::types::PyDict::new(py);
        d.set_item("restarts", p.restarts)?;
        d.set_item("translations", p.translations)?;
        d.set_item("coarse_points", p.coarse_points)?;
        d.set_item("coarse_iterations", p.coarse_iterations)?;
        d.set_item("keep", p.keep)?;
        d.set_item("refine", p.refine)?;
        d.set_item("refine_points", p.refine_points)?;
        d.set_item("refine_iterations", p.refine_iterations)?;
        d.set_item("scale_range", p.scale_range)?;
        d.set_item("seed", p.seed)?;
        d.set_item("oriented_grid", self.oriented_grid)?;
        Ok(d)
    }

    /// The model points of target `index` (object frame), `(M, 3)` float64.
    fn points<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        ensure_arg!(index < self.targets.len(), "index must be below {}", self.targets.len());
        let p = self.targets[index].points();
        let a = Array2::from_shape_vec((p.len(), 3), p.iter().flatten().copied().collect()).expect("M rows");
        Ok(a.into_pyarray(py))
    }

    /// The points and unit normals `register_oriented` matches against for target `index`
    /// (object frame): two `(M, 3)` float64 arrays.
    fn oriented_points<'py>(&self, py: Python<'py>, index: usize) -> PyResult<ArrayPair<'py>> {
        ensure_arg!(index < self.targets.len(), "index must be below {}", self.targets.len());
        let t = &self.oriented[index];
        let rows = |v: Vec<f64>| Array2::from_shape_vec((t.points().len(), 3), v).expect("M rows");
        let p = rows(t.points().iter().flat_map(|p| [p.x, p.y, p.z]).collect());
        let n = rows(t.normals().iter().flat_map(|n| [n.x, n.y, n.z]).collect());
        Ok((p.into_pyarray(py), n.into_pyarray(py)))
    }

    /// The initial poses `register` starts from for `points` and target `index`: `(S, 4, 4)`
    /// tactile → object-frame matrices.
    fn starts<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        index: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        ensure_arg!(index < self.targets.len(), "index must be below {}", self.targets.len());
        let p = points_from("points", &points)?;
        let s = initial_starts(&p, &self.targets[index], &self.params);
        let flat: Vec<f64> = s.iter().flat_map(|x| x.matrix().into_iter().flatten()).collect();
        let a = numpy::ndarray::Array3::from_shape_vec((s.len(), 4, 4), flat).expect("S x 4 x 4");
        Ok(a.into_pyarray(py).into_any())
    }

    /// Builds the nearest-point grids of the targets `indices` (all by default) now rather than
    /// on their first registration; with `oriented=True` the binned grids of
    /// `register_oriented` instead.
    #[pyo3(signature = (indices=None, oriented=false))]
    fn prepare(&self, py: Python<'_>, indices: Option<Vec<usize>>, oriented: bool) -> PyResult<()> {
        let idx = indices.unwrap_or_else(|| (0..self.targets.len()).collect());
        ensure_arg!(
            idx.iter().all(|&i| i < self.targets.len()),
            "indices must be below {}",
            self.targets.len()
        );
        detached(py, || {
            use rayon::prelude::*;
            if oriented {
                idx.par_iter().for_each(|&i| self.oriented[i].prepare());
            } else {
                idx.par_iter().for_each(|&i| self.targets[i].prepare());
            }
        });
        Ok(())
    }

    /// Registers the tactile cloud to the targets `indices` (in parallel): a list of
    /// `(4×4 matrix tactile→object frame, scale, Eq. 1 loss)`.
    fn register<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        indices: Vec<usize>,
    ) -> PyResult<Vec<RegTuple<'py>>> {
        let regs = self.candidates(py, &points, &indices)?;
        Ok(regs.iter().map(|all| reg_tuple(py, &all[0])).collect())
    }

    /// Like `register`, but up to `poses` registrations per target (its `refine` refined
    /// candidates, lowest loss first; the first is `register`'s): a list per index of
    /// `(4×4 matrix, scale, loss)`. `poses` must be in 1..=refine.
    fn register_poses<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        indices: Vec<usize>,
        poses: usize,
    ) -> PyResult<Vec<Vec<RegTuple<'py>>>> {
        ensure_arg!(
            (1..=self.params.refine).contains(&poses),
            "poses must be in 1..={} (the targets' refine), got {poses}",
            self.params.refine
        );
        let regs = self.candidates(py, &points, &indices)?;
        Ok(regs.iter().map(|all| all.iter().take(poses).map(|r| reg_tuple(py, r)).collect()).collect())
    }

    /// Like `register_poses`, but rigid and on the contacts' normals too
    /// (`oriented_registration.rs`): a list per index of up to `poses` `(4×4 matrix, 1.0,
    /// loss)`, the loss the mean 6-D squared distance (m²), lowest first. `normals` are the
    /// contacts' outward unit normals, one row per point.
    fn register_oriented<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        normals: PyReadonlyArray2<'py, f64>,
        indices: Vec<usize>,
        poses: usize,
    ) -> PyResult<Vec<Vec<RegTuple<'py>>>> {
        ensure_arg!(
            (1..=self.params.refine).contains(&poses),
            "poses must be in 1..={} (the targets' refine), got {poses}",
            self.params.refine
        );
        let (p, n) = cloud(&points, &normals)?;
        self.check_indices(&indices)?;
        let regs = detached(py, || {
            use rayon::prelude::*;
            indices
                .par_iter()
                .map(|&i| register_oriented(&p, &n, &self.oriented[i], &self.params, self.oriented_grid))
                .collect::<Result<Vec<_>>>()
        })?;
        Ok(regs.iter().map(|all| all.iter().take(poses).map(|r| reg_tuple(py, r)).collect()).collect())
    }

    /// The normal weight of `register_oriented`, metres.
    #[getter]
    fn normal_weight(&self) -> f64 {
        self.oriented.first().map_or(DEFAULT_NORMAL_WEIGHT, |t| t.weight())
    }
}

impl PyTargets {
    fn check_indices(&self, indices: &[usize]) -> Result<()> {
        ensure_arg!(
            indices.iter().all(|&i| i < self.targets.len()),
            "indices must be below {}",
            self.targets.len()
        );
        Ok(())
    }

    /// Every refined candidate of each target in `indices` (lowest loss first), registered in
    /// parallel with the GIL released; `register` keeps the first of each.
    fn candidates(
        &self,
        py: Python<'_>,
        points: &PyReadonlyArray2<'_, f64>,
        indices: &[usize],
    ) -> PyResult<Vec<Vec<Registration>>> {
        let p = points_from("points", points)?;
        self.check_indices(indices)?;
        let regs = detached(py, || {
            use rayon::prelude::*;
            indices
                .par_iter()
                .map(|&i| register_candidates(&p, &self.targets[i], &self.params))
                .collect::<Result<Vec<_>>>()
        })?;
        Ok(regs)
    }
}

/// Adds the recognition classes and functions to the `_core` module.
pub fn register_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(augment_samples, m)?)?;
    m.add_function(wrap_pyfunction!(expand_erode, m)?)?;
    m.add_function(wrap_pyfunction!(triangle_descriptors, m)?)?;
    m.add_function(wrap_pyfunction!(batch_descriptors, m)?)?;
    m.add_function(wrap_pyfunction!(triplet_descriptors, m)?)?;
    m.add_function(wrap_pyfunction!(tactile_samples, m)?)?;
    m.add_class::<PyTriangleNet>()?;
    m.add_class::<PyIncremental>()?;
    m.add_class::<PyTargets>()?;
    Ok(())
}

/// `(descriptors, contacts, patterns, budgets)` of [`tactile_samples`].
type TactileSamples<'py> =
    (Bound<'py, PyAny>, Bound<'py, PyArray1<i64>>, Vec<&'static str>, Bound<'py, PyArray1<i64>>);

/// Training samples made of the env's own episodes (see `crate::recognition::tactile_data`):
/// `(descriptors (N, max_triplets, 24) float32, contacts (N,) int64, patterns [str], budgets
/// (N,) int64)` for the candidate indices `labels` of `poke_env` (a poke-mode env core) and
/// `stroke_env` (the same candidates in move mode).
#[pyfunction]
#[pyo3(signature = (poke_env, stroke_env, labels, seed, patterns=None, budget=(3, 256), per_point=2,
    max_triplets=512, scale_invariant=false))]
#[allow(clippy::too_many_arguments)]
fn tactile_samples<'py>(
    py: Python<'py>,
    poke_env: PyRef<'py, super::explore::ExploreCore>,
    stroke_env: PyRef<'py, super::explore::ExploreCore>,
    labels: Vec<usize>,
    seed: u64,
    patterns: Option<Vec<String>>,
    budget: (usize, usize),
    per_point: usize,
    max_triplets: usize,
    scale_invariant: bool,
) -> PyResult<TactileSamples<'py>> {
    use crate::env::ActionMode;
    use crate::recognition::tactile_data::{sample_batch, Pattern, SampleSpec};
    let patterns = match patterns {
        None => Pattern::ALL.to_vec(),
        Some(v) => v.iter().map(|s| Pattern::parse(s)).collect::<Result<Vec<_>>>()?,
    };
    let (pe, se) = (poke_env.env(), stroke_env.env());
    ensure_arg!(
        pe.config().action_mode == ActionMode::Poke && se.config().action_mode == ActionMode::Move,
        "poke_env must be in poke mode and stroke_env in move mode"
    );
    ensure_arg!(
        pe.config().max_touches >= budget.1 && se.config().max_touches >= budget.1,
        "both envs need max_touches >= the largest budget {}",
        budget.1
    );
    let spec = SampleSpec { patterns, budget, per_point, max_triplets, scale_invariant };
    let b = detached(py, || sample_batch(pe, se, &labels, &spec, seed))?;
    let n = labels.len();
    Ok((
        f32_array(py, b.descriptors, &[n, max_triplets, DESCRIPTOR_LEN])?,
        PyArray1::from_iter(py, b.contacts.iter().map(|&c| c as i64)),
        b.patterns.iter().map(|p| p.name()).collect(),
        PyArray1::from_iter(py, b.budgets.iter().map(|&c| c as i64)),
    ))
}

/// Called by the module init.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    register_module(m)
}
