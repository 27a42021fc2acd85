//! Timings of the GP at the environment's scale. Run with
//! `cargo test --release --test surface_timing -- --ignored --nocapture`.
use _core::surface::{ExactGp, GpHyper};
use std::time::Instant;

fn points(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n).map(|_| [next() * 0.2, next() * 0.15, next() * 0.1]).collect()
}

#[test]
#[ignore]
fn gp_timings_n2000() {
    let h = GpHyper { lengthscale: 0.02, outputscale: 0.7, noise: 0.01, mean: 0.5 };
    let x = points(2000, 1);
    let y: Vec<f64> = x.iter().map(|p| p[0] * 5.0).collect();
    let grid: Vec<[f64; 3]> = (0..4096)
        .map(|i| [(i % 16) as f64 / 75.0, ((i / 16) % 16) as f64 / 100.0, (i / 256) as f64 / 150.0])
        .collect();
    let t = Instant::now();
    let mut gp = ExactGp::fit(&x, &y, h).unwrap();
    let fit = t.elapsed();
    let t = Instant::now();
    gp.set_variance_grid(&grid).unwrap();
    println!("fit n=2000: {fit:?}; attach 4096-grid (V = L^-1 K): {:?}", t.elapsed());
    let t = Instant::now();
    let _ = gp.alpha();
    println!("alpha back-solve: {:?}", t.elapsed());
    for (label, del) in
        [("tail", [1990usize, 1995, 1999]), ("middle", [1000, 1200, 1400]), ("head", [5, 10, 20])]
    {
        let xn = points(5, 7);
        let t = Instant::now();
        gp.append(&xn, &[1.0; 5]).unwrap();
        let ta = t.elapsed();
        let t = Instant::now();
        gp.remove(&del).unwrap();
        let tr = t.elapsed();
        let t = Instant::now();
        let v = gp.grid_variance().unwrap();
        let tv = t.elapsed();
        println!("append k=5 (+grid): {ta:?}; remove 3 at {label} (+grid): {tr:?}; grid variance read: {tv:?} ({})", v[0]);
    }
    let t = Instant::now();
    let (_, _g) = gp.lml_and_grad();
    println!("lml + gradient: {:?}", t.elapsed());
    let q = points(16384, 3);
    let t = Instant::now();
    let _ = gp.mean_gradient(&q).unwrap();
    println!("mean gradient at 16384 points: {:?}", t.elapsed());
}
