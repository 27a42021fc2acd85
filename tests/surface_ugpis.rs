//! uGPIS (Section III-B) and the GPIS baseline on a sphere: training-set construction,
//! Eq. 5, surfaces on the right radius, incremental == from scratch, degenerate input.
use _core::surface::{ExactGp, ExtractOptions, Gpis, GpisParams, PointKind, Sheet, Ugpis, UgpisParams};
use std::collections::HashMap;

const R: f64 = 0.05;

/// `n` near-uniform points on the sphere of radius `r` (Fibonacci lattice) and their normals.
fn sphere(n: usize, r: f64, phase: f64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let ga = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut p = Vec::new();
    let mut nrm = Vec::new();
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let s = (1.0 - z * z).sqrt();
        let t = ga * i as f64 + phase;
        let u = [s * t.cos(), s * t.sin(), z];
        p.push(u.map(|v| v * r));
        nrm.push(u);
    }
    (p, nrm)
}

fn fast(mut p: UgpisParams) -> UgpisParams {
    p.train_epochs = 0;
    p.extract = ExtractOptions { resolution: 32, n_points: 1500, project: true, seed: 1 };
    p
}

fn closed(faces: &[[u32; 3]]) -> bool {
    let mut e: HashMap<(u32, u32), i32> = HashMap::new();
    for f in faces {
        for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
            *e.entry((a, b)).or_default() += 1;
        }
    }
    e.iter().all(|(&(a, b), &c)| c == 1 && e.get(&(b, a)) == Some(&1))
}

fn d2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|d| (a[d] - b[d]).powi(2)).sum()
}

#[test]
fn training_set_follows_section_3b() {
    let (c, n) = sphere(120, R, 0.0);
    let free: Vec<[f64; 3]> =
        c.iter().zip(&n).step_by(3).map(|(p, u)| [0, 1, 2].map(|d| p[d] + 0.02 * u[d])).collect();
    let m = Ugpis::fit(&c, &free, fast(UgpisParams::default())).unwrap();
    let (lo, hi) = m.bounds();
    // d_U = 1/10 of each axis of the contacts' AABB: 11^3 grid points.
    assert_eq!(m.grid().len(), 1331);
    assert!((lo[0] + R).abs() < 1e-3 && (hi[2] - R).abs() < 1e-3);
    let d = m.removal_distance();
    assert!((d - (hi[0] - lo[0]) / 10.0).abs() < 1e-3 * R);
    let obs: Vec<[f64; 3]> = c.iter().chain(&free).copied().collect();
    let kept: Vec<u32> =
        m.kinds().iter().filter_map(|k| if let PointKind::Grid(g) = k { Some(*g) } else { None }).collect();
    for (gi, g) in m.grid().iter().enumerate() {
        let near = obs.iter().any(|o| d2(o, g) < d * d);
        assert_eq!(kept.contains(&(gi as u32)), !near, "grid point {gi}");
    }
    // Targets: 1 on O, 0 on V, u on U.
    for (k, y) in m.kinds().iter().zip(m.gp().targets()) {
        let want = match k {
            PointKind::Occupied => 1.0,
            PointKind::Void => 0.0,
            PointKind::Grid(_) => 0.5,
        };
        assert_eq!(*y, want);
    }
    // Eq. 5 from an independent evaluation of f* at the training points.
    let f = m.gp().predict_mean(m.gp().inputs()).unwrap();
    let (mn, mx) = f.iter().fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    assert!((m.iso_level() - (0.05 * mn + 0.95 * mx)).abs() < 1e-9);
}

#[test]
fn ugpis_surface_lies_on_the_sphere() {
    let (c, _) = sphere(300, R, 0.0);
    let params = UgpisParams { lengthscale: Some(0.012), ..fast(UgpisParams::default()) };
    let m = Ugpis::fit(&c, &[], params).unwrap();
    let s = m.reconstruct().unwrap();
    assert!(!s.mesh.faces.is_empty() && closed(&s.mesh.faces));
    assert_eq!(s.points.len(), 1500);
    // The c-level set is a shell around the contact sheet, within 1.5 lengthscales of R.
    let h = 0.012;
    for p in &s.points {
        let r = d2(p, &[0.0; 3]).sqrt();
        assert!((r - R).abs() < 1.5 * h, "point at radius {r}");
    }
    // Projection puts points on the level set; normals are unit.
    let f = m.occupancy(&s.points).unwrap();
    // Projection moves points towards the level set. Eq. 5's level (0.95 of the range) sits
    // near the ridge of f, where the gradient is small, so we only claim 2% of the range [0.5, 1].
    let mut err: Vec<f64> = f.iter().map(|v| (v - s.level).abs()).collect();
    err.sort_by(f64::total_cmp);
    let (p95, worst) = (err[err.len() * 95 / 100], err[err.len() - 1]);
    assert!(p95 < 0.01 && worst < 0.04, "|f - c|: 95% {p95}, max {worst}");
    assert!(s.normals.iter().all(|n| ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-9));
    // Normals are -grad f: f decreases along them.
    let step: Vec<[f64; 3]> =
        s.points.iter().zip(&s.normals).map(|(p, n)| [0, 1, 2].map(|d| p[d] + 1e-4 * n[d])).collect();
    let fs = m.occupancy(&step).unwrap();
    assert!(f.iter().zip(&fs).all(|(a, b)| b < a));
}

#[test]
fn incremental_observations_equal_refit() {
    let (c, n) = sphere(200, R, 0.3);
    let bounds = Some(([-0.06; 3], [0.06; 3]));
    let params = UgpisParams { bounds, ..fast(UgpisParams::default()) };
    let free: Vec<[f64; 3]> = c.iter().zip(&n).map(|(p, u)| [0, 1, 2].map(|d| p[d] + 0.01 * u[d])).collect();
    let mut inc = Ugpis::fit(&c[..100], &free[..100], params).unwrap();
    for t in 0..5 {
        let r = 100 + 20 * t..120 + 20 * t;
        inc.add_observations(&c[r.clone()], &free[r]).unwrap();
    }
    let scratch = Ugpis::fit(&c, &free, params).unwrap();
    assert_eq!(inc.gp().len(), scratch.gp().len());
    let q: Vec<[f64; 3]> = sphere(50, 0.045, 1.0).0;
    let (mi, vi) = inc.gp().predict(&q).unwrap();
    let (ms, vs) = scratch.gp().predict(&q).unwrap();
    for j in 0..q.len() {
        assert!((mi[j] - ms[j]).abs() <= 1e-8 * ms[j].abs().max(1e-3), "mean {j}");
        assert!((vi[j] - vs[j]).abs() <= 1e-8 * vs[j].abs().max(1e-3), "var {j}");
    }
    // Same model as refitting the final training set directly.
    let refit = ExactGp::fit(inc.gp().inputs(), inc.gp().targets(), inc.gp().hyper()).unwrap();
    assert!(
        (refit.log_marginal_likelihood() - inc.gp().log_marginal_likelihood()).abs()
            < 1e-8 * refit.log_marginal_likelihood().abs()
    );
}

#[test]
fn gpis_baseline_recovers_the_sphere() {
    let (c, n) = sphere(150, R, 0.0);
    let params = GpisParams {
        train_epochs: 0,
        extract: ExtractOptions { resolution: 32, n_points: 500, project: true, seed: 2 },
        lengthscale: Some(0.03),
        ..Default::default()
    };
    let g = Gpis::fit(&c, &n, params).unwrap();
    let s = g.reconstruct().unwrap();
    assert!(closed(&s.mesh.faces));
    for v in &s.mesh.vertices {
        let r = d2(v, &[0.0; 3]).sqrt();
        assert!((r - R).abs() < 0.1 * R, "vertex at radius {r}");
    }
    // Outward normals (inside-positive field).
    for (p, nn) in s.points.iter().zip(&s.normals) {
        assert!(p[0] * nn[0] + p[1] * nn[1] + p[2] * nn[2] > 0.0);
    }
    assert!(s.mesh.signed_volume() > 0.0);
    // Bad input.
    assert!(Gpis::fit(&c, &n[..10], params).is_err());
    assert!(Gpis::fit(&c[..1], &[[0.0; 3]], params).is_err());
    assert!(Gpis::fit(&[], &[], params).is_err());
}

#[test]
fn degenerate_observations() {
    let p = fast(UgpisParams::default());
    assert!(Ugpis::fit(&[], &[], p).is_err());
    assert!(Ugpis::fit(&[[f64::NAN, 0.0, 0.0]], &[], p).is_err());
    assert!(Ugpis::fit(&[[0.0; 3]], &[], UgpisParams { u: 1.5, ..p }).is_err());
    // One contact: a small blob around it.
    let one = Ugpis::fit(&[[0.1, 0.2, 0.3]], &[], p).unwrap();
    let s = one.reconstruct().unwrap();
    assert!(s.points.iter().all(|q| d2(q, &[0.1, 0.2, 0.3]).sqrt() < 2e-3));
    // Collinear and duplicate contacts still give a 3-D grid and a fit.
    let line: Vec<[f64; 3]> = (0..20).map(|i| [i as f64 * 0.005, 0.0, 0.0]).collect();
    let m = Ugpis::fit(&line, &[], p).unwrap();
    assert_eq!(m.grid().len(), 1331);
    assert!(!m.reconstruct().unwrap().mesh.faces.is_empty());
    let dup = vec![[0.0, 0.0, 0.01]; 10];
    assert!(Ugpis::fit(&dup, &[], p).unwrap().reconstruct().is_ok());
    // Incremental with nothing or with NaN.
    let mut m = Ugpis::fit(&line, &[], p).unwrap();
    assert!(m.add_observations(&[], &[]).is_ok());
    assert!(m.add_observations(&[[f64::INFINITY; 3]], &[]).is_err());
    // Training on tiny data works and keeps the GPyTorch noise bound.
    let t = Ugpis::fit(&line, &[], UgpisParams { train_epochs: 5, ..p }).unwrap();
    assert!(t.gp().hyper().noise > 1e-4);
}

/// The share of `normals` pointing away from the sphere's centre (the object's outside).
fn outward_share(points: &[[f64; 3]], normals: &[[f64; 3]]) -> f64 {
    let out =
        points.iter().zip(normals).filter(|(p, n)| (0..3).map(|d| p[d] * n[d]).sum::<f64>() > 0.0).count();
    out as f64 / points.len() as f64
}

/// Contacts on the sphere, each with the probe's path out along its normal as free space (a probe
/// of radius 5 mm: centres from 5 to 35 mm off the surface), as a poke senses them.
fn poked_sphere(n: usize) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let (c, nrm) = sphere(n, R, 0.3);
    let free = c
        .iter()
        .zip(&nrm)
        .flat_map(|(p, u)| (0..7).map(move |k| [0, 1, 2].map(|d| p[d] + (0.005 + 0.005 * k as f64) * u[d])))
        .collect();
    (c, free)
}

#[test]
fn the_void_facing_sheet_drops_the_inner_sheet_and_bubble_flanks() {
    // Dense (a shell with an inner sheet) and sparse (a bubble around each contact) observations.
    for n in [200, 16] {
        let (c, free) = poked_sphere(n);
        let m = Ugpis::fit(&c, &free, fast(UgpisParams::default())).unwrap();
        let opts = m.params().extract;
        let both = m.reconstruct_sheet(&opts, Sheet::Both).unwrap();
        let void = m.reconstruct_sheet(&opts, Sheet::FacingVoid).unwrap();
        // The mesh is the paper's surface either way; only the upsampled cloud differs.
        assert_eq!(both.mesh, void.mesh);
        assert_eq!(void.points.len(), opts.n_points);
        let (ob, ov) =
            (outward_share(&both.points, &both.normals), outward_share(&void.points, &void.normals));
        assert!(ob < 0.8, "{n} contacts: the whole shell has inward normals too ({ob:.2} outward)");
        assert!(ov > 0.95, "{n} contacts: the void-facing sheet points outward ({ov:.3})");
        // faces_void is Sheet::FacingVoid's test, checked here against the GP directly.
        let l = m.gp().hyper().lengthscale;
        let flags = m.faces_void(&both.points, &both.normals).unwrap();
        let out: Vec<[f64; 3]> =
            both.points.iter().zip(&both.normals).map(|(p, q)| [0, 1, 2].map(|d| p[d] + l * q[d])).collect();
        let f = m.gp().predict_mean(&out).unwrap();
        assert!(flags.iter().zip(&f).all(|(k, v)| *k == (*v < 0.25)));
    }
    // Without free space nothing faces void: the whole surface is sampled.
    let (c, _) = sphere(200, R, 0.0);
    let m = Ugpis::fit(&c, &[], fast(UgpisParams::default())).unwrap();
    let opts = m.params().extract;
    assert_eq!(
        m.reconstruct_sheet(&opts, Sheet::Both).unwrap(),
        m.reconstruct_sheet(&opts, Sheet::FacingVoid).unwrap()
    );
}

#[test]
fn sheet_names_parse_and_bad_ones_name_the_valid() {
    assert_eq!(Sheet::parse("void").unwrap(), Sheet::FacingVoid);
    assert_eq!(Sheet::parse("both").unwrap(), Sheet::Both);
    let e = Sheet::parse("outer").unwrap_err().to_string();
    assert!(e.contains("\"both\"") && e.contains("\"void\""), "{e}");
}
