//! A rapier3d world holding the object as a fixed trimesh collider and the probe as a kinematic
//! ball. Tactile readings are exact parry queries against the object's collider, not contact
//! manifolds, which go stale under rapier's contact recycling (DESIGN.md).
use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use parry3d::query::{self, PointQueryWithLocation, Ray, RayCast, ShapeCastOptions};
use parry3d::shape::{Ball, SharedShape, TriMesh as ParryTriMesh};
use rapier3d::prelude::{
    ActiveCollisionTypes, ColliderBuilder, ColliderHandle, ColliderSet, MassProperties, RigidBodyBuilder,
    RigidBodyHandle, RigidBodySet,
};

use crate::error::{FistdError, Result};
use crate::geometry::pose::{point_from_parry, point_to_parry, to_parry, vec_to_parry};
use crate::geometry::{Pose, TriMesh};

/// The object's collision shape, built once per mesh (the BVH build dominates) and shared, with
/// the smooth vertex normals that tactile readings report.
#[derive(Clone)]
pub struct ObjectShape {
    shape: SharedShape,
    faces: Arc<Vec<[u32; 3]>>,
    vertex_normals: Arc<Vec<Vector3<f64>>>,
}

impl ObjectShape {
    /// Builds the parry trimesh (single precision, object frame) of `mesh`.
    pub fn new(mesh: &TriMesh) -> Result<Self> {
        let v = mesh.vertices().iter().map(point_to_parry).collect();
        let tri = ParryTriMesh::new(v, mesh.faces().to_vec())
            .map_err(|e| FistdError::InvalidMesh(format!("cannot build a collision mesh: {e:?}")))?;
        Ok(Self {
            shape: SharedShape(Arc::new(tri)),
            faces: Arc::new(mesh.faces().to_vec()),
            vertex_normals: Arc::new(mesh.vertex_normals()),
        })
    }

    fn trimesh(&self) -> &ParryTriMesh {
        self.shape.as_trimesh().expect("ObjectShape always wraps a trimesh")
    }

    /// The smooth (Phong) normal on face `f` at barycentric coordinates `w`, object frame.
    fn smooth_normal(&self, f: usize, w: [f64; 3]) -> Vector3<f64> {
        let idx = self.faces[f];
        let n: Vector3<f64> = (0..3).map(|k| self.vertex_normals[idx[k] as usize] * w[k]).sum();
        n.try_normalize(1e-12).unwrap_or_else(Vector3::z)
    }

    /// The closest point of the surface, placed at `pose`, to `p` (world).
    pub fn closest_point(&self, pose: &Pose, p: &Point3<f64>) -> SurfacePoint {
        let local = pose.inverse_transform_point(p);
        let (proj, (face, location)) =
            self.trimesh().project_local_point_and_get_location(point_to_parry(&local), false);
        let w = location.barycentric_coordinates().unwrap_or([1.0 / 3.0; 3]).map(f64::from);
        let point = pose * point_from_parry(proj.point);
        let normal = pose.rotation * self.smooth_normal(face as usize, w);
        SurfacePoint { point, distance: (p - point).norm(), normal }
    }

    /// Casts a ball of `radius` from `from` along the unit `dir` for at most `max_dist` against
    /// the shape placed at `pose`; returns the travelled distance at first touch.
    ///
    /// parry's ball-versus-trimesh cast finds the first touch but stops up to ~0.5 mm inside the
    /// surface (measured), so its answer is refined by sphere tracing from a point safely before it:
    /// advancing by the current gap never penetrates, and the gap shrinks geometrically.
    pub fn cast_ball(
        &self,
        pose: &Pose,
        radius: f64,
        from: &Point3<f64>,
        dir: &Vector3<f64>,
        max_dist: f64,
    ) -> Option<f64> {
        let ball = Ball::new(radius as f32);
        let start = parry3d::math::Pose::from_translation(point_to_parry(from));
        let vel = vec_to_parry(&(dir * max_dist));
        let opts = ShapeCastOptions::with_max_time_of_impact(1.0);
        let hit = query::cast_shapes(
            &start,
            vel,
            &ball,
            &to_parry(pose),
            parry3d::math::Vector::ZERO,
            self.trimesh(),
            opts,
        )
        .ok()??;
        let rough = hit.time_of_impact as f64 * max_dist;
        let gap = |t: f64| self.closest_point(pose, &(from + dir * t)).distance - radius;
        let mut t = rough;
        let mut back = 1e-3;
        while t > 0.0 && gap(t) < 0.0 {
            t = (rough - back).max(0.0);
            back *= 2.0;
        }
        for _ in 0..64 {
            let g = gap(t);
            if g < 1e-6 {
                break;
            }
            t += g;
            if t > max_dist {
                return None;
            }
        }
        Some(t)
    }
}

/// The closest point of the object's surface to a query point.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    /// The point on the surface (world).
    pub point: Point3<f64>,
    /// Distance from the query point to `point`.
    pub distance: f64,
    /// The smooth surface normal at `point` (world; its sign follows the mesh's orientation).
    pub normal: Vector3<f64>,
}

impl SurfacePoint {
    /// The normal on the side of `from` (a probe centre): the side a sensor touches from.
    pub fn normal_towards(&self, from: &Point3<f64>) -> Vector3<f64> {
        if self.normal.dot(&(from - self.point)) >= 0.0 {
            self.normal
        } else {
            -self.normal
        }
    }
}

/// The world the probe explores: rapier body and collider sets with the fixed object and the
/// kinematic probe, plus the exact queries the probe needs.
pub struct TactileWorld {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    object: ColliderHandle,
    probe: RigidBodyHandle,
    shape: ObjectShape,
    pose: Pose,
    parry_pose: parry3d::math::Pose,
    probe_radius: f64,
    table: Option<f64>,
}

impl TactileWorld {
    /// A world with `shape` fixed at `pose` and a probe of `probe_radius` metres at `probe_at`.
    pub fn new(shape: ObjectShape, pose: Pose, probe_radius: f64, probe_at: Point3<f64>) -> Self {
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let parry_pose = to_parry(&pose);
        let object_body = bodies.insert(RigidBodyBuilder::fixed().pose(parry_pose));
        // A fixed body's mass is never used, and by density rapier would integrate it over the
        // trimesh at every reset (~4 % of a variance-on step in a profile of the batched env).
        let collider = ColliderBuilder::new(shape.shape.clone()).mass_properties(MassProperties::default());
        let object = colliders.insert_with_parent(collider, object_body, &mut bodies);
        let probe = bodies
            .insert(RigidBodyBuilder::kinematic_position_based().translation(point_to_parry(&probe_at)));
        // A kinematic probe only touches fixed geometry with all collision types on.
        colliders.insert_with_parent(
            ColliderBuilder::ball(probe_radius as f32).active_collision_types(ActiveCollisionTypes::all()),
            probe,
            &mut bodies,
        );
        Self { bodies, colliders, object, probe, shape, pose, parry_pose, probe_radius, table: None }
    }

    /// The same world with a table top at height `table` (world z) under the object: the probe
    /// cannot go below it (see [`probe_floor`](Self::probe_floor)).
    pub fn with_table(mut self, table: f64) -> Self {
        self.table = Some(table);
        self
    }

    /// The table top's height, when the object rests on a table.
    pub fn table_height(&self) -> Option<f64> {
        self.table
    }

    /// The lowest height the probe centre can reach: a probe radius above the table top.
    pub fn probe_floor(&self) -> Option<f64> {
        self.table.map(|t| t + self.probe_radius)
    }

    /// Moves the object to `pose` (it was pushed: a movable object on a table).
    pub fn set_object_pose(&mut self, pose: Pose) {
        self.pose = pose;
        self.parry_pose = to_parry(&pose);
        if let Some(body) = self.colliders[self.object].parent() {
            self.bodies[body].set_position(self.parry_pose, false);
        }
    }

    /// The object's pose (object frame to world).
    pub fn object_pose(&self) -> &Pose {
        &self.pose
    }

    /// The probe radius in metres.
    pub fn probe_radius(&self) -> f64 {
        self.probe_radius
    }

    /// The probe body's centre.
    pub fn probe_position(&self) -> Point3<f64> {
        point_from_parry(self.bodies[self.probe].translation())
    }

    /// Moves the kinematic probe body (it carries no dynamics of its own while exploring).
    pub fn set_probe_position(&mut self, p: Point3<f64>) {
        self.bodies[self.probe].set_translation(point_to_parry(&p), true);
    }

    /// The rapier collider of the object.
    pub fn object_collider(&self) -> ColliderHandle {
        self.object
    }

    /// The rapier sets, for code that steps dynamics in this world.
    pub fn sets(&self) -> (&RigidBodySet, &ColliderSet) {
        (&self.bodies, &self.colliders)
    }

    /// The closest point on the object's surface to `p` (the surface, not the solid: a point
    /// inside a closed mesh gets its distance to the nearest wall).
    pub fn closest_point(&self, p: &Point3<f64>) -> SurfacePoint {
        self.shape.closest_point(&self.pose, p)
    }

    /// Casts the probe ball from `from` along the unit `dir` for at most `max_dist`; returns the
    /// travelled distance at first touch (see [`ObjectShape::cast_ball`]).
    pub fn cast_probe(&self, from: &Point3<f64>, dir: &Vector3<f64>, max_dist: f64) -> Option<f64> {
        self.shape.cast_ball(&self.pose, self.probe_radius, from, dir, max_dist)
    }

    /// Casts a ray against the object: (distance, unit surface normal facing the ray origin).
    pub fn cast_ray(
        &self,
        from: &Point3<f64>,
        dir: &Vector3<f64>,
        max_dist: f64,
    ) -> Option<(f64, Vector3<f64>)> {
        let ray = Ray::new(point_to_parry(from), vec_to_parry(dir));
        let hit =
            self.shape.trimesh().cast_ray_and_get_normal(&self.parry_pose, &ray, max_dist as f32, false)?;
        let mut n = point_from_parry(hit.normal).coords;
        if n.dot(dir) > 0.0 {
            n = -n;
        }
        Some((hit.time_of_impact as f64, n))
    }
}
