//! A grasp trial that starts from a table: the paper's V-Rep test (Section IV-D, "a grasp is
//! successful if the object does not fall under gravity") as a pick from a support.
//!
//! [`crate::sim::trial`] holds the object still while the fingers close and then lets gravity act on
//! it; here the object rests free on a [`Table`] throughout, as it would in V-Rep or on a bench:
//!
//! 1. **settle**: the object, released at its given pose on the table (not dropped: a resting pose
//!    stays put), comes to rest; the grasp pose moves with it, `grasp' = rest · pose⁻¹ · grasp`;
//! 2. **approach**: the open gripper comes in along its approach axis (grasp frame `-x`) from
//!    [`TableTrialParams::approach_distance`] back; its palm and finger boxes are swept in steps of
//!    at most 5 mm, the grasp pose included, against the table plane and the object's convex parts,
//!    and any intersection fails the trial;
//! 3. **close** under gravity, the object free on the table, with today's velocity motors
//!    ([`TrialParams::max_torque`] per finger);
//! 4. **lift**: the finger servos hold as in today's hold phase and the palm rises
//!    [`TableTrialParams::lift_height`] at [`TableTrialParams::lift_speed`] (simulated in the palm's
//!    frame: the table sinks and the palm's acceleration joins gravity);
//! 5. **hold** lifted for [`TrialParams::hold_time`] (1 s).
//!
//! Success: after the hold the object's centre is at least 0.8 × `lift_height` above where it
//! rested, it moved at most [`TrialParams::max_displacement`] relative to the palm during the hold,
//! and both fingers still touch it. One thread, fixed step: deterministic.
use std::fmt;

use nalgebra::{Point3, Translation3, Vector3};
use parry3d::math::Vector as PVector;
use parry3d::query;
use parry3d::shape::{Cuboid, SharedShape};
use rapier3d::dynamics::SpringCoefficients;
use rapier3d::prelude::{CoefficientCombineRule, RigidBodyBuilder, RigidBodyType};

use crate::ensure_arg;
use crate::error::{FistdError, Result};
use crate::geometry::pose::{from_parry, to_parry, vec_to_parry};
use crate::geometry::Pose;
use crate::objects::ObjectModel;
use crate::sim::gripper::{GripperParams, Side};
use crate::sim::table::{table_slab, SettleParams, Table, TableScene};
use crate::sim::trial::{
    build, centre, convex_decomposition, finger_angle, finger_contact, Rig, TrialParams, DIVERGED,
    TRAJECTORY_PERIOD,
};

/// Natural frequency (Hz) of the trial's contacts (rapier's default: 30).
const CONTACT_HZ: f32 = 120.0;

/// Largest step (m) of the approach sweep: thinner than any gripper box, so nothing is jumped over.
pub const MAX_APPROACH_STEP: f64 = 0.005;

/// Settings of a table trial. SI units.
#[derive(Clone, Debug, PartialEq)]
pub struct TableTrialParams {
    /// Gripper, step, closing, squeeze and hold settings shared with [`crate::sim::trial`]. The
    /// closing force is [`TrialParams::max_torque`] per finger, [`Self::closing_force`] at the
    /// fingertip (3 N·m, 37.5 N by default). `fix_while_closing` must be false: the object rests free
    /// on the table. `gravity` must point straight down (world −z, the table's normal is +z).
    pub trial: TrialParams,
    /// Longest time (s) the object is given to come to rest on the table before the approach; 0 uses
    /// the given pose as it is.
    pub settle_time: f64,
    /// How far back along the approach axis the open gripper starts (m).
    pub approach_distance: f64,
    /// Step (m) of the approach sweep, at most [`MAX_APPROACH_STEP`].
    pub approach_step: f64,
    /// How high the palm rises (m).
    pub lift_height: f64,
    /// The palm's cruising speed while lifting (m/s).
    pub lift_speed: f64,
    /// The palm's acceleration and deceleration at the ends of the lift (m/s²): a lift starting at
    /// full speed in one step would jerk the object with about twice its weight.
    pub lift_acceleration: f64,
}

impl Default for TableTrialParams {
    fn default() -> Self {
        Self {
            trial: TrialParams { fix_while_closing: false, ..Default::default() },
            settle_time: 1.0,
            approach_distance: 0.10,
            approach_step: MAX_APPROACH_STEP,
            lift_height: 0.10,
            lift_speed: 0.10,
            lift_acceleration: 1.0,
        }
    }
}

impl TableTrialParams {
    /// Checks every parameter's domain.
    pub fn validate(&self) -> Result<()> {
        self.trial.validate()?;
        let t = &self.trial;
        ensure_arg!(
            !t.fix_while_closing,
            "fix_while_closing does not apply to the table trial: the object rests free on the table"
        );
        ensure_arg!(
            t.gravity.x == 0.0 && t.gravity.y == 0.0 && t.gravity.z < 0.0,
            "the table trial needs gravity straight down (0, 0, -g), the table's normal being +z, got {:?}",
            t.gravity.as_slice()
        );
        ensure_arg!(
            self.settle_time.is_finite() && self.settle_time >= 0.0,
            "settle_time must be >= 0 s, got {}",
            self.settle_time
        );
        ensure_arg!(
            self.approach_distance.is_finite() && self.approach_distance >= 0.0,
            "approach_distance must be >= 0 m, got {}",
            self.approach_distance
        );
        ensure_arg!(
            self.approach_step > 0.0 && self.approach_step <= MAX_APPROACH_STEP,
            "approach_step must lie in (0, {MAX_APPROACH_STEP}] m, got {}",
            self.approach_step
        );
        let lift = [self.lift_height, self.lift_speed, self.lift_acceleration];
        ensure_arg!(
            lift.iter().all(|v| v.is_finite() && *v > 0.0),
            "lift_height (m), lift_speed (m/s) and lift_acceleration (m/s²) must be positive, got {lift:?}"
        );
        Ok(())
    }

    /// The closing force (N) of each finger at its tip: `max_torque / finger_length`.
    pub fn closing_force(&self) -> f64 {
        self.trial.max_torque / self.trial.gripper.finger_length
    }
}

/// Why a table trial failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableTrialFailure {
    /// The open gripper, on its way in or at the grasp pose, dips below the table.
    ApproachHitsTable,
    /// The open gripper, on its way in or at the grasp pose, intersects the object.
    ApproachHitsObject,
    /// The object's centre rose less than 0.8 × `lift_height`.
    NotLifted,
    /// The object moved more than `max_displacement` relative to the palm during the hold.
    Slipped,
    /// A finger no longer touches the object after the hold.
    LostContact,
}

impl TableTrialFailure {
    /// Every failure, in the order they are checked.
    pub const ALL: [Self; 5] = [
        Self::ApproachHitsTable,
        Self::ApproachHitsObject,
        Self::NotLifted,
        Self::Slipped,
        Self::LostContact,
    ];

    /// A short description, e.g. "approach collides with the table".
    pub fn reason(self) -> &'static str {
        match self {
            Self::ApproachHitsTable => "approach collides with the table",
            Self::ApproachHitsObject => "approach collides with the object",
            Self::NotLifted => "the object did not rise with the gripper",
            Self::Slipped => "the object slipped in the gripper during the hold",
            Self::LostContact => "a finger lost contact with the object",
        }
    }
}

impl fmt::Display for TableTrialFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.reason())
    }
}

/// The outcome of one table trial.
#[derive(Clone, Debug, PartialEq)]
pub struct TableTrialResult {
    /// Whether the object rose with the gripper and stayed there.
    pub success: bool,
    /// Why not, if it failed.
    pub failure: Option<TableTrialFailure>,
    /// The object's pose once it had settled on the table (object frame to world).
    pub rest_pose: Pose,
    /// The grasp pose carried along with the object's settling.
    pub grasp_pose: Pose,
    /// How far (m) the object's centre rose from its rest to the end (0 if the approach failed).
    pub rise: f64,
    /// Displacement (m) of the object's centre relative to the palm during the hold.
    pub displacement: f64,
    /// Where each finger (`+y`, `-y`) touched the object at the end (world), if it did.
    pub contacts: [Option<Point3<f64>>; 2],
    /// Each finger's joint angle at the end of the closing phase (rad, the opening convention; the
    /// opening if the approach failed).
    pub closed_angles: [f64; 2],
    /// The object's final pose.
    pub final_pose: Pose,
    /// The object's pose every [`TRAJECTORY_PERIOD`] seconds from its rest through closing, lifting
    /// and holding (only the rest pose if the approach failed).
    pub trajectory: Vec<Pose>,
}

/// Whether the open gripper (palm and fingers at `opening`) at `grasp_pose` dips below `table`.
pub fn gripper_below_table(gripper: &GripperParams, grasp_pose: &Pose, opening: f64, table: &Table) -> bool {
    gripper.boxes(opening).iter().any(|b| box_below_table(&(grasp_pose * b.pose), &b.half, table))
}

/// Largest step (rad) of a finger's closing sweep in [`closing_below_table`].
const CLOSING_STEP: f64 = 0.02;

/// Whether a finger, closing from `opening` towards where it should touch the object (`contacts`,
/// world, `+y` finger first; a non-finite contact: all the way to the closed angle), dips below
/// `table` on its way: the check a planner that knows its support plane can make before a trial.
pub fn closing_below_table(
    gripper: &GripperParams,
    grasp_pose: &Pose,
    opening: f64,
    contacts: &[Point3<f64>; 2],
    table: &Table,
) -> bool {
    Side::BOTH.iter().zip(contacts).any(|(&side, c)| {
        let local = grasp_pose.inverse_transform_point(c);
        let stop = (c.coords.iter().all(|v| v.is_finite()))
            .then(|| gripper.sweep_angle(side, opening, &local))
            .flatten()
            .unwrap_or_else(|| gripper.closed_angle());
        let n = ((opening - stop) / CLOSING_STEP).ceil().max(1.0) as usize;
        (0..=n).any(|k| {
            let theta = opening - (opening - stop) * k as f64 / n as f64;
            let b = gripper.finger_box(side, theta);
            box_below_table(&(grasp_pose * b.pose), &b.half, table)
        })
    })
}

/// Whether an oriented box (its centre pose in the world and half extents) dips below `table`.
fn box_below_table(pose: &Pose, half: &Vector3<f64>, table: &Table) -> bool {
    // the lowest corner: the centre minus the half extents' reach along −z
    let reach: f64 = (0..3).map(|k| (pose.rotation * Vector3::ith(k, half[k])).z.abs()).sum();
    pose.translation.vector.z - reach < table.height
}

/// The first collision of the open gripper on its way in to `grasp_pose` from `distance` back along
/// the approach axis (grasp frame `+x`), in steps of at most `step`, the grasp pose included, with
/// `table` and, if `object` is given, the object's convex parts (`shape` at `object_pose`); the
/// table is checked before the object at each step.
#[allow(clippy::too_many_arguments)]
pub fn approach_collision(
    gripper: &GripperParams,
    grasp_pose: &Pose,
    opening: f64,
    object: Option<(&SharedShape, &Pose)>,
    table: &Table,
    distance: f64,
    step: f64,
) -> Option<TableTrialFailure> {
    let n = (distance / step).ceil().max(0.0) as usize;
    let boxes = gripper.boxes(opening);
    (0..=n).rev().find_map(|k| {
        let back = if n == 0 { 0.0 } else { distance * k as f64 / n as f64 };
        let pose = grasp_pose * Translation3::new(back, 0.0, 0.0);
        if gripper_below_table(gripper, &pose, opening, table) {
            return Some(TableTrialFailure::ApproachHitsTable);
        }
        let hits = object.is_some_and(|(shape, object_pose)| {
            let obj = to_parry(object_pose);
            boxes.iter().any(|b| {
                let cuboid = Cuboid::new(vec_to_parry(&b.half));
                query::intersection_test(&to_parry(&(pose * b.pose)), &cuboid, &obj, &*shape.0)
                    .map(|r| r.intersecting)
                    .unwrap_or(false)
            })
        });
        hits.then_some(TableTrialFailure::ApproachHitsObject)
    })
}

/// The palm's height above its start at time `t` of a lift of `height` with cruising `speed` and
/// `accel` at both ends (a trapezoidal velocity profile, triangular if too short to cruise), and the
/// lift's duration.
fn lift_profile(height: f64, speed: f64, accel: f64) -> (impl Fn(f64) -> f64, f64) {
    let v = speed.min((height * accel).sqrt());
    let ramp = v / accel;
    let cruise = (height - v * ramp) / v;
    let total = 2.0 * ramp + cruise;
    let at = move |t: f64| {
        let t = t.clamp(0.0, total);
        if t < ramp {
            0.5 * accel * t * t
        } else if t < ramp + cruise {
            0.5 * v * ramp + v * (t - ramp)
        } else {
            let r = total - t;
            height - 0.5 * accel * r * r
        }
    };
    (at, total)
}

/// Runs one table trial of `object` (at `object_pose`, resting on `table`) with the gripper at
/// `grasp_pose` (the grasp frame of [`crate::sim::gripper`]) closing from `opening`.
pub fn run_table_trial(
    object: &ObjectModel,
    object_pose: &Pose,
    table: &Table,
    grasp_pose: &Pose,
    opening: f64,
    params: &TableTrialParams,
) -> Result<TableTrialResult> {
    params.validate()?;
    table.validate()?;
    let p = &params.trial;
    let g = &p.gripper;
    ensure_arg!(
        opening.is_finite() && opening > g.closed_angle() && opening <= g.max_opening,
        "opening must lie in ({:.3}, {:.3}] rad, got {opening}",
        g.closed_angle(),
        g.max_opening
    );

    // (1) settle, carrying the grasp along
    let rest_pose = if params.settle_time > 0.0 {
        let settle = SettleParams { dt: p.dt, max_time: params.settle_time, ..Default::default() };
        let mut scene = TableScene::place(object, object_pose, table, settle)?;
        // a blow-up here is the trial's, which the grasp pipeline counts as a failed grasp
        scene.settle().map_err(|_| FistdError::Numerical(DIVERGED.into()))?;
        scene.object_pose()
    } else {
        *object_pose
    };
    let grasp_pose = rest_pose * object_pose.inverse() * grasp_pose;
    let shape = convex_decomposition(&object.mesh);
    let rest_centre = Point3::from(rest_pose.translation.vector);

    // (2) the approach, a swept collision test (Section IV-D's trial implies a reachable grasp)
    let blocked = approach_collision(
        g,
        &grasp_pose,
        opening,
        Some((&shape, &rest_pose)),
        table,
        params.approach_distance,
        params.approach_step,
    );
    if let Some(failure) = blocked {
        return Ok(TableTrialResult {
            success: false,
            failure: Some(failure),
            rest_pose,
            grasp_pose,
            rise: 0.0,
            displacement: 0.0,
            contacts: [None, None],
            closed_angles: [opening; 2],
            final_pose: rest_pose,
            trajectory: vec![rest_pose],
        });
    }

    let mut rig = build(object, &shape, &rest_pose, &grasp_pose, opening, p, RigidBodyType::Dynamic)?;
    // Rapier's default contacts (30 Hz) let a finger squeezing a light object with tens of newtons
    // sink a centimetre into it when nothing holds the object but the fingers; stiffer contacts keep
    // that under a millimetre.
    rig.world.integration_parameters.contact_softness =
        SpringCoefficients { natural_frequency: CONTACT_HZ, damping_ratio: 10.0 };
    rig.world.integration_parameters.static_contact_softness =
        SpringCoefficients { natural_frequency: 2.0 * CONTACT_HZ, damping_ratio: 10.0 };
    // The lift is simulated in the palm's frame, where the palm stays fixed (the rig that today's
    // trial uses, whose servoed fingers hold reliably): the table moves down instead, and while the
    // palm accelerates the world's gravity gains its acceleration (d'Alembert), which is exactly the
    // same physics for a translating frame. Poses are reported in the world, palm rising.
    // (A palm driven up by a prismatic joint servo let the test box slide through the fingers with
    // rapier's 4 solver iterations; it needed 64 to pass.)
    // the table as TableScene builds it
    let (table_body, _) = rig.world.insert(
        RigidBodyBuilder::kinematic_position_based().translation(PVector::new(0.0, 0.0, table.height as f32)),
        table_slab(table)
            // the object's collider carries the finger pads' friction; Min beats rapier's Average
            // and gives the table's own coefficient against the object
            .friction_combine_rule(CoefficientCombineRule::Min),
    );
    rig.world.gravity = vec_to_parry(&p.gravity);

    let steps = |t: f64| (t / p.dt).round().max(1.0) as usize;
    let every = steps(TRAJECTORY_PERIOD);
    let up = |pose: &Pose, rise: f64| Translation3::new(0.0, 0.0, rise) * pose;
    let mut trajectory = vec![rest_pose];
    let mut tick = 0usize;
    // `rise`: the palm's height above its start at the end of the step
    let mut step_and_record = |rig: &mut Rig, rise: f64| -> Result<()> {
        rig.step_checked()?;
        tick += 1;
        if tick.is_multiple_of(every) {
            trajectory.push(up(&from_parry(rig.world.bodies[rig.object].position()), rise));
        }
        Ok(())
    };

    // (3) close under gravity, the object free on the table
    for _ in 0..steps(p.close_time) {
        step_and_record(&mut rig, 0.0)?;
    }
    let closed_angles = [0, 1].map(|k| finger_angle(&rig, &grasp_pose, g, k, opening));
    rig.hold_fingers(&closed_angles, opening, p)?;

    // (4) lift: over step i the palm rises at v_i = Δheight / dt; its acceleration (v_i − v_{i−1})
    // / dt joins gravity, and the table sinks by the palm's height
    let (height_at, duration) = lift_profile(params.lift_height, params.lift_speed, params.lift_acceleration);
    let lift_steps = (duration / p.dt).ceil() as usize;
    let mut last_speed = 0.0;
    for i in 0..=lift_steps {
        let (t0, t1) = (i as f64 * p.dt, (i + 1) as f64 * p.dt);
        let speed = (height_at(t1) - height_at(t0)) / p.dt;
        let accel = (speed - last_speed) / p.dt;
        last_speed = speed;
        rig.world.gravity = vec_to_parry(&(p.gravity - Vector3::z() * accel));
        let sunk = table.height - height_at(t1);
        rig.world.bodies[table_body].set_next_kinematic_translation(PVector::new(0.0, 0.0, sunk as f32));
        step_and_record(&mut rig, height_at(t1))?;
    }
    rig.world.gravity = vec_to_parry(&p.gravity);

    // (5) hold lifted, the palm still
    let lifted = params.lift_height;
    let start = centre(&rig);
    for _ in 0..steps(p.hold_time) {
        step_and_record(&mut rig, lifted)?;
    }
    let displacement = (centre(&rig) - start).norm();
    let rise = centre(&rig).z + lifted - rest_centre.z;
    let contacts = [0, 1].map(|k| finger_contact(&rig, k, &shape).map(|c| c + Vector3::z() * lifted));
    let failure = if rise < 0.8 * params.lift_height {
        Some(TableTrialFailure::NotLifted)
    } else if displacement > p.max_displacement {
        Some(TableTrialFailure::Slipped)
    } else if contacts.iter().any(Option::is_none) {
        Some(TableTrialFailure::LostContact)
    } else {
        None
    };
    Ok(TableTrialResult {
        success: failure.is_none(),
        failure,
        rest_pose,
        grasp_pose,
        rise,
        displacement,
        contacts,
        closed_angles,
        final_pose: up(&from_parry(rig.world.bodies[rig.object].position()), lifted),
        trajectory,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lift_profile_reaches_the_height_smoothly() {
        for (h, v, a) in [(0.1, 0.1, 1.0), (0.001, 0.1, 1.0), (0.2, 0.05, 10.0)] {
            let (at, total) = lift_profile(h, v, a);
            assert!((at(total) - h).abs() < 1e-12 && at(0.0) == 0.0);
            let dt = total / 1000.0;
            let mut last = 0.0;
            for i in 1..=1000 {
                let speed = (at(i as f64 * dt) - at((i - 1) as f64 * dt)) / dt;
                assert!(speed >= -1e-12 && speed <= v + 1e-9, "{speed} at step {i} of {h} {v} {a}");
                assert!((speed - last).abs() <= a * dt + 1e-9, "a jerk at step {i}");
                last = speed;
            }
        }
    }
}
