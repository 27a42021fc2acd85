//! Grasp trials in rapier: the paper's V-Rep test (Section IV-D), "a grasp is successful if the
//! object does not fall under gravity".
//!
//! The object becomes a free dynamic body (its convex decomposition, computed once per mesh and
//! cached process-wide), the palm is fixed at the grasp pose with the fingers at the grasp's
//! opening, the fingers close under motor control with gravity off, and then gravity acts while the
//! motors keep squeezing. The grasp **holds** when, over the gravity phase, the object's centre of
//! mass moves at most [`TrialParams::max_displacement`] (2 cm) and both fingers still touch it.
//! Trials are deterministic: one thread, fixed step, no randomness.
use std::collections::HashMap;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::sync::{Mutex, OnceLock};

use nalgebra::{Point3, Translation3, Vector3};
use parry3d::math::{Matrix as PMatrix, Vector as PVector};
use parry3d::query;
use parry3d::shape::{Cuboid, SharedShape};
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, JointAxis, MassProperties, MotorModel, MultibodyJointHandle,
    PhysicsWorld, RevoluteJointBuilder, RigidBodyBuilder, RigidBodyHandle, RigidBodyType,
};

use crate::ensure_arg;
use crate::error::{FistdError, Result};
use crate::geometry::pose::{from_parry, point_from_parry, point_to_parry, to_parry, vec_to_parry};
use crate::geometry::{Pose, TriMesh};
use crate::objects::ObjectModel;
use crate::sim::gripper::{GripperBox, GripperParams, Side};

/// Settings of a grasp trial. SI units.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialParams {
    /// Gripper geometry.
    pub gripper: GripperParams,
    /// Physics step (s).
    pub dt: f64,
    /// Closing phase, gravity off (s).
    pub close_time: f64,
    /// Gravity phase (s), at least 1 s for the paper's test.
    pub hold_time: f64,
    /// Gravity (world, m/s²).
    pub gravity: Vector3<f64>,
    /// Finger closing speed (rad/s) commanded to the joint motors.
    pub close_speed: f64,
    /// Largest closing torque per finger (N·m): 3 N·m is about 37 N at the 8 cm fingertip, the grip
    /// of a small electric gripper (the paper gives none).
    pub max_torque: f64,
    /// Mass of each finger (kg).
    pub finger_mass: f64,
    /// Friction coefficient of finger pads and object (rapier averages the two).
    pub friction: f64,
    /// Largest displacement (m) of the object's centre of mass during the gravity phase for the
    /// grasp to count as held.
    pub max_displacement: f64,
    /// Stiffness (N·m/rad) of the finger servos during the gravity phase: when the fingers have
    /// closed, each joint holds a target `max_torque / hold_stiffness` past the angle where its
    /// finger stopped (a squeeze of `max_torque`), as a position-controlled gripper does; 0 keeps the
    /// closing velocity motors, whose equal saturated torques let the object drift along the
    /// closing axis under any load along it.
    pub hold_stiffness: f64,
    /// Largest servo torque per finger (N·m) during the gravity phase.
    pub hold_max_torque: f64,
    /// Whether the object stays fixed while the fingers close (as if resting on a support) and is
    /// released for the gravity phase; otherwise it floats free, without gravity, from the start.
    pub fix_while_closing: bool,
}

impl Default for TrialParams {
    fn default() -> Self {
        Self {
            gripper: GripperParams::default(),
            dt: 1.0 / 200.0,
            close_time: 0.4,
            hold_time: 1.0,
            gravity: Vector3::new(0.0, 0.0, -9.81),
            close_speed: 4.0,
            max_torque: 3.0,
            finger_mass: 0.04,
            friction: 1.0,
            max_displacement: 0.02,
            hold_stiffness: 20.0,
            hold_max_torque: 6.0,
            fix_while_closing: true,
        }
    }
}

impl TrialParams {
    /// Checks every parameter's domain.
    pub fn validate(&self) -> Result<()> {
        self.gripper.validate()?;
        let pos =
            [self.dt, self.close_time, self.hold_time, self.close_speed, self.max_torque, self.finger_mass];
        ensure_arg!(
            pos.iter().all(|v| v.is_finite() && *v > 0.0),
            "dt, close_time, hold_time, close_speed, max_torque and finger_mass must be positive: {self:?}"
        );
        ensure_arg!(self.dt <= 0.02, "dt must be at most 0.02 s for stable contacts, got {}", self.dt);
        ensure_arg!(
            self.friction.is_finite() && self.friction >= 0.0,
            "friction must be >= 0, got {}",
            self.friction
        );
        ensure_arg!(
            self.max_displacement.is_finite() && self.max_displacement > 0.0,
            "max_displacement must be positive (m), got {}",
            self.max_displacement
        );
        ensure_arg!(
            self.hold_stiffness.is_finite()
                && self.hold_stiffness >= 0.0
                && self.hold_max_torque.is_finite()
                && self.hold_max_torque > 0.0,
            "hold_stiffness must be >= 0 (N·m/rad) and hold_max_torque > 0 (N·m), got {} and {}",
            self.hold_stiffness,
            self.hold_max_torque
        );
        ensure_arg!(self.gravity.iter().all(|v| v.is_finite()), "gravity must be finite");
        Ok(())
    }
}

/// The outcome of one trial.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialResult {
    /// Whether the object was still held after the gravity phase.
    pub success: bool,
    /// Displacement (m) of the object's centre of mass during the gravity phase.
    pub displacement: f64,
    /// Displacement (m) of the centre of mass from its start, over the whole trial.
    pub total_displacement: f64,
    /// Rotation (rad) of the object from its start, over the whole trial.
    pub rotation: f64,
    /// Where each finger (`+y`, `-y`) touched the object at the end (world), if it did.
    pub contacts: [Option<Point3<f64>>; 2],
    /// Each finger's joint angle at the end of the closing phase (rad, the opening convention).
    pub closed_angles: [f64; 2],
    /// The object's final pose (object frame to world).
    pub final_pose: Pose,
    /// The object's pose every [`TRAJECTORY_PERIOD`] seconds of the trial, from its start to its
    /// end (closing, then holding under gravity): enough to replay it.
    pub trajectory: Vec<Pose>,
}

/// Simulated seconds between the poses of [`TrialResult::trajectory`] (50 frames a second).
pub const TRAJECTORY_PERIOD: f64 = 0.02;

/// The convex decomposition (VHACD, parry's defaults) of `mesh`, object frame, computed once per
/// distinct mesh per process and shared.
pub fn convex_decomposition(mesh: &TriMesh) -> SharedShape {
    static CACHE: OnceLock<Mutex<HashMap<u64, SharedShape>>> = OnceLock::new();
    let mut h = DefaultHasher::new();
    for v in mesh.vertices() {
        v.coords.iter().for_each(|c| c.to_bits().hash(&mut h));
    }
    mesh.faces().hash(&mut h);
    let key = h.finish();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(s) = cache.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
        return s.clone();
    }
    // computed outside the lock: two threads may both compute a new mesh once, harmlessly
    let verts: Vec<PVector> = mesh.vertices().iter().map(point_to_parry).collect();
    let shape = SharedShape::convex_decomposition(&verts, mesh.faces());
    cache.lock().unwrap_or_else(|e| e.into_inner()).entry(key).or_insert(shape).clone()
}

/// Whether the open gripper at `grasp_pose` (fingers at `opening`) intersects the object's true
/// surface `shape` at `object_pose` (Table II's "collision free" test).
pub fn gripper_collides(
    gripper: &GripperParams,
    grasp_pose: &Pose,
    opening: f64,
    shape: &SharedShape,
    object_pose: &Pose,
) -> bool {
    let obj = to_parry(object_pose);
    gripper.boxes(opening).iter().any(|b| {
        let pose = to_parry(&(grasp_pose * b.pose));
        let cuboid = Cuboid::new(vec_to_parry(&b.half));
        query::intersection_test(&pose, &cuboid, &obj, &*shape.0).map(|r| r.intersecting).unwrap_or(false)
    })
}

/// The catalogue mass and inertia of `object` as rapier mass properties (centre of mass at the
/// object frame's origin), for a body whose collider has density 0.
pub(crate) fn object_mass_properties(object: &ObjectModel) -> MassProperties {
    let i = object.inertia;
    let inertia = PMatrix::from_cols_array(&std::array::from_fn(|k| i[(k % 3, k / 3)] as f32));
    MassProperties::with_inertia_matrix(PVector::ZERO, object.mass as f32, inertia)
}

/// Damping (N·m·s/rad) of the finger servos in the gravity phase, about critical for a 40 g, 8 cm
/// finger at the default stiffness.
const HOLD_DAMPING: f32 = 0.1;

/// A trial's rapier world: the object, the palm and the two fingers on their revolute joints.
pub(crate) struct Rig {
    pub(crate) world: PhysicsWorld,
    pub(crate) joints: [MultibodyJointHandle; 2],
    pub(crate) object: RigidBodyHandle,
    pub(crate) object_collider: ColliderHandle,
    pub(crate) fingers: [(RigidBodyHandle, ColliderHandle); 2],
    pub(crate) finger_boxes: [GripperBox; 2],
}

/// Why a trial stopped when its physics blew up: a body's pose or velocity turned non-finite (or
/// rapier panicked on one). The grasp pipeline counts such a trial as a failed grasp.
pub const DIVERGED: &str = "the grasp trial's physics simulation diverged";

/// Whether `e` is the error of a trial whose physics diverged ([`DIVERGED`]).
pub fn diverged(e: &FistdError) -> bool {
    matches!(e, FistdError::Numerical(m) if m == DIVERGED)
}

/// Steps `world` once and says whether it is still sane: the step did not panic (caught, so a
/// blow-up ends no process) and every body's pose and velocity are finite afterwards.
pub(crate) fn step_sane(world: &mut PhysicsWorld) -> bool {
    let stepped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| world.step())).is_ok();
    let finite = |v: PVector| v.x.is_finite() && v.y.is_finite() && v.z.is_finite();
    stepped
        && world
            .bodies
            .iter()
            .all(|(_, b)| finite(b.translation()) && finite(b.linvel()) && finite(b.angvel()))
}

impl Rig {
    /// One physics step. A blow-up is an error ([`DIVERGED`]), not a crash of the process: rapier
    /// panics on non-finite joint targets and limits, which a non-finite body state leads to, so
    /// the state is checked after every step and a panic inside the step is caught as well.
    pub(crate) fn step_checked(&mut self) -> Result<()> {
        if step_sane(&mut self.world) {
            Ok(())
        } else {
            Err(FistdError::Numerical(DIVERGED.into()))
        }
    }

    /// Switches the finger joints from the closing velocity motors to position servos holding
    /// `max_torque` of squeeze past the angles where the fingers stopped (`closed_angles`), as a
    /// position-controlled gripper holds (see [`TrialParams::hold_stiffness`]).
    pub(crate) fn hold_fingers(
        &mut self,
        closed_angles: &[f64; 2],
        opening: f64,
        params: &TrialParams,
    ) -> Result<()> {
        if params.hold_stiffness <= 0.0 {
            return Ok(());
        }
        let squeeze = params.max_torque / params.hold_stiffness;
        for (k, theta) in closed_angles.iter().enumerate() {
            // joint angle 0 is the opening, positive closes
            let target = (opening - theta + squeeze) as f32;
            let (multibody, link) = self.world.multibody_joints.get_mut(self.joints[k]).ok_or_else(|| {
                FistdError::InvalidState("the finger joint vanished from the rapier world".into())
            })?;
            if let Some(link) = multibody.link_mut(link) {
                link.joint
                    .data
                    .set_motor_position(JointAxis::AngX, target, params.hold_stiffness as f32, HOLD_DAMPING)
                    .set_motor_max_force(JointAxis::AngX, params.hold_max_torque as f32);
            }
        }
        Ok(())
    }
}

/// Runs one grasp trial of `object` (at `object_pose`) with the gripper at `grasp_pose` (the grasp
/// frame of [`crate::sim::gripper`]) closing from `opening`.
pub fn run_trial(
    object: &ObjectModel,
    object_pose: &Pose,
    grasp_pose: &Pose,
    opening: f64,
    params: &TrialParams,
) -> Result<TrialResult> {
    params.validate()?;
    let g = &params.gripper;
    ensure_arg!(
        opening.is_finite() && opening > g.closed_angle() && opening <= g.max_opening,
        "opening must lie in ({:.3}, {:.3}] rad, got {opening}",
        g.closed_angle(),
        g.max_opening
    );
    let shape = convex_decomposition(&object.mesh);
    let body_type = if params.fix_while_closing { RigidBodyType::Fixed } else { RigidBodyType::Dynamic };
    let mut rig = build(object, &shape, object_pose, grasp_pose, opening, params, body_type)?;
    let steps = |t: f64| (t / params.dt).round().max(1.0) as usize;
    let every = steps(TRAJECTORY_PERIOD);
    let mut trajectory = vec![*object_pose];
    let mut step_and_record = |rig: &mut Rig, i: usize| -> Result<()> {
        rig.step_checked()?;
        if (i + 1).is_multiple_of(every) {
            trajectory.push(from_parry(rig.world.bodies[rig.object].position()));
        }
        Ok(())
    };
    for i in 0..steps(params.close_time) {
        step_and_record(&mut rig, i)?;
    }
    if params.fix_while_closing {
        rig.world.bodies[rig.object].set_body_type(RigidBodyType::Dynamic, true);
    }
    let start = centre(&rig);
    let closed_angles = [0, 1].map(|k| finger_angle(&rig, grasp_pose, g, k, opening));
    rig.hold_fingers(&closed_angles, opening, params)?;
    rig.world.gravity = vec_to_parry(&params.gravity);
    for i in 0..steps(params.hold_time) {
        step_and_record(&mut rig, i)?;
    }
    let end = centre(&rig);
    let body = &rig.world.bodies[rig.object];
    let final_pose = from_parry(body.position());
    let contacts = [0, 1].map(|k| finger_contact(&rig, k, &shape));
    let displacement = (end - start).norm();
    let success = displacement <= params.max_displacement && contacts.iter().all(Option::is_some);
    Ok(TrialResult {
        success,
        displacement,
        total_displacement: (final_pose.translation.vector - object_pose.translation.vector).norm(),
        rotation: final_pose.rotation.angle_to(&object_pose.rotation),
        contacts,
        closed_angles,
        final_pose,
        trajectory,
    })
}

/// A rig with the object (`object_body`: fixed or dynamic) at `object_pose`, the palm fixed at
/// `grasp_pose` and the fingers at `opening` on velocity motors; gravity off.
#[allow(clippy::too_many_arguments)]
pub(crate) fn build(
    object: &ObjectModel,
    shape: &SharedShape,
    object_pose: &Pose,
    grasp_pose: &Pose,
    opening: f64,
    params: &TrialParams,
    object_body: RigidBodyType,
) -> Result<Rig> {
    let g = &params.gripper;
    let mut world = PhysicsWorld::new();
    world.gravity = PVector::ZERO;
    world.integration_parameters.dt = params.dt as f32;
    let mu = params.friction as f32;

    let mprops = object_mass_properties(object);
    let (obj_body, obj_col) = world.insert(
        RigidBodyBuilder::new(object_body)
            .pose(to_parry(object_pose))
            .additional_mass_properties(mprops)
            .can_sleep(false),
        ColliderBuilder::new(shape.clone()).density(0.0).friction(mu),
    );

    let palm_box = g.palm_box();
    let (palm, _) = world.insert(
        RigidBodyBuilder::fixed().pose(to_parry(grasp_pose)),
        ColliderBuilder::cuboid(palm_box.half.x as f32, palm_box.half.y as f32, palm_box.half.z as f32)
            .position(to_parry(&palm_box.pose))
            .friction(mu),
    );
    let finger_boxes = [g.finger_box(Side::Pos, opening), g.finger_box(Side::Neg, opening)];
    let fingers = [0, 1].map(|k| {
        let side = Side::BOTH[k];
        let pivot = g.pivot(side);
        // the finger body's frame: the grasp frame's orientation, at the pivot
        let body_pose = grasp_pose * Translation3::from(pivot.coords);
        let local = Translation3::from(-pivot.coords) * finger_boxes[k].pose;
        let b = finger_boxes[k].half;
        let volume = 8.0 * b.x * b.y * b.z;
        let (body, col) = world.insert(
            RigidBodyBuilder::dynamic().pose(to_parry(&body_pose)).can_sleep(false),
            ColliderBuilder::cuboid(b.x as f32, b.y as f32, b.z as f32)
                .position(to_parry(&local))
                .density((params.finger_mass / volume) as f32)
                .friction(mu),
        );
        // positive joint angle closes the finger: about +z for the +y finger, -z for the other
        let axis = PVector::new(0.0, 0.0, side.sign() as f32);
        let joint = RevoluteJointBuilder::new(axis)
            .local_anchor1(point_to_parry(&pivot))
            .local_anchor2(PVector::ZERO)
            .limits([0.0, (opening - g.closed_angle()) as f32])
            .motor_model(MotorModel::ForceBased)
            .motor_velocity(params.close_speed as f32, (params.max_torque / params.close_speed) as f32 * 4.0)
            .motor_max_force(params.max_torque as f32)
            .contacts_enabled(false);
        (body, col, joint)
    });
    let mut out = [(obj_body, obj_col); 2];
    let mut joints = Vec::with_capacity(2);
    for (k, (body, col, joint)) in fingers.into_iter().enumerate() {
        let handle = world
            .insert_multibody_joint(palm, body, joint)
            .ok_or_else(|| FistdError::InvalidState("rapier refused the finger joint".into()))?;
        joints.push(handle);
        out[k] = (body, col);
    }
    let joints = [joints[0], joints[1]];
    Ok(Rig { world, joints, object: obj_body, object_collider: obj_col, fingers: out, finger_boxes })
}

/// Finger `k`'s current angle in the opening convention of [`crate::sim::gripper`].
pub(crate) fn finger_angle(rig: &Rig, grasp_pose: &Pose, g: &GripperParams, k: usize, opening: f64) -> f64 {
    let body = from_parry(rig.world.bodies[rig.fingers[k].0].position());
    let side = Side::BOTH[k];
    let u = grasp_pose.rotation.inverse() * body.rotation * g.finger_dir(side, opening);
    (side.sign() * u.y).atan2(-u.x)
}

pub(crate) fn centre(rig: &Rig) -> Point3<f64> {
    point_from_parry(rig.world.bodies[rig.object].translation())
}

/// Where finger `k` touches the object (world), from an exact query with a 1 mm tolerance.
pub(crate) fn finger_contact(rig: &Rig, k: usize, shape: &SharedShape) -> Option<Point3<f64>> {
    let finger = &rig.world.colliders[rig.fingers[k].1];
    let object = &rig.world.colliders[rig.object_collider];
    let b = rig.finger_boxes[k].half;
    let cuboid = Cuboid::new(vec_to_parry(&b));
    let c = query::contact(finger.position(), &cuboid, object.position(), &*shape.0, 1e-3).ok()??;
    Some(point_from_parry(c.point2))
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

    use super::*;

    /// A rig one of whose finger bodies turned non-finite (the state a physics blow-up leaves;
    /// rapier then panics on the joint constraints it builds from it, as it did in a training
    /// run): the next step is the [`DIVERGED`] error, not a panic.
    #[test]
    fn a_blown_up_rig_is_an_error_not_a_panic() {
        let obj =
            ObjectModel::from_mesh("block", TriMesh::cuboid(Vector3::new(0.03, 0.02, 0.015)), 0.2).unwrap();
        let params = TrialParams::default();
        let shape = convex_decomposition(&obj.mesh);
        let (x, y) = (Vector3::z(), Vector3::y());
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, x.cross(&y)]));
        let grasp =
            Pose::from_parts(Translation3::new(0.0, 0.0, -0.005), UnitQuaternion::from_rotation_matrix(&rot));
        let opening = 0.5;
        let mut rig =
            build(&obj, &shape, &Pose::identity(), &grasp, opening, &params, RigidBodyType::Dynamic).unwrap();
        for _ in 0..10 {
            rig.step_checked().unwrap();
        }
        rig.world.bodies[rig.fingers[0].0].set_angvel(PVector::new(f32::NAN, 0.0, 0.0), true);
        let err = rig.step_checked().unwrap_err();
        assert!(diverged(&err), "{err}");
        assert_eq!(err.to_string(), format!("numerical failure: {DIVERGED}"));
        assert!(!diverged(&FistdError::Numerical("something else".into())));
    }
}
