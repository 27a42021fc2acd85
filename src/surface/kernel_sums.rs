//! Weighted RBF kernel sums over the training set, `Σ_i w_i e^{g |q - x_i|²}` and its gradient
//! terms, for every query point: the inner loop of the posterior mean, its gradient and the
//! surface sampling (tens of millions of kernel values per reconstructed surface).
//!
//! The training inputs are laid out by coordinate (one array per axis). On CPUs with AVX2 and FMA
//! (chosen at run time: the crate is built for baseline x86-64) four points are summed at a time
//! with an `exp` of its own in vector registers ([`exp4`]); elsewhere a scalar loop with
//! libm's `exp` runs. Summation order differs from a plain left-to-right sum, so results agree
//! with it to rounding, not bit for bit.

/// Training inputs by coordinate, with one weight per point.
#[derive(Debug)]
pub struct WeightedPoints {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    w: Vec<f64>,
}

const LANES: usize = 4;

impl WeightedPoints {
    /// `points[i]` with weight `weights[i]` (equal lengths).
    pub fn new(points: &[[f64; 3]], weights: &[f64]) -> Self {
        debug_assert_eq!(points.len(), weights.len());
        Self {
            x: points.iter().map(|p| p[0]).collect(),
            y: points.iter().map(|p| p[1]).collect(),
            z: points.iter().map(|p| p[2]).collect(),
            w: weights.to_vec(),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.w.len()
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.w.is_empty()
    }

    /// `(Σ w_i e_i, Σ w_i e_i (x_i − q))` with `e_i = exp(g |q − x_i|²)`.
    #[inline]
    pub fn sum_and_moment(&self, q: &[f64; 3], g: f64) -> (f64, [f64; 3]) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the required CPU features were detected at run time.
            return unsafe { self.sum_and_moment_avx2(q, g) };
        }
        self.sum_and_moment_generic(q, g)
    }

    /// `Σ w_i exp(g |q − x_i|²)`.
    #[inline]
    pub fn sum(&self, q: &[f64; 3], g: f64) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the required CPU features were detected at run time.
            return unsafe { self.sum_avx2(q, g) };
        }
        self.sum_generic(q, g)
    }

    /// `out[i - from] = w_i exp(g |q − x_i|²)` for the points `from..` (`out` holds one value
    /// per point from `from` on).
    #[inline]
    pub fn column(&self, q: &[f64; 3], g: f64, from: usize, out: &mut [f64]) {
        assert_eq!(out.len() + from, self.w.len(), "one output per point from `from` on");
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the required CPU features were detected at run time.
            return unsafe { self.column_avx2(q, g, from, out) };
        }
        self.column_generic(q, g, from, from, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn column_avx2(&self, q: &[f64; 3], g: f64, from: usize, out: &mut [f64]) {
        use std::arch::x86_64::*;
        let n = self.w.len();
        let full = n - (n - from) % LANES;
        let (qx, qy, qz, gv) =
            (_mm256_set1_pd(q[0]), _mm256_set1_pd(q[1]), _mm256_set1_pd(q[2]), _mm256_set1_pd(g));
        for i in (from..full).step_by(LANES) {
            // SAFETY: i + 4 <= full <= the length of every array, and out[i - from + 3] exists
            // since out.len() = n - from (checked by the caller).
            let dx = _mm256_sub_pd(_mm256_loadu_pd(self.x.as_ptr().add(i)), qx);
            let dy = _mm256_sub_pd(_mm256_loadu_pd(self.y.as_ptr().add(i)), qy);
            let dz = _mm256_sub_pd(_mm256_loadu_pd(self.z.as_ptr().add(i)), qz);
            let d2 = _mm256_fmadd_pd(dz, dz, _mm256_fmadd_pd(dy, dy, _mm256_mul_pd(dx, dx)));
            let e = _mm256_mul_pd(_mm256_loadu_pd(self.w.as_ptr().add(i)), exp4(_mm256_mul_pd(gv, d2)));
            _mm256_storeu_pd(out.as_mut_ptr().add(i - from), e);
        }
        self.column_generic(q, g, from, full, out)
    }

    /// Scalar tail of [`column`](Self::column): points `start..` (`start >= from`).
    fn column_generic(&self, q: &[f64; 3], g: f64, from: usize, start: usize, out: &mut [f64]) {
        for j in start..self.w.len() {
            let d = [self.x[j] - q[0], self.y[j] - q[1], self.z[j] - q[2]];
            out[j - from] = self.w[j] * (g * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2])).exp();
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn sum_and_moment_avx2(&self, q: &[f64; 3], g: f64) -> (f64, [f64; 3]) {
        use std::arch::x86_64::*;
        let full = self.w.len() - self.w.len() % LANES;
        let (qx, qy, qz, gv) =
            (_mm256_set1_pd(q[0]), _mm256_set1_pd(q[1]), _mm256_set1_pd(q[2]), _mm256_set1_pd(g));
        let (mut s, mut mx, mut my, mut mz) =
            (_mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd());
        for i in (0..full).step_by(LANES) {
            // SAFETY: i + 4 <= full <= the length of every array.
            let dx = _mm256_sub_pd(_mm256_loadu_pd(self.x.as_ptr().add(i)), qx);
            let dy = _mm256_sub_pd(_mm256_loadu_pd(self.y.as_ptr().add(i)), qy);
            let dz = _mm256_sub_pd(_mm256_loadu_pd(self.z.as_ptr().add(i)), qz);
            let d2 = _mm256_fmadd_pd(dz, dz, _mm256_fmadd_pd(dy, dy, _mm256_mul_pd(dx, dx)));
            let e = _mm256_mul_pd(_mm256_loadu_pd(self.w.as_ptr().add(i)), exp4(_mm256_mul_pd(gv, d2)));
            s = _mm256_add_pd(s, e);
            mx = _mm256_fmadd_pd(e, dx, mx);
            my = _mm256_fmadd_pd(e, dy, my);
            mz = _mm256_fmadd_pd(e, dz, mz);
        }
        let (mut s, mut m) = (hsum(s), [hsum(mx), hsum(my), hsum(mz)]);
        for j in full..self.w.len() {
            let d = [self.x[j] - q[0], self.y[j] - q[1], self.z[j] - q[2]];
            let e = self.w[j] * (g * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2])).exp();
            s += e;
            (0..3).for_each(|k| m[k] += e * d[k]);
        }
        (s, m)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn sum_avx2(&self, q: &[f64; 3], g: f64) -> f64 {
        use std::arch::x86_64::*;
        let full = self.w.len() - self.w.len() % LANES;
        let (qx, qy, qz, gv) =
            (_mm256_set1_pd(q[0]), _mm256_set1_pd(q[1]), _mm256_set1_pd(q[2]), _mm256_set1_pd(g));
        let mut s = _mm256_setzero_pd();
        for i in (0..full).step_by(LANES) {
            // SAFETY: i + 4 <= full <= the length of every array.
            let dx = _mm256_sub_pd(_mm256_loadu_pd(self.x.as_ptr().add(i)), qx);
            let dy = _mm256_sub_pd(_mm256_loadu_pd(self.y.as_ptr().add(i)), qy);
            let dz = _mm256_sub_pd(_mm256_loadu_pd(self.z.as_ptr().add(i)), qz);
            let d2 = _mm256_fmadd_pd(dz, dz, _mm256_fmadd_pd(dy, dy, _mm256_mul_pd(dx, dx)));
            s = _mm256_fmadd_pd(_mm256_loadu_pd(self.w.as_ptr().add(i)), exp4(_mm256_mul_pd(gv, d2)), s);
        }
        let mut s = hsum(s);
        for j in full..self.w.len() {
            let d = [self.x[j] - q[0], self.y[j] - q[1], self.z[j] - q[2]];
            s += self.w[j] * (g * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2])).exp();
        }
        s
    }

    fn sum_and_moment_generic(&self, q: &[f64; 3], g: f64) -> (f64, [f64; 3]) {
        let (mut s, mut m) = (0.0, [0.0; 3]);
        for j in 0..self.w.len() {
            let d = [self.x[j] - q[0], self.y[j] - q[1], self.z[j] - q[2]];
            let e = self.w[j] * (g * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2])).exp();
            s += e;
            (0..3).for_each(|k| m[k] += e * d[k]);
        }
        (s, m)
    }

    fn sum_generic(&self, q: &[f64; 3], g: f64) -> f64 {
        (0..self.w.len())
            .map(|j| {
                let d = [self.x[j] - q[0], self.y[j] - q[1], self.z[j] - q[2]];
                self.w[j] * (g * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2])).exp()
            })
            .sum()
    }
}

/// The four lanes of `v` added.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn hsum(v: std::arch::x86_64::__m256d) -> f64 {
    let mut a = [0.0; 4];
    // SAFETY: `a` holds four f64.
    std::arch::x86_64::_mm256_storeu_pd(a.as_mut_ptr(), v);
    (a[0] + a[1]) + (a[2] + a[3])
}

// The constants of `exp4`.
/// `ln 2` split so that `k * LN2_HI` is exact for `|k| < 2^11`.
#[cfg(target_arch = "x86_64")]
const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
/// The rest of `ln 2`.
#[cfg(target_arch = "x86_64")]
const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
/// 1.5 · 2^52: adding it rounds to the nearest integer, kept in the low mantissa bits.
#[cfg(target_arch = "x86_64")]
const SHIFT: f64 = 6_755_399_441_055_744.0;
/// Below this the result is flushed to 0.
#[cfg(target_arch = "x86_64")]
const MIN_ARG: f64 = -708.0;
/// Taylor coefficients of `e^r`, highest degree (13) first, for Horner's scheme.
#[cfg(target_arch = "x86_64")]
const TAYLOR: [f64; 14] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
    1.0,
    1.0,
];

/// `e^x` on four lanes, computed with arithmetic only: Cody–Waite reduction `x = k ln 2 + r`,
/// `|r| <= ln 2 / 2`, the degree-13 Taylor polynomial of `e^r` (truncation below 5e-18 relative)
/// and a multiplication by `2^k` built from its bits. Within 2 ulp of `f64::exp` on `[-708, 709]`
/// (tested); 0 below −708 (`e^-708` is 3e-308: only what would be subnormal is flushed); NaN
/// stays NaN.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn exp4(x: std::arch::x86_64::__m256d) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::*;
    let lo = _mm256_set1_pd(MIN_ARG);
    // max(lo, x) returns x when x is NaN (the second operand), so NaN propagates
    let xc = _mm256_max_pd(lo, x);
    let t = _mm256_fmadd_pd(xc, _mm256_set1_pd(std::f64::consts::LOG2_E), _mm256_set1_pd(SHIFT));
    let k = _mm256_sub_pd(t, _mm256_set1_pd(SHIFT));
    let r = _mm256_fnmadd_pd(k, _mm256_set1_pd(LN2_LO), _mm256_fnmadd_pd(k, _mm256_set1_pd(LN2_HI), xc));
    let mut p = _mm256_set1_pd(TAYLOR[0]);
    for c in &TAYLOR[1..] {
        p = _mm256_fmadd_pd(p, r, _mm256_set1_pd(*c));
    }
    let bits = _mm256_slli_epi64::<52>(_mm256_add_epi64(_mm256_castpd_si256(t), _mm256_set1_epi64x(1023)));
    let y = _mm256_mul_pd(p, _mm256_castsi256_pd(bits));
    // lanes below the range are 0
    _mm256_andnot_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(x, lo), y)
}

#[cfg(test)]
mod tests {
    use super::WeightedPoints;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_exp_is_within_two_ulp_of_libm() {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return;
        }
        let ulps = |a: f64, b: f64| (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs();
        let mut worst = 0;
        let n = 1_000_000;
        for i in 0..n {
            let xs: [f64; 4] = std::array::from_fn(|l| -708.0 + 1417.0 * (4 * i + l) as f64 / (4 * n) as f64);
            let mut out = [0.0; 4];
            // SAFETY: AVX2 and FMA were detected above.
            unsafe {
                use std::arch::x86_64::*;
                _mm256_storeu_pd(out.as_mut_ptr(), super::exp4(_mm256_loadu_pd(xs.as_ptr())));
            }
            for l in 0..4 {
                worst = worst.max(ulps(out[l], xs[l].exp()));
            }
        }
        assert!(worst <= 2, "worst error {worst} ulp");
        let special = [f64::NAN, -708.5, f64::NEG_INFINITY, 0.0];
        let mut out = [0.0; 4];
        // SAFETY: as above.
        unsafe {
            use std::arch::x86_64::*;
            _mm256_storeu_pd(out.as_mut_ptr(), super::exp4(_mm256_loadu_pd(special.as_ptr())));
        }
        assert!(out[0].is_nan() && out[1] == 0.0 && out[2] == 0.0 && out[3] == 1.0, "{out:?}");
    }

    #[test]
    fn sums_match_a_direct_evaluation() {
        let pts: Vec<[f64; 3]> = (0..1003)
            .map(|i| [(i as f64 * 0.37).sin(), (i as f64 * 0.11).cos(), (i as f64 * 0.07).sin()])
            .collect();
        let w: Vec<f64> = (0..1003).map(|i| (i as f64 * 0.3).cos()).collect();
        let wp = WeightedPoints::new(&pts, &w);
        let g = -3.0;
        for q in [[0.1, -0.2, 0.3], [2.0, 2.0, 2.0], [0.0, 0.0, 0.0]] {
            let (mut s, mut m) = (0.0, [0.0; 3]);
            for (p, wi) in pts.iter().zip(&w) {
                let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                let e = wi * (g * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2])).exp();
                s += e;
                (0..3).for_each(|k| m[k] += e * d[k]);
            }
            let (s2, m2) = wp.sum_and_moment(&q, g);
            let from = 5;
            let mut col = vec![0.0; pts.len() - from];
            wp.column(&q, g, from, &mut col);
            for (c, (p, wi)) in col.iter().zip(pts.iter().zip(&w).skip(from)) {
                let d2 = (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>();
                let e = wi * (g * d2).exp();
                // exp's own error plus the rounding of the exponent (d² summed in another order)
                let tol = (1e-15 + 4e-16 * (g * d2).abs()) * e.abs();
                assert!((c - e).abs() <= tol, "{c} vs {e}");
            }
            let scale: f64 = w.iter().map(|v| v.abs()).sum();
            assert!((s - s2).abs() <= 1e-13 * scale, "{s} vs {s2}");
            assert!((s - wp.sum(&q, g)).abs() <= 1e-13 * scale);
            for k in 0..3 {
                assert!((m[k] - m2[k]).abs() <= 1e-13 * scale * 4.0, "{:?} vs {:?}", m, m2);
            }
        }
    }
}
