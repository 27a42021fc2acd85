//! The touch's two thin products against faer's general routines on the same operands, at the
//! environment's scale: the factor extension `L⁻¹ B` (`n = 2000`, `k = 39` columns) and the
//! variance-cache extension `C − Vᵀ Z` (`m = 4096`, `n = 2000`, `k = 39`).
//! Run: `cargo bench --bench thin_products`.
use _core::surface::thin_products::{solve_lower_thin, sub_product};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, MatMut, MatRef, Par};
use std::time::{Duration, Instant};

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

/// Best of `reps` runs, each after evicting the caches (the env's touches find the factor
/// and the cache cold: physics and everything else run between two touches).
fn best(reps: usize, mut f: impl FnMut()) -> Duration {
    let mut junk = vec![0u8; 256 << 20];
    (0..reps)
        .map(|r| {
            junk.iter_mut().step_by(64).for_each(|b| *b = b.wrapping_add(r as u8));
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .min()
        .unwrap()
}

fn main() {
    let (n, m, k) = (2000, 4096, 39);
    let ld = n + 516;
    let mut l = values(ld * n, 1);
    for c in 0..n {
        l[c + c * ld] = 20.0 + l[c + c * ld].abs();
    }
    let b = values(n * k, 2);
    let lr = MatRef::from_column_major_slice_with_stride(&l[..], n, n, ld);
    let gf = 1e-9 * (n * n * k) as f64;
    for (name, par) in [("1 thread", false), ("2 threads", true)] {
        let faer = best(20, || {
            let mut z = b.clone();
            let rhs = MatMut::from_column_major_slice_mut(&mut z[..], n, k);
            solve_lower_triangular_in_place(lr, rhs, if par { Par::rayon(0) } else { Par::Seq });
        });
        let ours = best(20, || {
            let mut z = b.clone();
            solve_lower_thin(&l, ld, n, &mut z, k, par);
        });
        println!(
            "L^-1 B, n={n} k={k}, {name}: faer {faer:?} ({:.1} GFLOP/s), thin {ours:?} ({:.1} GFLOP/s)",
            gf / faer.as_secs_f64(),
            gf / ours.as_secs_f64()
        );
    }
    let v = values(m * n, 3);
    let v32: Vec<f32> = v.iter().map(|x| *x as f32).collect();
    // The env's touches: k = 3..36 rows (most cancel removed grid points), n ≈ 1,600.
    for (n, k) in [(n, k), (1600, 15), (1600, 5)] {
        let z = values(n * k, 4);
        let c0 = values(m * k, 5);
        let gf = 2e-9 * (m * n * k) as f64;
        for (name, par) in [("1 thread", false), ("2 threads", true)] {
            let faer = best(20, || {
                let mut c = c0.clone();
                let dst = MatMut::from_column_major_slice_mut(&mut c[..], m, k);
                let a = MatRef::from_column_major_slice(&v[..m * n], m, n);
                let zr = MatRef::from_column_major_slice(&z[..], n, k);
                faer::linalg::matmul::matmul(
                    dst,
                    Accum::Add,
                    a,
                    zr,
                    -1.0,
                    if par { Par::rayon(0) } else { Par::Seq },
                );
            });
            let ours = best(20, || {
                let mut c = c0.clone();
                sub_product(&mut c, m, &v, m, &z, n, (m, n, k), par);
            });
            let single = best(20, || {
                let mut c = c0.clone();
                sub_product(&mut c, m, &v32, m, &z, n, (m, n, k), par);
            });
            println!(
            "C - V^T Z, m={m} n={n} k={k}, {name}: faer {faer:?} ({:.1} GFLOP/s), thin {ours:?} ({:.1} GFLOP/s), \
             thin with V in f32 {single:?} ({:.1} GFLOP/s)",
            gf / faer.as_secs_f64(),
            gf / ours.as_secs_f64(),
            gf / single.as_secs_f64()
        );
        }
    }
}
