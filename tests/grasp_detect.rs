//! Grasp detection (Alg. 2) on analytic shapes and hand-built contacts.
use std::f64::consts::FRAC_PI_3;
use std::time::Instant;

use _core::geometry::sampling::sample_surface;
use _core::geometry::TriMesh;
use _core::grasp::{
    antipodal, detect, mass_distribution_ok, quality_ok, soft_contact_ok, DetectParams, GraspCloud, Obb,
};
use _core::rng::Rng;
use nalgebra::{Point3, Vector3};

fn cloud_of(mesh: &TriMesh, n: usize, seed: u64) -> GraspCloud {
    let (p, nn) = sample_surface(mesh, n, &mut Rng::new(seed));
    GraspCloud::new(p, nn).unwrap()
}

#[test]
fn a_box_gives_antipodal_grasps_across_opposite_faces_only() {
    // 6 × 4 × 3 cm box: every pair of opposite faces fits in the gripper
    let mesh = TriMesh::cuboid(Vector3::new(0.03, 0.02, 0.015));
    let cloud = cloud_of(&mesh, 4000, 1);
    let grasps = detect(&cloud, None, &DetectParams::default()).unwrap();
    assert!(grasps.len() > 50, "only {} grasps", grasps.len());
    assert!(grasps[0].score > 0.97, "best score {}", grasps[0].score);
    for w in grasps.windows(2) {
        assert!(w[0].score >= w[1].score, "sorted best first");
    }
    for g in &grasps {
        // the contacts lie on opposite faces (antiparallel normals), never across an edge
        let [n1, n2] = g.contact_normals;
        assert!(n1.dot(&n2) < -0.9, "contacts on adjacent faces: {n1:?} {n2:?}");
        assert!(g.score >= 0.5 && g.alpha < FRAC_PI_3 && g.beta < FRAC_PI_3);
        // the approach axis is the face normal at the interest point, an axis of the box
        let x = g.pose.rotation * Vector3::x();
        assert!(x.abs().max() > 0.999, "approach {x:?}");
    }
    // both the 4 cm and the 6 cm spans are grasped
    let spans: Vec<f64> = grasps.iter().map(|g| (g.contacts[0] - g.contacts[1]).norm()).collect();
    assert!(spans.iter().any(|s| (s - 0.04).abs() < 0.005));
    assert!(spans.iter().any(|s| (s - 0.06).abs() < 0.005));
}

#[test]
fn a_box_larger_than_the_opening_gives_no_grasp_across_it() {
    // 30 cm square slab, 2 cm thick: only grasps across the thickness (from the rim) are possible
    let mesh = TriMesh::cuboid(Vector3::new(0.15, 0.15, 0.01));
    let cloud = cloud_of(&mesh, 8000, 2);
    let grasps = detect(&cloud, None, &DetectParams::default()).unwrap();
    assert!(!grasps.is_empty());
    for g in &grasps {
        let span = (g.contacts[0] - g.contacts[1]).norm();
        assert!(span < 0.03, "a span of {span} m cannot fit");
        assert!(g.contact_normals[0].z.abs() > 0.9);
    }
}

#[test]
fn a_cylinder_is_grasped_across_its_axis() {
    let mesh = TriMesh::cylinder(0.025, 0.06, 64).unwrap();
    let cloud = cloud_of(&mesh, 6000, 3);
    let grasps = detect(&cloud, None, &DetectParams::default()).unwrap();
    assert!(grasps.len() > 30, "only {} grasps", grasps.len());
    let across = grasps.iter().filter(|g| g.contact_normals[0].z.abs() < 0.1).count();
    assert!(across > 20);
    assert!(grasps[0].score > 0.95, "best {}", grasps[0].score);
    for g in &grasps {
        // contacts both on the side or both on the caps, never one across the rim edge
        let [n1, n2] = g.contact_normals;
        let side = n1.z.abs() < 0.2 && n2.z.abs() < 0.2;
        let caps = n1.z.abs() > 0.98 && n2.z.abs() > 0.98;
        assert!(side || caps, "{n1:?} {n2:?}");
    }
}

#[test]
fn score_and_criteria_on_hand_built_contacts() {
    let e1 = Point3::new(0.0, 0.03, 0.0);
    let e2 = Point3::new(0.0, -0.03, 0.0);
    let a = antipodal(&e1, &Vector3::y(), &e2, &(-Vector3::y())).unwrap();
    assert!((a.score - 1.0).abs() < 1e-12 && a.alpha.abs() < 1e-6 && a.beta.abs() < 1e-6);
    // tilt both normals by 40°: s = cos²40° ≈ 0.587 passes; by 50°: α < π/3 but s ≈ 0.41 fails
    let tilt = |deg: f64, s: f64| Vector3::new(deg.to_radians().sin(), s * deg.to_radians().cos(), 0.0);
    let a = antipodal(&e1, &tilt(40.0, 1.0), &e2, &tilt(40.0, -1.0)).unwrap();
    assert!((a.score - 40f64.to_radians().cos().powi(2)).abs() < 1e-9);
    assert!(quality_ok(&a, 0.5, FRAC_PI_3));
    let a = antipodal(&e1, &tilt(50.0, 1.0), &e2, &tilt(50.0, -1.0)).unwrap();
    assert!(a.alpha < FRAC_PI_3 && !quality_ok(&a, 0.5, FRAC_PI_3));
    // one perfect contact and one at 62°: s ≈ 0.47 fails; at 59°: s ≈ 0.515 passes
    let a = antipodal(&e1, &Vector3::y(), &e2, &tilt(62.0, -1.0)).unwrap();
    assert!(!quality_ok(&a, 0.5, FRAC_PI_3));
    let a = antipodal(&e1, &Vector3::y(), &e2, &tilt(59.0, -1.0)).unwrap();
    assert!(quality_ok(&a, 0.5, FRAC_PI_3));
    // ... and the angle bound alone: s ≥ 0.3 allowed, but β = 62° ≥ π/3 still fails
    let a = antipodal(&e1, &Vector3::y(), &e2, &tilt(62.0, -1.0)).unwrap();
    assert!(a.score > 0.3 && !quality_ok(&a, 0.3, FRAC_PI_3));
    // inward-facing (flipped) normals score negatively and fail
    let a = antipodal(&e1, &(-Vector3::y()), &e2, &Vector3::y()).unwrap();
    assert!(a.score > 0.99 && !quality_ok(&a, 0.5, FRAC_PI_3) || a.score < 0.0);
    assert!(antipodal(&e1, &Vector3::y(), &e1, &Vector3::y()).is_none());

    // soft contact: gravity -z, closing axis y
    let g = Vector3::new(0.0, 0.0, -9.81);
    let mid = Point3::origin();
    // com 8 cm along x (the approach axis): torque axis g × (E_m − C) ∥ y → discarded
    assert!(!soft_contact_ok(&mid, &Point3::new(0.08, 0.0, 0.0), &g, &Vector3::y(), 0.05, FRAC_PI_3));
    // the same lever arm within 5 cm passes
    assert!(soft_contact_ok(&mid, &Point3::new(0.04, 0.0, 0.0), &g, &Vector3::y(), 0.05, FRAC_PI_3));
    // com 8 cm along y (the closing axis): torque ∥ x ⟂ y → passes
    assert!(soft_contact_ok(&mid, &Point3::new(0.0, 0.08, 0.0), &g, &Vector3::y(), 0.05, FRAC_PI_3));
    // com straight below: no torque → passes
    assert!(soft_contact_ok(&mid, &Point3::new(0.0, 0.0, -0.1), &g, &Vector3::y(), 0.05, FRAC_PI_3));

    // mass distribution: a 20 cm rod along x, split by planes normal to x
    let rod: Vec<Point3<f64>> = (0..=40)
        .flat_map(|i| [-0.01, 0.01].map(move |y| Point3::new(-0.1 + 0.005 * i as f64, y, 0.005 * y.signum())))
        .collect();
    let obb = Obb::from_points(&rod).unwrap();
    assert!(mass_distribution_ok(&obb, &Point3::origin(), &Vector3::x(), 3.0));
    assert!(mass_distribution_ok(&obb, &Point3::new(0.045, 0.0, 0.0), &Vector3::x(), 3.0)); // 1 : 2.3
    assert!(!mass_distribution_ok(&obb, &Point3::new(0.07, 0.0, 0.0), &Vector3::x(), 3.0)); // 1 : 5.7
                                                                                            // a plane along the rod splits it evenly wherever the grasp sits along it
    assert!(mass_distribution_ok(&obb, &Point3::new(0.09, 0.0, 0.0), &Vector3::z(), 3.0));
}

#[test]
fn com_criteria_remove_grasps_at_the_end_of_a_long_bar() {
    // 24 cm bar of 3 cm square section; with the centre of mass given, grasps near the ends go
    let mesh = TriMesh::cuboid(Vector3::new(0.12, 0.015, 0.015));
    let cloud = cloud_of(&mesh, 8000, 4);
    let params = DetectParams::default();
    let free = detect(&cloud, None, &params).unwrap();
    let with_com = detect(&cloud, Some(&Point3::origin()), &params).unwrap();
    assert!(!with_com.is_empty() && with_com.len() < free.len());
    assert!(free.iter().any(|g| g.pose.translation.vector.x.abs() > 0.08));
    for g in &with_com {
        // off-centre grasps survive only on the end faces (the xy plane then halves the bar),
        // closing across the gravity torque axis (world y)
        if g.pose.translation.vector.x.abs() > 0.065 {
            let approach = g.pose.rotation * Vector3::x();
            let closing = g.pose.rotation * Vector3::y();
            assert!(approach.x.abs() > 0.99 && closing.y.abs() <= 0.5 + 1e-9, "{approach:?} {closing:?}");
        }
    }
    let side_free = free
        .iter()
        .filter(|g| {
            g.pose.translation.vector.x.abs() > 0.08 && (g.pose.rotation * Vector3::x()).x.abs() < 0.1
        })
        .count();
    assert!(side_free > 0, "without com, side grasps near the ends exist");
}

#[test]
fn bad_clouds_get_clear_errors() {
    let p: Vec<Point3<f64>> = (0..20).map(|i| Point3::new(i as f64 * 0.01, 0.0, 0.0)).collect();
    let n = vec![Vector3::z(); 20];
    let msg =
        |r: Result<GraspCloud, _>| r.err().map(|e: _core::FistdError| e.to_string()).unwrap_or_default();
    assert!(msg(GraspCloud::new(p.clone(), vec![])).contains("normal"));
    assert!(msg(GraspCloud::new(p.clone(), n[..5].to_vec())).contains("same length"));
    assert!(msg(GraspCloud::new(p[..3].to_vec(), n[..3].to_vec())).contains("at least"));
    let mut bad = p.clone();
    bad[7].y = f64::NAN;
    assert!(msg(GraspCloud::new(bad, n.clone())).contains("point 7"));
    let mut zero = n.clone();
    zero[2] = Vector3::zeros();
    assert!(msg(GraspCloud::new(p.clone(), zero)).contains("normal 2"));
    let cloud = GraspCloud::new(p, n).unwrap();
    let params = DetectParams { depths: vec![0.5], ..Default::default() };
    assert!(detect(&cloud, None, &params).is_err());
    assert!(detect(&cloud, Some(&Point3::new(f64::NAN, 0.0, 0.0)), &DetectParams::default()).is_err());
}

#[test]
fn detection_is_deterministic_and_timed() {
    let mesh = TriMesh::cylinder(0.04, 0.08, 48).unwrap();
    let cloud = cloud_of(&mesh, 16_384, 5);
    let t = Instant::now();
    let a = detect(&cloud, None, &DetectParams::default()).unwrap();
    let dt = t.elapsed();
    let b = detect(&cloud, None, &DetectParams::default()).unwrap();
    assert_eq!(a, b);
    eprintln!(
        "detect on 16,384 points / 128 interest points: {:.1} ms, {} grasps",
        dt.as_secs_f64() * 1e3,
        a.len()
    );
}
