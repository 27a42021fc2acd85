//! `fistd._core.ExploreBatchCore`: N envs stepped in Rust with the GIL released, in parallel over
//! the cores; `fistd.vector.TactileExploreVectorEnv` and the SB3 adapter wrap it.
use numpy::{IxDyn, PyArray, PyArray1, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;

use super::detached;
use pyo3::types::PyDict;

use super::arrays::rows_f64;
use super::explore::grasp_attempt_dict;
use crate::env::observation::KeySpec;
use crate::env::{ExploreBatch, SlotCommand};
use crate::geometry::pose;

/// `(rewards, terminated, truncated)` of a batch step.
type StepArrays<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<bool>>, Bound<'py, PyArray1<bool>>);

/// N exploration envs with shared assets, stepped together (made by `ExploreCore.batch(n)`).
#[pyclass(module = "fistd._core")]
pub struct ExploreBatchCore {
    pub(super) batch: ExploreBatch,
    pub(super) ids: Vec<String>,
}

/// One new zeroed `(count, *shape)` float32 array per observation key, in the specs' order.
fn stacked_arrays<'py>(
    py: Python<'py>,
    specs: &[KeySpec],
    count: usize,
) -> Vec<Bound<'py, PyArray<f32, IxDyn>>> {
    specs
        .iter()
        .map(|spec| {
            let mut shape = vec![count];
            shape.extend_from_slice(&spec.shape);
            PyArray::<f32, _>::zeros(py, shape, false)
        })
        .collect()
}

/// `{key: array}` for [`stacked_arrays`]' arrays.
fn key_dict<'py>(
    py: Python<'py>,
    specs: &[KeySpec],
    arrays: Vec<Bound<'py, PyArray<f32, IxDyn>>>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (spec, a) in specs.iter().zip(arrays) {
        d.set_item(spec.key.name(), a)?;
    }
    Ok(d)
}

fn commands(n: usize, slots: &[usize], objects: &[usize], seeds: &[u64]) -> PyResult<Vec<SlotCommand>> {
    crate::ensure_arg!(
        slots.len() == objects.len() && slots.len() == seeds.len(),
        "reset slots, objects and seeds must have the same length, got {}, {} and {}",
        slots.len(),
        objects.len(),
        seeds.len()
    );
    let mut out = vec![SlotCommand::Step; n];
    for ((&slot, &object), &seed) in slots.iter().zip(objects).zip(seeds) {
        crate::ensure_arg!(slot < n, "slot {slot} is out of range; valid: 0..{n}");
        out[slot] = SlotCommand::Reset { object, seed };
    }
    Ok(out)
}

#[pymethods]
impl ExploreBatchCore {
    /// Number of slots.
    fn __len__(&self) -> usize {
        self.batch.len()
    }

    /// The candidate object ids, in index order.
    #[getter]
    fn object_ids(&self) -> Vec<String> {
        self.ids.clone()
    }

    /// Starts new episodes in `slots` with candidate `objects` and pose `seeds` (in parallel).
    fn reset(
        &mut self,
        py: Python<'_>,
        slots: Vec<usize>,
        objects: Vec<usize>,
        seeds: Vec<u64>,
    ) -> PyResult<()> {
        commands(self.batch.len(), &slots, &objects, &seeds)?;
        let which: Vec<(usize, usize, u64)> =
            slots.iter().zip(&objects).zip(&seeds).map(|((&s, &o), &d)| (s, o, d)).collect();
        let batch = &mut self.batch;
        detached(py, || batch.reset(&which))?;
        Ok(())
    }

    /// One batch step: `actions` `(N, action_dim)`; the slots in `reset_slots` start a new
    /// episode (with `objects`, `seeds`) instead of stepping. Returns `((rewards, terminated,
    /// truncated), {key: (N, *shape) float32})`, the observations as `observations()` gives them
    /// after the step. The GIL is released while the slots step in parallel, and each slot writes
    /// its rows on the thread that stepped it.
    fn step_observe<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
        reset_slots: Vec<usize>,
        objects: Vec<usize>,
        seeds: Vec<u64>,
    ) -> PyResult<(StepArrays<'py>, Bound<'py, PyDict>)> {
        let n = self.batch.len();
        let a = actions.as_array();
        let dim = self.batch.action_dim();
        crate::ensure_arg!(
            a.shape() == [n, dim],
            "actions must have shape ({n}, {dim}), got {:?}",
            a.shape()
        );
        let flat: Vec<f64> = a.iter().copied().collect();
        let cmds = commands(n, &reset_slots, &objects, &seeds)?;
        let specs = self.batch.observation_specs();
        let arrays = stacked_arrays(py, specs, n);
        let mut guards: Vec<_> = arrays.iter().map(|a| a.readwrite()).collect();
        let mut sinks: Vec<&mut [f32]> =
            guards.iter_mut().map(|g| g.as_slice_mut().expect("a fresh array is contiguous")).collect();
        let batch = &mut self.batch;
        // Not `detached`: the batch's own map runs slots on this thread and its helpers. The
        // arrays are new and not yet visible to Python, so the slots may fill them without the GIL.
        let out = py.detach(|| batch.step_into(&flat, &cmds, &mut sinks))?;
        drop(sinks);
        drop(guards);
        let d = key_dict(py, self.batch.observation_specs(), arrays)?;
        let arrays = (
            PyArray1::from_iter(py, out.iter().map(|o| o.reward)),
            PyArray1::from_iter(py, out.iter().map(|o| o.terminated)),
            PyArray1::from_iter(py, out.iter().map(|o| o.truncated)),
        );
        Ok((arrays, d))
    }

    /// The slots' last observations stacked: `{key: (N, *shape) float32}` (or only `slots`).
    #[pyo3(signature = (slots=None))]
    fn observations<'py>(&self, py: Python<'py>, slots: Option<Vec<usize>>) -> PyResult<Bound<'py, PyDict>> {
        let n = self.batch.len();
        let slots = slots.unwrap_or_else(|| (0..n).collect());
        let obs = self.batch.observations();
        let mut rows = Vec::with_capacity(slots.len());
        for &slot in &slots {
            crate::ensure_arg!(slot < n, "slot {slot} is out of range; valid: 0..{n}");
            match &obs[slot] {
                Some(o) => rows.push(o),
                None => return Err(crate::invalid_arg!("slot {slot} was never reset").into()),
            }
        }
        let specs = self.batch.observation_specs();
        let arrays = stacked_arrays(py, specs, rows.len());
        for (k, (spec, a)) in specs.iter().zip(&arrays).enumerate() {
            // Written in place: one copy from the slots' observations, none through a Vec.
            let size: usize = spec.shape.iter().product();
            let mut rw = a.readwrite();
            let dst = rw.as_slice_mut().expect("a fresh array is contiguous");
            for (chunk, o) in dst.chunks_exact_mut(size.max(1)).zip(&rows) {
                chunk.copy_from_slice(&o.entries[k].1);
            }
        }
        key_dict(py, specs, arrays)
    }

    /// Per-slot info arrays: `object` (index), `object_pose` (N, 7), `n_contacts`, `coverage`,
    /// `touches`, `object_displacement`; with a table `table_height`; with a classifier
    /// `confidence`, `correct` (top-1) and `in_top5` (the single env's keys); `grasp_success` (-1
    /// where no grasp was tried yet, else 0 or 1).
    fn infos<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let n = self.batch.len();
        let (mut object, mut poses, mut contacts) = (vec![0i64; n], vec![[0.0; 7]; n], vec![0i64; n]);
        let (mut coverage, mut touches, mut displacement) = (vec![0.0; n], vec![0i64; n], vec![0.0; n]);
        let (mut confidence, mut rank, mut grasp) = (vec![f64::NAN; n], vec![-1i64; n], vec![-1i8; n]);
        let mut classifier = false;
        let mut table: Option<Vec<f64>> = None;
        for (i, env) in self.batch.envs().iter().enumerate() {
            if let Some(h) = env.table_height()? {
                table.get_or_insert_with(|| vec![f64::NAN; n])[i] = h;
            }
            let (o, p) = env.object()?;
            object[i] = o as i64;
            poses[i] = pose::to_array(&p);
            contacts[i] = env.tactile_cloud()?.contacts.len() as i64;
            coverage[i] = env.coverage()?;
            touches[i] = env.touches()? as i64;
            displacement[i] = env.object_displacement()?;
            if let Some(v) = env.recognition()? {
                classifier = true;
                confidence[i] = v.confidence;
                rank[i] = v.rank as i64;
            }
            if let Some(a) = env.grasp_attempt()? {
                grasp[i] = i8::from(a.success());
            }
        }
        let d = PyDict::new(py);
        d.set_item("object", PyArray1::from_vec(py, object))?;
        let flat: Vec<f64> = poses.iter().flatten().copied().collect();
        d.set_item("object_pose", PyArray1::from_vec(py, flat).reshape([n, 7])?)?;
        d.set_item("n_contacts", PyArray1::from_vec(py, contacts))?;
        d.set_item("coverage", PyArray1::from_vec(py, coverage))?;
        d.set_item("touches", PyArray1::from_vec(py, touches))?;
        d.set_item("object_displacement", PyArray1::from_vec(py, displacement))?;
        if let Some(h) = table {
            d.set_item("table_height", PyArray1::from_vec(py, h))?;
        }
        if classifier {
            d.set_item("confidence", PyArray1::from_vec(py, confidence))?;
            d.set_item("correct", PyArray1::from_iter(py, rank.iter().map(|&r| r == 0)))?;
            d.set_item("in_top5", PyArray1::from_iter(py, rank.iter().map(|&r| (0..5).contains(&r))))?;
        }
        d.set_item("grasp_success", PyArray1::from_vec(py, grasp))?;
        Ok(d)
    }

    /// Slot `slot`'s grasp attempt (as `ExploreCore.grasp_attempt`).
    fn grasp_attempt<'py>(&self, py: Python<'py>, slot: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        match self.batch.env(slot)?.grasp_attempt()? {
            Some(a) => Ok(Some(grasp_attempt_dict(py, a)?)),
            None => Ok(None),
        }
    }

    /// Slot `slot`'s current episode as an `(H, W, 3)` uint8 image.
    #[pyo3(signature = (slot, options=None))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        slot: usize,
        options: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        let opts = super::render::render_options(options)?;
        super::render::frame(py, self.batch.env(slot)?, &opts)
    }

    /// Slot `slot`'s top 5 `[(id, probability)]`, with a classifier.
    fn top5(&self, slot: usize) -> PyResult<Option<Vec<(String, f64)>>> {
        Ok(self.batch.env(slot)?.recognition()?.map(|v| v.top5))
    }

    /// Everything slot `slot` sensed this episode (as `ExploreCore.tactile_cloud`).
    fn tactile_cloud<'py>(&self, py: Python<'py>, slot: usize) -> PyResult<Bound<'py, PyDict>> {
        let c = self.batch.env(slot)?.tactile_cloud()?;
        let d = PyDict::new(py);
        d.set_item("points", rows_f64(py, c.contacts.iter().map(|k| k.point.into())))?;
        d.set_item("normals", rows_f64(py, c.contacts.iter().map(|k| k.normal.into())))?;
        d.set_item("free", rows_f64(py, c.free.iter().map(|p| (*p).into())))?;
        Ok(d)
    }
}
