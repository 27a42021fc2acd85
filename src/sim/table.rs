//! An object resting on a table (the paper's future work, Section V: "relax the assumption that the
//! configuration of the object needs to remain unchanged during tactile exploration").
//!
//! A rapier world holds a fixed support plane and the object as a dynamic body (its convex
//! decomposition, catalogue mass and inertia, friction). The object is dropped from just above the
//! table and settles onto a stable face; a touch then pushes it with a bounded force, and it may
//! slide or topple before it comes to rest again. Everything runs on one thread with a fixed step,
//! so a scene is deterministic.
use nalgebra::{Point3, Vector3};
use parry3d::math::Vector as PVector;
use rapier3d::prelude::{ColliderBuilder, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle};

use crate::ensure_arg;
use crate::error::{FistdError, Result};
use crate::geometry::pose::{from_parry, point_to_parry, to_parry, vec_to_parry};
use crate::geometry::{Pose, TriMesh};
use crate::objects::ObjectModel;
use crate::sim::trial::{convex_decomposition, object_mass_properties, step_sane};

/// A horizontal support plane (world z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Table {
    /// Height of the table top (world z, metres).
    pub height: f64,
    /// Friction coefficient of table and object (rapier averages the two; both get this value).
    /// 0.5 is about wood or plastic on a laminate table top.
    pub friction: f64,
}

impl Table {
    /// Checks the height is finite and the friction non-negative.
    pub fn validate(&self) -> Result<()> {
        ensure_arg!(self.height.is_finite(), "the table height must be finite, got {}", self.height);
        ensure_arg!(
            self.friction.is_finite() && self.friction >= 0.0,
            "the table friction must be finite and >= 0, got {}",
            self.friction
        );
        Ok(())
    }
}

/// How long the scene simulates and when the object counts as at rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SettleParams {
    /// Physics step (s).
    pub dt: f64,
    /// Longest simulated time to come to rest (s) after a drop or a push.
    pub max_time: f64,
    /// The object is at rest once its speed stays below this (m/s) ...
    pub rest_speed: f64,
    /// ... and its angular speed below this (rad/s) ...
    pub rest_spin: f64,
    /// ... for this long (s).
    pub rest_time: f64,
    /// Angular damping of the object (1/s): rapier has no rolling resistance, so without it a
    /// mug on its side rocks, and a can rolls, for ever.
    pub angular_damping: f64,
}

impl Default for SettleParams {
    fn default() -> Self {
        Self {
            dt: 1.0 / 200.0,
            max_time: 2.0,
            rest_speed: 5e-3,
            rest_spin: 0.1,
            rest_time: 0.1,
            angular_damping: 5.0,
        }
    }
}

/// The lowest point of `mesh` at `pose` (world z).
pub fn lowest_point(mesh: &TriMesh, pose: &Pose) -> f64 {
    mesh.vertices().iter().map(|v| (pose * v).z).fold(f64::INFINITY, f64::min)
}

/// rapier's tolerances are scaled to a 1 m length unit (5 mm allowed penetration, 2 cm contact
/// prediction, manifolds recycled over 5 cm): at the scale of a mug they make resting contacts
/// jitter for seconds. A 10 cm unit, and fresh manifolds every step, let objects come to rest.
pub fn scale_for_tabletop(p: &mut rapier3d::prelude::IntegrationParameters) {
    p.length_unit = 0.1;
    p.contact_recycling = false;
}

/// A table and an object on it, simulated.
pub struct TableScene {
    world: PhysicsWorld,
    table: RigidBodyHandle,
    object: RigidBodyHandle,
    settle: SettleParams,
}

/// The table slab's half side and half thickness (m): far wider than any workspace.
const TABLE_HALF_SIDE: f32 = 20.0;
const TABLE_HALF_THICKNESS: f32 = 0.5;

/// The table's collider for a body at the table top's height: a thick slab below it rather than a
/// half-space, because rapier's compound-versus-half-space contacts jitter (a VHACD mug never came
/// to rest on one) and its box contacts do not.
pub(crate) fn table_slab(table: &Table) -> ColliderBuilder {
    ColliderBuilder::cuboid(TABLE_HALF_SIDE, TABLE_HALF_SIDE, TABLE_HALF_THICKNESS)
        .translation(PVector::new(0.0, 0.0, -TABLE_HALF_THICKNESS))
        .friction(table.friction as f32)
}

/// Why a table scene stopped: its physics blew up (a non-finite body state, or rapier panicking
/// on one).
pub const TABLE_DIVERGED: &str = "the physics simulation of the object on the table diverged";

/// Gap (m) between the table and the object's lowest point when it is dropped.
const DROP_GAP: f64 = 1e-3;

impl TableScene {
    /// `object` held at `pose` (translated straight up or down so its lowest point is [`DROP_GAP`]
    /// above the table) and released: call [`settle`](Self::settle) to let it come to rest.
    pub fn drop(object: &ObjectModel, pose: &Pose, table: &Table, settle: SettleParams) -> Result<Self> {
        let mut start = *pose;
        start.translation.vector.z += table.height + DROP_GAP - lowest_point(&object.mesh, pose);
        Self::place(object, &start, table, settle)
    }

    /// `object` released at `pose` exactly as given, e.g. a pose it already rests in (a drop would
    /// lift it by the gap between its mesh and its convex parts, and a ball would roll off on
    /// landing): call [`settle`](Self::settle) to let it come to rest.
    pub fn place(object: &ObjectModel, pose: &Pose, table: &Table, settle: SettleParams) -> Result<Self> {
        table.validate()?;
        ensure_arg!(
            settle.dt > 0.0 && settle.dt <= 0.02 && settle.max_time >= 0.0 && settle.rest_time >= 0.0,
            "settle parameters: dt in (0, 0.02] s, max_time and rest_time >= 0, got {settle:?}"
        );
        let mut world = PhysicsWorld::new();
        world.gravity = PVector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = settle.dt as f32;
        scale_for_tabletop(&mut world.integration_parameters);
        let mu = table.friction as f32;
        let (table_body, _) = world.insert(
            RigidBodyBuilder::fixed().translation(PVector::new(0.0, 0.0, table.height as f32)),
            table_slab(table),
        );
        let (body, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .pose(to_parry(pose))
                .additional_mass_properties(object_mass_properties(object))
                .angular_damping(settle.angular_damping as f32)
                .can_sleep(false),
            ColliderBuilder::new(convex_decomposition(&object.mesh)).density(0.0).friction(mu),
        );
        Ok(Self { world, table: table_body, object: body, settle })
    }

    /// The object's pose (object frame to world).
    pub fn object_pose(&self) -> Pose {
        from_parry(self.world.bodies[self.object].position())
    }

    /// The table top's height (world z).
    pub fn table_height(&self) -> f64 {
        f64::from(self.world.bodies[self.table].translation().z)
    }

    /// Moves table and object together by `shift` (the scene is translation invariant, so this
    /// changes nothing in how it evolves).
    pub fn translate(&mut self, shift: &Vector3<f64>) {
        let d = vec_to_parry(shift);
        for h in [self.table, self.object] {
            let body = &mut self.world.bodies[h];
            let moved = body.translation() + d;
            body.set_translation(moved, false);
        }
    }

    /// Simulates until the object is at rest or [`SettleParams::max_time`] has passed, then holds
    /// it still; returns whether it came to rest by itself. A simulation that blows up (a
    /// non-finite body state, or rapier panicking on one) is the [`TABLE_DIVERGED`] error.
    pub fn settle(&mut self) -> Result<bool> {
        let s = self.settle;
        let (max_steps, rest_steps) =
            ((s.max_time / s.dt).round() as usize, (s.rest_time / s.dt).round() as usize);
        let mut slow = 0;
        for _ in 0..max_steps {
            self.step()?;
            let body = &self.world.bodies[self.object];
            let still =
                body.linvel().length() < s.rest_speed as f32 && body.angvel().length() < s.rest_spin as f32;
            slow = if still { slow + 1 } else { 0 };
            if slow > rest_steps {
                self.hold_still();
                return Ok(true);
            }
        }
        self.hold_still();
        Ok(false)
    }

    /// One physics step, checked ([`step_sane`]).
    fn step(&mut self) -> Result<()> {
        if step_sane(&mut self.world) {
            Ok(())
        } else {
            Err(FistdError::Numerical(TABLE_DIVERGED.into()))
        }
    }

    /// Zeroes the object's velocity: at rest it stops the solver's residual jitter from creeping
    /// it along; after [`SettleParams::max_time`] it ends a slow rocking that damping has not.
    fn hold_still(&mut self) {
        let body = &mut self.world.bodies[self.object];
        body.set_linvel(PVector::ZERO, false);
        body.set_angvel(PVector::ZERO, false);
    }

    /// A touch: the probe presses on the object at `point` (world, on its surface; the point moves
    /// with the object) with `force` (world, N) until that point has moved `depth` metres along
    /// the force (the probe's travel past first contact; a moving object then leaves it) or
    /// `max_time` seconds have passed; then the object settles. Static friction may hold it still.
    /// Returns whether it came to rest; a simulation that blows up is the [`TABLE_DIVERGED`] error.
    pub fn press(
        &mut self,
        point: &Point3<f64>,
        force: &Vector3<f64>,
        depth: f64,
        max_time: f64,
    ) -> Result<bool> {
        ensure_arg!(
            depth.is_finite() && depth >= 0.0 && max_time.is_finite() && max_time >= 0.0,
            "a press needs a depth >= 0 m and a time >= 0 s, got {depth} and {max_time}"
        );
        let dir = force.try_normalize(1e-12);
        let (Some(dir), true) = (dir, force.iter().all(|f| f.is_finite())) else {
            ensure_arg!(force.iter().all(|f| f.is_finite()), "the press force must be finite, got {force:?}");
            return Ok(true); // no force: nothing touches it, nothing to simulate
        };
        let local = self.object_pose().inverse_transform_point(point);
        let steps = (max_time / self.settle.dt).round() as usize;
        let (handle, f) = (self.object, vec_to_parry(force));
        for _ in 0..steps {
            let body = &mut self.world.bodies[handle];
            let at = from_parry(body.position()) * local;
            if (at - point).dot(&dir) >= depth {
                break;
            }
            body.reset_forces(true);
            body.reset_torques(true); // add_force_at_point adds a torque too
            body.add_force_at_point(f, point_to_parry(&at), true);
            self.step()?;
        }
        self.world.bodies[handle].reset_forces(true);
        self.world.bodies[handle].reset_torques(true);
        self.settle()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    const G: f64 = 9.81;

    fn cube(mass: f64) -> ObjectModel {
        ObjectModel::from_mesh("cube", TriMesh::cuboid(Vector3::new(0.03, 0.03, 0.03)), mass).unwrap()
    }

    #[test]
    fn a_tilted_cube_settles_flat_on_the_table() {
        let table = Table { height: -0.1, friction: 0.5 };
        let tilt = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.7);
        let pose = Isometry3::from_parts(Translation3::new(0.01, 0.0, 0.0), tilt);
        let mut scene = TableScene::drop(&cube(0.2), &pose, &table, SettleParams::default()).unwrap();
        assert!(scene.settle().unwrap(), "the cube did not come to rest");
        let rest = scene.object_pose();
        // a face down: the centre is half a side above the table, and some cube axis is vertical
        assert!((rest.translation.vector.z - (table.height + 0.03)).abs() < 1e-3, "{rest}");
        let up = (0..3).map(|k| (rest.rotation * Vector3::ith(k, 1.0)).z.abs()).fold(0.0, f64::max);
        assert!(up > 0.999, "no axis vertical: {up}");
    }

    /// A scene whose object's pose turned non-finite (the state a blow-up leaves): settling and
    /// pressing are the [`TABLE_DIVERGED`] error, not a panic. (rapier itself zeroes non-finite
    /// velocities of a free body, so a blow-up shows in the pose.)
    #[test]
    fn a_blown_up_table_scene_is_an_error_not_a_panic() {
        let table = Table { height: 0.0, friction: 0.5 };
        let diverged = format!("numerical failure: {TABLE_DIVERGED}");
        for press in [false, true] {
            let mut scene =
                TableScene::drop(&cube(0.2), &Isometry3::identity(), &table, SettleParams::default())
                    .unwrap();
            assert!(scene.settle().unwrap());
            let at = Point3::new(-0.03, 0.0, scene.object_pose().translation.vector.z);
            scene.world.bodies[scene.object].set_translation(PVector::new(f32::NAN, 0.0, 0.0), true);
            let err = if press {
                scene.press(&at, &Vector3::new(0.5, 0.0, 0.0), 0.002, 0.2).unwrap_err()
            } else {
                scene.settle().unwrap_err()
            };
            assert_eq!(err.to_string(), diverged);
        }
    }

    #[test]
    fn a_push_below_friction_does_not_move_the_object_and_one_above_slides_it_as_coulomb_says() {
        let (m, mu) = (0.2, 0.5);
        let table = Table { height: 0.0, friction: mu };
        let pose = Isometry3::identity();
        let mut scene = TableScene::drop(&cube(m), &pose, &table, SettleParams::default()).unwrap();
        scene.settle().unwrap();
        let start = scene.object_pose().translation.vector;
        // through the centre of mass, so the cube slides without tipping
        let at = Point3::new(-0.03, 0.0, start.z);
        scene.press(&at, &Vector3::new(0.5 * mu * m * G, 0.0, 0.0), 1.0, 0.2).unwrap();
        let moved = (scene.object_pose().translation.vector - start).norm();
        assert!(moved < 5e-4, "a push of half the friction force moved the cube {moved} m");
        let (f, t) = (2.0 * mu * m * G, 0.1);
        let start = scene.object_pose().translation.vector;
        let at = Point3::new(start.x - 0.03, 0.0, start.z);
        scene.press(&at, &Vector3::new(f, 0.0, 0.0), 1.0, t).unwrap();
        let moved = scene.object_pose().translation.vector - start;
        // Coulomb: accelerates at (F - mu m g)/m for t, then decelerates at mu g to rest
        let a = (f - mu * m * G) / m;
        let v = a * t;
        let expected = 0.5 * a * t * t + v * v / (2.0 * mu * G);
        assert!((moved.x - expected).abs() < 0.15 * expected, "slid {} m, Coulomb says {expected}", moved.x);
        assert!(moved.y.abs() < 0.1 * expected && moved.z.abs() < 1e-3, "{moved}");
        // a press that ends after 2 mm of travel: the push's work (F - mu m g) d turns into sliding
        // against friction, so the cube stops (F - mu m g) d / (mu m g) further on
        let start = scene.object_pose().translation.vector;
        let at = Point3::new(start.x - 0.03, 0.0, start.z);
        let depth = 0.002;
        scene.press(&at, &Vector3::new(f, 0.0, 0.0), depth, 1.0).unwrap();
        let moved = (scene.object_pose().translation.vector - start).x;
        let expected = depth + (f - mu * m * G) * depth / (mu * m * G);
        assert!((moved - expected).abs() < 0.25 * expected, "slid {moved} m, work-energy says {expected}");
    }
}
