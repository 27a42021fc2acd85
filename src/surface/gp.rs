//! Exact GP regression (Section III-B, Eqs. 2–4), as GPyTorch's `ExactGP` with
//! `ScaleKernel(RBFKernel)`, `GaussianLikelihood` and `ConstantMean` defines it, plus the
//! incremental machinery the environment needs per touch:
//!
//! * appending `k` points extends the Cholesky factor by a block (`O(n^2 k)`),
//! * removing points deletes their rows/columns from the factor and repairs the trailing block
//!   with Givens rotations (`O((n - j)^2 r)` for `r` deletions from position `j`),
//! * an optional cached variance grid `V = L^-1 K(X, Q)` follows both updates: appends add rows
//!   (`O(n k m)`), deletions apply the *same* Givens rotations to the rows of `V` (`O((n - j) r m)`),
//!   so the grid variance never needs the `O(n^2 m)` recompute. The cache may be stored in `f32`
//!   ([`CachePrecision`]); the products with it are the thin ones of
//!   [`thin_products`](super::thin_products). On a product grid the cache can instead be the
//!   RBF's per-axis factors ([`ExactGp::set_variance_product_grid`]): the same updates from
//!   `K(Q, X) α`, with `n · (|ax||ay| + |az|)` stored values instead of `n · m`.
//!
//! Posterior variances are those of the latent `f` (no likelihood noise added), like GPyTorch's
//! `model(x).variance` and sklearn's `predict(return_std=True)` with a kernel that has no
//! `WhiteKernel` (noise given as `alpha`).
use super::kernel::{sigmoid, sq_dist, GpHyper, RawHyper};
use crate::{ensure_arg, FistdError, Result};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::{Accum, MatMut, MatRef, Par};

use super::kernel_sums::WeightedPoints;
use super::product_grid::{product_points, ProductFactors};
use super::thin_products::{solve_lower_thin, sub_product, Storage};
use super::vector_state::{settle, settle_here};
use rayon::prelude::*;
use std::sync::{Arc, OnceLock};

/// Relative jitters tried (times the mean diagonal) when the Cholesky factorisation fails.
const JITTERS: [f64; 7] = [0.0, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3];

/// [`ExactGp::update`] compacts (refits) once the dead factor rows exceed both the live points
/// and this count.
const COMPACT_MIN_DEAD: usize = 256;

/// Blocks of more rows than this (and more than a quarter of the factor) refit instead.
const LARGEST_BLOCK: usize = 256;

/// Whether this thread may split work over the pool (not inside a batch slot, nor on an env step
/// run where it was called: [`crate::parallel::sequential`]). Every parallel region of this file
/// asks, so that a sequential step never reaches for rayon's global pool.
fn inner() -> bool {
    crate::parallel::inner_parallelism()
}

/// Parallelism for an operation of `work` flops: threads only pay off on big blocks.
fn par_for(work: usize) -> Par {
    if work > 200_000 && inner() {
        Par::rayon(0)
    } else {
        Par::Seq
    }
}

/// faer's Cholesky on two threads is slower than on one below about this order (seq/par, ms:
/// n = 500 1.04/1.60, 800 3.8/4.8, 1,200 13.0/12.5, 2,000 65/42).
const PARALLEL_CHOLESKY_FROM: usize = 1_000;
/// ... and its inverse from `L` below about this one (n = 300 0.64/0.84, 500 2.08/1.70).
const PARALLEL_INVERSE_FROM: usize = 400;

/// Reusable buffers of [`ExactGp::lml_and_grad`] (training calls it every epoch).
#[derive(Default)]
struct GradWorkspace {
    ainv: Vec<f64>,
    mem: Option<(usize, MemBuffer)>,
}

/// The most training points an exact GP takes: its dense factor holds n² doubles (16,384 points:
/// 2.1 GB, plus a quarter for growth), so a larger request is refused with an error instead of an
/// allocation that aborts the process.
pub const MAX_TRAINING_POINTS: usize = 16_384;

/// The most `training points × grid points` of an attached variance grid (its cache holds one
/// value per pair: 2²⁸ doubles = 2 GB).
pub const MAX_GRID_PRODUCT: usize = 1 << 28;

fn check_size(n: usize) -> Result<()> {
    ensure_arg!(
        n <= MAX_TRAINING_POINTS,
        "an exact GP of {n} training points needs {:.1} GB for its factor; the limit is {MAX_TRAINING_POINTS} points \
         (thin the data, or use fewer grid divisions)",
        (n as f64).powi(2) * 8.0 * 1.25 / 1e9
    );
    Ok(())
}

fn check_grid(n: usize, m: usize) -> Result<()> {
    ensure_arg!(
        n.saturating_mul(m) <= MAX_GRID_PRODUCT,
        "a variance grid of {m} points over {n} training points needs a cache of {:.1} GB; the limit is \
         {MAX_GRID_PRODUCT} values (fewer grid points or training points)",
        n as f64 * m as f64 * 8.0 / 1e9
    );
    Ok(())
}

/// Checks that every coordinate is finite.
pub(crate) fn check_points(x: &[[f64; 3]], what: &str) -> Result<()> {
    if let Some(i) = x.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(crate::invalid_arg!("{what}: point {i} is {:?}; all coordinates must be finite", x[i]));
    }
    Ok(())
}

/// Options for [`ExactGp::train`], defaults as Section IV-E (200 epochs, lr 0.1) and
/// `torch.optim.Adam` (betas 0.9/0.999, eps 1e-8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainOptions {
    /// Number of Adam steps.
    pub epochs: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Adam first-moment decay.
    pub beta1: f64,
    /// Adam second-moment decay.
    pub beta2: f64,
    /// Adam denominator epsilon.
    pub eps: f64,
    /// Whether the constant mean is trained (GPyTorch trains it: it is in `model.parameters()`).
    pub train_mean: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions { epochs: 200, lr: 0.1, beta1: 0.9, beta2: 0.999, eps: 1e-8, train_mean: true }
    }
}

/// What [`ExactGp::train`] did: the loss before every step (GPyTorch's `-mll(output, y)`, i.e.
/// the negative LML divided by `n`), and the hyper-parameters after the last step.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainReport {
    /// Loss evaluated before each Adam step.
    pub losses: Vec<f64>,
    /// Final hyper-parameters.
    pub hyper: GpHyper,
}

/// How the variance grid's cache `V` is stored (see [`ExactGp::set_variance_grid_with`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CachePrecision {
    /// `f64` throughout: incremental variances equal a refit's to rounding.
    #[default]
    Double,
    /// `V` in `f32`, and a touch's product with it in `f32` (twice the vector width, half the
    /// memory): about 2× faster touches, incremental variances within ≈ 1e-6 of the prior
    /// variance of a refit's for well-conditioned kernels (more when `noise ≪ outputscale`).
    /// The env uses this: it observes the variance as `float32`.
    Single,
}

/// The rows of `V`, point-major (row `i`, one value per query, contiguous), or no `V` at all
/// but the kernel's per-axis factors on a product grid.
#[derive(Debug, Clone)]
enum CacheRows {
    Double(Vec<f64>),
    Single(Vec<f32>),
    Factored(ProductFactors),
}

impl CacheRows {
    fn precision(&self) -> CachePrecision {
        match self {
            CacheRows::Double(_) | CacheRows::Factored(_) => CachePrecision::Double,
            CacheRows::Single(_) => CachePrecision::Single,
        }
    }
}

/// Cached `V = L^-1 K(X, Q)` for a fixed set of query points `Q` and its column sums of
/// squares, kept in `f64` (from the unrounded rows, whatever the storage).
#[derive(Debug, Clone)]
struct VarianceGrid {
    q: Vec<[f64; 3]>,
    /// `q` prepared for the kernel (`GpHyper::cross_points`): every touch evaluates `K(Q, X2)`,
    /// and `q` never changes. A change of hyper-parameters refactors and so rebuilds the whole
    /// grid ([`ExactGp::factor_from_scratch`]), so this always has the GP's output scale. Shared
    /// by clones. `None` for a factored grid, whose kernel rows come from its factors.
    qw: Option<Arc<WeightedPoints>>,
    v: CacheRows,
    ssq: Vec<f64>,
}

impl VarianceGrid {
    /// `clone_from` that keeps the rows' allocation (see [`ExactGp::assign_from`]).
    fn assign_from(&mut self, src: &VarianceGrid) {
        self.q.clone_from(&src.q);
        self.qw.clone_from(&src.qw);
        self.ssq.clone_from(&src.ssq);
        match (&mut self.v, &src.v) {
            (CacheRows::Double(d), CacheRows::Double(s)) => d.clone_from(s),
            (CacheRows::Single(d), CacheRows::Single(s)) => d.clone_from(s),
            (CacheRows::Factored(d), CacheRows::Factored(s)) => d.assign_from(s),
            (d, s) => *d = s.clone(),
        }
    }
}

/// Runs `$body` with `$v` bound to the cache rows' vector, whatever their type. Every caller
/// handles [`CacheRows::Factored`] (which has no rows) before it gets here.
macro_rules! with_rows {
    ($rows:expr, $v:ident => $body:expr) => {
        match $rows {
            CacheRows::Double($v) => $body,
            CacheRows::Single($v) => $body,
            CacheRows::Factored(_) => unreachable!("a factored grid has no rows of V"),
        }
    };
}

/// A fitted exact GP. Training inputs are 3-D points; the factor is `L L^T = K + (noise +
/// jitter) I`, where `jitter` is 0 unless the factorisation needed it.
#[derive(Debug, Clone)]
pub struct ExactGp {
    /// Inputs of the factor's rows (live points, removed points and their cancelling rows).
    x: Vec<[f64; 3]>,
    /// Targets of the factor's rows.
    y: Vec<f64>,
    /// Pivot sign of every factor row: `+1` for a point, `-1` for the row that cancels a removed
    /// point (see [`ExactGp::update`]); the factor is `L D Lᵀ` with `D = diag(sign)`.
    sign: Vec<f64>,
    /// Factor row of every live point, in live order.
    live: Vec<usize>,
    /// Live inputs (what [`ExactGp::inputs`] returns).
    live_x: Vec<[f64; 3]>,
    /// Live targets.
    live_y: Vec<f64>,
    hyper: GpHyper,
    jitter: f64,
    /// Column stride (row capacity) of `l`.
    ld: usize,
    /// Lower Cholesky factor, column-major with stride `ld`; only the lower triangle is read.
    l: Vec<f64>,
    /// `L^-1 (y - mean)`: kept instead of `alpha` because it updates like a row of `V`.
    beta: Vec<f64>,
    /// `(K + s^2 I)^-1 (y - mean)` over the live points, computed on first use after a change.
    alpha: OnceLock<Vec<f64>>,
    grid: Option<VarianceGrid>,
}

impl ExactGp {
    /// Fits the GP (Cholesky of `K + noise I`) to `x` and targets `y` with fixed
    /// hyper-parameters. An empty training set gives the prior. If the factorisation fails a
    /// jitter of 1e-8, 1e-7, ... 1e-3 times the mean diagonal is added; past that,
    /// [`FistdError::Numerical`].
    pub fn fit(x: &[[f64; 3]], y: &[f64], hyper: GpHyper) -> Result<Self> {
        hyper.validate()?;
        check_points(x, "training inputs")?;
        ensure_arg!(
            x.len() == y.len(),
            "training inputs and targets must have the same length, got {} points and {} targets",
            x.len(),
            y.len()
        );
        ensure_arg!(y.iter().all(|v| v.is_finite()), "training targets must all be finite");
        check_size(x.len())?;
        let mut gp = ExactGp {
            x: x.to_vec(),
            y: y.to_vec(),
            sign: vec![1.0; x.len()],
            live: (0..x.len()).collect(),
            live_x: x.to_vec(),
            live_y: y.to_vec(),
            hyper,
            jitter: 0.0,
            ld: 0,
            l: Vec::new(),
            beta: Vec::new(),
            alpha: OnceLock::new(),
            grid: None,
        };
        gp.factor_from_scratch()?;
        Ok(gp)
    }

    /// Number of training points.
    pub fn len(&self) -> usize {
        self.live_x.len()
    }

    /// Rows of the factor: [`len`](Self::len) plus two rows per point removed by
    /// [`update`](Self::update) since the last compaction.
    pub fn factor_len(&self) -> usize {
        self.x.len()
    }

    fn dim(&self) -> usize {
        self.x.len()
    }

    /// Whether the GP has no training points (it then predicts the prior).
    pub fn is_empty(&self) -> bool {
        self.live_x.is_empty()
    }

    /// Training inputs, in factor order.
    pub fn inputs(&self) -> &[[f64; 3]] {
        &self.live_x
    }

    /// Training targets, in factor order.
    pub fn targets(&self) -> &[f64] {
        &self.live_y
    }

    /// Hyper-parameters.
    pub fn hyper(&self) -> GpHyper {
        self.hyper
    }

    /// Absolute jitter that was added to the diagonal on top of the noise (0 if none was needed).
    pub fn jitter(&self) -> f64 {
        self.jitter
    }

    /// Replaces the hyper-parameters and refactors from scratch (also the variance grid).
    pub fn set_hyper(&mut self, hyper: GpHyper) -> Result<()> {
        hyper.validate()?;
        self.hyper = hyper;
        self.factor_from_scratch()
    }

    /// The lower factor `L` of `K + (noise + jitter) I` as a dense matrix (a copy): the
    /// Cholesky factor when [`factor_len`](Self::factor_len) equals [`len`](Self::len),
    /// otherwise the signed factor `L D Lᵀ` over the factor rows (see [`update`](Self::update)).
    pub fn cholesky_factor(&self) -> faer::Mat<f64> {
        let n = self.dim();
        faer::Mat::from_fn(n, n, |i, j| if i >= j { self.l[i + j * self.ld] } else { 0.0 })
    }

    fn lref(&self) -> MatRef<'_, f64> {
        let n = self.dim();
        MatRef::from_column_major_slice_with_stride(&self.l[..], n, n, self.ld.max(1))
    }

    /// Diagonal added to the kernel matrix.
    fn diag_add(&self) -> f64 {
        self.hyper.noise + self.jitter
    }

    /// Factorises `K + (noise + jitter) I` with the jitter escalation, then `beta` and the grid.
    fn factor_from_scratch(&mut self) -> Result<()> {
        // Compact: only the live points enter the new factor.
        self.x = self.live_x.clone();
        self.y = self.live_y.clone();
        let n = self.dim();
        self.sign = vec![1.0; n];
        self.live = (0..n).collect();
        self.alpha = OnceLock::new();
        if self.ld < n || self.l.len() < self.ld * self.ld {
            self.ld = n + n / 4 + 16;
            self.l = vec![0.0; self.ld * self.ld];
        }
        let ld = self.ld;
        let mean_diag = self.hyper.outputscale + self.hyper.noise;
        let par = if n >= PARALLEL_CHOLESKY_FROM && inner() { Par::rayon(0) } else { Par::Seq };
        let mut mem =
            MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(n, par, Default::default()));
        let mut ok = false;
        for rel in JITTERS {
            self.jitter = rel * mean_diag;
            let dadd = self.diag_add();
            fill_lower(&self.hyper, &self.x, &mut self.l, ld, dadd);
            let a = MatMut::from_column_major_slice_with_stride_mut(&mut self.l[..], n, n, ld);
            let stack = MemStack::new(&mut mem);
            let factored =
                llt::factor::cholesky_in_place(a, Default::default(), par, stack, Default::default());
            settle(par);
            if factored.is_ok() {
                ok = true;
                break;
            }
        }
        if !ok {
            return Err(FistdError::Numerical(format!(
                "Cholesky of the {n}x{n} GP kernel matrix failed even with jitter {:.3e} \
                 (1e-3 x mean diagonal); check for non-finite or extreme hyper-parameters",
                self.jitter
            )));
        }
        let m = self.hyper.mean;
        let mut b: Vec<f64> = self.y.iter().map(|v| v - m).collect();
        self.forward_solve(&mut b);
        self.beta = b;
        if let Some(g) = self.grid.take() {
            match g.v {
                CacheRows::Factored(f) => self.attach_product_grid(f.axes().clone()),
                v => self.set_variance_grid_with(&g.q, v.precision())?,
            }
        }
        Ok(())
    }

    /// Solves `L z = b` in place.
    fn forward_solve<'a>(&self, b: &'a mut [f64]) -> &'a mut [f64] {
        let n = self.dim();
        if n > 0 {
            let rhs = MatMut::from_column_major_slice_mut(&mut b[..], n, 1);
            solve_lower_triangular_in_place(self.lref(), rhs, Par::Seq);
            settle(Par::Seq);
        }
        b
    }

    /// `alpha = (K + s^2 I)^-1 (y - mean)` over the live points (in [`inputs`](Self::inputs)
    /// order), cached until the next change. Computed as `L^-T D beta` over the factor rows; a
    /// removed point and its cancelling row get opposite weights at the same input, so they
    /// drop out and only the live rows are returned.
    pub fn alpha(&self) -> &[f64] {
        self.alpha.get_or_init(|| {
            let n = self.dim();
            let mut a: Vec<f64> = self.beta.iter().zip(&self.sign).map(|(b, s)| b * s).collect();
            if n > 0 {
                let rhs = MatMut::from_column_major_slice_mut(&mut a[..], n, 1);
                solve_upper_triangular_in_place(self.lref().transpose(), rhs, Par::Seq);
                settle(Par::Seq);
            }
            if self.live.len() == n {
                a
            } else {
                self.live.iter().map(|&r| a[r]).collect()
            }
        })
    }

    /// Posterior mean (Eq. 3, plus the constant mean) at each query point.
    pub fn predict_mean(&self, q: &[[f64; 3]]) -> Result<Vec<f64>> {
        check_points(q, "query points")?;
        let h = self.hyper;
        let g = -0.5 / (h.lengthscale * h.lengthscale);
        let wx = WeightedPoints::new(&self.live_x, self.alpha());
        let f = |p: &[f64; 3]| h.mean + h.outputscale * wx.sum(p, g);
        Ok(if q.len() * self.len() > 20_000 && inner() {
            q.par_iter().map(f).collect()
        } else {
            q.iter().map(f).collect()
        })
    }

    /// Posterior mean and latent variance (Eqs. 3–4; no noise term) at each query point.
    pub fn predict(&self, q: &[[f64; 3]]) -> Result<(Vec<f64>, Vec<f64>)> {
        if self.dim() == self.len() && self.dim() > 0 {
            // One pass over K(X, Q): the mean is read off it before the solve overwrites it.
            check_points(q, "query points")?;
            let (mean, var) = self.variance_and_mean(q, Some(self.alpha()));
            return Ok((mean.expect("alpha given"), var));
        }
        let mean = self.predict_mean(q)?;
        let var = self.predict_variance(q)?;
        Ok((mean, var))
    }

    /// Posterior latent variance `k** - k*^T (K + s^2 I)^-1 k*` (Eq. 4), clamped at 0.
    pub fn predict_variance(&self, q: &[[f64; 3]]) -> Result<Vec<f64>> {
        check_points(q, "query points")?;
        if self.dim() == 0 {
            return Ok(vec![self.hyper.outputscale; q.len()]);
        }
        Ok(self.variance_and_mean(q, None).1)
    }

    /// The variance at `q` and, given `alpha` over the factor rows, the mean `mean + K(Q, X) alpha`
    /// from the same kernel values. Needs a non-empty factor.
    fn variance_and_mean(&self, q: &[[f64; 3]], alpha: Option<&[f64]>) -> (Option<Vec<f64>>, Vec<f64>) {
        let n = self.dim();
        let os = self.hyper.outputscale;
        let mut out = Vec::with_capacity(q.len());
        let mut mean = alpha.map(|_| Vec::with_capacity(q.len()));
        // Chunks bound the n x chunk temporary (to 64 MB) and are of equal size: larger ones keep
        // faer's blocks efficient, a small last one would not be.
        let most = (8_000_000 / n).clamp(256, 8192);
        let chunk_len = q.len().div_ceil(q.len().div_ceil(most).max(1)).max(1);
        for chunk in q.chunks(chunk_len) {
            let mut v = vec![0.0; n * chunk.len()];
            self.hyper.fill_cross(&self.x, chunk, &mut v, n);
            if let (Some(a), Some(m)) = (alpha, mean.as_mut()) {
                let m0 = self.hyper.mean;
                let f = |col: &[f64]| m0 + dot(col, a);
                if inner() {
                    m.par_extend(v.par_chunks(n).with_min_len(64).map(f));
                } else {
                    m.extend(v.chunks(n).map(f));
                }
            }
            let rhs = MatMut::from_column_major_slice_mut(&mut v[..], n, chunk.len());
            let par = par_for(n * n * chunk.len());
            solve_lower_triangular_in_place(self.lref(), rhs, par);
            settle(par);
            let sg = &self.sign;
            let f = |c: &[f64]| (os - signed_squares(c, sg)).max(0.0);
            if inner() {
                out.par_extend(v.par_chunks(n).with_min_len(64).map(f));
            } else {
                out.extend(v.chunks(n).map(f));
            }
        }
        (mean, out)
    }

    /// Gradient of the posterior mean with respect to each query point:
    /// `sum_i alpha_i k(q, x_i) (x_i - q) / lengthscale^2`. uGPIS normals are its negation.
    pub fn mean_gradient(&self, q: &[[f64; 3]]) -> Result<Vec<[f64; 3]>> {
        check_points(q, "query points")?;
        let h = self.hyper;
        let il2 = 1.0 / (h.lengthscale * h.lengthscale);
        let wx = WeightedPoints::new(&self.live_x, self.alpha());
        let f = |p: &[f64; 3]| wx.sum_and_moment(p, -0.5 * il2).1.map(|g| g * h.outputscale * il2);
        Ok(if q.len() * self.len() > 20_000 && inner() {
            q.par_iter().map(f).collect()
        } else {
            q.iter().map(f).collect()
        })
    }

    /// Posterior mean and its gradient at each query point in one pass over the training set.
    pub fn mean_and_gradient(&self, q: &[[f64; 3]]) -> Result<(Vec<f64>, Vec<[f64; 3]>)> {
        check_points(q, "query points")?;
        let h = self.hyper;
        let il2 = 1.0 / (h.lengthscale * h.lengthscale);
        let wx = WeightedPoints::new(&self.live_x, self.alpha());
        let f = |p: &[f64; 3]| {
            let (s, gr) = wx.sum_and_moment(p, -0.5 * il2);
            (h.mean + h.outputscale * s, gr.map(|g| g * h.outputscale * il2))
        };
        Ok(if q.len() * self.len() > 20_000 && inner() {
            q.par_iter().map(f).unzip()
        } else {
            q.iter().map(f).unzip()
        })
    }

    /// Posterior mean on every sample of a regular grid, using the separability of the RBF
    /// kernel: `mu(a,b,c) = mean + os * sum_i alpha_i Ex[a,i] Ey[b,i] Ez[c,i]`, i.e. one
    /// `nx x n` by `n x ny` matrix product per z-slice instead of `nx ny nz n` exponentials.
    /// Values are in [`Grid3`](super::marching_cubes::Grid3) storage order.
    pub fn mean_on_grid(&self, grid: &super::marching_cubes::Grid3) -> Vec<f64> {
        let [nx, ny, nz] = grid.dims;
        let n = self.len();
        let h = self.hyper;
        if n == 0 {
            return vec![h.mean; nx * ny * nz];
        }
        let alpha = self.alpha();
        let g = -0.5 / (h.lengthscale * h.lengthscale);
        let axis = |d: usize, m: usize| -> Vec<f64> {
            // Column-major m x n: entry (a, i) = exp(g (origin + a h - x_i)^2).
            let mut e = vec![0.0; m * n];
            for (i, xi) in self.live_x.iter().enumerate() {
                for a in 0..m {
                    let t = grid.origin[d] + a as f64 * grid.spacing[d] - xi[d];
                    e[a + i * m] = (g * t * t).exp();
                }
            }
            e
        };
        let (ex, ey, ez) = (axis(0, nx), axis(1, ny), axis(2, nz));
        let eyt = MatRef::from_column_major_slice(&ey[..], ny, n).transpose();
        let mut out = vec![0.0; nx * ny * nz];
        let slice_of = |(c, slice): (usize, &mut [f64])| {
            let mut lhs = ex.clone();
            for i in 0..n {
                let w = h.outputscale * alpha[i] * ez[c + i * nz];
                lhs[i * nx..(i + 1) * nx].iter_mut().for_each(|v| *v *= w);
            }
            let l = MatRef::from_column_major_slice(&lhs[..], nx, n);
            let dst = MatMut::from_column_major_slice_mut(slice, nx, ny);
            faer::linalg::matmul::matmul(dst, Accum::Replace, l, eyt, 1.0, Par::Seq);
            settle_here();
            slice.iter_mut().for_each(|v| *v += h.mean);
        };
        if inner() {
            out.par_chunks_mut(nx * ny).enumerate().for_each(slice_of);
        } else {
            out.chunks_mut(nx * ny).enumerate().for_each(slice_of);
        }
        out
    }

    /// Posterior mean at the training inputs, `y - (noise + jitter) alpha` (O(n), no kernel
    /// evaluations). Used for the iso-level of Eq. 5.
    pub fn mean_at_training_points(&self) -> Vec<f64> {
        let s = self.diag_add();
        self.live_y.iter().zip(self.alpha()).map(|(y, a)| y - s * a).collect()
    }

    /// Log marginal likelihood `log N(y; mean, K + s^2 I)` (not divided by n).
    pub fn log_marginal_likelihood(&self) -> f64 {
        if self.dim() != self.len() {
            return self.compacted().map_or(f64::NAN, |g| g.log_marginal_likelihood());
        }
        let n = self.len();
        let quad: f64 = self.beta.iter().map(|b| b * b).sum();
        let logdet: f64 = (0..n).map(|i| self.l[i + i * self.ld].ln()).sum::<f64>() * 2.0;
        -0.5 * quad - 0.5 * logdet - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln()
    }

    /// Log marginal likelihood and its analytic gradient with respect to the raw (GPyTorch,
    /// softplus) parameters `[raw_lengthscale, raw_outputscale, raw_noise, mean]`:
    /// `dL/dθ = ½ tr((α αᵀ − A⁻¹) ∂A/∂θ)` chained with `softplus' = sigmoid`. Costs `O(n^3)`.
    pub fn lml_and_grad(&self) -> (f64, [f64; 4]) {
        self.lml_and_grad_in(&mut GradWorkspace::default())
    }

    fn lml_and_grad_in(&self, ws: &mut GradWorkspace) -> (f64, [f64; 4]) {
        if self.dim() != self.len() {
            return self.compacted().map_or((f64::NAN, [f64::NAN; 4]), |g| g.lml_and_grad());
        }
        let n = self.len();
        let lml = self.log_marginal_likelihood();
        if n == 0 {
            return (lml, [0.0; 4]);
        }
        let par = if n >= PARALLEL_INVERSE_FROM && inner() { Par::rayon(0) } else { Par::Seq };
        ws.ainv.resize(n * n, 0.0);
        if ws.mem.as_ref().is_none_or(|(size, _)| *size != n) {
            ws.mem = Some((n, MemBuffer::new(llt::inverse::inverse_scratch::<f64>(n, par))));
        }
        let mem = &mut ws.mem.as_mut().expect("just set").1;
        let ainv = MatMut::from_column_major_slice_mut(&mut ws.ainv[..], n, n);
        llt::inverse::inverse(ainv, self.lref(), par, MemStack::new(mem));
        settle(par);
        let alpha = self.alpha();
        let h = self.hyper;
        let il2 = 1.0 / (h.lengthscale * h.lengthscale);
        let x = &self.x;
        let ainv = MatRef::from_column_major_slice(&ws.ainv[..], n, n);
        // Only the lower triangle of A^-1 is computed; off-diagonal terms count twice.
        let unit = WeightedPoints::new(x, &vec![1.0; n]);
        let term = |kr: &mut Vec<f64>, j: usize| {
            let col = ainv.col(j);
            let (mut gl, mut go) = (0.0, 0.0);
            let tr = col[j];
            let kr = &mut kr[..n - j];
            unit.column(&x[j], -0.5 * il2, j, kr);
            for (i, k) in (j..n).zip(kr.iter()) {
                let d2 = sq_dist(&x[i], &x[j]);
                let w = if i == j { 1.0 } else { 2.0 } * (alpha[i] * alpha[j] - col[i]);
                gl += w * k * d2;
                go += w * k;
            }
            (gl, go, tr)
        };
        let add = |a: (f64, f64, f64), b: (f64, f64, f64)| (a.0 + b.0, a.1 + b.1, a.2 + b.2);
        let (g_ls, g_os, tr) = if inner() {
            (0..n).into_par_iter().map_init(|| vec![0.0; n], term).reduce(|| (0.0, 0.0, 0.0), add)
        } else {
            let mut kr = vec![0.0; n];
            (0..n).map(|j| term(&mut kr, j)).fold((0.0, 0.0, 0.0), add)
        };
        let aa: f64 = alpha.iter().map(|a| a * a).sum();
        // dK/dl = os * kr * d2 / l^3 ; dK/dos = kr ; dA/dnoise = I.
        let d_ls = 0.5 * g_ls * h.outputscale * il2 / h.lengthscale;
        let d_os = 0.5 * g_os;
        let d_noise = 0.5 * (aa - tr);
        let d_mean: f64 = alpha.iter().sum();
        let raw = h.to_raw();
        (
            lml,
            [
                d_ls * sigmoid(raw.raw_lengthscale),
                d_os * sigmoid(raw.raw_outputscale),
                d_noise * sigmoid(raw.raw_noise),
                d_mean,
            ],
        )
    }

    /// Trains the hyper-parameters by Adam on GPyTorch's loss `-LML / n`
    /// (`ExactMarginalLogLikelihood`), stepping on the raw softplus parameters exactly as
    /// `torch.optim.Adam` does, so the trajectory matches GPyTorch's step for step (in exact
    /// arithmetic; GPyTorch itself switches from Cholesky to CG/Lanczos above
    /// `max_cholesky_size = 800` points). Returns the GP fitted with the final parameters.
    pub fn train(
        x: &[[f64; 3]],
        y: &[f64],
        init: GpHyper,
        opts: TrainOptions,
    ) -> Result<(Self, TrainReport)> {
        ensure_arg!(!x.is_empty(), "training needs at least one point (the loss is the LML divided by n)");
        ensure_arg!(
            opts.lr.is_finite() && opts.lr > 0.0,
            "learning rate must be finite and > 0, got {}",
            opts.lr
        );
        ensure_arg!(
            (0.0..1.0).contains(&opts.beta1) && (0.0..1.0).contains(&opts.beta2) && opts.eps >= 0.0,
            "Adam betas must be in [0, 1) and eps >= 0"
        );
        let mut gp = Self::fit(x, y, init)?;
        let nf = x.len() as f64;
        let mut p = init.to_raw().to_array();
        let (mut m1, mut m2) = ([0.0; 4], [0.0; 4]);
        let mut losses = Vec::with_capacity(opts.epochs);
        let mut ws = GradWorkspace::default();
        for t in 1..=opts.epochs {
            let (lml, g) = gp.lml_and_grad_in(&mut ws);
            losses.push(-lml / nf);
            let bc1 = 1.0 - opts.beta1.powi(t as i32);
            let bc2 = 1.0 - opts.beta2.powi(t as i32);
            for d in 0..4 {
                if d == 3 && !opts.train_mean {
                    continue;
                }
                let gd = -g[d] / nf;
                m1[d] = opts.beta1 * m1[d] + (1.0 - opts.beta1) * gd;
                m2[d] = opts.beta2 * m2[d] + (1.0 - opts.beta2) * gd * gd;
                let denom = m2[d].sqrt() / bc2.sqrt() + opts.eps;
                p[d] -= opts.lr / bc1 * m1[d] / denom;
            }
            let h = RawHyper::from_array(p).to_hyper();
            h.validate()
                .map_err(|e| FistdError::Numerical(format!("GP training diverged at epoch {t}: {e}")))?;
            gp.hyper = h;
            gp.factor_from_scratch()?;
        }
        let hyper = gp.hyper;
        Ok((gp, TrainReport { losses, hyper }))
    }

    /// Makes `self` a copy of `src`, keeping `self`'s allocations: an episode that restarts from
    /// the prior reuses the memory its variance cache grew into instead of growing a fresh one
    /// (a clone starts with no spare capacity, so every episode reallocated and page-faulted its
    /// way back up to `n × m` floats).
    pub fn assign_from(&mut self, src: &ExactGp) {
        self.x.clone_from(&src.x);
        self.y.clone_from(&src.y);
        self.sign.clone_from(&src.sign);
        self.live.clone_from(&src.live);
        self.live_x.clone_from(&src.live_x);
        self.live_y.clone_from(&src.live_y);
        self.hyper = src.hyper;
        self.jitter = src.jitter;
        self.ld = src.ld;
        self.l.clone_from(&src.l);
        self.beta.clone_from(&src.beta);
        self.alpha = src.alpha.clone();
        match (&mut self.grid, &src.grid) {
            (Some(dst), Some(g)) => dst.assign_from(g),
            (dst, g) => *dst = g.clone(),
        }
    }

    /// Appends training points, extending the factor by a block instead of refactoring:
    /// `L21 = K12ᵀ L11⁻ᵀ D1`, `L22 D2 L22ᵀ = K22 + s² I − L21 D1 L21ᵀ`; `O(n² k)`. The variance
    /// grid gains rows `V2 = L22⁻¹ (K(X2, Q) − L21 V1)` (`O(n k m)`, one matrix product). If the
    /// new block is not positive definite, everything is refactored with the jitter escalation.
    pub fn append(&mut self, xn: &[[f64; 3]], yn: &[f64]) -> Result<()> {
        self.update(&[], xn, yn)
    }

    /// One touch: removes the live points at `remove` (indices into [`inputs`](Self::inputs),
    /// any order, duplicates ignored) and appends `xn` with targets `yn`, in **one** block
    /// extension of the factor, never touching its existing rows.
    ///
    /// A point is removed *lazily* but exactly: a GP posterior is the prior times one Gaussian
    /// likelihood factor per observation, so dividing the factor of point `j` out again — an
    /// observation of `y_j` at `x_j` with noise `−(s² + jitter)` — gives exactly the posterior
    /// without `j`. The extended kernel matrix is then indefinite; it is factored as `L D Lᵀ`
    /// with `D = diag(±1)`, the cancelling rows first in the block (their Schur complement is
    /// `σ²_post(x_j) − s² ≤ −s⁴/(k(x,x) + s²) < 0`), then the new points (Schur complement = their
    /// predictive variance `> s²`), so every pivot stays bounded away from zero. The variance
    /// grid becomes `k** − Σ_i D_ii V_i²`, the mean weights of a removed point and its cancelling
    /// row sum to zero and are dropped. Cost per touch `O(n² (k + r) + n (k + r) m)` for `k` new
    /// and `r` removed points, whatever their positions. When the dead rows (removed points and
    /// their cancellers) outnumber the live points, the factor is compacted by a refit.
    pub fn update(&mut self, remove: &[usize], xn: &[[f64; 3]], yn: &[f64]) -> Result<()> {
        check_points(xn, "appended points")?;
        ensure_arg!(
            xn.len() == yn.len(),
            "appended points and targets must have the same length, got {} and {}",
            xn.len(),
            yn.len()
        );
        ensure_arg!(yn.iter().all(|v| v.is_finite()), "appended targets must all be finite");
        let nl = self.len();
        if let Some(&bad) = remove.iter().find(|&&i| i >= nl) {
            return Err(crate::invalid_arg!(
                "cannot remove training point {bad}: the GP has {nl} points (valid: 0..{nl})"
            ));
        }
        let mut del = remove.to_vec();
        del.sort_unstable();
        del.dedup();
        let (r, k) = (del.len(), xn.len());
        if r + k == 0 {
            return Ok(());
        }
        check_size(nl - r + k)?;
        if let Some(g) = &self.grid {
            check_grid(nl - r + k, g.q.len())?;
        }
        self.alpha = OnceLock::new();
        // The block: cancelling rows of the removed points, then the new points.
        let mut xb: Vec<[f64; 3]> = del.iter().map(|&i| self.live_x[i]).collect();
        let mut yb: Vec<f64> = del.iter().map(|&i| self.live_y[i]).collect();
        let mut sb = vec![-1.0; r];
        xb.extend_from_slice(xn);
        yb.extend_from_slice(yn);
        sb.extend(std::iter::repeat_n(1.0, k));
        if r > 0 {
            let mut is_del = vec![false; nl];
            del.iter().for_each(|&i| is_del[i] = true);
            let mut it = 0usize;
            self.live.retain(|_| {
                it += 1;
                !is_del[it - 1]
            });
            it = 0;
            self.live_x.retain(|_| {
                it += 1;
                !is_del[it - 1]
            });
            it = 0;
            self.live_y.retain(|_| {
                it += 1;
                !is_del[it - 1]
            });
        }
        let n0 = self.dim();
        self.live_x.extend_from_slice(xn);
        self.live_y.extend_from_slice(yn);
        self.live.extend(n0 + r..n0 + r + k);
        let dead = n0 + r + k - self.len();
        // A block of r + k rows costs n²(r + k) for the new rows plus (r + k)³ for its own small
        // LDL; past a few hundred rows a refit (faer's blocked Cholesky, far faster per flop)
        // is cheaper: 1,000 / 2,000 / 3,000 points appended to a 1,331-point uGPIS took 0.78 /
        // 13 / 126 s as a block, against 0.11 / 0.45 / 1.2 s for a fresh fit.
        let big_block = r + k > LARGEST_BLOCK && r + k > n0 / 4;
        if n0 == 0 || self.is_empty() || dead > self.len().max(COMPACT_MIN_DEAD) || big_block {
            return self.factor_from_scratch();
        }
        if !self.append_block(&xb, &yb, &sb) {
            return self.factor_from_scratch();
        }
        Ok(())
    }

    /// A copy with only the live points, refactored (no variance grid).
    fn compacted(&self) -> Result<Self> {
        ExactGp::fit(&self.live_x, &self.live_y, self.hyper)
    }

    /// Extends the signed factor by the rows `xb` (targets `yb`, pivot signs `sb`); false (and
    /// nothing changed) if a pivot has the wrong sign or vanishes.
    fn append_block(&mut self, xb: &[[f64; 3]], yb: &[f64], sb: &[f64]) -> bool {
        let n = self.dim();
        let k = xb.len();
        if self.ld < n + k {
            self.grow(n + k);
        }
        let ld = self.ld;
        // Z = L11^-1 K12 (n x k); Zs = D1 Z, whose transpose is L21.
        let mut z = vec![0.0; n * k];
        self.hyper.fill_cross(&self.x, xb, &mut z, n);
        solve_lower_thin(&self.l, ld, n, &mut z, k, n * n * k > 200_000);
        let mut zs = z.clone();
        if self.sign.iter().any(|s| *s < 0.0) {
            for col in zs.chunks_mut(n) {
                col.iter_mut().zip(&self.sign).for_each(|(v, s)| *v *= s);
            }
        }
        // S = K22 + diag(sb) (s^2 + jitter) - Z^T D1 Z, then S = L22 D2 L22^T.
        let dadd = self.diag_add();
        let mut s = vec![0.0; k * k];
        for b in 0..k {
            for a in 0..k {
                s[a + b * k] = self.hyper.k(&xb[a], &xb[b]) + if a == b { sb[a] * dadd } else { 0.0 };
            }
        }
        {
            let dst = MatMut::from_column_major_slice_mut(&mut s[..], k, k);
            let zr = MatRef::from_column_major_slice(&z[..], n, k);
            let zsr = MatRef::from_column_major_slice(&zs[..], n, k);
            let par = par_for(n * k * k);
            faer::linalg::matmul::matmul(dst, Accum::Add, zr.transpose(), zsr, -1.0, par);
            settle(par);
        }
        let scale = self.hyper.outputscale + dadd;
        if !small_ldl(&mut s, k, sb, 1e-12 * scale) {
            return false;
        }
        // Write L21 (rows n..n+k, cols 0..n; column by column, where the k rows are contiguous)
        // and L22.
        for c in 0..n {
            let dst = &mut self.l[n + c * ld..n + k + c * ld];
            dst.iter_mut().enumerate().for_each(|(a, d)| *d = zs[c + a * n]);
        }
        for a in 0..k {
            for b in 0..=a {
                self.l[(n + a) + (n + b) * ld] = s[a + b * k];
            }
        }
        // beta2 = L22^-1 (y2 - m - L21 beta1).
        let m = self.hyper.mean;
        let mut b2: Vec<f64> = (0..k)
            .map(|a| {
                yb[a] - m - zs[a * n..(a + 1) * n].iter().zip(&self.beta).map(|(p, q)| p * q).sum::<f64>()
            })
            .collect();
        small_forward(&s, k, &mut b2, 1);
        self.beta.extend_from_slice(&b2);
        if let Some(g) = self.grid.as_mut() {
            let mq = g.q.len();
            // Bt = K(Q, X2) - V1^T Zs  (m x k, column a = new row a of V before the L22 solve).
            let mut bt = vec![0.0; mq * k];
            if let CacheRows::Factored(f) = &g.v {
                f.fill_kernel(xb, &mut bt);
                // V1ᵀ Zs = K(Q, X1) α with α = L11⁻ᵀ Zs = K11⁻¹ K12 (the signed factor's inverse).
                let mut alpha = zs.clone();
                let rhs = MatMut::from_column_major_slice_mut(&mut alpha[..], n, k);
                let lt = MatRef::from_column_major_slice_with_stride(&self.l[..], n, n, ld).transpose();
                solve_upper_triangular_in_place(lt, rhs, Par::Seq);
                settle(Par::Seq);
                f.sub_cross_product(&alpha, k, &mut bt, par_for(mq * n * k));
            } else {
                let qw = g.qw.as_ref().expect("a V cache keeps its prepared grid points");
                self.hyper.fill_cross_prepared(qw, xb, &mut bt, mq);
                // V1 is point-major, i.e. V1ᵀ column-major with stride m.
                let par = mq * n * k > 200_000;
                with_rows!(&g.v, v => sub_product(&mut bt, mq, v, mq, &zs, n, (mq, n, k), par));
            }
            small_forward(&s, k, &mut bt, mq);
            for (col, sg) in bt.chunks(mq).zip(sb) {
                for (acc, v) in g.ssq.iter_mut().zip(col) {
                    *acc += sg * v * v;
                }
            }
            match &mut g.v {
                CacheRows::Factored(f) => f.push(xb),
                rows => with_rows!(rows, v => push_rows(v, &bt)),
            }
        }
        self.x.extend_from_slice(xb);
        self.y.extend_from_slice(yb);
        self.sign.extend_from_slice(sb);
        true
    }

    /// Grows the factor's storage to hold at least `need` rows/columns (amortised).
    fn grow(&mut self, need: usize) {
        let n = self.dim();
        let new_ld = need + need / 4 + 16;
        let mut nl = vec![0.0; new_ld * new_ld];
        for c in 0..n {
            nl[c * new_ld + c..c * new_ld + n].copy_from_slice(&self.l[c * self.ld + c..c * self.ld + n]);
        }
        self.l = nl;
        self.ld = new_ld;
    }

    /// Removes the training points at `indices` (any order, duplicates ignored) without
    /// refactoring: the rows/columns are deleted from `L` and the trailing block, which now
    /// factors `L_RR L_RRᵀ + W Wᵀ` with `W = L[R, D]`, is repaired by Givens rotations
    /// (a rank-`r` update, always positive definite). The same rotations applied to the
    /// stacked rows `[V_R; V_D]` give the new variance grid exactly, and likewise for `beta`.
    /// Cost `O((n − j)² r + (n − j) r m)` where `j` is the smallest removed index.
    pub fn remove(&mut self, indices: &[usize]) -> Result<()> {
        let n = self.len();
        if let Some(&bad) = indices.iter().find(|&&i| i >= n) {
            return Err(crate::invalid_arg!(
                "cannot remove training point {bad}: the GP has {n} points (valid: 0..{n})"
            ));
        }
        if self.dim() != n {
            // Givens rotations need a Cholesky factor: compact the signed one first.
            self.factor_from_scratch()?;
        }
        self.remove_compact(indices);
        self.sign.truncate(self.dim());
        self.live = (0..self.dim()).collect();
        self.live_x = self.x.clone();
        self.live_y = self.y.clone();
        Ok(())
    }

    fn remove_compact(&mut self, indices: &[usize]) {
        let n = self.dim();
        let mut del = indices.to_vec();
        del.sort_unstable();
        del.dedup();
        if del.is_empty() {
            return;
        }
        self.alpha = OnceLock::new();
        let r = del.len();
        let np = n - r;
        let j1 = del[0];
        let ld = self.ld;
        let mut is_del = vec![false; n];
        for &d in &del {
            is_del[d] = true;
        }
        let keep: Vec<usize> = (0..n).filter(|&i| !is_del[i]).collect();
        // W[s][i'] = L[keep[i'], del[s]] (zero above the deleted index).
        let mut w: Vec<Vec<f64>> = del
            .iter()
            .map(|&d| keep.iter().map(|&i| if i > d { self.l[i + d * ld] } else { 0.0 }).collect())
            .collect();
        let mut ext_beta: Vec<f64> = del.iter().map(|&d| self.beta[d]).collect();
        // Compact L in place: destinations never overtake unread sources (both increase).
        for (cn, &co) in keep.iter().enumerate() {
            let start = if cn < j1 { j1 } else { cn };
            for (inew, &iold) in keep.iter().enumerate().skip(start) {
                self.l[inew + cn * ld] = self.l[iold + co * ld];
            }
        }
        let keep_mask = |v: &mut Vec<f64>| {
            let mut it = 0usize;
            v.retain(|_| {
                it += 1;
                !is_del[it - 1]
            });
        };
        keep_mask(&mut self.y);
        keep_mask(&mut self.beta);
        {
            let mut it = 0usize;
            self.x.retain(|_| {
                it += 1;
                !is_del[it - 1]
            });
        }
        // Rank-r update by Givens rotations, column by column; record them for V and beta.
        let mut rots: Vec<(u32, u32, f64, f64)> = Vec::new();
        for kk in j1..np {
            for (s, ws) in w.iter_mut().enumerate() {
                let wk = ws[kk];
                if wk == 0.0 {
                    continue;
                }
                let col = &mut self.l[kk * ld + kk..kk * ld + np];
                let lkk = col[0];
                let rr = lkk.hypot(wk);
                let (c, sn) = (lkk / rr, wk / rr);
                col[0] = rr;
                ws[kk] = 0.0;
                rotate(&mut col[1..], &mut ws[kk + 1..np], c, sn);
                rots.push((kk as u32, s as u32, c, sn));
            }
        }
        for &(kk, s, c, sn) in &rots {
            let (a, b) = (self.beta[kk as usize], ext_beta[s as usize]);
            self.beta[kk as usize] = c * a + sn * b;
            ext_beta[s as usize] = -sn * a + c * b;
        }
        if let Some(CacheRows::Factored(f)) = self.grid.as_ref().map(|g| &g.v) {
            // No rows to rotate: the factors follow the inputs, the sums come from the new factor
            // (whose rows are all points: `remove` works on a compacted factor).
            let axes = f.axes().clone();
            self.sign.truncate(np);
            self.attach_product_grid(axes);
        } else if let Some(g) = self.grid.as_mut() {
            let mq = g.q.len();
            let mut ext: Vec<f64> = Vec::with_capacity(r * mq);
            with_rows!(&mut g.v, v => {
                for &d in &del {
                    ext.extend(v[d * mq..(d + 1) * mq].iter().map(|x| x.widen()));
                }
                // Compact rows of V (point-major, so each row moves as one block).
                for (inew, &iold) in keep.iter().enumerate().skip(j1) {
                    v.copy_within(iold * mq..(iold + 1) * mq, inew * mq);
                }
                v.truncate(np * mq);
                rotate_grid(&mut v[j1 * mq..], &mut ext, mq, j1, r, &rots);
            });
            // Rotations are orthogonal on [V_R; V_D]: what left V is what remains in `ext`.
            for s in 0..r {
                for (acc, e) in g.ssq.iter_mut().zip(&ext[s * mq..(s + 1) * mq]) {
                    *acc -= e * e;
                }
            }
            if np == 0 {
                // No rows left: the prior, exactly (the f32 rows' rounding does not cancel).
                g.ssq.iter_mut().for_each(|s| *s = 0.0);
            }
        }
    }

    /// Attaches a fixed set of query points whose latent variance is maintained through
    /// [`append`](Self::append) and [`remove`](Self::remove). Computing `V = L⁻¹ K(X, Q)` costs
    /// `O(n² m)` once. The cache is `f64`; see [`set_variance_grid_with`](Self::set_variance_grid_with).
    pub fn set_variance_grid(&mut self, q: &[[f64; 3]]) -> Result<()> {
        self.set_variance_grid_with(q, CachePrecision::Double)
    }

    /// [`set_variance_grid`](Self::set_variance_grid) with the cache stored at `precision`.
    pub fn set_variance_grid_with(&mut self, q: &[[f64; 3]], precision: CachePrecision) -> Result<()> {
        check_points(q, "variance grid points")?;
        check_grid(self.dim(), q.len())?;
        self.grid = Some(match precision {
            CachePrecision::Double => self.variance_cache::<f64>(q, CacheRows::Double),
            CachePrecision::Single => self.variance_cache::<f32>(q, CacheRows::Single),
        });
        Ok(())
    }

    /// Attaches the product grid `axes[0] × axes[1] × axes[2]` (cells x slowest, z fastest, as
    /// [`variance_grid_points`](Self::variance_grid_points) returns them) as the variance grid,
    /// cached as the RBF's per-axis factors instead of `V`: a touch costs the same multiply-adds
    /// as with a `V` cache ([`set_variance_grid_with`](Self::set_variance_grid_with)) but reads
    /// `n · (|ax||ay| + |az|)` stored values instead of `n · m`, in `f64`. Every update of the GP
    /// keeps it as it keeps a `V` cache; a deletion ([`remove`](Self::remove)) recomputes its
    /// sums from the new factor (`O(n² m)`).
    pub fn set_variance_product_grid(&mut self, axes: [&[f64]; 3]) -> Result<()> {
        for (d, a) in axes.iter().enumerate() {
            ensure_arg!(!a.is_empty(), "product grid axis {d} is empty; every axis needs at least one value");
            ensure_arg!(a.iter().all(|v| v.is_finite()), "product grid axis {d} has a non-finite value");
        }
        let axes = axes.map(<[f64]>::to_vec);
        check_grid(self.dim(), axes.iter().map(Vec::len).product())?;
        self.attach_product_grid(axes);
        Ok(())
    }

    /// Attaches the product grid `axes` with the factors of the current inputs and
    /// hyper-parameters, and sums of squares from the factor.
    fn attach_product_grid(&mut self, axes: [Vec<f64>; 3]) {
        let q = product_points(&axes);
        // The sums of squares from a temporary V (a refit's cost, once); V is not kept.
        let (_, ssq) = self.solved_cross(&q);
        let f = ProductFactors::new(axes, &self.hyper, &self.x);
        self.grid = Some(VarianceGrid { q, qw: None, v: CacheRows::Factored(f), ssq });
    }

    /// The precision of the attached variance grid's cache, if any.
    pub fn variance_grid_precision(&self) -> Option<CachePrecision> {
        self.grid.as_ref().map(|g| g.v.precision())
    }

    /// `L⁻¹ K(X, Q)` column-major (`n × m`, one column per query) and its signed column sums of
    /// squares (`Σ D V²` per query).
    fn solved_cross(&self, q: &[[f64; 3]]) -> (Vec<f64>, Vec<f64>) {
        let n = self.dim();
        let mq = q.len();
        let mut ssq = vec![0.0; mq];
        if n == 0 || mq == 0 {
            return (Vec::new(), ssq);
        }
        let mut vc = vec![0.0; n * mq];
        self.hyper.fill_cross(&self.x, q, &mut vc, n);
        let rhs = MatMut::from_column_major_slice_mut(&mut vc[..], n, mq);
        let par = par_for(n * n * mq);
        solve_lower_triangular_in_place(self.lref(), rhs, par);
        settle(par);
        let sg = &self.sign;
        if inner() {
            ssq.par_iter_mut().zip(vc.par_chunks(n)).with_min_len(64).for_each(|(acc, col)| {
                *acc = signed_squares(col, sg);
            });
        } else {
            ssq.iter_mut().zip(vc.chunks(n)).for_each(|(acc, col)| *acc = signed_squares(col, sg));
        }
        (vc, ssq)
    }

    fn variance_cache<T: Storage>(&self, q: &[[f64; 3]], wrap: fn(Vec<T>) -> CacheRows) -> VarianceGrid {
        let n = self.dim();
        let mq = q.len();
        // Solve L V = K(X, Q) column-major (faer's fast path), then store V point-major.
        let (vc, ssq) = self.solved_cross(q);
        let mut v = vec![T::narrow(0.0); n * mq];
        if !vc.is_empty() {
            let narrow = |(i, row): (usize, &mut [T])| {
                for (j, r) in row.iter_mut().enumerate() {
                    *r = T::narrow(vc[i + j * n]);
                }
            };
            if inner() {
                v.par_chunks_mut(mq).enumerate().for_each(narrow);
            } else {
                v.chunks_mut(mq).enumerate().for_each(narrow);
            }
        }
        // Room for the rows later touches append (amortised growth without 65 MB copies).
        v.reserve(mq * (n / 4 + 64));
        let qw = Some(Arc::new(self.hyper.cross_points(q)));
        VarianceGrid { q: q.to_vec(), qw, v: wrap(v), ssq }
    }

    /// The attached variance-grid points, if any.
    pub fn variance_grid_points(&self) -> Option<&[[f64; 3]]> {
        self.grid.as_ref().map(|g| &g.q[..])
    }

    /// Latent posterior variance at the attached grid points (`k** − Σ V²`, clamped at 0), or
    /// `None` without a grid. `O(m)`: the column sums are maintained incrementally.
    pub fn grid_variance(&self) -> Option<Vec<f64>> {
        let os = self.hyper.outputscale;
        self.grid.as_ref().map(|g| g.ssq.iter().map(|s| (os - s).max(0.0)).collect())
    }

    /// Per attached grid point, how much of the prior variance the data explain (`Σ D V²`, so
    /// the latent variance is `outputscale − this`, clamped at 0), without allocating: what a
    /// caller summing or rescaling [`grid_variance`](Self::grid_variance) reads every touch.
    pub fn grid_explained_variance(&self) -> Option<&[f64]> {
        self.grid.as_ref().map(|g| &g.ssq[..])
    }

    /// Posterior mean at the attached grid points, `mean + Vᵀ beta` (`O(n m)`).
    pub fn grid_mean(&self) -> Option<Vec<f64>> {
        let g = self.grid.as_ref()?;
        let mq = g.q.len();
        let mut out = vec![self.hyper.mean; mq];
        if let CacheRows::Factored(f) = &g.v {
            // mean + K(Q, X) (K + s² I)⁻¹ (y − mean) over the factor rows: w = L⁻ᵀ D beta.
            let n = self.dim();
            let mut w: Vec<f64> = self.beta.iter().zip(&self.sign).map(|(b, s)| -b * s).collect();
            if n > 0 {
                let rhs = MatMut::from_column_major_slice_mut(&mut w[..], n, 1);
                solve_upper_triangular_in_place(self.lref().transpose(), rhs, Par::Seq);
                settle(Par::Seq);
            }
            f.sub_cross_product(&w, 1, &mut out, Par::Seq);
            return Some(out);
        }
        with_rows!(&g.v, v => {
            for ((row, b), sg) in v.chunks(mq.max(1)).zip(&self.beta).zip(&self.sign) {
                let w = b * sg;
                for (o, x) in out.iter_mut().zip(row) {
                    *o += w * x.widen();
                }
            }
        });
        Some(out)
    }
}

/// `Σ f(a_i, b_i)` in eight independent partial sums, so the loop vectorises (a single running
/// sum is one dependent add per element).
#[inline(always)]
fn sum_pairs(a: &[f64], b: &[f64], f: impl Fn(f64, f64) -> f64) -> f64 {
    let mut acc = [0.0f64; 8];
    let (ac, bc) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ac.remainder().iter().zip(bc.remainder()).map(|(x, y)| f(*x, *y)).sum();
    for (x, y) in ac.zip(bc) {
        for l in 0..8 {
            acc[l] += f(x[l], y[l]);
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// `Σ a_i b_i`.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    sum_pairs(a, b, |x, y| x * y)
}

/// `Σ sign_i t_i²`.
fn signed_squares(t: &[f64], sign: &[f64]) -> f64 {
    sum_pairs(t, sign, |t, s| s * t * t)
}

/// Appends rows (given in `f64`) to the cache at its storage precision.
fn push_rows<T: Storage>(v: &mut Vec<T>, rows: &[f64]) {
    v.extend(rows.iter().map(|x| T::narrow(*x)));
}

/// Fills the lower triangle of `K(x, x) + d I` column-major with stride `ld`.
fn fill_lower(h: &GpHyper, x: &[[f64; 3]], out: &mut [f64], ld: usize, d: f64) {
    let n = x.len();
    if n == 0 {
        return;
    }
    let g = -0.5 / (h.lengthscale * h.lengthscale);
    let os = h.outputscale;
    let sx = WeightedPoints::new(x, &vec![os; n]);
    let f = |(j, col): (usize, &mut [f64])| {
        col[j] = os + d;
        sx.column(&x[j], g, j + 1, &mut col[j + 1..n]);
    };
    let cols = &mut out[..ld * n];
    if n * n > 40_000 && inner() {
        cols.par_chunks_mut(ld).enumerate().for_each(f);
    } else {
        cols.chunks_mut(ld).enumerate().for_each(f);
    }
}

/// Applies the plane rotation `(a, b) <- (c a + s b, −s a + c b)` element-wise. This loop is
/// the whole cost of a deletion, so it is compiled a second time for AVX2+FMA and picked at
/// run time (the crate is built for baseline x86-64).
/// `a` may be stored in `f32` (the variance cache's rows); the rotation is computed in `f64`.
#[inline]
fn rotate<T: Storage>(a: &mut [T], b: &mut [f64], c: f64, s: f64) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the required CPU features were detected at run time.
        return unsafe { rotate_avx2(a, b, c, s) };
    }
    rotate_generic(a, b, c, s)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn rotate_avx2<T: Storage>(a: &mut [T], b: &mut [f64], c: f64, s: f64) {
    rotate_generic(a, b, c, s)
}

#[inline(always)]
fn rotate_generic<T: Storage>(a: &mut [T], b: &mut [f64], c: f64, s: f64) {
    for (x, y) in a.iter_mut().zip(b.iter_mut()) {
        let (p, q) = (x.widen(), *y);
        *x = T::narrow(c * p + s * q);
        *y = c * q - s * p;
    }
}

/// Applies the recorded rotations to the point-major rows of `V` (starting at row `j1`) and the
/// `r` extra rows, splitting the query columns across threads (columns are independent).
fn rotate_grid<T: Storage>(
    v: &mut [T],
    ext: &mut [f64],
    mq: usize,
    j1: usize,
    r: usize,
    rots: &[(u32, u32, f64, f64)],
) {
    if mq == 0 || rots.is_empty() {
        return;
    }
    // Column chunks only balance threads; sequentially, one chunk walks every row once.
    let chunk = if inner() { mq.div_ceil(rayon::current_num_threads().max(1) * 2).max(64) } else { mq };
    let nch = mq.div_ceil(chunk);
    // Per column chunk, the list of its slices of every V row and every extra row.
    type Slices<'a, T> = (Vec<&'a mut [T]>, Vec<&'a mut [f64]>);
    let mut parts: Vec<Slices<'_, T>> = (0..nch).map(|_| (Vec::new(), Vec::new())).collect();
    for row in v.chunks_mut(mq) {
        for (t, piece) in row.chunks_mut(chunk).enumerate() {
            parts[t].0.push(piece);
        }
    }
    for row in ext.chunks_mut(mq).take(r) {
        for (t, piece) in row.chunks_mut(chunk).enumerate() {
            parts[t].1.push(piece);
        }
    }
    let apply = |(mut rows, mut exts): Slices<'_, T>| {
        for &(kk, s, c, sn) in rots {
            rotate(rows[kk as usize - j1], exts[s as usize], c, sn);
        }
    };
    if inner() {
        parts.into_par_iter().for_each(apply);
    } else {
        parts.into_iter().for_each(apply);
    }
}

/// In-place signed Cholesky `A = L D Lᵀ` of a small symmetric column-major matrix with the
/// prescribed pivot signs `D = diag(signs)`; false if a pivot has the wrong sign or
/// `|pivot| <= tiny`.
fn small_ldl(a: &mut [f64], k: usize, signs: &[f64], tiny: f64) -> bool {
    for j in 0..k {
        let mut t = a[j + j * k];
        for p in 0..j {
            t -= signs[p] * a[j + p * k] * a[j + p * k];
        }
        if !t.is_finite() || t * signs[j] <= tiny {
            return false;
        }
        let ljj = t.abs().sqrt();
        a[j + j * k] = ljj;
        let inv = 1.0 / (signs[j] * ljj);
        for i in j + 1..k {
            let mut s = a[i + j * k];
            for p in 0..j {
                s -= signs[p] * a[i + p * k] * a[j + p * k];
            }
            a[i + j * k] = s * inv;
        }
    }
    true
}

/// Solves `L X = B` for a small `k x k` lower factor `l` (column-major) where `B` is stored
/// as `k` contiguous columns of length `m` (i.e. `X` row `a` = `b[a*m..(a+1)*m]`).
fn small_forward(l: &[f64], k: usize, b: &mut [f64], m: usize) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn wide(l: &[f64], k: usize, b: &mut [f64], m: usize) {
        small_forward_body(l, k, b, m)
    }
    #[cfg(target_arch = "x86_64")]
    if m > 64 && std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU feature was detected at run time.
        return unsafe { wide(l, k, b, m) };
    }
    small_forward_body(l, k, b, m)
}

#[inline(always)]
fn small_forward_body(l: &[f64], k: usize, b: &mut [f64], m: usize) {
    for a in 0..k {
        let (head, tail) = b.split_at_mut(a * m);
        let ra = &mut tail[..m];
        for p in 0..a {
            let lap = l[a + p * k];
            for (x, y) in ra.iter_mut().zip(&head[p * m..(p + 1) * m]) {
                *x -= lap * y;
            }
        }
        let inv = 1.0 / l[a + a * k];
        ra.iter_mut().for_each(|x| *x *= inv);
    }
}
