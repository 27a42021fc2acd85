//! The RBF kernel between training points and the cells of a product grid, kept as per-axis
//! factors instead of a cache of `V = L⁻¹ K(X, Q)`.
//!
//! On a grid `Q = ax × ay × az` the RBF kernel separates,
//! `k(x, q) = s² · e_x(q_a) · e_y(q_b) · e_z(q_c)` with `e_d(t) = exp(−(x_d − t)² / 2ℓ²)`, so a
//! point's kernel row over all `|ax|·|ay|·|az|` cells is fixed by `|ax| + |ay| + |az|` numbers.
//! A touch's variance update needs `K(Q, X) α` for the block's `α = K⁻¹ K(X, X₂)` (n × k); with
//! the factors that is one matrix product, `P = G · T` with `G[(a, b), i] = s² e_x,i(a) e_y,i(b)`
//! (`|ax||ay| × n`) and `T[i, (c, j)] = e_z,i(c) α_ij` (`n × |az| k`) — the same multiply-adds as
//! the product with `V`, but over `n · |ax||ay|` stored values instead of `n · |Q|`: 256 instead
//! of 4,096 per point on the env's 16³ grid. The env's cache no longer streams megabytes per
//! touch, which is what slowed every env in a batch (docs/PERFORMANCE.md).
use faer::{Accum, MatMut, MatRef, Par};

use super::kernel::GpHyper;

/// Per-axis kernel factors of every factor row's input on a fixed product grid.
#[derive(Debug, Clone)]
pub(crate) struct ProductFactors {
    axes: [Vec<f64>; 3],
    /// `−1 / 2ℓ²`.
    gamma: f64,
    outputscale: f64,
    /// Column-major `(|ax|·|ay|) × n`: column `i` holds `s² e_x,i(a) e_y,i(b)` at row `a |ay| + b`.
    gxy: Vec<f64>,
    /// Point-major `n × |az|`: row `i` holds `e_z,i(c)`.
    ez: Vec<f64>,
}

impl ProductFactors {
    /// Factors for the points `x` on the grid `axes` (x slowest, z fastest) under `hyper`.
    pub(crate) fn new(axes: [Vec<f64>; 3], hyper: &GpHyper, x: &[[f64; 3]]) -> Self {
        let mut f = Self {
            axes,
            gamma: -0.5 / (hyper.lengthscale * hyper.lengthscale),
            outputscale: hyper.outputscale,
            gxy: Vec::new(),
            ez: Vec::new(),
        };
        f.push(x);
        f
    }

    /// The grid's axes.
    pub(crate) fn axes(&self) -> &[Vec<f64>; 3] {
        &self.axes
    }

    /// Number of cells, `|ax| |ay| |az|`.
    pub(crate) fn cells(&self) -> usize {
        self.axes.iter().map(Vec::len).product()
    }

    fn rows_xy(&self) -> usize {
        self.axes[0].len() * self.axes[1].len()
    }

    /// Number of points held.
    pub(crate) fn len(&self) -> usize {
        self.ez.len().checked_div(self.axes[2].len()).unwrap_or(0)
    }

    fn factor(&self, d: usize, xd: f64) -> impl Iterator<Item = f64> + '_ {
        self.axes[d].iter().map(move |t| (self.gamma * (xd - t) * (xd - t)).exp())
    }

    /// Appends the factors of `x` (new factor rows, in order).
    pub(crate) fn push(&mut self, x: &[[f64; 3]]) {
        self.gxy.reserve(x.len() * self.rows_xy());
        for p in x {
            let ey: Vec<f64> = self.factor(1, p[1]).collect();
            let ex: Vec<f64> = self.factor(0, p[0]).map(|v| v * self.outputscale).collect();
            for a in ex {
                self.gxy.extend(ey.iter().map(|b| a * b));
            }
            let ez: Vec<f64> = self.factor(2, p[2]).collect();
            self.ez.extend(ez);
        }
    }

    /// `out[q + m j] = k(q, x_j)` for every cell `q` and point `x_j` (`out` is `m × |x|`
    /// column-major): `3 g` exponentials per point instead of `g³`.
    pub(crate) fn fill_kernel(&self, x: &[[f64; 3]], out: &mut [f64]) {
        let (m, nz) = (self.cells(), self.axes[2].len());
        assert!(out.len() >= m * x.len(), "out is m x |x|");
        for (p, col) in x.iter().zip(out.chunks_mut(m.max(1))) {
            let ex: Vec<f64> = self.factor(0, p[0]).map(|v| v * self.outputscale).collect();
            let ey: Vec<f64> = self.factor(1, p[1]).collect();
            let ez: Vec<f64> = self.factor(2, p[2]).collect();
            let mut rows = col.chunks_mut(nz.max(1));
            for a in &ex {
                for b in &ey {
                    let ab = a * b;
                    if let Some(row) = rows.next() {
                        row.iter_mut().zip(&ez).for_each(|(o, c)| *o = ab * c);
                    }
                }
            }
        }
    }

    /// `clone_from` that keeps the allocations.
    pub(crate) fn assign_from(&mut self, src: &Self) {
        self.axes.clone_from(&src.axes);
        self.gamma = src.gamma;
        self.outputscale = src.outputscale;
        self.gxy.clone_from(&src.gxy);
        self.ez.clone_from(&src.ez);
    }

    /// `out[q + m j] -= Σ_i k(q, x_i) w[i + n j]` for the `k` columns of `w` (n × k,
    /// column-major; `n` = [`len`](Self::len)) and every cell `q` (x slowest, z fastest; `out`
    /// is `m × k` column-major).
    pub(crate) fn sub_cross_product(&self, w: &[f64], k: usize, out: &mut [f64], par: Par) {
        let (n, nz, r) = (self.len(), self.axes[2].len(), self.rows_xy());
        let m = self.cells();
        assert!(w.len() >= n * k && out.len() >= m * k, "w is n x k and out m x k");
        if n == 0 || k == 0 || m == 0 {
            return;
        }
        // Per column j: out_j, seen as the nz × r matrix [c, (a, b)] (column-major, as the cells
        // are ordered), −= T_j · Gᵀ with T_j[c, i] = e_z,i(c) w_ij: no reordering afterwards.
        let g = MatRef::from_column_major_slice(&self.gxy[..r * n], r, n);
        let mut t = vec![0.0; nz * n];
        for j in 0..k {
            for (i, col) in t.chunks_exact_mut(nz).enumerate() {
                let wij = w[i + n * j];
                col.iter_mut().zip(&self.ez[i * nz..(i + 1) * nz]).for_each(|(v, e)| *v = e * wij);
            }
            let tj = MatRef::from_column_major_slice(&t[..], nz, n);
            let dst = MatMut::from_column_major_slice_mut(&mut out[m * j..m * (j + 1)], nz, r);
            faer::linalg::matmul::matmul(dst, Accum::Add, tj, g.transpose(), -1.0, par);
        }
        super::vector_state::settle(par);
    }
}

/// The cells of the product grid `axes`, x slowest and z fastest.
pub(crate) fn product_points(axes: &[Vec<f64>; 3]) -> Vec<[f64; 3]> {
    let mut out = Vec::with_capacity(axes.iter().map(Vec::len).product());
    for &x in &axes[0] {
        for &y in &axes[1] {
            for &z in &axes[2] {
                out.push([x, y, z]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The factored product equals the kernel evaluated cell by cell.
    #[test]
    fn the_factored_cross_product_is_the_kernel_times_the_weights() {
        let hyper = GpHyper { lengthscale: 0.3, outputscale: 0.7, noise: 0.01, mean: 0.0 };
        let axes = [vec![-1.0, 0.0, 0.5], vec![-0.5, 0.25], vec![-1.0, -0.2, 0.3, 0.9]];
        let x: Vec<[f64; 3]> =
            (0..7).map(|i| [0.3 * i as f64 - 0.9, 0.1 * i as f64 - 0.3, 0.9 - 0.25 * i as f64]).collect();
        let mut f = ProductFactors::new(axes.clone(), &hyper, &x[..4]);
        f.push(&x[4..]);
        assert_eq!(f.len(), 7);
        let q = product_points(&axes);
        let (n, m, k) = (x.len(), q.len(), 3);
        let w: Vec<f64> = (0..n * k).map(|i| ((i * 7919) % 13) as f64 / 6.0 - 1.0).collect();
        let start: Vec<f64> = (0..m * k).map(|i| i as f64 * 0.01).collect();
        let mut out = start.clone();
        f.sub_cross_product(&w, k, &mut out, Par::Seq);
        let mut kern = vec![0.0; m * 2];
        f.fill_kernel(&x[2..4], &mut kern);
        for (c, qc) in q.iter().enumerate() {
            for j in 0..2 {
                assert!((kern[c + m * j] - hyper.k(qc, &x[2 + j])).abs() < 1e-15, "kernel at cell {c}");
            }
        }
        for j in 0..k {
            for (c, qc) in q.iter().enumerate() {
                let want = start[c + m * j] - (0..n).map(|i| hyper.k(qc, &x[i]) * w[i + n * j]).sum::<f64>();
                assert!((out[c + m * j] - want).abs() < 1e-12, "cell {c}, column {j}");
            }
        }
    }
}
