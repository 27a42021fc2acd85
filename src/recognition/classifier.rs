//! Triangle-Net inference from exported weights (safetensors, batch norm already folded into the
//! linear layers by `fistd.recognition.export`), and the per-touch incremental classifier.
//!
//! The network: a shared MLP maps each triplet descriptor to a feature; the maximum over a
//! point's triplets and then over the points (together: over all triplets) is the global feature;
//! fully connected layers give the class logits. Because the pooling is a maximum, adding points
//! only needs the new points' triplets: [`IncrementalClassifier`] keeps the running maximum.
//!
//! File layout: float32 tensors `mlp.{i}.weight` `(out, in)`, `mlp.{i}.bias` `(out,)` (each
//! followed by ReLU), `head.{i}.weight`, `head.{i}.bias` (ReLU after all but the last); metadata
//! `format = "fistd-trianglenet-1"`, `classes` (ids separated by newlines), `triplets_per_point`,
//! `scale_invariant` (`"0"`/`"1"`).
use std::path::Path;
use std::sync::Arc;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use nalgebra::{Point3, Vector3};
use safetensors::{Dtype, SafeTensors};

use super::descriptor::{descriptors, sample_triplets, DESCRIPTOR_LEN};
use crate::rng::Rng;
use crate::{ensure_arg, parallel, FistdError, Result};

/// One folded linear layer, `y = W x + b`, `W` row-major `(out, in)`.
#[derive(Clone, Debug)]
pub struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

/// Triplets pushed through the shared MLP together (one matrix product per layer).
const BLOCK: usize = 256;

impl Dense {
    /// `y = x Wᵀ + b` (then ReLU) for `rows` inputs at once; `x` is row-major `(rows, n_in)`, `y`
    /// row-major `(rows, n_out)`.
    fn forward_rows(&self, x: &[f32], rows: usize, y: &mut Vec<f32>, relu: bool) {
        y.clear();
        y.resize(rows * self.n_out, 0.0);
        // Row-major (rows, k) is column-major (k, rows): Yᵀ = W Xᵀ.
        let xt = MatRef::from_column_major_slice(x, self.n_in, rows);
        let w = MatRef::from_row_major_slice(&self.w, self.n_out, self.n_in);
        let yt = MatMut::from_column_major_slice_mut(&mut y[..], self.n_out, rows);
        matmul(yt, Accum::Replace, w, xt, 1.0f32, Par::Seq);
        // faer's kernels can leave the vector registers dirty for the SSE code that follows
        crate::surface::vector_state::settle_here();
        for r in y.chunks_exact_mut(self.n_out) {
            for (v, b) in r.iter_mut().zip(&self.b) {
                *v += b;
                if relu {
                    *v = v.max(0.0);
                }
            }
        }
    }

    /// One input through the layer by a plain loop: the reference the blocked products are
    /// tested against.
    #[cfg(test)]
    fn forward(&self, x: &[f32], y: &mut Vec<f32>, relu: bool) {
        y.clear();
        for o in 0..self.n_out {
            let row = &self.w[o * self.n_in..(o + 1) * self.n_in];
            let acc = self.b[o] + row.iter().zip(x).map(|(a, b)| a * b).sum::<f32>();
            y.push(if relu { acc.max(0.0) } else { acc });
        }
    }
}

/// A trained Triangle-Net.
#[derive(Clone, Debug)]
pub struct TriangleNet {
    mlp: Vec<Dense>,
    head: Vec<Dense>,
    classes: Vec<String>,
    triplets_per_point: usize,
    scale_invariant: bool,
}

fn bad(msg: String) -> FistdError {
    FistdError::InvalidArgument(format!("invalid Triangle-Net weights: {msg}"))
}

fn layers(st: &SafeTensors<'_>, prefix: &str) -> Result<Vec<Dense>> {
    let mut out: Vec<Dense> = Vec::new();
    for i in 0.. {
        let (Ok(w), Ok(b)) =
            (st.tensor(&format!("{prefix}.{i}.weight")), st.tensor(&format!("{prefix}.{i}.bias")))
        else {
            break;
        };
        if w.dtype() != Dtype::F32 || b.dtype() != Dtype::F32 {
            return Err(bad(format!("{prefix}.{i} must be float32")));
        }
        let (ws, bs) = (w.shape(), b.shape());
        if ws.len() != 2 || bs.len() != 1 || bs[0] != ws[0] {
            return Err(bad(format!("{prefix}.{i} has shapes {ws:?} and {bs:?}")));
        }
        if let Some(prev) = out.last() {
            if prev.n_out != ws[1] {
                return Err(bad(format!("{prefix}.{i} takes {} inputs after {} outputs", ws[1], prev.n_out)));
            }
        }
        let f = |d: &[u8]| d.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        out.push(Dense { w: f(w.data()), b: f(b.data()), n_in: ws[1], n_out: ws[0] });
    }
    if out.is_empty() {
        return Err(bad(format!("no {prefix}.0.weight tensor")));
    }
    Ok(out)
}

impl TriangleNet {
    /// Reads a network from safetensors bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| bad(e.to_string()))?;
        let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| bad(e.to_string()))?;
        let meta = meta.metadata().clone().unwrap_or_default();
        let get = |k: &str| meta.get(k).cloned().ok_or_else(|| bad(format!("metadata has no {k:?}")));
        if get("format")? != "fistd-trianglenet-1" {
            return Err(bad("format must be fistd-trianglenet-1".into()));
        }
        let classes: Vec<String> = get("classes")?.lines().map(str::to_string).collect();
        let triplets_per_point: usize = get("triplets_per_point")?
            .parse()
            .map_err(|_| bad("triplets_per_point is not an integer".into()))?;
        let scale_invariant = get("scale_invariant")? == "1";
        let mlp = layers(&st, "mlp")?;
        let head = layers(&st, "head")?;
        if mlp[0].n_in != DESCRIPTOR_LEN {
            return Err(bad(format!(
                "mlp.0 takes {} inputs, descriptors have {DESCRIPTOR_LEN}",
                mlp[0].n_in
            )));
        }
        if head[0].n_in != mlp.last().unwrap().n_out {
            return Err(bad("head.0 does not take the pooled feature".into()));
        }
        if head.last().unwrap().n_out != classes.len() {
            return Err(bad(format!("{} outputs for {} classes", head.last().unwrap().n_out, classes.len())));
        }
        Ok(Self { mlp, head, classes, triplets_per_point, scale_invariant })
    }

    /// Reads a network from a `.safetensors` file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path)
            .map_err(|e| FistdError::Io(format!("cannot read {}: {e}", path.display())))?;
        Self::from_bytes(&bytes)
    }

    /// The class ids, in output order.
    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    /// Triplets drawn per point.
    pub fn triplets_per_point(&self) -> usize {
        self.triplets_per_point
    }

    /// Whether descriptors are scale-normalised.
    pub fn scale_invariant(&self) -> bool {
        self.scale_invariant
    }

    /// Width of the pooled feature.
    pub fn feature_len(&self) -> usize {
        self.mlp.last().unwrap().n_out
    }

    /// Folds the shared-MLP features of `desc` (row-major `(T, 24)`) into `pooled` by maximum.
    /// Blocks of [`BLOCK`] triplets go through each layer as one matrix product.
    pub fn pool_into(&self, desc: &[f32], pooled: &mut [f32]) {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for d in desc.chunks(BLOCK * DESCRIPTOR_LEN) {
            let rows = d.len() / DESCRIPTOR_LEN;
            a.clear();
            a.extend_from_slice(&d[..rows * DESCRIPTOR_LEN]);
            for layer in &self.mlp {
                layer.forward_rows(&a, rows, &mut b, true);
                std::mem::swap(&mut a, &mut b);
            }
            for row in a.chunks_exact(pooled.len()) {
                for (p, x) in pooled.iter_mut().zip(row) {
                    *p = p.max(*x);
                }
            }
        }
    }

    /// Class logits of a pooled feature.
    pub fn head_logits(&self, pooled: &[f32]) -> Vec<f32> {
        let (mut a, mut b) = (pooled.to_vec(), Vec::new());
        let last = self.head.len() - 1;
        for (i, layer) in self.head.iter().enumerate() {
            // A one-row matrix product: faer's kernel vectorises the sums a plain loop cannot
            // (a float reduction is not reassociated), 5-8× faster at the 512-wide head.
            layer.forward_rows(&a, 1, &mut b, i < last);
            std::mem::swap(&mut a, &mut b);
        }
        a
    }

    /// Logits from precomputed descriptors (at least one triplet).
    pub fn logits_from_descriptors(&self, desc: &[f32]) -> Result<Vec<f32>> {
        ensure_arg!(
            !desc.is_empty() && desc.len().is_multiple_of(DESCRIPTOR_LEN),
            "descriptors must be a non-empty (T, {DESCRIPTOR_LEN}) array"
        );
        let mut pooled = vec![f32::NEG_INFINITY; self.feature_len()];
        self.pool_into(desc, &mut pooled);
        Ok(self.head_logits(&pooled))
    }

    /// Class probabilities of a cloud (its triplets drawn from `seed`).
    pub fn classify(&self, points: &[Point3<f64>], normals: &[Vector3<f64>], seed: u64) -> Result<Vec<f32>> {
        ensure_arg!(points.len() >= 3, "classification needs at least 3 points, got {}", points.len());
        let t = sample_triplets(0, points.len(), self.triplets_per_point, &mut Rng::new(seed));
        let d = descriptors(points, normals, &t, self.scale_invariant)?;
        Ok(softmax(&self.logits_from_descriptors(&d)?))
    }
}

/// Numerically stable softmax.
pub fn softmax(logits: &[f32]) -> Vec<f32> {
    let m = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = logits.iter().map(|x| (x - m).exp()).collect();
    let s: f32 = e.iter().sum();
    e.into_iter().map(|x| x / s).collect()
}

/// The classifier state of one episode: the points seen so far and the running max-pooled
/// feature. [`add`](Self::add) computes only the new points' triplets (their partners are drawn
/// among all points so far), so a touch costs in proportion to the points it adds.
#[derive(Clone, Debug)]
pub struct IncrementalClassifier {
    net: Arc<TriangleNet>,
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    pooled: Vec<f32>,
    described: usize,
    triplets: Vec<[u32; 3]>,
    rng: Rng,
}

impl IncrementalClassifier {
    /// An empty state; `seed` drives the triplet draws.
    pub fn new(net: Arc<TriangleNet>, seed: u64) -> Self {
        let pooled = vec![f32::NEG_INFINITY; net.feature_len()];
        Self {
            net,
            points: Vec::new(),
            normals: Vec::new(),
            pooled,
            described: 0,
            triplets: Vec::new(),
            rng: Rng::new(seed),
        }
    }

    /// Forgets every point (a new episode).
    pub fn reset(&mut self, seed: u64) {
        self.points.clear();
        self.normals.clear();
        self.pooled.fill(f32::NEG_INFINITY);
        self.described = 0;
        self.triplets.clear();
        self.rng = Rng::new(seed);
    }

    /// Adds contacts (world frame) and folds their triplets into the pooled feature. Points wait
    /// until the cloud has 3 points.
    pub fn add(&mut self, points: &[Point3<f64>], normals: &[Vector3<f64>]) -> Result<()> {
        ensure_arg!(points.len() == normals.len(), "points and normals must have the same length");
        ensure_arg!(
            points.iter().all(|p| p.coords.iter().all(|x| x.is_finite()))
                && normals.iter().all(|n| n.iter().all(|x| x.is_finite())),
            "points and normals must be finite"
        );
        self.points.extend_from_slice(points);
        self.normals.extend_from_slice(normals);
        let n = self.points.len();
        if n >= 3 && self.described < n {
            let t = sample_triplets(self.described, n, self.net.triplets_per_point, &mut self.rng);
            let d = descriptors(&self.points, &self.normals, &t, self.net.scale_invariant)?;
            self.net.pool_into(&d, &mut self.pooled);
            self.triplets.extend_from_slice(&t);
            self.described = n;
        }
        Ok(())
    }

    /// The class probabilities after adding each one candidate contact `(point, normal)` in
    /// turn, the state itself unchanged: row `j` is what [`probabilities`](Self::probabilities)
    /// would give after `add(&[p_j], &[n_j])`. Every row draws its triplets from this state's
    /// RNG as it is now, so candidates are compared on the same draws (common random numbers);
    /// rows are computed in parallel. A non-finite candidate is refused, as by
    /// [`add`](Self::add).
    pub fn probabilities_if_added(
        &self,
        candidates: &[(Point3<f64>, Vector3<f64>)],
    ) -> Result<Vec<Vec<f32>>> {
        parallel::install(|| {
            use rayon::prelude::*;
            candidates
                .par_iter()
                .map(|(p, n)| {
                    let mut next = self.clone();
                    next.add(std::slice::from_ref(p), std::slice::from_ref(n))?;
                    Ok(next.probabilities())
                })
                .collect()
        })
    }

    /// Number of points added so far.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no point was added.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Class probabilities (uniform until the cloud has 3 points).
    pub fn probabilities(&self) -> Vec<f32> {
        if self.described == 0 {
            let k = self.net.classes().len();
            return vec![1.0 / k as f32; k];
        }
        softmax(&self.net.head_logits(&self.pooled))
    }

    /// Every triplet drawn so far (indices into the points in the order they were added): the
    /// pooled feature is the max of the shared MLP over exactly these.
    pub fn triplets(&self) -> &[[u32; 3]] {
        &self.triplets
    }

    /// The network.
    pub fn net(&self) -> &Arc<TriangleNet> {
        &self.net
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dense(rng: &mut Rng, n_in: usize, n_out: usize) -> Dense {
        let mut v = |n: usize| (0..n).map(|_| rng.uniform_range(-0.5, 0.5) as f32).collect::<Vec<f32>>();
        Dense { w: v(n_in * n_out), b: v(n_out), n_in, n_out }
    }

    #[test]
    fn blocked_pooling_equals_one_triplet_at_a_time() {
        let mut rng = Rng::new(8);
        let net = TriangleNet {
            mlp: vec![dense(&mut rng, DESCRIPTOR_LEN, 40), dense(&mut rng, 40, 72)],
            head: vec![dense(&mut rng, 72, 5)],
            classes: (0..5).map(|i| i.to_string()).collect(),
            triplets_per_point: 2,
            scale_invariant: false,
        };
        // 2.5 blocks, so full and partial blocks are both exercised.
        let t = BLOCK * 5 / 2;
        let desc: Vec<f32> = (0..t * DESCRIPTOR_LEN).map(|_| rng.uniform_range(-1.0, 1.0) as f32).collect();
        let mut blocked = vec![f32::NEG_INFINITY; 72];
        net.pool_into(&desc, &mut blocked);
        let mut want = vec![f32::NEG_INFINITY; 72];
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for d in desc.chunks_exact(DESCRIPTOR_LEN) {
            a.clear();
            a.extend_from_slice(d);
            for layer in &net.mlp {
                layer.forward(&a, &mut b, true);
                std::mem::swap(&mut a, &mut b);
            }
            for (p, x) in want.iter_mut().zip(&a) {
                *p = p.max(*x);
            }
        }
        for (x, y) in blocked.iter().zip(&want) {
            assert!((x - y).abs() <= 1e-5 * (1.0 + y.abs()), "{x} vs {y}");
        }
        // The head's one-row products against the plain loop.
        let (mut a, mut b) = (want.clone(), Vec::new());
        for (i, layer) in net.head.iter().enumerate() {
            layer.forward(&a, &mut b, i + 1 < net.head.len());
            std::mem::swap(&mut a, &mut b);
        }
        for (x, y) in net.head_logits(&want).iter().zip(&a) {
            assert!((x - y).abs() <= 1e-5 * (1.0 + y.abs()), "head {x} vs {y}");
        }
    }
}
