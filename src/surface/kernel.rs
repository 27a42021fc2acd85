//! The scaled RBF kernel and its GPyTorch-style hyper-parameters (Section III-B, Eqs. 2–4).
//!
//! `k(x, x') = outputscale * exp(-|x - x'|^2 / (2 lengthscale^2))`, exactly GPyTorch's
//! `ScaleKernel(RBFKernel())`. Hyper-parameters are stored constrained ([`GpHyper`]) and are
//! optimised in GPyTorch's raw, softplus-parametrised space ([`RawHyper`]).
use faer::Mat;
use rayon::prelude::*;

use super::kernel_sums::WeightedPoints;

/// Lower bound of the likelihood noise, as GPyTorch's `GaussianLikelihood` default
/// `GreaterThan(1e-4)` constraint.
pub const NOISE_LOWER_BOUND: f64 = 1e-4;

/// Squared Euclidean distance.
#[inline]
pub fn sq_dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let d0 = a[0] - b[0];
    let d1 = a[1] - b[1];
    let d2 = a[2] - b[2];
    d0 * d0 + d1 * d1 + d2 * d2
}

/// `softplus(x) = ln(1 + e^x)`, computed without overflow (torch's `softplus` switches to the
/// identity above 20; we keep the exact value, which differs from it by < 2e-9).
#[inline]
pub fn softplus(x: f64) -> f64 {
    if x > 30.0 {
        x + (-x).exp().ln_1p()
    } else {
        x.exp().ln_1p()
    }
}

/// Inverse of [`softplus`]: `ln(e^y - 1)` for `y > 0`.
#[inline]
pub fn inv_softplus(y: f64) -> f64 {
    if y > 30.0 {
        y + (-(-y).exp()).ln_1p()
    } else {
        y.exp_m1().ln()
    }
}

/// Derivative of [`softplus`], the logistic sigmoid.
#[inline]
pub fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// Constrained GP hyper-parameters (the values GPyTorch reports as `.lengthscale`,
/// `.outputscale`, `likelihood.noise`, `mean.constant`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpHyper {
    /// RBF lengthscale (metres), > 0.
    pub lengthscale: f64,
    /// Kernel output scale (signal variance), > 0.
    pub outputscale: f64,
    /// Gaussian likelihood noise variance, > 1e-4 ([`NOISE_LOWER_BOUND`]).
    pub noise: f64,
    /// Constant prior mean.
    pub mean: f64,
}

impl Default for GpHyper {
    /// GPyTorch's initial values: every raw parameter is 0, so `lengthscale = outputscale =
    /// softplus(0) = ln 2`, `noise = 1e-4 + ln 2`, `mean = 0`.
    fn default() -> Self {
        RawHyper::default().to_hyper()
    }
}

impl GpHyper {
    /// Checks the domain of every field; the message says what is valid.
    pub fn validate(&self) -> crate::Result<()> {
        // Below ~1e-150 the kernel's exponent −d²/(2l²) divides by an l² that underflows to 0
        // (NaN predictions); no metre-scale data needs a length scale below a picometre.
        crate::ensure_arg!(
            self.lengthscale.is_finite() && (1e-12..=1e12).contains(&self.lengthscale),
            "lengthscale must be in [1e-12, 1e12] (metres), got {}",
            self.lengthscale
        );
        crate::ensure_arg!(
            self.outputscale.is_finite() && self.outputscale > 0.0,
            "outputscale must be finite and > 0, got {}",
            self.outputscale
        );
        crate::ensure_arg!(
            self.noise.is_finite() && self.noise > NOISE_LOWER_BOUND,
            "noise must be finite and > {NOISE_LOWER_BOUND} (GPyTorch's GreaterThan(1e-4) bound), got {}",
            self.noise
        );
        crate::ensure_arg!(self.mean.is_finite(), "mean must be finite, got {}", self.mean);
        Ok(())
    }

    /// The raw (unconstrained) parameters that map to these values.
    pub fn to_raw(&self) -> RawHyper {
        RawHyper {
            raw_lengthscale: inv_softplus(self.lengthscale),
            raw_outputscale: inv_softplus(self.outputscale),
            raw_noise: inv_softplus(self.noise - NOISE_LOWER_BOUND),
            mean: self.mean,
        }
    }

    /// Kernel value between two points.
    #[inline]
    pub fn k(&self, a: &[f64; 3], b: &[f64; 3]) -> f64 {
        self.outputscale * (-0.5 * sq_dist(a, b) / (self.lengthscale * self.lengthscale)).exp()
    }

    /// Cross-covariance matrix `K(a, b)` (`a.len() x b.len()`).
    pub fn cross_matrix(&self, a: &[[f64; 3]], b: &[[f64; 3]]) -> Mat<f64> {
        let mut buf = vec![0.0; a.len() * b.len()];
        self.fill_cross(a, b, &mut buf, a.len().max(1));
        Mat::from_fn(a.len(), b.len(), |i, j| buf[i + j * a.len()])
    }

    /// Writes `K(a, b)` column-major into `out` with column stride `ld >= a.len()`
    /// (column `j` occupies `out[j*ld .. j*ld + a.len()]`). Columns are assembled in parallel
    /// when the work is large enough to pay for the threads.
    pub fn fill_cross(&self, a: &[[f64; 3]], b: &[[f64; 3]], out: &mut [f64], ld: usize) {
        debug_assert!(ld >= a.len() && out.len() >= ld * b.len().saturating_sub(1) + a.len());
        if a.is_empty() || b.is_empty() {
            return;
        }
        self.fill_cross_prepared(&self.cross_points(a), b, out, ld);
    }

    /// `a` as [`fill_cross_prepared`](Self::fill_cross_prepared) takes it: by coordinate, each
    /// weighted by the output scale. Worth keeping for a fixed `a` (a variance grid).
    pub fn cross_points(&self, a: &[[f64; 3]]) -> WeightedPoints {
        WeightedPoints::new(a, &vec![self.outputscale; a.len()])
    }

    /// [`fill_cross`](Self::fill_cross) with `a` prepared by [`cross_points`](Self::cross_points)
    /// (with this kernel's output scale).
    pub fn fill_cross_prepared(&self, sa: &WeightedPoints, b: &[[f64; 3]], out: &mut [f64], ld: usize) {
        let na = sa.len();
        debug_assert!(ld >= na && out.len() >= ld * b.len().saturating_sub(1) + na);
        if na == 0 || b.is_empty() {
            return;
        }
        let g = -0.5 / (self.lengthscale * self.lengthscale);
        let f = |(j, col): (usize, &mut [f64])| sa.column(&b[j], g, 0, &mut col[..na]);
        let end = (ld * b.len()).min(out.len());
        let out = &mut out[..end];
        if na * b.len() > 20_000 && crate::parallel::inner_parallelism() {
            out.par_chunks_mut(ld).enumerate().for_each(f);
        } else {
            out.chunks_mut(ld).enumerate().for_each(f);
        }
    }
}

/// GPyTorch's raw parameters: `lengthscale = softplus(raw_lengthscale)`,
/// `outputscale = softplus(raw_outputscale)`, `noise = 1e-4 + softplus(raw_noise)`, and the
/// constant mean is unconstrained. Adam steps on these, so our trajectory matches GPyTorch's.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RawHyper {
    /// Raw lengthscale.
    pub raw_lengthscale: f64,
    /// Raw output scale.
    pub raw_outputscale: f64,
    /// Raw noise.
    pub raw_noise: f64,
    /// Constant mean (not transformed).
    pub mean: f64,
}

impl RawHyper {
    /// The constrained values.
    pub fn to_hyper(&self) -> GpHyper {
        GpHyper {
            lengthscale: softplus(self.raw_lengthscale),
            outputscale: softplus(self.raw_outputscale),
            noise: NOISE_LOWER_BOUND + softplus(self.raw_noise),
            mean: self.mean,
        }
    }

    /// As an array in the order `[raw_lengthscale, raw_outputscale, raw_noise, mean]`.
    pub fn to_array(&self) -> [f64; 4] {
        [self.raw_lengthscale, self.raw_outputscale, self.raw_noise, self.mean]
    }

    /// From an array in the order of [`RawHyper::to_array`].
    pub fn from_array(a: [f64; 4]) -> Self {
        RawHyper { raw_lengthscale: a[0], raw_outputscale: a[1], raw_noise: a[2], mean: a[3] }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softplus_roundtrip_and_defaults() {
        for y in [1e-6, 0.01, 0.7, 5.0, 40.0] {
            assert!((softplus(inv_softplus(y)) - y).abs() <= 1e-12 * y.max(1.0));
        }
        let h = GpHyper::default();
        assert!((h.lengthscale - std::f64::consts::LN_2).abs() < 1e-15);
        assert!((h.noise - 1e-4 - std::f64::consts::LN_2).abs() < 1e-15);
        let r = h.to_raw();
        assert!(r.raw_lengthscale.abs() < 1e-12 && r.raw_noise.abs() < 1e-12);
    }

    #[test]
    fn cross_matrix_matches_pointwise() {
        let h = GpHyper { lengthscale: 0.3, outputscale: 2.0, noise: 0.1, mean: 0.0 };
        let a: Vec<[f64; 3]> = (0..50).map(|i| [i as f64 * 0.01, 0.1, -(i as f64) * 0.02]).collect();
        let b: Vec<[f64; 3]> = (0..500).map(|i| [0.0, i as f64 * 0.003, 0.2]).collect();
        let k = h.cross_matrix(&a, &b);
        for (i, ai) in a.iter().enumerate() {
            for (j, bj) in b.iter().enumerate().step_by(37) {
                assert!((k[(i, j)] - h.k(ai, bj)).abs() < 1e-14);
            }
        }
        assert!(h.validate().is_ok());
        assert!(GpHyper { noise: 1e-5, ..h }.validate().is_err());
        assert!(GpHyper { lengthscale: f64::NAN, ..h }.validate().is_err());
    }
}
