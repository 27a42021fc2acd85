//! The uncertainty the agent observes: the posterior variance of the occupancy GP over a G×G×G
//! grid of cell centres covering the workspace cube, updated incrementally after every touch.
//!
//! The GP is uGPIS's occupancy GP (Section III-B: contacts O with target 1, free-space probe
//! centres V with target 0, the same RBF kernel, noise and output scale) conditioned on **the
//! sensed points only**. uGPIS's uncertainty grid U (pseudo-observations `f_o = u` wherever
//! nothing was sensed) is left out of this field and its role is played by the prior mean `u`:
//! the posterior mean in unexplored space is `u` either way, but U's thousand pseudo-observations
//! would make unexplored space look *known* to the variance, and every touch, by removing the U
//! points near it, would *raise* it (docs/DEVIATIONS.md). Without U the field is what an
//! uncertainty should be: the prior variance where nothing was sensed, falling wherever contacts
//! or free space were sensed, and — for fixed hyper-parameters — never rising when a touch adds
//! data. The paper's uGPIS, with U, stays what surfaces are reconstructed with
//! ([`crate::surface::Ugpis`], the grasp reward).
//!
//! Every episode starts from the same GP, the prior with the grid's cache attached; a touch
//! extends the factor and the cache by the touch's rows ([`ExactGp::append`]).
use nalgebra::Point3;

use crate::error::Result;
use crate::geometry::grid_index::GridIndex;
use crate::surface::kernel::GpHyper;
use crate::surface::{ExactGp, UgpisParams};

/// The per-env part: the prior GP with its grid cache, and which cells the reward counts.
#[derive(Clone)]
pub struct VarianceField {
    start: ExactGp,
    side: usize,
    /// Cells whose centre lies inside the workspace sphere, where the probe can sense.
    reachable: Vec<bool>,
    /// The summed prior variance over the reachable cells.
    prior_sum: f64,
    outputscale: f64,
    thin: f64,
    u: f64,
}

/// Cell centres of a `g`³ grid over the cube [-r, r]³, x slowest and z fastest, so that the flat
/// array reshapes to `(g, g, g)` indexed `[ix, iy, iz]`.
pub fn cube_grid(r: f64, g: usize) -> Vec<[f64; 3]> {
    let c = |i: usize| -r + (i as f64 + 0.5) * 2.0 * r / g as f64;
    let mut out = Vec::with_capacity(g * g * g);
    for ix in 0..g {
        for iy in 0..g {
            for iz in 0..g {
                out.push([c(ix), c(iy), c(iz)]);
            }
        }
    }
    out
}

/// The occupancy GP's hyper-parameters for a workspace of radius `r`, as uGPIS chooses them for a
/// grid box of side `2r` (lengthscale one U spacing `2r / grid_divisions` unless given, prior
/// mean `u`).
pub fn field_hyper(r: f64, params: &UgpisParams) -> GpHyper {
    GpHyper {
        lengthscale: params.lengthscale.unwrap_or(2.0 * r / params.grid_divisions as f64),
        outputscale: params.outputscale,
        noise: params.noise,
        mean: params.u,
    }
}

impl VarianceField {
    /// The field over the workspace sphere of radius `r` (centred at the origin) with `g` cells
    /// per axis; `params` gives the occupancy GP's `u`, kernel and noise (see [`field_hyper`];
    /// bounds, padding and training do not apply: hyper-parameters stay fixed, so every touch
    /// is an incremental update).
    pub fn new(r: f64, g: usize, params: UgpisParams) -> Result<Self> {
        crate::ensure_arg!((2..=64).contains(&g), "variance_grid must be in 2..=64, got {g}");
        crate::ensure_arg!((0.0..=1.0).contains(&params.u), "u must be in [0, 1], got {}", params.u);
        crate::ensure_arg!(params.grid_divisions >= 1, "grid_divisions must be >= 1");
        let hyper = field_hyper(r, &params);
        let mut start = ExactGp::fit(&[], &[], hyper)?;
        let cells = cube_grid(r, g);
        // The grid is a product of three axes, so the cache is the kernel's per-axis factors
        // (n · (g² + g) values in f64) instead of V (n · g³): a touch no longer streams MBs
        // through memory, which is what slowed every env of a batch (docs/PERFORMANCE.md).
        let axis: Vec<f64> = (0..g).map(|i| cells[i][2]).collect();
        start.set_variance_product_grid([&axis, &axis, &axis])?;
        debug_assert_eq!(start.variance_grid_points(), Some(&cells[..]));
        let reachable: Vec<bool> =
            cells.iter().map(|c| c.iter().map(|v| v * v).sum::<f64>() < r * r).collect();
        let prior_sum = reachable.iter().filter(|&&k| k).count() as f64 * hyper.outputscale;
        // Free-space points closer than one U spacing (= the default lengthscale) to one already
        // in the GP add little to it but cost a full row of the factor and of the variance cache.
        let thin = 2.0 * r / params.grid_divisions as f64;
        Ok(Self { start, side: g, reachable, prior_sum, outputscale: hyper.outputscale, thin, u: params.u })
    }

    /// Cells per axis.
    pub fn side(&self) -> usize {
        self.side
    }

    /// Whether each cell's centre lies inside the workspace sphere (grid order).
    pub fn reachable(&self) -> &[bool] {
        &self.reachable
    }

    /// A fresh state for an episode: the prior.
    pub fn state(&self) -> VarianceState {
        VarianceState {
            gp: self.start.clone(),
            seen: GridIndex::new(Vec::new(), self.thin),
            contacts: Vec::new(),
            free: Vec::new(),
            u: self.u,
        }
    }

    /// [`state`](Self::state) in the memory of a finished episode's state, so the next episode's
    /// factor and variance cache do not grow from nothing again.
    pub fn restart(&self, mut old: VarianceState) -> VarianceState {
        old.gp.assign_from(&self.start);
        old.seen = GridIndex::new(Vec::new(), self.thin);
        old.contacts.clear();
        old.free.clear();
        old.u = self.u;
        old
    }

    /// The posterior variance per cell divided by the kernel's output scale (its prior), in [0, 1].
    pub fn observe(&self, s: &VarianceState) -> Vec<f32> {
        let os = self.outputscale;
        let explained = s.gp.grid_explained_variance().unwrap_or_default();
        explained.iter().map(|e| ((os - e) / os).clamp(0.0, 1.0) as f32).collect()
    }

    /// The summed variance over the reachable cells as a share of the prior's: 1 before the first
    /// touch, non-increasing as touches add data, ≥ 0.
    pub fn remaining_share(&self, s: &VarianceState) -> f64 {
        let Some(explained) = s.gp.grid_explained_variance() else { return 0.0 };
        let os = self.outputscale;
        let sum: f64 =
            explained.iter().zip(&self.reachable).filter(|(_, k)| **k).map(|(e, _)| (os - e).max(0.0)).sum();
        if self.prior_sum > 0.0 {
            (sum / self.prior_sum).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// One episode's occupancy GP and what it was conditioned on.
#[derive(Clone)]
pub struct VarianceState {
    gp: ExactGp,
    seen: GridIndex,
    contacts: Vec<[f64; 3]>,
    free: Vec<[f64; 3]>,
    u: f64,
}

impl VarianceState {
    /// Conditions on a touch's contacts (occupied, target 1) and free-space points (void, target
    /// 0; thinned, see [`VarianceField::new`]). Fails only on non-finite points, changing nothing.
    pub fn add(&mut self, contacts: &[Point3<f64>], free: &[Point3<f64>]) -> Result<()> {
        let thin = self.seen.cell();
        let mut kept_free: Vec<Point3<f64>> = Vec::with_capacity(free.len());
        for p in free {
            let mut near = kept_free.iter().any(|q| (q - p).norm_squared() < thin * thin);
            if !near {
                self.seen.for_each_within(p, thin, |_| near = true);
            }
            if !near {
                kept_free.push(*p);
            }
        }
        let as_row = |p: &Point3<f64>| [p.x, p.y, p.z];
        let x: Vec<[f64; 3]> = contacts.iter().chain(&kept_free).map(as_row).collect();
        let y: Vec<f64> = std::iter::repeat_n(1.0, contacts.len())
            .chain(std::iter::repeat_n(0.0, kept_free.len()))
            .collect();
        // The GP checks the points before it changes anything; the index follows only on success.
        self.gp.append(&x, &y)?;
        self.contacts.extend(contacts.iter().map(as_row));
        self.free.extend(kept_free.iter().map(as_row));
        kept_free.into_iter().for_each(|p| {
            self.seen.insert(p);
        });
        Ok(())
    }

    /// The episode's occupancy GP (sensed points only; prior mean `u`).
    pub fn gp(&self) -> &ExactGp {
        &self.gp
    }

    /// The contacts the GP was conditioned on (world metres).
    pub fn contacts(&self) -> &[[f64; 3]] {
        &self.contacts
    }

    /// The (thinned) free-space points the GP was conditioned on (world metres).
    pub fn free_points(&self) -> &[[f64; 3]] {
        &self.free
    }

    /// The prior mean, `u` of uGPIS.
    pub fn prior_mean(&self) -> f64 {
        self.u
    }
}
