//! Why [`_core::surface::vector_state`] exists: a kernel sum (the GP's inner loop: 16,000 queries x
//! 1,636 points of `exp`) on the rayon workers, before and after a parallel faer product, and
//! after clearing the vector registers' upper halves.
//! Run: `cargo bench --bench vector_state`.
use std::time::Instant;

use _core::surface::vector_state::settle;
use faer::{Accum, Mat, Par};
use rayon::prelude::*;

fn kernel_sum(x: &[[f64; 3]], q: &[[f64; 3]]) -> f64 {
    let t = Instant::now();
    let s: f64 = q
        .par_iter()
        .map(|p| {
            x.iter()
                .map(|xi| {
                    let d2 = (0..3).map(|d| (p[d] - xi[d]).powi(2)).sum::<f64>();
                    (-0.5 * d2 / (0.0075f64 * 0.0075)).exp()
                })
                .sum::<f64>()
        })
        .sum();
    std::hint::black_box(s);
    t.elapsed().as_secs_f64() * 1e3
}

fn main() {
    let wave = |i: usize, a: f64, b: f64, c: f64| {
        let t = i as f64;
        [(t * a).sin() * 0.05, (t * b).cos() * 0.05, (t * c).sin() * 0.05]
    };
    let x: Vec<[f64; 3]> = (0..1636).map(|i| wave(i, 0.37, 0.11, 0.07)).collect();
    let q: Vec<[f64; 3]> = (0..16_000).map(|i| wave(i, 0.13, 0.17, 0.19)).collect();
    let fresh = kernel_sum(&x, &q);
    let a = Mat::<f64>::from_fn(1500, 1500, |i, j| ((i * 7 + j * 3) % 11) as f64);
    let mut c = Mat::<f64>::zeros(1500, 1500);
    let par = Par::rayon(0);
    faer::linalg::matmul::matmul(c.as_mut(), Accum::Replace, a.as_ref(), a.as_ref(), 1.0, par);
    let dirty = kernel_sum(&x, &q);
    settle(par);
    let settled = kernel_sum(&x, &q);
    println!(
        "kernel sum on rayon workers (ms): fresh {fresh:.0}, after a parallel faer matmul {dirty:.0} \
         ({:.1}x slower), after vector_state::settle {settled:.0}",
        dirty / fresh
    );
}
