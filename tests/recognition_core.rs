//! Recognition core on real YCB meshes: Alg. 1 ratios, descriptor invariance, scaled registration.
mod common;

use std::time::Instant;

use _core::geometry::TriMesh;
use _core::recognition::augment::{AugmentParams, Augmenter};
use _core::recognition::descriptor::{descriptors, sample_triplets, triplet_descriptor};
use _core::recognition::oriented_registration::{
    register_oriented, OrientedTarget, DEFAULT_NORMAL_WEIGHT, ORIENTED_GRID_CELLS,
};
use _core::recognition::registration::{register, register_candidates, ModelCloud, RegistrationParams};
use _core::rng::Rng;
use nalgebra::{Isometry3, Point3, Translation3, Vector3};

#[test]
fn expand_and_erosion_take_exact_fractions_of_a_ycb_mesh() {
    let m = common::ycb().load("025_mug").unwrap();
    let aug = Augmenter::new(&m.mesh).unwrap();
    let g = aug.graph();
    let v = g.len();
    let mut rng = Rng::new(11);
    for m_anchors in [3usize, 4, 5] {
        let anchors: Vec<u32> = (0..m_anchors).map(|_| rng.below(v) as u32).collect();
        let s = g.expand(&anchors, 0.6, &mut rng);
        assert_eq!(s.len(), (0.6 * v as f64).round() as usize);
        let mut u = s.clone();
        u.sort_unstable();
        u.dedup();
        assert_eq!(u.len(), s.len(), "expanded vertices are distinct");
        assert!(anchors.iter().all(|a| s.contains(a)), "anchors are expanded first");
        let a2: Vec<u32> = (0..4).map(|_| s[rng.below(s.len())]).collect();
        let kept = g.erode(&s, &a2, 0.4, &mut rng);
        assert_eq!(kept.len(), s.len() - (0.4 * s.len() as f64).round() as usize);
        assert!(a2.iter().all(|a| !kept.contains(a)), "erosion anchors are removed");
        assert!(kept.iter().all(|k| u.binary_search(k).is_ok()));
    }
}

#[test]
fn samples_are_partial_rotated_and_fast() {
    let m = common::ycb().load("011_banana").unwrap();
    let aug = Augmenter::new(&m.mesh).unwrap();
    let p = AugmentParams::default();
    let mut rng = Rng::new(3);
    let t0 = Instant::now();
    let n = 200;
    for _ in 0..n {
        let c = aug.sample(&p, &mut rng).unwrap();
        assert_eq!(c.points.len(), 512);
        assert!(c.normals.iter().all(|n| (n.norm() - 1.0).abs() < 1e-9));
    }
    let per_min = n as f64 / t0.elapsed().as_secs_f64() * 60.0;
    eprintln!("Alg. 1 samples per minute (one core, test profile): {per_min:.0}");
    // A partial sample covers less than the full model: its extent along the model's axes is
    // smaller for most draws (here checked unrotated against the full extent).
    let q = AugmentParams { rotate: false, ..AugmentParams::default() };
    let full = AugmentParams { rotate: false, partial: false, ..AugmentParams::default() };
    let ext = |c: &_core::recognition::OrientedCloud| {
        let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
        for p in &c.points {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        (hi - lo).norm()
    };
    let fe = ext(&aug.sample(&full, &mut rng).unwrap());
    let smaller = (0..20).filter(|_| ext(&aug.sample(&q, &mut rng).unwrap()) < 0.98 * fe).count();
    assert!(smaller >= 12, "{smaller} of 20 partial samples smaller than the full model");
}

fn random_motion(rng: &mut Rng) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(rng.normal(), rng.normal(), rng.normal()), rng.rotation())
}

#[test]
fn descriptors_are_invariant_to_rigid_motions() {
    let m = common::ycb().load("037_scissors").unwrap();
    let aug = Augmenter::new(&m.mesh).unwrap();
    let mut rng = Rng::new(8);
    let c = aug.sample(&AugmentParams::default(), &mut rng).unwrap();
    let t = sample_triplets(0, c.points.len(), 8, &mut rng);
    assert_eq!(t.len(), 4096);
    let d0 = descriptors(&c.points, &c.normals, &t, false).unwrap();
    for _ in 0..5 {
        let g = random_motion(&mut rng);
        let p: Vec<Point3<f64>> = c.points.iter().map(|p| g * p).collect();
        let n: Vec<Vector3<f64>> = c.normals.iter().map(|n| g.rotation * n).collect();
        let d = descriptors(&p, &n, &t, false).unwrap();
        let err = d0.iter().zip(&d).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(err < 1e-5, "max change under a rigid motion {err}");
    }
    // Scale invariance only with the option on.
    let p2: Vec<Point3<f64>> = c.points.iter().map(|p| Point3::from(p.coords * 1.7)).collect();
    let a = descriptors(&c.points, &c.normals, &t, true).unwrap();
    let b = descriptors(&p2, &c.normals, &t, true).unwrap();
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5));
    let b2 = descriptors(&p2, &c.normals, &t, false).unwrap();
    assert!(d0.iter().zip(&b2).any(|(x, y)| (x - y).abs() > 1e-3));
    // A mirror changes normal/side relations only through the orientation of the normals; a
    // genuinely different triangle changes the numbers.
    let q = triplet_descriptor([c.points[0], c.points[1], c.points[2]], [c.normals[0]; 3], false);
    let r = triplet_descriptor([c.points[0], c.points[1], c.points[3]], [c.normals[0]; 3], false);
    assert!(q.iter().zip(&r).any(|(x, y)| (x - y).abs() > 1e-6));
}

#[test]
fn registration_recovers_a_known_transform_and_scale() {
    let lib = common::ycb();
    let m = lib.load("035_power_drill").unwrap();
    let target = ModelCloud::from_mesh(&m.mesh, 4000).unwrap();
    let aug = Augmenter::new(&m.mesh).unwrap();
    let mut rng = Rng::new(21);
    let params = RegistrationParams::default();
    let mut ok = 0;
    let trials = 8;
    for _ in 0..trials {
        // A partial, unrotated sample in the object frame, then moved by g and scaled by 1/s.
        let c = aug
            .sample(&AugmentParams { rotate: false, n_points: 256, ..AugmentParams::default() }, &mut rng)
            .unwrap();
        let g = random_motion(&mut rng);
        let s_true = rng.uniform_range(0.9, 1.1);
        let src: Vec<Point3<f64>> = c.points.iter().map(|p| g * Point3::from(p.coords / s_true)).collect();
        let t0 = Instant::now();
        let r = register(&src, &target, &params).unwrap();
        let dt = t0.elapsed();
        // The recovered map sends every source point back to its original object-frame point.
        let err =
            src.iter().zip(&c.points).map(|(p, q)| (r.transform.apply(p) - q).norm()).fold(0.0, f64::max);
        eprintln!(
            "loss {:.3e} scale {:.4} (true {:.4}) max error {:.4} m in {dt:?}",
            r.loss, r.transform.scale, s_true, err
        );
        if err < 0.01 && (r.transform.scale - s_true).abs() < 0.02 {
            ok += 1;
        }
    }
    // Measured 6 of 8 with the default parameters (docs/recognition.md); a regression fails here.
    assert!(ok >= 4, "{ok} of {trials} recovered");
}

#[test]
fn registration_candidates_are_the_refined_poses_best_first() {
    // A sparse cloud (12 points) fits several poses: every refined candidate comes back, its
    // loss the Eq. 1 loss of its own transform, sorted, and the first is `register`'s answer.
    let lib = common::ycb();
    let m = lib.load("051_large_clamp").unwrap();
    let target = ModelCloud::from_mesh(&m.mesh, 4000).unwrap();
    let aug = Augmenter::new(&m.mesh).unwrap();
    let mut rng = Rng::new(5);
    let c = aug.sample(&AugmentParams { n_points: 12, ..AugmentParams::default() }, &mut rng).unwrap();
    let params = RegistrationParams { refine: 4, ..RegistrationParams::default() };
    let all = register_candidates(&c.points, &target, &params).unwrap();
    assert_eq!(all.len(), 4);
    for w in all.windows(2) {
        assert!(w[0].loss <= w[1].loss, "not sorted: {} > {}", w[0].loss, w[1].loss);
    }
    for r in &all {
        assert!((target.loss(&c.points, &r.transform) - r.loss).abs() <= 1e-15);
    }
    let best = register(&c.points, &target, &params).unwrap();
    assert_eq!(best.loss, all[0].loss);
    assert_eq!(best.transform.matrix(), all[0].transform.matrix());
    assert!(register_candidates(&c.points[..2], &target, &params).is_err());
}

#[test]
fn the_right_model_has_the_lowest_loss() {
    let lib = common::ycb();
    let ids = ["025_mug", "011_banana", "043_phillips_screwdriver", "024_bowl", "033_spatula"];
    let models: Vec<_> = ids.iter().map(|i| lib.load(i).unwrap()).collect();
    let targets: Vec<ModelCloud> =
        models.iter().map(|m| ModelCloud::from_mesh(&m.mesh, 4000).unwrap()).collect();
    let mut rng = Rng::new(4);
    for (k, m) in models.iter().enumerate() {
        let aug = Augmenter::new(&m.mesh).unwrap();
        let c = aug.sample(&AugmentParams { n_points: 200, ..AugmentParams::default() }, &mut rng).unwrap();
        let losses: Vec<f64> = targets
            .iter()
            .map(|t| register(&c.points, t, &RegistrationParams::default()).unwrap().loss)
            .collect();
        let best = (0..ids.len()).min_by(|&a, &b| losses[a].total_cmp(&losses[b])).unwrap();
        assert_eq!(best, k, "{}: losses {losses:?}", ids[k]);
    }
}

#[test]
fn oriented_registration_puts_one_sided_contacts_on_the_face_they_touched() {
    // Contacts on one face of a thin plate, normals out of it: for points alone the opposite face
    // fits as well (the contacts then face into the plate), so only the normals decide. Every
    // candidate must be rigid, its loss its own transform's, sorted; the best maps each contact
    // onto a face (z = ±h) whose outward normal is the contact's. The plate is symmetric, so
    // either face will do, as long as normal and face agree.
    let half = Vector3::new(0.05, 0.03, 0.002);
    let mesh = TriMesh::cuboid(half);
    let target = OrientedTarget::from_mesh(&mesh, 4000, DEFAULT_NORMAL_WEIGHT).unwrap();
    let points_only = ModelCloud::from_mesh(&mesh, 4000).unwrap();
    let mut rng = Rng::new(3);
    let params = RegistrationParams { refine: 4, ..RegistrationParams::default() };
    let mut inward_by_points = 0;
    for _ in 0..8 {
        let g = random_motion(&mut rng);
        let top: Vec<Point3<f64>> = (0..12)
            .map(|_| Point3::new(rng.uniform_range(-0.04, 0.04), rng.uniform_range(-0.02, 0.02), half.z))
            .collect();
        let pts: Vec<Point3<f64>> = top.iter().map(|p| g * p).collect();
        let nrm: Vec<Vector3<f64>> = top.iter().map(|_| g.rotation * Vector3::z()).collect();
        let all = register_oriented(&pts, &nrm, &target, &params, false).unwrap();
        assert_eq!(all.len(), 4);
        for w in all.windows(2) {
            assert!(w[0].loss <= w[1].loss, "not sorted: {} > {}", w[0].loss, w[1].loss);
        }
        for r in &all {
            assert_eq!(r.transform.scale, 1.0);
            assert!((target.loss(&pts, &nrm, &r.transform.isometry) - r.loss).abs() <= 1e-15);
        }
        let best = all[0].transform.isometry;
        for (p, n) in pts.iter().zip(&nrm) {
            let (q, m) = (best * p, best * n);
            assert!(
                (q.z.abs() - half.z).abs() < 5e-4,
                "a contact mapped to z = {} (faces at ±{})",
                q.z,
                half.z
            );
            assert!(m.z * q.z.signum() > 0.99, "a contact at z = {} with its normal mapped to {m:?}", q.z);
        }
        // the model's 4,000 samples lie ~1.5 mm apart: the residual is that spacing, not a tilt
        assert!(all[0].loss < 1e-6, "loss {}", all[0].loss);
        // points alone: where its contacts land, does the face's outward normal oppose theirs?
        let a = register(&pts, &points_only, &params).unwrap().transform;
        let (q, m) = (a.apply(&pts[0]), a.isometry * nrm[0]);
        inward_by_points += usize::from(m.z * q.z.signum() < 0.0);
    }
    // measured: 3 of the 8 registrations on points alone put the contacts on the other face
    assert!(inward_by_points >= 1, "points alone never chose the wrong face; the test shows nothing");
}

#[test]
fn oriented_registration_recovers_sparse_contacts_more_often_than_points_alone() {
    // 12 contacts of a partial sample of the large clamp, with their normals, moved rigidly: the
    // pose counts as recovered when the contacts land within 3 mm (mean) of where they came from.
    let m = common::ycb().load("051_large_clamp").unwrap();
    let points_only = ModelCloud::from_mesh(&m.mesh, 4000).unwrap();
    let oriented = OrientedTarget::from_mesh(&m.mesh, 4000, DEFAULT_NORMAL_WEIGHT).unwrap();
    let aug = Augmenter::new(&m.mesh).unwrap();
    let mut rng = Rng::new(11);
    let params = RegistrationParams::default();
    let (mut by_points, mut by_normals, trials) = (0, 0, 12);
    for _ in 0..trials {
        let c = aug
            .sample(&AugmentParams { rotate: false, n_points: 12, ..AugmentParams::default() }, &mut rng)
            .unwrap();
        let g = random_motion(&mut rng);
        let src: Vec<Point3<f64>> = c.points.iter().map(|p| g * p).collect();
        let nrm: Vec<Vector3<f64>> = c.normals.iter().map(|n| g.rotation * n).collect();
        let err = |f: &dyn Fn(&Point3<f64>) -> Point3<f64>| {
            src.iter().zip(&c.points).map(|(p, q)| (f(p) - q).norm()).sum::<f64>() / src.len() as f64
        };
        let a = register(&src, &points_only, &params).unwrap().transform;
        let b = register_oriented(&src, &nrm, &oriented, &params, false).unwrap()[0].transform;
        let (ea, eb) = (err(&|p| a.apply(p)), err(&|p| b.apply(p)));
        eprintln!("mean error: points alone {:.1} mm, with normals {:.1} mm", 1e3 * ea, 1e3 * eb);
        by_points += usize::from(ea < 3e-3);
        by_normals += usize::from(eb < 3e-3);
    }
    eprintln!("recovered: points alone {by_points}, with normals {by_normals} of {trials}");
    // measured: 4 of 12 with normals, none by points alone (many 12-point patches stay ambiguous)
    assert!(by_normals > by_points, "with normals {by_normals}, points alone {by_points} of {trials}");
    assert!(by_normals >= 3, "with normals only {by_normals} of {trials}");
}

#[test]
fn oriented_registration_refuses_what_it_cannot_use() {
    let target =
        OrientedTarget::from_mesh(&TriMesh::cuboid(Vector3::new(0.05, 0.03, 0.01)), 500, 0.01).unwrap();
    let p = vec![Point3::new(0.0, 0.0, 0.01), Point3::new(0.01, 0.0, 0.01), Point3::new(0.0, 0.01, 0.01)];
    let n = vec![Vector3::z(); 3];
    let params = RegistrationParams::default();
    assert!(register_oriented(&p, &n, &target, &params, false).is_ok());
    let msg =
        |r: _core::Result<Vec<_core::recognition::registration::Registration>>| r.unwrap_err().to_string();
    assert!(msg(register_oriented(&p, &n[..2], &target, &params, false)).contains("one normal per point"));
    assert!(msg(register_oriented(&p[..2], &n[..2], &target, &params, false)).contains("at least 3"));
    let zero = vec![Vector3::z(), Vector3::zeros(), Vector3::z()];
    assert!(msg(register_oriented(&p, &zero, &target, &params, false)).contains("non-zero"));
    assert!(OrientedTarget::from_parts(p.clone(), n.clone(), 0.0).is_err());
    assert!(OrientedTarget::from_parts(p.clone(), n[..1].to_vec(), 0.01).is_err());
}

#[test]
fn the_oriented_grid_is_an_upper_bound_within_a_cell_and_a_bin() {
    // The pruning stages' look-up returns a real model point, so its 6-D distance is never below
    // the exact nearest's; and by the triangle inequality it exceeds it by at most twice the
    // distance from the query to its cell centre and bin direction: half a cell diagonal in
    // position plus w times the 26 bins' largest chord (0.48) in normal.
    let m = common::ycb().load("051_large_clamp").unwrap();
    let target = OrientedTarget::from_mesh(&m.mesh, 4000, DEFAULT_NORMAL_WEIGHT).unwrap();
    let pts = target.points();
    let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
    let c = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64;
    let radius = pts.iter().map(|p| (p.coords - c).norm()).fold(0.0, f64::max);
    for p in pts {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    let ext = hi - lo + Vector3::repeat(2.0 * (0.15 * radius + 1e-3));
    let h = (ext.x * ext.y * ext.z / ORIENTED_GRID_CELLS as f64).cbrt();
    let slack = 2.0 * ((0.5 * 3f64.sqrt() * h).powi(2) + (DEFAULT_NORMAL_WEIGHT * 0.48).powi(2)).sqrt();
    let mut rng = Rng::new(9);
    let mut worst: f64 = 0.0;
    for i in (0..pts.len()).step_by(37) {
        let q = pts[i] + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 2e-3;
        let n =
            (target.normals()[i] + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.2).normalize();
        let (_, exact) = target.nearest(&q, &n);
        let (_, approx) = target.nearest_approx(&q, &n);
        assert!(approx >= exact - 1e-15, "the grid's point is closer than the nearest: {approx} < {exact}");
        assert!(
            approx.sqrt() <= exact.sqrt() + slack + 1e-12,
            "{} > {} + {slack}",
            approx.sqrt(),
            exact.sqrt()
        );
        worst = worst.max(approx.sqrt() - exact.sqrt());
    }
    eprintln!("cell {:.1} mm, bound {:.1} mm, worst excess {:.1} mm", 1e3 * h, 1e3 * slack, 1e3 * worst);
}
