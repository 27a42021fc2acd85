//! The table trial (pick from a table): a box grasped across its sides from above lifts and holds;
//! grasps whose gripper would pass below the table or through the object fail on the approach; too
//! little squeeze for the box's weight (Coulomb: 2 μ F < m g) lets it slip.
use std::f64::consts::FRAC_PI_6;

use _core::geometry::{Pose, TriMesh};
use _core::objects::ObjectModel;
use _core::sim::table::Table;
use _core::sim::table_trial::{run_table_trial, TableTrialFailure, TableTrialParams};
use _core::sim::trial::TrialParams;
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

const G: f64 = 9.81;
/// The block's half extents: 6 × 4 × 3 cm, resting on its largest face.
const HALF: [f64; 3] = [0.03, 0.02, 0.015];

fn block(mass: f64) -> ObjectModel {
    ObjectModel::from_mesh("block", TriMesh::cuboid(Vector3::from(HALF)), mass).unwrap()
}

/// The block resting on a table at z = 0.
fn on_table() -> (Pose, Table) {
    (Pose::translation(0.0, 0.0, HALF[2]), Table { height: 0.0, friction: 0.5 })
}

/// A grasp frame with approach axis `x` and closing axis `y` (world), centred at `at`.
fn frame(x: Vector3<f64>, y: Vector3<f64>, at: [f64; 3]) -> Pose {
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, x.cross(&y)]));
    Pose::from_parts(Translation3::new(at[0], at[1], at[2]), UnitQuaternion::from_rotation_matrix(&rot))
}

/// From above (palm up), closing across the block's 4 cm (world y), the grasp centre at `height`.
fn from_above(height: f64) -> Pose {
    frame(Vector3::z(), Vector3::y(), [0.0, 0.0, height])
}

#[test]
fn a_box_grasped_across_its_sides_from_above_rises_with_the_gripper_and_stays() {
    let (pose, table) = on_table();
    let params = TableTrialParams::default();
    // grasp centre 1 cm above the table, 5 mm below the block's centre
    let r = run_table_trial(&block(0.2), &pose, &table, &from_above(0.01), FRAC_PI_6, &params).unwrap();
    assert!(r.success && r.failure.is_none(), "{r:?}");
    assert!((r.rise - params.lift_height).abs() < 0.01, "rose {} m", r.rise);
    assert!(r.displacement < 0.005, "{r:?}");
    // the trajectory starts at rest and ends lifted
    let z = |p: &Pose| p.translation.vector.z;
    assert!((z(&r.trajectory[0]) - HALF[2]).abs() < 2e-3);
    assert!((z(r.trajectory.last().unwrap()) - z(&r.trajectory[0]) - params.lift_height).abs() < 0.01);
    // a resting pose barely settles: the grasp moved with it by less than a millimetre
    assert!((r.grasp_pose.translation.vector - from_above(0.01).translation.vector).norm() < 1e-3);
    let again = run_table_trial(&block(0.2), &pose, &table, &from_above(0.01), FRAC_PI_6, &params).unwrap();
    assert_eq!(r, again, "not deterministic");
}

#[test]
fn a_grasp_whose_fingers_would_go_below_the_table_fails_on_the_approach() {
    let (pose, table) = on_table();
    // at π/6 the fingertips are 1.07 cm above the grasp centre: 2 cm below the table puts them 9 mm
    // under it, while they stay clear of the block (6.5 cm out on either side)
    let params = TableTrialParams::default();
    let r = run_table_trial(&block(0.2), &pose, &table, &from_above(-0.02), FRAC_PI_6, &params).unwrap();
    assert_eq!(r.failure, Some(TableTrialFailure::ApproachHitsTable), "{r:?}");
    assert!(!r.success && r.trajectory.len() == 1);
    assert_eq!(TableTrialFailure::ApproachHitsTable.to_string(), "approach collides with the table");
}

#[test]
fn a_grasp_whose_approach_path_crosses_the_object_fails_on_the_approach() {
    let (pose, table) = on_table();
    // beside the block, palm towards it (grasp x = world +x), the palm's back face 5 mm from its
    // −x end and its lower 5 mm below the block's top: free where it ends, but coming in from 10 cm
    // back along +x the palm passes through the block
    let palm_back = 0.08 + 0.03;
    let at = frame(Vector3::x(), Vector3::y(), [-HALF[0] - palm_back - 0.005, 0.0, 0.05]);
    let params = TableTrialParams::default();
    let r = run_table_trial(&block(0.2), &pose, &table, &at, FRAC_PI_6, &params).unwrap();
    assert_eq!(r.failure, Some(TableTrialFailure::ApproachHitsObject), "{r:?}");
    // without an approach (only the grasp pose is tested) the same pose is not blocked
    let none = TableTrialParams { approach_distance: 0.0, ..Default::default() };
    let r = run_table_trial(&block(0.2), &pose, &table, &at, FRAC_PI_6, &none).unwrap();
    assert!(
        !matches!(
            r.failure,
            Some(TableTrialFailure::ApproachHitsObject | TableTrialFailure::ApproachHitsTable)
        ),
        "{r:?}"
    );
}

#[test]
fn too_little_squeeze_for_the_weight_slips_and_enough_holds() {
    let (pose, table) = on_table();
    let (m, mu) = (0.2, 1.0);
    // the pads meet the block's top edges: grasp centre 1 cm up, top at 3 cm, pivots 8 cm above the
    // grasp centre and 5 mm outside the faces
    let r = (0.06f64.powi(2) + 0.005f64.powi(2)).sqrt();
    // Coulomb (Section IV-D's "does not fall under gravity"): two pads of normal force F = τ / r hold
    // the weight, plus the lift's acceleration, when 2 μ F ≥ m (g + a)
    let lift = TableTrialParams::default();
    let needed = m * (G + lift.lift_acceleration) * r / (2.0 * mu);
    let with = |tau: f64| TableTrialParams {
        trial: TrialParams {
            max_torque: tau,
            hold_max_torque: 2.0 * tau,
            friction: mu,
            fix_while_closing: false,
            ..Default::default()
        },
        ..Default::default()
    };
    let weak =
        run_table_trial(&block(m), &pose, &table, &from_above(0.01), FRAC_PI_6, &with(needed / 3.0)).unwrap();
    assert!(
        !weak.success
            && matches!(weak.failure, Some(TableTrialFailure::NotLifted | TableTrialFailure::Slipped)),
        "{needed} N·m needed, a third of it held: {weak:?}"
    );
    let strong =
        run_table_trial(&block(m), &pose, &table, &from_above(0.01), FRAC_PI_6, &with(3.0 * needed)).unwrap();
    assert!(strong.success, "{needed} N·m needed, three times it dropped the block: {strong:?}");
}

#[test]
fn bad_table_trial_arguments_are_rejected() {
    let (pose, table) = on_table();
    let obj = block(0.2);
    let run = |p: &TableTrialParams, t: &Table, opening: f64| {
        run_table_trial(&obj, &pose, t, &from_above(0.01), opening, p)
    };
    let ok = TableTrialParams::default();
    assert!(run(&ok, &table, f64::NAN).is_err());
    assert!(
        run(&TableTrialParams { lift_height: f64::NAN, ..Default::default() }, &table, FRAC_PI_6).is_err()
    );
    assert!(run(&TableTrialParams { approach_step: 0.01, ..Default::default() }, &table, FRAC_PI_6).is_err());
    assert!(
        run(&TableTrialParams { approach_distance: -0.1, ..Default::default() }, &table, FRAC_PI_6).is_err()
    );
    let sideways = TableTrialParams {
        trial: TrialParams {
            gravity: Vector3::new(9.81, 0.0, 0.0),
            fix_while_closing: false,
            ..Default::default()
        },
        ..Default::default()
    };
    let e = run(&sideways, &table, FRAC_PI_6).unwrap_err();
    assert!(e.to_string().contains("straight down"), "{e}");
    let fixed = TableTrialParams { trial: TrialParams::default(), ..Default::default() };
    assert!(run(&fixed, &table, FRAC_PI_6).unwrap_err().to_string().contains("fix_while_closing"));
    assert!(run(&ok, &Table { height: f64::INFINITY, friction: 0.5 }, FRAC_PI_6).is_err());
    assert_eq!(TableTrialParams::default().closing_force(), 3.0 / 0.08);
}

#[test]
fn a_resting_object_placed_stays_put_and_closing_fingers_are_checked_against_the_table() {
    use _core::sim::table::{SettleParams, TableScene};
    use _core::sim::table_trial::closing_below_table;
    let (pose, table) = on_table();
    let mut scene = TableScene::place(&block(0.2), &pose, &table, SettleParams::default()).unwrap();
    assert!(scene.settle().unwrap());
    let moved = (scene.object_pose().translation.vector - pose.translation.vector).norm();
    assert!(moved < 1e-3, "a resting block placed moved {moved} m");
    // from above with the grasp centre 5 mm below the table: open at π/3 the fingertips are 3.5 cm
    // up, but closing to the closed angle they pass parallel, tips at the grasp centre
    let g = _core::sim::gripper::GripperParams::default();
    let nowhere = [nalgebra::Point3::new(f64::NAN, f64::NAN, f64::NAN); 2];
    let low = from_above(-0.005);
    assert!(closing_below_table(&g, &low, std::f64::consts::FRAC_PI_3, &nowhere, &table));
    assert!(!_core::sim::table_trial::gripper_below_table(&g, &low, std::f64::consts::FRAC_PI_3, &table));
    // contacts on the block's sides 1 cm up stop the fingers before they get low
    let high = from_above(0.01);
    let sides = [nalgebra::Point3::new(0.0, 0.02, 0.012), nalgebra::Point3::new(0.0, -0.02, 0.012)];
    assert!(!closing_below_table(&g, &high, FRAC_PI_6, &sides, &table));
}

#[test]
fn a_plate_lying_flat_is_planned_at_the_shallow_depths_and_picked() {
    use _core::geometry::sampling::sample_surface;
    use _core::grasp::{detect, DetectParams, GraspCloud};
    use _core::pipeline::{detect_above_table, TABLE_DEPTHS};
    use _core::rng::Rng;
    use _core::sim::table_trial::{approach_collision, closing_below_table};

    // a plate 8 × 3 × 0.8 cm lying on a table at z = 0: thinner than any finger reach of the
    // paper's depths (2 and 4 cm past the interest point)
    let half = Vector3::new(0.04, 0.015, 0.004);
    let plate = ObjectModel::from_mesh("plate", TriMesh::cuboid(half), 0.05).unwrap();
    let pose = Pose::translation(0.0, 0.0, half.z);
    let table = Table { height: 0.0, friction: 0.5 };
    let (p, n) = sample_surface(&plate.mesh, 8192, &mut Rng::new(3));
    let p: Vec<_> = p.iter().map(|q| pose * q).collect();
    let cloud = GraspCloud::new(p, n).unwrap();
    let com = pose.translation.vector.into();
    let params = TableTrialParams::default();
    let detect_params = DetectParams::default();
    let g = &params.trial.gripper;
    let clears = |c: &_core::grasp::Grasp| {
        approach_collision(
            g,
            &c.pose,
            c.opening,
            None,
            &table,
            params.approach_distance,
            params.approach_step,
        )
        .is_none()
            && !closing_below_table(g, &c.pose, c.opening, &c.contacts, &table)
    };
    // at the paper's depths grasps exist, but none clears the table ...
    let paper = detect(&cloud, Some(&com), &detect_params).unwrap();
    assert!(!paper.is_empty() && !paper.iter().any(clears), "{} grasps at D", paper.len());
    assert!(detect_above_table(&cloud, Some(&com), &detect_params, &[], &table, &params).unwrap().is_empty());
    // ... the second pass at 5 and 10 mm finds grasps that do, and the best one lifts the plate
    let shallow =
        detect_above_table(&cloud, Some(&com), &detect_params, &TABLE_DEPTHS, &table, &params).unwrap();
    assert!(!shallow.is_empty());
    assert!(shallow.iter().all(|c| clears(c) && TABLE_DEPTHS.contains(&c.depth)));
    let r = run_table_trial(&plate, &pose, &table, &shallow[0].pose, shallow[0].opening, &params).unwrap();
    assert!(r.success, "{r:?}");
}
