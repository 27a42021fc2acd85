//! The exact GP against independent dense computations (nalgebra), finite differences and
//! from-scratch refits.
use _core::surface::{ExactGp, GpHyper, RawHyper, TrainOptions};
use nalgebra::{DMatrix, DVector};

/// Deterministic pseudo-random points in a box (no RNG crate needed).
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

fn targets(x: &[[f64; 3]]) -> Vec<f64> {
    x.iter().map(|p| (20.0 * p[0]).sin() + p[1] * 3.0 - p[2]).collect()
}

fn hyper() -> GpHyper {
    GpHyper { lengthscale: 0.05, outputscale: 0.8, noise: 0.01, mean: 0.3 }
}

fn dense_k(h: &GpHyper, a: &[[f64; 3]], b: &[[f64; 3]]) -> DMatrix<f64> {
    DMatrix::from_fn(a.len(), b.len(), |i, j| h.k(&a[i], &b[j]))
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-12)
}

#[test]
fn predictions_match_dense_solve() {
    let h = hyper();
    let x = points(60, 1);
    let y = targets(&x);
    let q = points(25, 2);
    let gp = ExactGp::fit(&x, &y, h).unwrap();
    let (mean, var) = gp.predict(&q).unwrap();
    let a = dense_k(&h, &x, &x) + DMatrix::identity(60, 60) * h.noise;
    let ks = dense_k(&h, &x, &q);
    let yc = DVector::from_iterator(60, y.iter().map(|v| v - h.mean));
    let chol = a.cholesky().unwrap();
    let alpha = chol.solve(&yc);
    let kinv_ks = chol.solve(&ks);
    for j in 0..q.len() {
        let m = h.mean + ks.column(j).dot(&alpha);
        let v = h.outputscale - ks.column(j).dot(&kinv_ks.column(j));
        assert!((mean[j] - m).abs() < 1e-9, "mean {j}: {} vs {m}", mean[j]);
        assert!((var[j] - v).abs() < 1e-9, "var {j}: {} vs {v}", var[j]);
    }
    // Mean at training points via the O(n) identity equals direct prediction.
    let direct = gp.predict_mean(&x).unwrap();
    for (a, b) in gp.mean_at_training_points().iter().zip(&direct) {
        assert!((a - b).abs() < 1e-9);
    }
    // LML against the dense formula.
    let lml = -0.5 * yc.dot(&alpha)
        - chol.l().diagonal().map(|d| d.ln()).sum()
        - 30.0 * (2.0 * std::f64::consts::PI).ln();
    assert!(rel(gp.log_marginal_likelihood(), lml) < 1e-10);
}

#[test]
fn mean_gradient_matches_finite_differences() {
    let x = points(40, 3);
    let gp = ExactGp::fit(&x, &targets(&x), hyper()).unwrap();
    let q = points(5, 4);
    let g = gp.mean_gradient(&q).unwrap();
    let e = 1e-6;
    for (p, gi) in q.iter().zip(&g) {
        for d in 0..3 {
            let (mut a, mut b) = (*p, *p);
            a[d] += e;
            b[d] -= e;
            let fd = (gp.predict_mean(&[a]).unwrap()[0] - gp.predict_mean(&[b]).unwrap()[0]) / (2.0 * e);
            assert!((fd - gi[d]).abs() < 1e-5 * (1.0 + fd.abs()), "{fd} vs {}", gi[d]);
        }
    }
}

#[test]
fn lml_gradient_matches_central_differences() {
    let x = points(50, 5);
    let y = targets(&x);
    let raw = hyper().to_raw();
    let gp = ExactGp::fit(&x, &y, raw.to_hyper()).unwrap();
    let (_, g) = gp.lml_and_grad();
    let p = raw.to_array();
    for d in 0..4 {
        let e = 1e-5;
        let (mut a, mut b) = (p, p);
        a[d] += e;
        b[d] -= e;
        let la = ExactGp::fit(&x, &y, RawHyper::from_array(a).to_hyper()).unwrap().log_marginal_likelihood();
        let lb = ExactGp::fit(&x, &y, RawHyper::from_array(b).to_hyper()).unwrap().log_marginal_likelihood();
        let fd = (la - lb) / (2.0 * e);
        assert!((fd - g[d]).abs() < 1e-5 * (1.0 + fd.abs()), "param {d}: fd {fd} vs analytic {}", g[d]);
    }
}

#[test]
fn adam_first_step_and_descent() {
    let x = points(40, 6);
    let y = targets(&x);
    let init = GpHyper::default();
    // One Adam step moves every raw parameter by lr against its gradient's sign (m̂/√v̂ = ±1).
    let gp0 = ExactGp::fit(&x, &y, init).unwrap();
    let (_, g) = gp0.lml_and_grad();
    let opts = TrainOptions { epochs: 1, ..Default::default() };
    let (_, rep) = ExactGp::train(&x, &y, init, opts).unwrap();
    let p1 = rep.hyper.to_raw().to_array();
    for d in 0..4 {
        let expect = -0.1 * (-g[d]).signum();
        assert!((p1[d] - expect).abs() < 1e-6, "param {d}: {} vs {expect}", p1[d]);
    }
    let (gp, rep) = ExactGp::train(&x, &y, init, TrainOptions { epochs: 60, ..Default::default() }).unwrap();
    let last = -gp.log_marginal_likelihood() / 40.0;
    assert!(last < rep.losses[0] - 0.1, "loss {} -> {last}", rep.losses[0]);
}

#[test]
fn incremental_equals_from_scratch() {
    let h = hyper();
    let x0 = points(300, 7);
    let y0 = targets(&x0);
    let grid = points(200, 8);
    let mut gp = ExactGp::fit(&x0, &y0, h).unwrap();
    gp.set_variance_grid(&grid).unwrap();
    // Several touches: append a few, remove a few (including early indices and duplicates).
    for t in 0..4u64 {
        let xn = points(5, 100 + t);
        gp.append(&xn, &targets(&xn)).unwrap();
        gp.remove(&[3 + t as usize, 150, 40, 40, gp.len() - 2]).unwrap();
    }
    let scratch = {
        let mut s = ExactGp::fit(gp.inputs(), gp.targets(), h).unwrap();
        s.set_variance_grid(&grid).unwrap();
        s
    };
    assert_eq!(gp.len(), 300 + 4 * 5 - 4 * 4);
    let (li, ls) = (gp.cholesky_factor(), scratch.cholesky_factor());
    for j in 0..gp.len() {
        for i in j..gp.len() {
            assert!((li[(i, j)] - ls[(i, j)]).abs() <= 1e-8 * ls[(j, j)], "L[{i},{j}]");
        }
    }
    let (vi, vs) = (gp.grid_variance().unwrap(), scratch.grid_variance().unwrap());
    let direct = scratch.predict_variance(&grid).unwrap();
    for ((a, b), c) in vi.iter().zip(&vs).zip(&direct) {
        assert!(rel(*a, *b) < 1e-8 && rel(*b, *c) < 1e-8, "{a} {b} {c}");
    }
    let (mi, ms) = (gp.grid_mean().unwrap(), scratch.predict_mean(&grid).unwrap());
    for (a, b) in mi.iter().zip(&ms) {
        assert!(rel(*a, *b) < 1e-8);
    }
    let q = points(20, 9);
    for (a, b) in gp.predict_mean(&q).unwrap().iter().zip(&scratch.predict_mean(&q).unwrap()) {
        assert!(rel(*a, *b) < 1e-8);
    }
    assert!(rel(gp.log_marginal_likelihood(), scratch.log_marginal_likelihood()) < 1e-8);
}

#[test]
fn degenerate_inputs() {
    let h = hyper();
    // No points: the prior.
    let mut gp = ExactGp::fit(&[], &[], h).unwrap();
    let (m, v) = gp.predict(&[[0.0; 3]]).unwrap();
    assert_eq!((m[0], v[0]), (h.mean, h.outputscale));
    assert!(ExactGp::train(&[], &[], h, TrainOptions::default()).is_err());
    // Growing from empty and shrinking back to empty.
    gp.set_variance_grid(&[[0.0; 3], [1.0, 0.0, 0.0]]).unwrap();
    gp.append(&[[0.0; 3]], &[1.0]).unwrap();
    gp.append(&[[0.01, 0.0, 0.0]], &[1.0]).unwrap();
    gp.remove(&[0, 1]).unwrap();
    assert!(gp.is_empty());
    assert!((gp.grid_variance().unwrap()[0] - h.outputscale).abs() < 1e-12);
    // One point: closed form.
    let gp = ExactGp::fit(&[[0.0; 3]], &[1.3], h).unwrap();
    let m = gp.predict_mean(&[[0.0; 3]]).unwrap()[0];
    let expect = h.mean + h.outputscale / (h.outputscale + h.noise) * (1.3 - h.mean);
    assert!((m - expect).abs() < 1e-12);
    // Duplicate and collinear points: the noise keeps K + s^2 I positive definite.
    let dup = vec![[0.1, 0.1, 0.1]; 30];
    assert!(ExactGp::fit(&dup, &[0.5; 30], h).is_ok());
    let line: Vec<[f64; 3]> = (0..50).map(|i| [i as f64 * 1e-4, 0.0, 0.0]).collect();
    assert!(ExactGp::fit(&line, &[1.0; 50], h).is_ok());
    // NaN and shape errors.
    assert!(ExactGp::fit(&[[f64::NAN, 0.0, 0.0]], &[1.0], h).is_err());
    assert!(ExactGp::fit(&[[0.0; 3]], &[f64::INFINITY], h).is_err());
    assert!(ExactGp::fit(&[[0.0; 3]], &[1.0, 2.0], h).is_err());
    assert!(ExactGp::fit(&[[0.0; 3]], &[1.0], GpHyper { lengthscale: -1.0, ..h }).is_err());
    let mut gp = ExactGp::fit(&[[0.0; 3]], &[1.0], h).unwrap();
    assert!(gp.remove(&[1]).is_err());
    assert!(gp.append(&[[f64::NAN; 3]], &[0.0]).is_err());
    assert!(gp.predict_mean(&[[f64::NAN; 3]]).is_err());
}

#[test]
fn mean_on_grid_matches_pointwise() {
    use _core::surface::Grid3;
    let x = points(80, 11);
    let gp = ExactGp::fit(&x, &targets(&x), hyper()).unwrap();
    let grid = Grid3 { origin: [-0.01, 0.0, 0.02], spacing: [0.02, 0.015, 0.01], dims: [7, 5, 4] };
    let fast = gp.mean_on_grid(&grid);
    let slow = gp.predict_mean(&grid.points()).unwrap();
    for (a, b) in fast.iter().zip(&slow) {
        assert!((a - b).abs() < 1e-10, "{a} vs {b}");
    }
}

#[test]
fn lazy_update_equals_from_scratch() {
    let h = hyper();
    let x0 = points(300, 17);
    let y0 = targets(&x0);
    let grid = points(150, 18);
    let mut gp = ExactGp::fit(&x0, &y0, h).unwrap();
    gp.set_variance_grid(&grid).unwrap();
    // Touches that cancel early, middle and just-appended points while appending new ones.
    for t in 0..6u64 {
        let xn = points(7, 200 + t);
        let n = gp.len();
        gp.update(&[t as usize, 120 + t as usize, 120 + t as usize, n - 1], &xn, &targets(&xn)).unwrap();
    }
    assert_eq!(gp.len(), 300 + 6 * 7 - 6 * 3);
    assert_eq!(gp.factor_len(), gp.len() + 2 * 6 * 3);
    let mut scratch = ExactGp::fit(gp.inputs(), gp.targets(), h).unwrap();
    scratch.set_variance_grid(&grid).unwrap();
    let (vi, vs) = (gp.grid_variance().unwrap(), scratch.grid_variance().unwrap());
    let direct = gp.predict_variance(&grid).unwrap();
    for ((a, b), c) in vi.iter().zip(&vs).zip(&direct) {
        assert!((a - b).abs() < 1e-9 && (c - b).abs() < 1e-9, "{a} {b} {c}");
    }
    let (mi, ms) = (gp.grid_mean().unwrap(), scratch.predict_mean(&grid).unwrap());
    for (a, b) in mi.iter().zip(&ms) {
        assert!((a - b).abs() < 1e-9, "{a} {b}");
    }
    let q = points(30, 19);
    let (ga, gb) = (gp.mean_gradient(&q).unwrap(), scratch.mean_gradient(&q).unwrap());
    for (a, b) in ga.iter().zip(&gb) {
        assert!((0..3).all(|d| (a[d] - b[d]).abs() < 1e-7 * (1.0 + b[d].abs())));
    }
    for (a, b) in gp.mean_at_training_points().iter().zip(&scratch.mean_at_training_points()) {
        assert!((a - b).abs() < 1e-9);
    }
    assert!(rel(gp.log_marginal_likelihood(), scratch.log_marginal_likelihood()) < 1e-10);
    // An exact Givens removal afterwards compacts and still agrees.
    gp.remove(&[0, 5]).unwrap();
    assert_eq!(gp.factor_len(), gp.len());
    let s2 = ExactGp::fit(gp.inputs(), gp.targets(), h).unwrap();
    for (a, b) in gp.predict_variance(&grid).unwrap().iter().zip(&s2.predict_variance(&grid).unwrap()) {
        assert!((a - b).abs() < 1e-9);
    }
    // Removing everything gives the prior; bad indices are errors.
    assert!(gp.update(&[gp.len()], &[], &[]).is_err());
    let all: Vec<usize> = (0..gp.len()).collect();
    gp.update(&all, &[], &[]).unwrap();
    assert!(gp.is_empty());
    assert!(gp.grid_variance().unwrap().iter().all(|v| (v - h.outputscale).abs() < 1e-12));
}

#[test]
fn single_precision_cache_follows_touches_within_its_rounding() {
    use _core::surface::CachePrecision;
    let h = hyper();
    let x0 = points(300, 27);
    let grid = points(200, 28);
    let (mut single, mut double) =
        (ExactGp::fit(&x0, &targets(&x0), h).unwrap(), ExactGp::fit(&x0, &targets(&x0), h).unwrap());
    single.set_variance_grid_with(&grid, CachePrecision::Single).unwrap();
    double.set_variance_grid(&grid).unwrap();
    assert_eq!(single.variance_grid_precision(), Some(CachePrecision::Single));
    // A fresh cache: the sums of squares come from the unrounded rows, so both agree to f64.
    for (a, b) in single.grid_variance().unwrap().iter().zip(&double.grid_variance().unwrap()) {
        assert!((a - b).abs() < 1e-12, "{a} {b}");
    }
    for t in 0..6u64 {
        let xn = points(9, 300 + t);
        let del = [t as usize, 100 + t as usize];
        single.update(&del, &xn, &targets(&xn)).unwrap();
        double.update(&del, &xn, &targets(&xn)).unwrap();
    }
    single.remove(&[2, 50]).unwrap();
    double.remove(&[2, 50]).unwrap();
    let exact = double.predict_variance(&grid).unwrap();
    let (vs, vd) = (single.grid_variance().unwrap(), double.grid_variance().unwrap());
    let worst = vs.iter().zip(&exact).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-6 * h.outputscale, "single-precision cache off by {worst}");
    // ... but not to f64 rounding (else the test would not be exercising the f32 path).
    assert!(worst > 1e-12, "{worst}");
    for (a, b) in vd.iter().zip(&exact) {
        assert!((a - b).abs() < 1e-9);
    }
    // A refit (here: new hyper-parameters) keeps the precision.
    single.set_hyper(GpHyper { lengthscale: 0.06, ..h }).unwrap();
    assert_eq!(single.variance_grid_precision(), Some(CachePrecision::Single));
}

#[test]
fn assign_from_is_a_clone_that_keeps_the_memory() {
    use _core::surface::CachePrecision;
    let h = hyper();
    let grid = points(150, 41);
    let mut prior = ExactGp::fit(&[], &[], h).unwrap();
    prior.set_variance_grid_with(&grid, CachePrecision::Single).unwrap();
    // A used GP: many more points than the prior it is reset to, a removal, another precision.
    let mut used = prior.clone();
    for t in 0..5u64 {
        let xn = points(20, 500 + t);
        used.append(&xn, &targets(&xn)).unwrap();
    }
    used.remove(&[3]).unwrap();
    used.assign_from(&prior);
    let mut fresh = prior.clone();
    assert_eq!(used.len(), 0);
    for t in 0..4u64 {
        let xn = points(7, 700 + t);
        used.append(&xn, &targets(&xn)).unwrap();
        fresh.append(&xn, &targets(&xn)).unwrap();
        // Bit for bit: the same arithmetic on the same numbers, only the allocations differ.
        assert_eq!(used.grid_variance().unwrap(), fresh.grid_variance().unwrap());
        assert_eq!(used.predict_mean(&grid).unwrap(), fresh.predict_mean(&grid).unwrap());
    }
    assert_eq!(used.inputs(), fresh.inputs());
    // A double-precision GP assigned from a single-precision one takes its precision.
    let mut double = ExactGp::fit(&points(30, 9), &targets(&points(30, 9)), h).unwrap();
    double.set_variance_grid(&grid).unwrap();
    double.assign_from(&prior);
    assert_eq!(double.variance_grid_precision(), Some(CachePrecision::Single));
    assert_eq!(double.grid_variance().unwrap(), prior.grid_variance().unwrap());
}

/// A product grid kept as the kernel's per-axis factors (no `V`) follows every kind of update as
/// a `V` cache does, and both equal a direct prediction: appends, lazy removals with cancelling
/// rows, a Givens removal, new hyper-parameters (a refit), and the grid mean.
#[test]
fn a_factored_product_grid_follows_every_update_exactly() {
    let h = hyper();
    let axes = [
        (0..6).map(|i| -0.02 + 0.045 * i as f64).collect::<Vec<_>>(),
        (0..5).map(|i| 0.0 + 0.04 * i as f64).collect::<Vec<_>>(),
        (0..7).map(|i| -0.01 + 0.02 * i as f64).collect::<Vec<_>>(),
    ];
    // The same cells as an explicit list, x slowest and z fastest.
    let mut cells = Vec::new();
    for &x in &axes[0] {
        for &y in &axes[1] {
            for &z in &axes[2] {
                cells.push([x, y, z]);
            }
        }
    }
    let x0 = points(40, 61);
    let mut factored = ExactGp::fit(&x0, &targets(&x0), h).unwrap();
    factored.set_variance_product_grid([&axes[0], &axes[1], &axes[2]]).unwrap();
    assert_eq!(factored.variance_grid_points().unwrap(), &cells[..]);
    let mut rows = ExactGp::fit(&x0, &targets(&x0), h).unwrap();
    rows.set_variance_grid(&cells).unwrap();
    let check = |a: &ExactGp, b: &ExactGp, what: &str| {
        let direct = a.predict_variance(&cells).unwrap();
        let (va, vb) = (a.grid_variance().unwrap(), b.grid_variance().unwrap());
        for ((p, q), d) in va.iter().zip(&vb).zip(&direct) {
            assert!((p - d).abs() < 1e-10 && (q - d).abs() < 1e-10, "{what}: {p} {q} vs direct {d}");
        }
        let (ma, md) = (a.grid_mean().unwrap(), a.predict_mean(&cells).unwrap());
        for (p, d) in ma.iter().zip(&md) {
            assert!((p - d).abs() < 1e-9, "{what}: mean {p} vs direct {d}");
        }
    };
    check(&factored, &rows, "fresh");
    for t in 0..5u64 {
        let xn = points(6, 900 + t);
        factored.append(&xn, &targets(&xn)).unwrap();
        rows.append(&xn, &targets(&xn)).unwrap();
        check(&factored, &rows, "append");
    }
    for t in 0..3u64 {
        let xn = points(4, 950 + t);
        let del = [t as usize, 20 + t as usize, factored.len() - 1];
        factored.update(&del, &xn, &targets(&xn)).unwrap();
        rows.update(&del, &xn, &targets(&xn)).unwrap();
        check(&factored, &rows, "lazy removal");
    }
    factored.remove(&[1, 7]).unwrap();
    rows.remove(&[1, 7]).unwrap();
    check(&factored, &rows, "Givens removal");
    let h2 = GpHyper { lengthscale: 0.07, ..h };
    factored.set_hyper(h2).unwrap();
    rows.set_hyper(h2).unwrap();
    check(&factored, &rows, "new hyper-parameters");
    // Far fewer stored values than the cells it covers is the point; a clone keeps working.
    let mut copy = ExactGp::fit(&[], &[], h2).unwrap();
    copy.set_variance_product_grid([&axes[0], &axes[1], &axes[2]]).unwrap();
    copy.assign_from(&factored);
    let xn = points(5, 990);
    copy.append(&xn, &targets(&xn)).unwrap();
    rows.append(&xn, &targets(&xn)).unwrap();
    check(&copy, &rows, "assigned, then appended");
    // Bad axes are errors that name what is valid.
    let empty: [f64; 0] = [];
    let err = factored.set_variance_product_grid([&axes[0], &empty, &axes[2]]).unwrap_err();
    assert!(err.to_string().contains("axis 1 is empty"), "{err}");
    assert!(factored.set_variance_product_grid([&axes[0], &[f64::NAN], &axes[2]]).is_err());
}
