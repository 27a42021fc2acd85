//! uGPIS, unilateral GP implicit surfaces (Section III-B): GP regression of an occupancy
//! possibility `f_o` with occupied points O (contacts, target 1), void points V (free-space
//! probe centres, target 0) and an uncertainty grid U (target `u`) from which the grid points
//! within `d` of any point of O ∪ V are removed; the surface is the `c`-isosurface of Eq. 5.
use super::gp::{check_points, ExactGp, TrainOptions};
use super::isosurface::{extract, extract_sampling, ExtractOptions, ImplicitSurface};
use super::kernel::GpHyper;
use crate::{ensure_arg, Result};
use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// uGPIS parameters. Hyper-parameters are initial values when `train_epochs > 0`.
///
/// Choice of the two values the paper leaves open:
/// * `u = 0.5`: unexplored space is, a priori, as likely occupied as void, so the prior pulls
///   it towards neither label; it also keeps `u` well below the iso-level `c` of Eq. 5
///   (`≈ 0.95` of the range with `α = 0.05`), so unexplored space never becomes surface, and
///   above 0 so that it stays distinguishable from observed free space.
/// * `d = one grid spacing` (the mean of the three entries of `d_U`, when `d` is `None`): every
///   surviving grid point is then at least one grid cell from any observation, so a target `u`
///   is never placed closer to a contributing 1 or 0 than the grid itself resolves; a smaller
///   `d` leaves conflicting targets next to each other (a steep, noisy field around every
///   contact), a larger one erases the prior over a whole neighbourhood of every probe path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UgpisParams {
    /// Target of the uncertainty grid U, in [0, 1]. Default 0.5.
    pub u: f64,
    /// Grid points closer than `d` to O ∪ V are removed; `None` = one grid spacing.
    pub d: Option<f64>,
    /// RBF lengthscale; `None` = one grid spacing (the mean entry of `d_U`), at most twice the
    /// median distance from a contact to its nearest free-space point (see
    /// [`default_lengthscale`]).
    pub lengthscale: Option<f64>,
    /// Kernel output scale. Default 0.25 (the variance of targets spread over [0, 1]).
    pub outputscale: f64,
    /// Likelihood noise variance (> 1e-4). Default 0.01.
    pub noise: f64,
    /// Constant prior mean. Default 0.5 (= `u`).
    pub mean: f64,
    /// `α` of Eq. 5. Default 0.05.
    pub alpha: f64,
    /// Grid divisions per bounding-box axis: `d_U = extent / divisions`. Default 10.
    pub grid_divisions: usize,
    /// Marching-cubes box = contacts' bounding box padded on every side by this fraction of its
    /// largest extent. Default 0.2 (two grid spacings: the `c`-level shell around contacts is
    /// about half a lengthscale thick, and must not be clipped by the box).
    pub padding: f64,
    /// Box of the uncertainty grid; `None` = the contacts' axis-aligned bounding box at fit
    /// time. Pass a fixed box (e.g. the workspace) when observations arrive incrementally.
    pub bounds: Option<([f64; 3], [f64; 3])>,
    /// Axis extents below `max(min_extent, 0.1 x largest extent)` are widened to it, so flat,
    /// collinear or single-point observations still get a 3-D grid. Default 1e-3 (metres).
    pub min_extent: f64,
    /// Adam epochs at fit time (Section IV-E: 200); 0 keeps the given hyper-parameters.
    /// [`Ugpis::add_observations`] never retrains.
    pub train_epochs: usize,
    /// Adam learning rate. Default 0.1 (Section IV-E).
    pub lr: f64,
    /// Surface extraction options.
    pub extract: ExtractOptions,
    /// Which sheet of the shell the upsampled cloud comes from. Default [`Sheet::Both`] (the
    /// paper's surface); the grasp path uses [`Sheet::FacingVoid`].
    pub sheet: Sheet,
}

/// The sheets of the uGPIS surface an upsampled cloud is drawn from.
///
/// Eq. 5's level lies near the top of the occupancy's range, so the surface is a thin shell
/// around the contacts: an outer sheet facing the void the probe passed through, and an inner
/// sheet facing unexplored space (target `u`), whose normals `−∇f` point into the object; with
/// few contacts the shell breaks into a small bubble around each one. Grasps planned on the
/// inner sheet or a bubble's flanks close on normals that the object does not have
/// (docs/DEVIATIONS.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sheet {
    /// The whole `c`-isosurface (Section III-B).
    Both,
    /// Only the faces whose vertices mostly face observed void: one lengthscale out along the
    /// normal, the occupancy is below `u / 2` (nearer void's 0 than unexplored space's `u`).
    /// Falls back to the whole surface when no face does (no free space was sensed).
    FacingVoid,
}

impl Sheet {
    /// Every sheet's name, as [`Sheet::parse`] accepts it.
    pub const NAMES: [&'static str; 2] = ["both", "void"];

    /// Parses `"both"` or `"void"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "both" => Ok(Self::Both),
            "void" => Ok(Self::FacingVoid),
            _ => Err(crate::invalid_arg!(
                "unknown uGPIS sheet {s:?}; valid: {}",
                Self::NAMES.map(|n| format!("{n:?}")).join(", ")
            )),
        }
    }
}

impl Default for UgpisParams {
    fn default() -> Self {
        UgpisParams {
            u: 0.5,
            d: None,
            lengthscale: None,
            outputscale: 0.25,
            noise: 0.01,
            mean: 0.5,
            alpha: 0.05,
            grid_divisions: 10,
            padding: 0.2,
            bounds: None,
            min_extent: 1e-3,
            train_epochs: 200,
            lr: 0.1,
            extract: ExtractOptions::default(),
            sheet: Sheet::Both,
        }
    }
}

/// Which set a training point belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointKind {
    /// Occupied (a contact), target 1.
    Occupied,
    /// Void (free space), target 0.
    Void,
    /// Uncertainty grid point with its index in [`Ugpis::grid`], target `u`.
    Grid(u32),
}

/// A fitted uGPIS model.
#[derive(Debug, Clone)]
pub struct Ugpis {
    params: UgpisParams,
    lo: [f64; 3],
    hi: [f64; 3],
    d: f64,
    grid: Vec<[f64; 3]>,
    contacts: Vec<[f64; 3]>,
    free: Vec<[f64; 3]>,
    kinds: Vec<PointKind>,
    gp: ExactGp,
}

/// Axis-aligned bounding box with each extent widened (about its centre) to at least
/// `max(min_extent, 0.1 * largest extent)`, so flat or collinear data get a 3-D box.
pub(crate) fn aabb(p: &[[f64; 3]], min_extent: f64) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for q in p {
        for d in 0..3 {
            lo[d] = lo[d].min(q[d]);
            hi[d] = hi[d].max(q[d]);
        }
    }
    let floor = (0..3).map(|d| hi[d] - lo[d]).fold(min_extent, |a, e| a.max(0.1 * e));
    for d in 0..3 {
        if hi[d] - lo[d] < floor {
            let c = 0.5 * (lo[d] + hi[d]);
            lo[d] = c - 0.5 * floor;
            hi[d] = c + 0.5 * floor;
        }
    }
    (lo, hi)
}

/// Mask of the `targets` lying strictly closer than `d` to any of `obs` (k-d tree queries).
fn near_mask(obs: &[[f64; 3]], targets: &[[f64; 3]], d: f64) -> Result<Vec<bool>> {
    if obs.is_empty() {
        return Ok(vec![false; targets.len()]);
    }
    let tree = ImmutableKdTree::<f64, 3>::new_from_slice(obs)
        .map_err(|e| crate::FistdError::Numerical(format!("k-d tree construction failed: {e:?}")))?;
    Ok(targets
        .iter()
        .map(|t| tree.query(t).nearest_one::<SquaredEuclidean<f64>>().execute().distance < d * d)
        .collect())
}

impl Ugpis {
    /// Builds the training set of Section III-B from contacts (O) and free-space points (V)
    /// and fits (and, if `train_epochs > 0`, trains) the GP. Needs at least one contact.
    pub fn fit(contacts: &[[f64; 3]], free: &[[f64; 3]], params: UgpisParams) -> Result<Self> {
        check_points(contacts, "contacts")?;
        check_points(free, "free-space points")?;
        let p = params;
        ensure_arg!((0.0..=1.0).contains(&p.u), "u must be in [0, 1], got {}", p.u);
        ensure_arg!(
            p.alpha.is_finite() && (0.0..=1.0).contains(&p.alpha),
            "alpha must be in [0, 1], got {}",
            p.alpha
        );
        ensure_arg!(p.grid_divisions >= 1, "grid_divisions must be >= 1");
        ensure_arg!(
            p.padding.is_finite() && p.padding >= 0.0,
            "padding must be finite and >= 0, got {}",
            p.padding
        );
        ensure_arg!(p.min_extent.is_finite() && p.min_extent > 0.0, "min_extent must be finite and > 0");
        ensure_arg!(
            p.d.is_none_or(|d| d.is_finite() && d >= 0.0),
            "d must be finite and >= 0, got {:?}",
            p.d
        );
        ensure_arg!(
            !contacts.is_empty() || p.bounds.is_some(),
            "uGPIS needs at least one contact point (or explicit bounds) to place its grid"
        );
        let (lo, hi) = match p.bounds {
            Some((lo, hi)) => {
                ensure_arg!(
                    (0..3).all(|d| lo[d].is_finite() && hi[d].is_finite() && hi[d] >= lo[d]),
                    "bounds must be finite with hi >= lo, got {lo:?} {hi:?}"
                );
                aabb(&[lo, hi], p.min_extent)
            }
            None => aabb(contacts, p.min_extent),
        };
        let nd = p.grid_divisions;
        let grid_points = (nd + 1).saturating_pow(3);
        ensure_arg!(
            grid_points <= super::gp::MAX_TRAINING_POINTS,
            "grid_divisions = {nd} makes {grid_points} uncertainty-grid points, more than an exact GP takes \
             ({} points); valid: grid_divisions <= 24",
            super::gp::MAX_TRAINING_POINTS
        );
        let spacing = [0, 1, 2].map(|d| (hi[d] - lo[d]) / nd as f64);
        let mean_spacing = (spacing[0] + spacing[1] + spacing[2]) / 3.0;
        let d = p.d.unwrap_or(mean_spacing);
        let mut grid = Vec::with_capacity((nd + 1).pow(3));
        for k in 0..=nd {
            for j in 0..=nd {
                for i in 0..=nd {
                    grid.push([
                        lo[0] + i as f64 * spacing[0],
                        lo[1] + j as f64 * spacing[1],
                        lo[2] + k as f64 * spacing[2],
                    ]);
                }
            }
        }
        let obs: Vec<[f64; 3]> = contacts.iter().chain(free).copied().collect();
        let near = near_mask(&obs, &grid, d)?;
        // Order: O, V, then U, so early deletions of grid points touch only the factor's tail.
        let mut x = obs.clone();
        let mut kinds: Vec<PointKind> = contacts
            .iter()
            .map(|_| PointKind::Occupied)
            .chain(free.iter().map(|_| PointKind::Void))
            .collect();
        for (gi, g) in grid.iter().enumerate() {
            if !near[gi] {
                x.push(*g);
                kinds.push(PointKind::Grid(gi as u32));
            }
        }
        let y: Vec<f64> = kinds.iter().map(|k| target(k, p.u)).collect();
        let hyper = GpHyper {
            lengthscale: p.lengthscale.unwrap_or_else(|| default_lengthscale(mean_spacing, contacts, free)),
            outputscale: p.outputscale,
            noise: p.noise,
            mean: p.mean,
        };
        let gp = if p.train_epochs > 0 {
            let opts = TrainOptions { epochs: p.train_epochs, lr: p.lr, ..Default::default() };
            ExactGp::train(&x, &y, hyper, opts)?.0
        } else {
            ExactGp::fit(&x, &y, hyper)?
        };
        Ok(Ugpis { params: p, lo, hi, d, grid, contacts: contacts.to_vec(), free: free.to_vec(), kinds, gp })
    }

    /// Adds contacts (O) and free-space points (V) incrementally: the grid points now closer
    /// than `d` are removed from the GP and the new points appended, in one block extension of
    /// the factor by [`ExactGp::update`] (no refit, no retraining; the grid box stays the one
    /// chosen at fit time). Cost `O(n² (k + r) + n (k + r) m)` for `k` new points, `r` removed
    /// grid points and an attached variance grid of `m` points.
    pub fn add_observations(&mut self, contacts: &[[f64; 3]], free: &[[f64; 3]]) -> Result<()> {
        check_points(contacts, "contacts")?;
        check_points(free, "free-space points")?;
        let obs: Vec<[f64; 3]> = contacts.iter().chain(free).copied().collect();
        if obs.is_empty() {
            return Ok(());
        }
        let grid_pos: Vec<usize> =
            (0..self.kinds.len()).filter(|&i| matches!(self.kinds[i], PointKind::Grid(_))).collect();
        let pts: Vec<[f64; 3]> = grid_pos.iter().map(|&i| self.gp.inputs()[i]).collect();
        let near = near_mask(&obs, &pts, self.d)?;
        let del: Vec<usize> = grid_pos.iter().zip(&near).filter(|(_, n)| **n).map(|(i, _)| *i).collect();
        let new_kinds: Vec<PointKind> = contacts
            .iter()
            .map(|_| PointKind::Occupied)
            .chain(free.iter().map(|_| PointKind::Void))
            .collect();
        let y: Vec<f64> = new_kinds.iter().map(|k| target(k, self.params.u)).collect();
        // One block extension of the factor: cancel the removed grid points, append the new ones.
        self.gp.update(&del, &obs, &y)?;
        let mut it = 0usize;
        let mut is_del = vec![false; self.kinds.len()];
        del.iter().for_each(|&i| is_del[i] = true);
        self.kinds.retain(|_| {
            it += 1;
            !is_del[it - 1]
        });
        self.kinds.extend(new_kinds);
        self.contacts.extend_from_slice(contacts);
        self.free.extend_from_slice(free);
        Ok(())
    }

    /// The underlying GP (training points in factor order, see [`Ugpis::kinds`]).
    pub fn gp(&self) -> &ExactGp {
        &self.gp
    }

    /// Mutable GP, e.g. to attach a variance grid with [`ExactGp::set_variance_grid`].
    pub fn gp_mut(&mut self) -> &mut ExactGp {
        &mut self.gp
    }

    /// The set of each GP training point, in factor order.
    pub fn kinds(&self) -> &[PointKind] {
        &self.kinds
    }

    /// The full uncertainty grid U before removals.
    pub fn grid(&self) -> &[[f64; 3]] {
        &self.grid
    }

    /// Box of the grid, `(lo, hi)`.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        (self.lo, self.hi)
    }

    /// The removal distance `d` in use.
    pub fn removal_distance(&self) -> f64 {
        self.d
    }

    /// All contacts so far.
    pub fn contacts(&self) -> &[[f64; 3]] {
        &self.contacts
    }

    /// All free-space points so far.
    pub fn free_points(&self) -> &[[f64; 3]] {
        &self.free
    }

    /// The parameters.
    pub fn params(&self) -> &UgpisParams {
        &self.params
    }

    /// `c = α min f*(χ) + (1 − α) max f*(χ)` over the training points (Eq. 5).
    pub fn iso_level(&self) -> f64 {
        let f = self.gp.mean_at_training_points();
        let (mn, mx) = f.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
        self.params.alpha * mn + (1.0 - self.params.alpha) * mx
    }

    /// Occupancy posterior mean at `q`.
    pub fn occupancy(&self, q: &[[f64; 3]]) -> Result<Vec<f64>> {
        self.gp.predict_mean(q)
    }

    /// Surface normals `−∂f*/∂x`, normalised (zero where the gradient vanishes).
    pub fn normals(&self, q: &[[f64; 3]]) -> Result<Vec<[f64; 3]>> {
        Ok(self
            .gp
            .mean_gradient(q)?
            .into_iter()
            .map(|g| {
                let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                if n > 0.0 {
                    g.map(|v| -v / n)
                } else {
                    [0.0; 3]
                }
            })
            .collect())
    }

    /// The `c`-isosurface over the contacts' bounding box padded by `padding` x its largest
    /// extent (the grid box
    /// when there are no contacts): mesh, normals and the upsampled cloud.
    pub fn reconstruct(&self) -> Result<ImplicitSurface> {
        self.reconstruct_with(&self.params.extract)
    }

    /// [`reconstruct`](Self::reconstruct) with other extraction options (resolution, number of
    /// upsampled points, seed).
    pub fn reconstruct_with(&self, opts: &ExtractOptions) -> Result<ImplicitSurface> {
        self.reconstruct_sheet(opts, self.params.sheet)
    }

    /// [`reconstruct_with`](Self::reconstruct_with), the cloud drawn from `sheet` whatever the
    /// parameters say.
    pub fn reconstruct_sheet(&self, opts: &ExtractOptions, sheet: Sheet) -> Result<ImplicitSurface> {
        let (lo, hi) = if self.contacts.is_empty() {
            (self.lo, self.hi)
        } else {
            aabb(&self.contacts, self.params.min_extent)
        };
        let pad = self.params.padding * (0..3).map(|d| hi[d] - lo[d]).fold(0.0, f64::max);
        let lo = lo.map(|v| v - pad);
        let hi = hi.map(|v| v + pad);
        match sheet {
            Sheet::Both => extract(&self.gp, lo, hi, self.iso_level(), opts),
            Sheet::FacingVoid => extract_sampling(&self.gp, lo, hi, self.iso_level(), opts, |s| {
                let faces_void = self.faces_void(&s.mesh.vertices, &s.vertex_normals)?;
                let mask =
                    s.mesh.faces.iter().map(|f| f.iter().filter(|&&i| faces_void[i as usize]).count() >= 2);
                Ok(Some(mask.collect()))
            }),
        }
    }

    /// Whether each surface point, with its unit normal, faces observed void: the occupancy one
    /// lengthscale out along the normal is below `u / 2` ([`Sheet::FacingVoid`]).
    pub fn faces_void(&self, points: &[[f64; 3]], normals: &[[f64; 3]]) -> Result<Vec<bool>> {
        ensure_arg!(points.len() == normals.len(), "{} points but {} normals", points.len(), normals.len());
        let l = self.gp.hyper().lengthscale;
        let out: Vec<[f64; 3]> =
            points.iter().zip(normals).map(|(p, n)| [0, 1, 2].map(|d| p[d] + l * n[d])).collect();
        let f = self.gp.predict_mean(&out)?;
        Ok(f.iter().map(|v| *v < 0.5 * self.params.u).collect())
    }
}

/// The default lengthscale: one grid spacing, capped at twice the median distance from a contact
/// to its nearest free-space point.
///
/// A probe senses the void right next to every contact (its centre, one probe radius away), so
/// the occupancy steps from 1 to 0 over a few millimetres there. With a lengthscale much longer
/// than that step — one grid spacing is 1/10 of the bounding box, 17 mm for a 26 cm plate — the
/// GP cannot follow it: the fitted occupancy at the contacts stays near 0.7, the iso-level of
/// Eq. 5 falls towards `u`, and surface appears centimetres from anything touched (on `029_plate`
/// with 62 contacts: 15 mm mean distance to the true mesh, 90th percentile 37 mm; with the cap
/// 4 mm and 10 mm; docs/reconstruction.md).
pub fn default_lengthscale(mean_spacing: f64, contacts: &[[f64; 3]], free: &[[f64; 3]]) -> f64 {
    if contacts.is_empty() || free.is_empty() {
        return mean_spacing;
    }
    let Ok(tree) = ImmutableKdTree::<f64, 3>::new_from_slice(free) else { return mean_spacing };
    let mut d: Vec<f64> = contacts
        .iter()
        .map(|c| tree.query(c).nearest_one::<SquaredEuclidean<f64>>().execute().distance.sqrt())
        .collect();
    let mid = d.len() / 2;
    let (_, median, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    let cap = 2.0 * *median;
    if cap > 0.0 && cap.is_finite() {
        mean_spacing.min(cap)
    } else {
        mean_spacing
    }
}

fn target(k: &PointKind, u: f64) -> f64 {
    match k {
        PointKind::Occupied => 1.0,
        PointKind::Void => 0.0,
        PointKind::Grid(_) => u,
    }
}
