//! Timings of the GP at the environment's scale (n = 2000 training points, a 16³ = 4096-point
//! variance grid, touches of k = 31 new points that remove r = 8 early points): a touch's
//! incremental update against a full refit. Run: `cargo bench --bench gp_touch`.
use _core::surface::{ExactGp, GpHyper};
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

fn main() {
    let h = GpHyper { lengthscale: 0.02, outputscale: 0.25, noise: 0.01, mean: 0.5 };
    let x = points(2000, 1);
    let y: Vec<f64> = x.iter().map(|p| p[0] * 5.0).collect();
    let grid: Vec<[f64; 3]> = (0..4096)
        .map(|i| [(i % 16) as f64 / 75.0, ((i / 16) % 16) as f64 / 100.0, (i / 256) as f64 / 150.0])
        .collect();
    let (mut fits, mut grids) = (Vec::new(), Vec::new());
    let mut gp = ExactGp::fit(&x, &y, h).unwrap();
    for _ in 0..3 {
        let t = Instant::now();
        gp = ExactGp::fit(&x, &y, h).unwrap();
        fits.push(t.elapsed());
        let t = Instant::now();
        gp.set_variance_grid(&grid).unwrap();
        grids.push(t.elapsed());
    }
    let (fit, attach) = (median(fits), median(grids));
    println!("full refit n=2000: factor {fit:?} + 4096-grid V = L^-1 K {attach:?} = {:?}", fit + attach);
    let (mut tu, mut tg) = (Vec::new(), Vec::new());
    for t in 0..10u64 {
        let xn = points(31, 100 + t);
        let del: Vec<usize> = (0..8).map(|i| 3 + 40 * i + t as usize).collect();
        let yn = vec![0.0; 31];
        let t0 = Instant::now();
        gp.update(&del, &xn, &yn).unwrap();
        tg.push(t0.elapsed());
        let _ = gp.grid_variance().unwrap();
        // The same touch without a variance grid: the factor update alone.
        let mut nogrid = ExactGp::fit(&x, &y, h).unwrap();
        let t0 = Instant::now();
        nogrid.update(&del, &xn, &yn).unwrap();
        tu.push(t0.elapsed());
    }
    let (touch_f, touch_g) = (median(tu), median(tg));
    println!(
        "touch k=31 new + r=8 removed: factor only {touch_f:?} ({:.1}% of the factor refit); \
         factor + grid {touch_g:?} ({:.1}% of refit + grid)",
        100.0 * touch_f.as_secs_f64() / fit.as_secs_f64(),
        100.0 * touch_g.as_secs_f64() / (fit + attach).as_secs_f64()
    );
    println!("factor rows after 10 touches: {} for {} live points", gp.factor_len(), gp.len());
    let t = Instant::now();
    let (_, _g) = gp.lml_and_grad();
    println!("lml + gradient: {:?}", t.elapsed());
    let q = points(16384, 3);
    let t = Instant::now();
    let _ = gp.mean_gradient(&q).unwrap();
    println!("mean gradient at 16384 points: {:?}", t.elapsed());
}
