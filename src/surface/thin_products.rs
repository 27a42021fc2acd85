//! Products of a large matrix with a *thin* one — the few columns a touch adds — which is what
//! a touch's incremental update costs: the triangular solve `L⁻¹ K(X, x_new)` that extends the
//! factor (`n × n` by `n × k`) and the product that extends the variance cache (`m × n` by
//! `n × k`), with `k` ≈ 40 against `n` ≈ 2,000 and `m` = 4,096.
//!
//! A general GEMM packs the large operand before multiplying, which with only `k` columns to
//! reuse each packed value costs about as much as the product itself; these kernels instead read
//! the large operand in place, `16 × 8` output tiles at a time (`32 × 8` when it is stored in
//! `f32`, see [`Storage`]), prefetching the next tile's rows, and pack only the thin operand.
//! The tile kernel uses AVX-512 when the CPU has it (chosen at run time: the crate is built for
//! baseline x86-64), otherwise a portable loop compiled for AVX2+FMA or baseline.
//! `cargo bench --bench thin_products` times both against faer's general routines.
use rayon::prelude::*;

/// A value type the large operand may be stored in: `f64`, or `f32` for the single-precision
/// variance cache (whose products then run in `f32`, see [`sub_product`]).
pub trait Storage: Copy + Send + Sync + 'static + private::Sealed {
    /// Whether this is `f32` (the kernel then loads 16 values as one vector and widens them).
    const SINGLE: bool;
    /// The value as `f64`.
    fn widen(self) -> f64;
    /// `v` rounded to this type.
    fn narrow(v: f64) -> Self;
}

mod private {
    pub trait Sealed {}
    impl Sealed for f64 {}
    impl Sealed for f32 {}
}

impl Storage for f64 {
    const SINGLE: bool = false;
    #[inline(always)]
    fn widen(self) -> f64 {
        self
    }
    #[inline(always)]
    fn narrow(v: f64) -> Self {
        v
    }
}

impl Storage for f32 {
    const SINGLE: bool = true;
    #[inline(always)]
    fn widen(self) -> f64 {
        self as f64
    }
    /// Rounds to `f32`, flushing what would be subnormal to zero: far-apart points give kernel
    /// values far below `f32::MIN_POSITIVE`, and arithmetic on subnormals takes a microcode
    /// assist per operation (the env's touches ran 2–5× slower with them).
    #[inline(always)]
    fn narrow(v: f64) -> Self {
        if v.abs() < f32::MIN_POSITIVE as f64 {
            0.0
        } else {
            v as f32
        }
    }
}

/// Rows of an output tile: two vectors (8 lanes of `f64`, or 16 of `f32`).
const fn tile_rows<T: Storage>() -> usize {
    if T::SINGLE {
        32
    } else {
        16
    }
}
/// Columns of an output tile (and of a packed panel of the thin operand).
const NR: usize = 8;
/// Inner-dimension block: a tile's `KC` columns of the large operand stay in L1 across the
/// panels (and, in `f32`, bound the terms summed in single precision).
const KC: usize = 128;
/// Rows per parallel task of [`sub_product`].
const ROWS_PER_TASK: usize = 256;

/// The thin operand `B` (`p × k`) repacked in the large operand's type as `ceil(k / NR)`
/// panels, each row-major `p × NR` (zero-padded), so a tile's `NR` values for one inner index
/// are contiguous.
struct Panels<T> {
    data: Vec<T>,
    p: usize,
    k: usize,
}

impl<T: Storage> Panels<T> {
    /// Packs `b` (column-major, column stride `ldb`).
    fn pack(b: &[f64], ldb: usize, p: usize, k: usize) -> Self {
        let np = k.div_ceil(NR);
        let mut data = vec![T::narrow(0.0); np * p * NR];
        for j in 0..k {
            let (panel, jj) = (j / NR, j % NR);
            let dst = &mut data[panel * p * NR..(panel + 1) * p * NR];
            for (r, v) in b[j * ldb..j * ldb + p].iter().enumerate() {
                dst[r * NR + jj] = T::narrow(*v);
            }
        }
        Panels { data, p, k }
    }

    fn count(&self) -> usize {
        self.k.div_ceil(NR)
    }

    /// Panel `t` from inner index `p0` on.
    fn at(&self, t: usize, p0: usize) -> &[T] {
        &self.data[t * self.p * NR + p0 * NR..(t + 1) * self.p * NR]
    }
}

/// A pointer to column-major storage that tasks share; each task writes disjoint rows.
#[derive(Clone, Copy)]
struct SharedOut(*mut f64);
// SAFETY: `sub_product` hands every task a disjoint set of rows of the output, so no two
// threads ever write (or read) the same element.
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

/// `C −= A B`: `A` is `m × p` (column-major, stride `lda`), `B` is `p × k` (stride `ldb`) and `C`
/// is `m × k` (stride `ldc`). Row blocks run on the rayon pool when `parallel` is set.
///
/// With `A` in `f32` the product is formed in single precision (`B` rounded to `f32`, sums of
/// at most `KC` terms in `f32`, added to `C` in `f64`): twice the vector width. The error is then
/// about `2⁻²⁴ √KC` relative to `Σ |a| |b|`, against `2⁻⁵³` in `f64`.
#[allow(clippy::too_many_arguments)]
pub fn sub_product<T: Storage>(
    c: &mut [f64],
    ldc: usize,
    a: &[T],
    lda: usize,
    b: &[f64],
    ldb: usize,
    (m, p, k): (usize, usize, usize),
    parallel: bool,
) {
    if m == 0 || p == 0 || k == 0 {
        return;
    }
    assert!(lda >= m && ldc >= m && ldb >= p, "strides must cover the rows");
    assert!(a.len() >= lda * (p - 1) + m, "A holds m x p values");
    assert!(b.len() >= ldb * (k - 1) + p, "B holds p x k values");
    assert!(c.len() >= ldc * (k - 1) + m, "C holds m x k values");
    let panels = Panels::<T>::pack(b, ldb, p, k);
    let out = SharedOut(c.as_mut_ptr());
    let task = |r0: usize| {
        let rows = ROWS_PER_TASK.min(m - r0);
        // SAFETY: bounds were asserted above; the row range r0..r0+rows is this task's alone.
        unsafe { rows_times_panels(out, ldc, &a[r0..], lda, &panels, r0, rows) }
    };
    let starts: Vec<usize> = (0..m).step_by(ROWS_PER_TASK).collect();
    if parallel && starts.len() > 1 && crate::parallel::inner_parallelism() {
        starts.into_par_iter().for_each(task);
    } else {
        starts.into_iter().for_each(task);
    }
}

/// `C[r0..r0+rows, :] −= A[0..rows, :] B` for one task's rows (`a` starts at the task's row).
///
/// # Safety
/// `out` must be valid for the `ldc`-strided `m × k` output and rows `r0..r0 + rows` must not be
/// accessed by anyone else meanwhile.
unsafe fn rows_times_panels<T: Storage>(
    out: SharedOut,
    ldc: usize,
    a: &[T],
    lda: usize,
    panels: &Panels<T>,
    r0: usize,
    rows: usize,
) {
    let (p, k) = (panels.p, panels.k);
    let mrt = tile_rows::<T>();
    // Products of two small normal f32 values can still be subnormal: flush them for this loop.
    let _ftz = T::SINGLE.then(FlushSubnormals::new);
    for p0 in (0..p).step_by(KC) {
        let kc = KC.min(p - p0);
        for i0 in (0..rows).step_by(mrt) {
            let mr = mrt.min(rows - i0);
            for t in 0..panels.count() {
                let nr = NR.min(k - t * NR);
                let ap = &a[i0 + p0 * lda..];
                let cp = out.0.add(r0 + i0 + t * NR * ldc);
                // The first panel's pass pulls the next tile's rows of A into cache: its columns
                // are too many strided streams for the hardware prefetcher to follow.
                let ahead = t == 0 && i0 + mrt < rows;
                tile(kc, ap, lda, panels.at(t, p0), cp, ldc, (mr, nr), ahead);
            }
        }
    }
}

/// Sets the flush-to-zero and denormals-are-zero bits of this thread's MXCSR while it lives,
/// restoring the previous state on drop.
struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushSubnormals {
    #[allow(deprecated)] // `_mm_getcsr`/`_mm_setcsr`: the replacement is inline assembly
    fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
            // SAFETY: reading and writing this thread's MXCSR; FTZ (bit 15) and DAZ (bit 6) only
            // change how subnormal values are treated.
            unsafe {
                let saved = _mm_getcsr();
                _mm_setcsr(saved | 0x8040);
                FlushSubnormals { saved }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        FlushSubnormals {}
    }
}

impl Drop for FlushSubnormals {
    #[allow(deprecated)]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: restores the MXCSR value read in `new`.
        unsafe {
            std::arch::x86_64::_mm_setcsr(self.saved)
        }
    }
}

/// One `mr × nr` tile (`mr ≤` [`tile_rows`], `nr ≤ NR`): `C −= A[0..mr, 0..kc] ·
/// panel[0..kc, 0..nr]` (`ahead`: also prefetch the next tile's rows of `A`).
///
/// # Safety
/// `c` must be valid for `nr` columns of `mr` values at stride `ldc`; `a` holds column `kc − 1`'s
/// first `mr` values (checked in debug builds).
#[allow(clippy::too_many_arguments)]
#[inline]
unsafe fn tile<T: Storage>(
    kc: usize,
    a: &[T],
    lda: usize,
    panel: &[T],
    c: *mut f64,
    ldc: usize,
    (mr, nr): (usize, usize),
    ahead: bool,
) {
    debug_assert!(a.len() >= (kc - 1) * lda + mr && panel.len() >= kc * NR);
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        let (a, b) = (a.as_ptr(), panel.as_ptr());
        return if T::SINGLE {
            tile_avx512_single(kc, a as *const f32, lda, b as *const f32, c, ldc, (mr, nr), ahead)
        } else {
            tile_avx512_double(kc, a as *const f64, lda, b as *const f64, c, ldc, (mr, nr), ahead)
        };
    }
    let _ = ahead;
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        return tile_portable_avx2(kc, a, lda, panel, c, ldc, (mr, nr));
    }
    tile_portable(kc, a, lda, panel, c, ldc, (mr, nr))
}

/// [`tile_portable`] compiled for AVX2 and FMA, for CPUs without AVX-512.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tile_portable_avx2<T: Storage>(
    kc: usize,
    a: &[T],
    lda: usize,
    panel: &[T],
    c: *mut f64,
    ldc: usize,
    (mr, nr): (usize, usize),
) {
    tile_portable(kc, a, lda, panel, c, ldc, (mr, nr))
}

/// The portable tile (accumulating in `f64` whatever the storage).
#[inline(always)]
unsafe fn tile_portable<T: Storage>(
    kc: usize,
    a: &[T],
    lda: usize,
    panel: &[T],
    c: *mut f64,
    ldc: usize,
    (mr, nr): (usize, usize),
) {
    let mut acc = [[0.0f64; 32]; NR];
    for q in 0..kc {
        let col = &a[q * lda..q * lda + mr];
        let bq = &panel[q * NR..q * NR + NR];
        for (accj, bj) in acc.iter_mut().zip(bq) {
            for (s, av) in accj.iter_mut().zip(col) {
                *s += av.widen() * bj.widen();
            }
        }
    }
    for (j, accj) in acc.iter().enumerate().take(nr) {
        for (i, s) in accj.iter().enumerate().take(mr) {
            *c.add(i + j * ldc) -= s;
        }
    }
}

/// Load/store mask of the first `rows` (clamped to 0..=8) of an 8-lane vector.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn mask8(rows: usize) -> u8 {
    if rows >= 8 {
        0xff
    } else {
        ((1u32 << rows) - 1) as u8
    }
}

/// The `f64` AVX-512 tile: 16 rows × 8 columns in 16 accumulators, masked edge tiles.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_avx512_double(
    kc: usize,
    a: *const f64,
    lda: usize,
    panel: *const f64,
    c: *mut f64,
    ldc: usize,
    (mr, nr): (usize, usize),
    ahead: bool,
) {
    use std::arch::x86_64::*;
    let (m0, m1) = (mask8(mr), mask8(mr.saturating_sub(8)));
    let mut lo = [_mm512_setzero_pd(); NR];
    let mut hi = [_mm512_setzero_pd(); NR];
    for q in 0..kc {
        let col = a.add(q * lda);
        let a0 = _mm512_maskz_loadu_pd(m0, col);
        let a1 = _mm512_maskz_loadu_pd(m1, col.add(8));
        if ahead {
            // Prefetches never fault, so the rows past A's end are harmless.
            _mm_prefetch::<_MM_HINT_T0>(col.add(16) as *const i8);
            _mm_prefetch::<_MM_HINT_T0>(col.add(24) as *const i8);
        }
        let bq = panel.add(q * NR);
        for j in 0..NR {
            let bj = _mm512_set1_pd(*bq.add(j));
            lo[j] = _mm512_fmadd_pd(a0, bj, lo[j]);
            hi[j] = _mm512_fmadd_pd(a1, bj, hi[j]);
        }
    }
    for j in 0..nr {
        let cj = c.add(j * ldc);
        _mm512_mask_storeu_pd(cj, m0, _mm512_sub_pd(_mm512_maskz_loadu_pd(m0, cj), lo[j]));
        if m1 != 0 {
            let c1 = _mm512_maskz_loadu_pd(m1, cj.add(8));
            _mm512_mask_storeu_pd(cj.add(8), m1, _mm512_sub_pd(c1, hi[j]));
        }
    }
}

/// The `f32` AVX-512 tile: 32 rows × 8 columns in 16 single-precision accumulators, widened to
/// `f64` when they are subtracted from `C`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_avx512_single(
    kc: usize,
    a: *const f32,
    lda: usize,
    panel: *const f32,
    c: *mut f64,
    ldc: usize,
    (mr, nr): (usize, usize),
    ahead: bool,
) {
    use std::arch::x86_64::*;
    let m16 = |rows: usize| -> u16 { (mask8(rows) as u16) | ((mask8(rows.saturating_sub(8)) as u16) << 8) };
    let (m0, m1) = (m16(mr), m16(mr.saturating_sub(16)));
    let mut lo = [_mm512_setzero_ps(); NR];
    let mut hi = [_mm512_setzero_ps(); NR];
    for q in 0..kc {
        let col = a.add(q * lda);
        let a0 = _mm512_maskz_loadu_ps(m0, col);
        let a1 = _mm512_maskz_loadu_ps(m1, col.add(16));
        if ahead {
            _mm_prefetch::<_MM_HINT_T0>(col.add(32) as *const i8);
            _mm_prefetch::<_MM_HINT_T0>(col.add(48) as *const i8);
        }
        let bq = panel.add(q * NR);
        for j in 0..NR {
            let bj = _mm512_set1_ps(*bq.add(j));
            lo[j] = _mm512_fmadd_ps(a0, bj, lo[j]);
            hi[j] = _mm512_fmadd_ps(a1, bj, hi[j]);
        }
    }
    // Rows 8r..8r+8 of the tile: quarter r of the two accumulators, widened.
    let widen = |v: __m512, upper: bool| -> __m512d {
        let half = if upper {
            _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(v)))
        } else {
            _mm512_castps512_ps256(v)
        };
        _mm512_cvtps_pd(half)
    };
    for j in 0..nr {
        let cj = c.add(j * ldc);
        for (r, part) in
            [(lo[j], false), (lo[j], true), (hi[j], false), (hi[j], true)].into_iter().enumerate()
        {
            let m = mask8(mr.saturating_sub(8 * r));
            if m != 0 {
                let p = cj.add(8 * r);
                _mm512_mask_storeu_pd(
                    p,
                    m,
                    _mm512_sub_pd(_mm512_maskz_loadu_pd(m, p), widen(part.0, part.1)),
                );
            }
        }
    }
}

/// Diagonal-block width of [`solve_lower_thin`].
const NB: usize = 64;

/// Solves `L Z = B` in place for a lower-triangular `L` (`n × n`, column-major, stride `ldl`;
/// only its lower triangle is read) and `B` (`n × k`, column-major, stride `n`). Blocked: each `NB`-wide diagonal block is solved directly, then subtracted from the rows below
/// with [`sub_product`]'s kernel; with `parallel`, column groups of `Z` are solved on separate
/// threads (splitting rows instead, which reads `L` once, measured slower: a synchronisation
/// per block).
pub fn solve_lower_thin(l: &[f64], ldl: usize, n: usize, z: &mut [f64], k: usize, parallel: bool) {
    if n == 0 || k == 0 {
        return;
    }
    assert!(ldl >= n && l.len() >= ldl * (n - 1) + n, "L holds n x n values");
    assert!(z.len() >= n * k, "Z holds n x k values");
    let z = &mut z[..n * k];
    // Column groups are independent solves: one per thread, no synchronisation.
    let groups = if parallel && crate::parallel::inner_parallelism() {
        rayon::current_num_threads().clamp(1, k)
    } else {
        1
    };
    let per = k.div_ceil(groups);
    let solve = |zg: &mut [f64]| {
        let kg = zg.len() / n;
        for b0 in (0..n).step_by(NB) {
            let be = (b0 + NB).min(n);
            solve_diagonal_block(l, ldl, n, zg, b0, be);
            if be < n {
                subtract_solved(l, ldl, n, zg, kg, (b0, be));
            }
        }
    };
    if groups > 1 {
        z.par_chunks_mut(n * per).for_each(solve);
    } else {
        solve(z);
    }
}

/// `Z[s1.., :] −= L[s1.., s0..s1] Z[s0..s1, :]` (the solved rows `s0..s1` are copied out so the
/// product can write the rows below them).
fn subtract_solved(l: &[f64], ldl: usize, n: usize, z: &mut [f64], k: usize, (s0, s1): (usize, usize)) {
    let w = s1 - s0;
    let mut blk = vec![0.0; w * k];
    for (j, col) in z.chunks(n).take(k).enumerate() {
        blk[j * w..(j + 1) * w].copy_from_slice(&col[s0..s1]);
    }
    sub_product(&mut z[s1..], n, &l[s1 + s0 * ldl..], ldl, &blk, w, (n - s1, w, k), false);
}

/// Forward substitution within the diagonal block `b0..be` for every column of `z`.
fn solve_diagonal_block(l: &[f64], ldl: usize, n: usize, z: &mut [f64], b0: usize, be: usize) {
    #[inline(always)]
    fn body(l: &[f64], ldl: usize, n: usize, z: &mut [f64], b0: usize, be: usize) {
        for col in z.chunks_mut(n) {
            for c in b0..be {
                let lc = &l[c * ldl..c * ldl + be];
                let zc = col[c] / lc[c];
                col[c] = zc;
                col[c + 1..be].iter_mut().zip(&lc[c + 1..be]).for_each(|(v, lv)| *v -= lv * zc);
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn wide(l: &[f64], ldl: usize, n: usize, z: &mut [f64], b0: usize, be: usize) {
        body(l, ldl, n, z, b0, be)
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU feature was detected at run time.
        return unsafe { wide(l, ldl, n, z, b0, be) };
    }
    body(l, ldl, n, z, b0, be)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: u64) -> Vec<f64> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect()
    }

    /// Every shape class: edge tiles in rows and columns, inner dimension across a KC block,
    /// more than one parallel task, strides larger than the rows.
    #[test]
    fn sub_product_equals_the_triple_loop() {
        for &(m, p, k, lda, ldc, par) in &[
            (1, 1, 1, 1, 1, false),
            (5, 3, 2, 7, 6, false),
            (16, 256, 8, 16, 16, false),
            (37, 300, 13, 40, 37, true),
            (600, 70, 39, 611, 600, true),
        ] {
            let a = values(lda * p, 1);
            let b = values(p * k + 3, 2);
            let ldb = p;
            let mut c = values(ldc * k, 3);
            let mut want = c.clone();
            for j in 0..k {
                for i in 0..m {
                    let s: f64 = (0..p).map(|q| a[i + q * lda] * b[q + j * ldb]).sum();
                    want[i + j * ldc] -= s;
                }
            }
            let single: Vec<f32> = a.iter().map(|v| *v as f32).collect();
            let mut want32 = c.clone();
            for j in 0..k {
                for i in 0..m {
                    let s: f64 = (0..p).map(|q| single[i + q * lda] as f64 * b[q + j * ldb]).sum();
                    want32[i + j * ldc] -= s;
                }
            }
            let mut c32 = c.clone();
            sub_product(&mut c, ldc, &a, lda, &b, ldb, (m, p, k), par);
            sub_product(&mut c32, ldc, &single, lda, &b, ldb, (m, p, k), par);
            for j in 0..k {
                for i in 0..ldc {
                    let (g, w) = (c[i + j * ldc], want[i + j * ldc]);
                    assert!((g - w).abs() <= 1e-12 * (1.0 + w.abs()), "({m},{p},{k}) [{i},{j}]: {g} vs {w}");
                    // f32: against the f64 product of the rounded values, within the sums'
                    // single-precision rounding.
                    let (g, w) = (c32[i + j * ldc], want32[i + j * ldc]);
                    let scale: f64 =
                        (0..p).map(|q| (single[i.min(m - 1) + q * lda] as f64 * b[q + j * ldb]).abs()).sum();
                    assert!((g - w).abs() <= 1e-6 * (1.0 + scale), "f32 ({m},{p},{k}) [{i},{j}]: {g} vs {w}");
                }
            }
        }
    }

    /// The portable tile (what machines without AVX-512 run) against the AVX-512 ones, on
    /// every edge shape, for both storage types.
    #[test]
    fn portable_tile_equals_the_vector_tiles() {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            let (kc, lda, ldc) = (37, 40, 33);
            let a = values(lda * kc, 6);
            let a32: Vec<f32> = a.iter().map(|v| *v as f32).collect();
            let panel = values(kc * NR, 7);
            let p32: Vec<f32> = panel.iter().map(|v| *v as f32).collect();
            for mr in [1, 7, 8, 9, 16, 17, 31, 32] {
                for nr in [1, 5, 8] {
                    let c0 = values(ldc * NR, 8);
                    let (mut c1, mut c2) = (c0.clone(), c0.clone());
                    if mr <= 16 {
                        unsafe {
                            tile_portable_avx2(kc, &a, lda, &panel, c1.as_mut_ptr(), ldc, (mr, nr));
                            tile_avx512_double(
                                kc,
                                a.as_ptr(),
                                lda,
                                panel.as_ptr(),
                                c2.as_mut_ptr(),
                                ldc,
                                (mr, nr),
                                true,
                            );
                        }
                        assert!(c1.iter().zip(&c2).all(|(x, y)| (x - y).abs() < 1e-13), "f64 {mr}x{nr}");
                    }
                    let (mut c1, mut c2) = (c0.clone(), c0.clone());
                    unsafe {
                        tile_portable(kc, &a32, lda, &p32, c1.as_mut_ptr(), ldc, (mr, nr));
                        let mut c3 = c0.clone();
                        tile_portable_avx2(kc, &a32, lda, &p32, c3.as_mut_ptr(), ldc, (mr, nr));
                        assert!(c1.iter().zip(&c3).all(|(x, y)| (x - y).abs() < 1e-12), "avx2 {mr}x{nr}");
                        tile_avx512_single(
                            kc,
                            a32.as_ptr(),
                            lda,
                            p32.as_ptr(),
                            c2.as_mut_ptr(),
                            ldc,
                            (mr, nr),
                            true,
                        );
                    }
                    assert!(c1.iter().zip(&c2).all(|(x, y)| (x - y).abs() < 1e-5), "f32 {mr}x{nr}");
                    // Only the tile's mr x nr block changed.
                    for j in 0..NR {
                        for i in 0..ldc {
                            if i >= mr || j >= nr {
                                assert_eq!(c2[i + j * ldc], c0[i + j * ldc], "outside the tile");
                            }
                        }
                    }
                }
            }
        }
    }

    /// Subnormal results are flushed in single precision, and `narrow` never stores one.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn single_precision_never_holds_subnormals() {
        assert_eq!(f32::narrow(1e-40), 0.0);
        assert_eq!(f32::narrow(-1e-39), 0.0);
        assert_eq!(f32::narrow(2e-38), 2e-38f32);
        let a = vec![1e-20f32; 64];
        let b = vec![1e-20; 4];
        let mut c = vec![0.0; 64 * 4];
        #[allow(deprecated)]
        let before = unsafe { std::arch::x86_64::_mm_getcsr() };
        sub_product(&mut c, 64, &a, 64, &b, 1, (64, 1, 4), false);
        #[allow(deprecated)]
        let after = unsafe { std::arch::x86_64::_mm_getcsr() };
        // Control bits (rounding, masks, FTZ, DAZ) restored; bits 0-5 are sticky exception flags.
        assert_eq!(before & !0x3f, after & !0x3f, "the caller's MXCSR is restored");
        if std::is_x86_feature_detected!("avx512f") {
            // 1e-20 * 1e-20 = 1e-40 is subnormal in f32: flushed to zero in the f32 kernel.
            assert!(c.iter().all(|v| *v == 0.0), "{:?}", &c[..4]);
        } else {
            // The portable kernel accumulates in f64, where 1e-40 is normal.
            assert!(c.iter().all(|v| (*v + 1e-40).abs() < 1e-46));
        }
    }

    /// The solve reproduces `B` when multiplied back, across block edges and column groups.
    #[test]
    fn solve_lower_thin_inverts_the_product() {
        for &(n, k, ldl, par) in
            &[(1, 1, 1, false), (63, 5, 70, false), (64, 9, 64, true), (200, 39, 213, true)]
        {
            let mut l = values(ldl * n, 4);
            for c in 0..n {
                l[c + c * ldl] = 2.0 + l[c + c * ldl].abs();
                for r in 0..c {
                    l[r + c * ldl] = f64::NAN; // the upper triangle must never be read
                }
            }
            let b = values(n * k, 5);
            let mut z = b.clone();
            solve_lower_thin(&l, ldl, n, &mut z, k, par);
            for j in 0..k {
                for i in 0..n {
                    let back: f64 = (0..=i).map(|q| l[i + q * ldl] * z[q + j * n]).sum();
                    assert!((back - b[i + j * n]).abs() < 1e-12, "n={n} k={k} [{i},{j}]: {back}");
                }
            }
        }
    }
}
