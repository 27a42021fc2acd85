//! Recognition core on real YCB meshes: Alg. 1 ratios, descriptor invariance, scaled registration.
mod common;

use std::time::Instant;

use _core::recognition::augment::{AugmentParams, Augmenter};
use _core::recognition::descriptor::{descriptors, sample_triplets, triplet_descriptor};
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
