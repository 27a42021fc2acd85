//! Timings of the GP at the environment's scale (n = 2000 training points, a 16³ = 4096-point
//! variance grid, touches of k = 31 new points that remove r = 8 early points): a touch's
//! incremental update against a full refit, with the variance cache in f64 and in f32 (the env's).
//! Run: `cargo bench --bench gp_touch`.
use _core::surface::{CachePrecision, ExactGp, GpHyper};
use std::time::{Duration, Instant};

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

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

/// Ten touches of k = 31 new + r = 8 removed points, in a row as the env makes them (so the
/// factor and the cache are as warm, or cold, as between two env steps): their median time.
fn touches(gp: &mut ExactGp) -> Duration {
    let mut times = Vec::new();
    for t in 0..10u64 {
        let xn = points(31, 100 + t);
        let del: Vec<usize> = (0..8).map(|i| 3 + 40 * i + t as usize).collect();
        let t0 = Instant::now();
        gp.update(&del, &xn, &vec![0.0; 31]).unwrap();
        let _ = gp.grid_variance();
        times.push(t0.elapsed());
    }
    median(times)
}

fn main() {
    let h = GpHyper { lengthscale: 0.02, outputscale: 0.25, noise: 0.01, mean: 0.5 };
    let x = points(2000, 1);
    let y: Vec<f64> = x.iter().map(|p| p[0] * 5.0).collect();
    let grid: Vec<[f64; 3]> = (0..4096)
        .map(|i| [(i % 16) as f64 / 75.0, ((i / 16) % 16) as f64 / 100.0, (i / 256) as f64 / 150.0])
        .collect();
    let (mut fits, mut grids) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        let t = Instant::now();
        let mut gp = ExactGp::fit(&x, &y, h).unwrap();
        fits.push(t.elapsed());
        let t = Instant::now();
        gp.set_variance_grid(&grid).unwrap();
        grids.push(t.elapsed());
    }
    let (fit, attach) = (median(fits), median(grids));
    let refit = fit + attach;
    println!("full refit n=2000: factor {fit:?} + 4096-grid V = L^-1 K {attach:?} = {refit:?}");
    let pct = |d: Duration, of: Duration| 100.0 * d.as_secs_f64() / of.as_secs_f64();
    let factor_only = touches(&mut ExactGp::fit(&x, &y, h).unwrap());
    println!(
        "touch k=31 new + r=8 removed, factor only: {factor_only:?} ({:.1}% of the factor refit)",
        pct(factor_only, fit)
    );
    let mut last = None;
    for precision in [CachePrecision::Double, CachePrecision::Single] {
        let mut gp = ExactGp::fit(&x, &y, h).unwrap();
        gp.set_variance_grid_with(&grid, precision).unwrap();
        let t = touches(&mut gp);
        println!("  factor + grid, {precision:?} cache: {t:?} ({:.1}% of refit + grid)", pct(t, refit));
        last = Some(gp);
    }
    let gp = last.unwrap();
    println!("factor rows after 10 touches: {} for {} live points", gp.factor_len(), gp.len());
    let t = Instant::now();
    let (_, _g) = gp.lml_and_grad();
    println!("lml + gradient: {:?}", t.elapsed());
    let q = points(16384, 3);
    let t = Instant::now();
    let _ = gp.mean_gradient(&q).unwrap();
    println!("mean gradient at 16384 points: {:?}", t.elapsed());
}
