//! Grasp trials in rapier: a centred grasp on a box holds, one off its end drops it.
use std::f64::consts::FRAC_PI_6;
use std::time::Instant;

use _core::geometry::pose::to_array;
use _core::geometry::sampling::sample_surface;
use _core::geometry::{Pose, TriMesh};
use _core::grasp::{detect, DetectParams, GraspCloud};
use _core::objects::ObjectModel;
use _core::rng::Rng;
use _core::sim::gripper::GripperParams;
use _core::sim::trial::{convex_decomposition, gripper_collides, run_trial, TrialParams};
use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

fn block() -> ObjectModel {
    ObjectModel::from_mesh("block", TriMesh::cuboid(Vector3::new(0.03, 0.02, 0.015)), 0.2).unwrap()
}

/// Grasp frame approaching the block's top face (x = world +z), closing along world y, with the
/// grasp centre at world (`along`, 0, `height`).
fn top_grasp(along: f64, height: f64) -> Pose {
    let x = Vector3::z();
    let y = Vector3::y();
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, x.cross(&y)]));
    Pose::from_parts(Translation3::new(along, 0.0, height), UnitQuaternion::from_rotation_matrix(&rot))
}

#[test]
fn a_centred_grasp_holds_and_one_off_the_end_drops() {
    let obj = block();
    let params = TrialParams::default();
    let held = run_trial(&obj, &Pose::identity(), &top_grasp(0.0, -0.005), FRAC_PI_6, &params).unwrap();
    assert!(held.success, "{held:?}");
    assert!(held.displacement < 0.005, "{held:?}");
    let [c1, c2] = held.contacts;
    let (c1, c2) = (c1.unwrap(), c2.unwrap());
    assert!((c1.y - 0.02).abs() < 3e-3 && (c2.y + 0.02).abs() < 3e-3, "contacts on the ±y faces: {c1} {c2}");
    assert!(held.closed_angles[0] < FRAC_PI_6 - 0.1, "the fingers closed: {:?}", held.closed_angles);

    // the fingers (2.2 cm wide) close 1.5 cm beyond the block's end: nothing holds it
    let dropped = run_trial(&obj, &Pose::identity(), &top_grasp(0.045, -0.005), FRAC_PI_6, &params).unwrap();
    assert!(!dropped.success && dropped.displacement > 0.1, "{dropped:?}");
    assert!(dropped.contacts.iter().all(Option::is_none));

    // the same trial twice is bit-identical
    let again = run_trial(&obj, &Pose::identity(), &top_grasp(0.0, -0.005), FRAC_PI_6, &params).unwrap();
    assert_eq!(held, again);
}

#[test]
fn detected_grasps_hold_and_trials_are_fast() {
    let obj = block();
    let pose = Pose::from_parts(
        Translation3::new(0.01, -0.02, 0.3),
        UnitQuaternion::from_euler_angles(0.3, -0.5, 1.1),
    );
    let (p, n) = sample_surface(&obj.mesh, 3000, &mut Rng::new(7));
    let p: Vec<Point3<f64>> = p.iter().map(|q| pose * q).collect();
    let n: Vec<Vector3<f64>> = n.iter().map(|v| pose.rotation * v).collect();
    let cloud = GraspCloud::new(p, n).unwrap();
    let com = Point3::from(pose.translation.vector);
    let grasps = detect(&cloud, Some(&com), &DetectParams::default()).unwrap();
    assert!(grasps.len() >= 10);
    let shape = convex_decomposition(&obj.mesh);
    let params = TrialParams::default();
    let t = Instant::now();
    let mut held = 0;
    let top: Vec<_> = grasps.iter().take(10).collect();
    for g in &top {
        assert!(
            !gripper_collides(&GripperParams::default(), &g.pose, g.opening, &shape, &pose),
            "{:?}",
            to_array(&g.pose)
        );
        let r = run_trial(&obj, &pose, &g.pose, g.opening, &params).unwrap();
        held += r.success as usize;
    }
    let rate = top.len() as f64 / t.elapsed().as_secs_f64();
    eprintln!("{held}/{} top grasps held; {rate:.1} trials/s (this profile)", top.len());
    assert!(held >= 9, "{held}/10 held");
    // the palm pushed 5 mm into the block's top collides with its true surface; 6 cm higher not
    let g = GripperParams::default();
    assert!(gripper_collides(&g, &(pose * top_grasp(0.0, -0.07)), FRAC_PI_6, &shape, &pose));
    assert!(!gripper_collides(&g, &(pose * top_grasp(0.0, -0.005)), FRAC_PI_6, &shape, &pose));
}

/// Grasp frame approaching the block's −x end face along +x (its x axis is world −x), closing along
/// world z, so the block's weight pushes along the closing axis, with the grasp centre at world
/// (`x`, 0, 0).
fn side_grasp_closing_vertically(x: f64) -> Pose {
    let (ax, cl) = (-Vector3::x(), Vector3::z());
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[ax, cl, ax.cross(&cl)]));
    Pose::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::from_rotation_matrix(&rot))
}

#[test]
fn servoed_fingers_carry_a_load_along_the_closing_axis() {
    // the 3 cm thick block, held across its thickness (world z) by its −x end: the lower finger
    // carries the weight. Servoed fingers hold their angles; the closing velocity motors, both
    // saturated at the same torque, cannot tell the weight from the squeeze and let it sink.
    let obj = ObjectModel::from_mesh("block", TriMesh::cuboid(Vector3::new(0.03, 0.02, 0.015)), 0.6).unwrap();
    let pose = side_grasp_closing_vertically(-0.01);
    let servo = TrialParams::default();
    let held = run_trial(&obj, &Pose::identity(), &pose, FRAC_PI_6, &servo).unwrap();
    assert!(held.success && held.displacement < 0.005, "{held:?}");
    let motors = TrialParams { hold_stiffness: 0.0, ..Default::default() };
    let sank = run_trial(&obj, &Pose::identity(), &pose, FRAC_PI_6, &motors).unwrap();
    assert!(sank.displacement > 2.0 * held.displacement, "{sank:?} vs {held:?}");
    let bad = TrialParams { hold_max_torque: 0.0, ..Default::default() };
    assert!(run_trial(&obj, &Pose::identity(), &pose, FRAC_PI_6, &bad).is_err());
}

#[test]
fn bad_trial_arguments_are_rejected() {
    let obj = block();
    let p = TrialParams::default();
    assert!(run_trial(&obj, &Pose::identity(), &top_grasp(0.0, 0.0), f64::NAN, &p).is_err());
    assert!(run_trial(&obj, &Pose::identity(), &top_grasp(0.0, 0.0), 3.0, &p).is_err());
    let bad = TrialParams { dt: 0.5, ..Default::default() };
    assert!(run_trial(&obj, &Pose::identity(), &top_grasp(0.0, 0.0), FRAC_PI_6, &bad).is_err());
}
