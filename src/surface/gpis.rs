//! The GPIS baseline ([19], [29], [35]; Section III-B and IV-C): GP regression of a signed
//! distance with contacts at 0 and anchors shifted by `d_n` along the contact normals, then
//! the 0-isosurface by the same marching cubes and GP machinery as uGPIS.
//!
//! Sign convention: the field is **positive inside**, so that, as for the uGPIS occupancy, the
//! mesh normals and `−∇f` point outwards. Inward anchors `p − d_n n` get `+d_n`, optional
//! outward anchors `p + d_n n` get `−d_n`, where `n` is the outward contact normal.
use super::gp::{check_points, ExactGp, TrainOptions};
use super::isosurface::{extract, ExtractOptions, ImplicitSurface};
use super::kernel::GpHyper;
use super::ugpis::aabb;
use crate::{ensure_arg, Result};

/// GPIS parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpisParams {
    /// Anchor offset along the normals (metres). Default 0.01; the paper notes it must be
    /// tuned per object.
    pub d_n: f64,
    /// Also add outward anchors (target `−d_n`). Default true.
    pub outward_anchors: bool,
    /// RBF lengthscale; `None` = a tenth of the mean extent of the contacts' box (one uGPIS
    /// grid spacing, for comparison on equal terms).
    pub lengthscale: Option<f64>,
    /// Kernel output scale. Default 1e-4 (the variance of targets of size ~`d_n`).
    pub outputscale: f64,
    /// Likelihood noise variance (> 1e-4 by GPyTorch's bound). Default 1.01e-4.
    pub noise: f64,
    /// Constant prior mean; `None` = `−d_n`, so that space far from the data is outside.
    pub mean: Option<f64>,
    /// Padding of the marching-cubes box, as a fraction of the contacts' largest extent.
    /// Default 0.2 (as uGPIS).
    pub padding: f64,
    /// Minimum box extent per axis (metres; see [`UgpisParams::min_extent`](super::UgpisParams)).
    /// Default 1e-3.
    pub min_extent: f64,
    /// Adam epochs (0 keeps the given hyper-parameters). Default 200.
    pub train_epochs: usize,
    /// Adam learning rate. Default 0.1.
    pub lr: f64,
    /// Surface extraction options.
    pub extract: ExtractOptions,
}

impl Default for GpisParams {
    fn default() -> Self {
        GpisParams {
            d_n: 0.01,
            outward_anchors: true,
            lengthscale: None,
            outputscale: 1e-4,
            noise: 1.01e-4,
            mean: None,
            padding: 0.2,
            min_extent: 1e-3,
            train_epochs: 200,
            lr: 0.1,
            extract: ExtractOptions::default(),
        }
    }
}

/// A fitted GPIS model.
#[derive(Debug, Clone)]
pub struct Gpis {
    params: GpisParams,
    lo: [f64; 3],
    hi: [f64; 3],
    gp: ExactGp,
}

impl Gpis {
    /// Fits GPIS to contact points and their outward normals (any non-zero length).
    pub fn fit(points: &[[f64; 3]], normals: &[[f64; 3]], params: GpisParams) -> Result<Self> {
        check_points(points, "contact points")?;
        check_points(normals, "contact normals")?;
        ensure_arg!(!points.is_empty(), "GPIS needs at least one contact point with a normal");
        ensure_arg!(
            points.len() == normals.len(),
            "need one normal per point, got {} points and {} normals",
            points.len(),
            normals.len()
        );
        let p = params;
        ensure_arg!(p.d_n.is_finite() && p.d_n > 0.0, "d_n must be finite and > 0, got {}", p.d_n);
        ensure_arg!(p.padding.is_finite() && p.padding >= 0.0, "padding must be finite and >= 0");
        ensure_arg!(p.min_extent.is_finite() && p.min_extent > 0.0, "min_extent must be finite and > 0");
        let mut x = points.to_vec();
        let mut y = vec![0.0; points.len()];
        for (i, (q, n)) in points.iter().zip(normals).enumerate() {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            ensure_arg!(
                len.is_finite() && len > 1e-12,
                "normal {i} is zero; every contact needs a direction"
            );
            let u = n.map(|v| v / len);
            x.push([0, 1, 2].map(|d| q[d] - p.d_n * u[d]));
            y.push(p.d_n);
            if p.outward_anchors {
                x.push([0, 1, 2].map(|d| q[d] + p.d_n * u[d]));
                y.push(-p.d_n);
            }
        }
        let (lo, hi) = aabb(points, p.min_extent);
        let mean_ext = (0..3).map(|d| hi[d] - lo[d]).sum::<f64>() / 3.0;
        let hyper = GpHyper {
            lengthscale: p.lengthscale.unwrap_or(mean_ext / 10.0),
            outputscale: p.outputscale,
            noise: p.noise,
            mean: p.mean.unwrap_or(-p.d_n),
        };
        let gp = if p.train_epochs > 0 {
            ExactGp::train(
                &x,
                &y,
                hyper,
                TrainOptions { epochs: p.train_epochs, lr: p.lr, ..Default::default() },
            )?
            .0
        } else {
            ExactGp::fit(&x, &y, hyper)?
        };
        Ok(Gpis { params: p, lo, hi, gp })
    }

    /// The underlying GP.
    pub fn gp(&self) -> &ExactGp {
        &self.gp
    }

    /// The parameters.
    pub fn params(&self) -> &GpisParams {
        &self.params
    }

    /// The 0-isosurface over the contacts' padded box.
    pub fn reconstruct(&self) -> Result<ImplicitSurface> {
        self.reconstruct_with(&self.params.extract)
    }

    /// [`reconstruct`](Self::reconstruct) with other extraction options.
    pub fn reconstruct_with(&self, opts: &ExtractOptions) -> Result<ImplicitSurface> {
        let pad = self.params.padding * (0..3).map(|d| self.hi[d] - self.lo[d]).fold(0.0, f64::max);
        let lo = self.lo.map(|v| v - pad);
        let hi = self.hi.map(|v| v + pad);
        extract(&self.gp, lo, hi, 0.0, opts)
    }
}
