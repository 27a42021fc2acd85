//! The uGPIS posterior variance the agent observes (Section III-B): a G×G×G grid of cell centres
//! over the workspace cube, updated incrementally after every touch.
//!
//! Every episode starts from the same GP — the workspace's uncertainty grid U alone — so it is
//! built once per env (its Cholesky factor and the cached variance rows are the expensive part)
//! and cloned at reset. The grid box is the workspace cube rather than the observation's bounding
//! box, which changes with every touch and would force a refit (docs/DEVIATIONS.md).
use nalgebra::Point3;

use crate::error::Result;
use crate::geometry::grid_index::GridIndex;
use crate::surface::{CachePrecision, Ugpis, UgpisParams};

/// The per-env part: the starting GP and the variance grid.
#[derive(Clone)]
pub struct VarianceField {
    start: Ugpis,
    side: usize,
    prior_sum: f64,
    outputscale: f64,
    thin: f64,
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

impl VarianceField {
    /// The field over the workspace sphere of radius `r` (centred at the origin) with `g` cells
    /// per axis, and uGPIS parameters `params` (its `bounds` and `train_epochs` are overridden:
    /// the workspace cube, and no training, so every touch is an incremental update).
    pub fn new(r: f64, g: usize, params: UgpisParams) -> Result<Self> {
        crate::ensure_arg!((2..=64).contains(&g), "variance_grid must be in 2..=64, got {g}");
        let params = UgpisParams { bounds: Some(([-r; 3], [r; 3])), train_epochs: 0, ..params };
        let mut start = Ugpis::fit(&[], &[], params)?;
        // Single precision: the observation is float32, and a touch costs half (docs/DEVIATIONS.md).
        start.gp_mut().set_variance_grid_with(&cube_grid(r, g), CachePrecision::Single)?;
        let prior_sum = start.gp().grid_variance().map_or(0.0, |v| v.iter().sum());
        let outputscale = start.gp().hyper().outputscale;
        // Free-space points closer than one grid spacing (= the default lengthscale) to one already
        // in the GP add little to it but cost a full row of the factor and of the variance cache
        // (the n·k·m product per touch dominates a step); half a spacing made steps 30% slower.
        let thin = 2.0 * r / params.grid_divisions as f64;
        Ok(Self { start, side: g, prior_sum, outputscale, thin })
    }

    /// Cells per axis.
    pub fn side(&self) -> usize {
        self.side
    }

    /// A fresh state for an episode.
    pub fn state(&self) -> VarianceState {
        VarianceState { ugpis: self.start.clone(), seen: GridIndex::new(Vec::new(), self.thin) }
    }

    /// The posterior variance per cell divided by the kernel's output scale (its prior), in [0, 1].
    pub fn observe(&self, s: &VarianceState) -> Vec<f32> {
        let v = s.ugpis.gp().grid_variance().unwrap_or_default();
        v.iter().map(|x| (x / self.outputscale).clamp(0.0, 1.0) as f32).collect()
    }

    /// The summed grid variance as a share of the episode's starting sum.
    pub fn remaining_share(&self, s: &VarianceState) -> f64 {
        let v: f64 = s.ugpis.gp().grid_variance().map_or(0.0, |v| v.iter().sum());
        if self.prior_sum > 0.0 {
            v / self.prior_sum
        } else {
            0.0
        }
    }
}

/// One episode's uGPIS.
#[derive(Clone)]
pub struct VarianceState {
    ugpis: Ugpis,
    seen: GridIndex,
}

impl VarianceState {
    /// Adds a touch's contacts (occupied) and free-space points (void; thinned, see
    /// [`VarianceField::new`]).
    pub fn add(&mut self, contacts: &[Point3<f64>], free: &[Point3<f64>]) -> Result<()> {
        let thin = self.seen_radius();
        let mut kept_free = Vec::with_capacity(free.len());
        for p in free {
            let mut near = false;
            self.seen.for_each_within(p, thin, |_| near = true);
            if !near {
                self.seen.insert(*p);
                kept_free.push([p.x, p.y, p.z]);
            }
        }
        let c: Vec<[f64; 3]> = contacts.iter().map(|p| [p.x, p.y, p.z]).collect();
        self.ugpis.add_observations(&c, &kept_free)
    }

    fn seen_radius(&self) -> f64 {
        self.seen.cell()
    }

    /// The episode's uGPIS.
    pub fn ugpis(&self) -> &Ugpis {
        &self.ugpis
    }
}
