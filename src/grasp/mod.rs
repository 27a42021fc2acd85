//! Grasp detection for the Taurus gripper (Alg. 2, Section III-C) on any cloud with normals: raw
//! tactile points, uGPIS upsampled points or points of a full CAD model.
//!
//! For each interest point (farthest point sampling), the gripper's x axis is aligned with the
//! outward surface normal in the Darboux frame at the point, and every roll ψ, opening λ and depth
//! d of the search grid is tried: a placement passes `Contact_Filter` when the open gripper holds
//! no cloud point and both closing fingers meet the cloud; `GraspRefine` turns the first-touch
//! patches into contact points `E1, E2` and normals, scored by Eq. 7 and filtered by the criteria.
//! See [`crate::sim::gripper`] for the frame and parameter conventions.
pub mod cloud;
pub mod quality;
pub mod search;

use std::f64::consts::{FRAC_PI_3, FRAC_PI_6, PI};

use nalgebra::{Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

pub use cloud::{GraspCloud, MIN_POINTS};
pub use quality::{antipodal, mass_distribution_ok, quality_ok, soft_contact_ok, Antipodal, Obb};
use search::{place, refine, LocalPoint, Placement};

use crate::ensure_arg;
use crate::error::Result;
use crate::geometry::sampling::farthest_point_indices;
use crate::geometry::Pose;
use crate::sim::gripper::{GripperParams, Side};

/// A detected grasp. Contacts and normals are world-frame; index 0 is the `+y` finger.
#[derive(Clone, Debug, PartialEq)]
pub struct Grasp {
    /// The grasp frame (see [`crate::sim::gripper`]) to world.
    pub pose: Pose,
    /// Opening λ (rad) the fingers close from.
    pub opening: f64,
    /// Depth d (m) of the grasp centre below the interest point.
    pub depth: f64,
    /// Roll ψ (rad) about the approach axis, from the Darboux frame's first tangent.
    pub roll: f64,
    /// Antipodal score `cos α · cos β` (Eq. 7).
    pub score: f64,
    /// α (rad) at contact 0.
    pub alpha: f64,
    /// β (rad) at contact 1.
    pub beta: f64,
    /// Contact points E1 (`+y` finger) and E2 (`-y` finger), world.
    pub contacts: [Point3<f64>; 2],
    /// Unit outward surface normals at the contacts, world.
    pub contact_normals: [Vector3<f64>; 2],
    /// Index of the interest point in the input cloud.
    pub interest_point: usize,
}

/// Parameters of Alg. 2 and the criteria; `Default` is the paper's setting.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectParams {
    /// Gripper geometry.
    pub gripper: GripperParams,
    /// Number of interest points chosen by farthest point sampling (128).
    pub n_interest: usize,
    /// Rolls Ψ (rad): {0, π/6, π/3, π/2, 2π/3, 5π/6}.
    pub rolls: Vec<f64>,
    /// Openings Λ (rad): {π/6, π/3}.
    pub openings: Vec<f64>,
    /// Depths D (m): {0.02, 0.04}.
    pub depths: Vec<f64>,
    /// Smallest accepted score (0.5).
    pub min_score: f64,
    /// Largest accepted α and β (π/3, exclusive).
    pub max_angle: f64,
    /// Growth of the gripper boxes in the collision test (m), for the gaps of sampled clouds.
    pub collision_margin: f64,
    /// Radius of a finger's contact patch (m): the cloud points this close to the first touch
    /// and to the pad there give the contact point and normal.
    pub contact_patch: f64,
    /// Edge of the voxels (m) whose first point stands for the cloud in the collision and sweep
    /// tests (0.004; 0 uses every point). Contact patches always use every point.
    pub voxel: f64,
    /// Neighbourhood radius of the Darboux frame (m).
    pub frame_radius: f64,
    /// Smallest mean resultant length `|Σn| / k` of a contact patch's normals (0.95): patches on
    /// sharp edges, where normals disagree, are not contacts with a defined normal.
    pub min_normal_agreement: f64,
    /// Soft contact criterion distance (0.05 m) and angle (π/3).
    pub soft_contact_distance: f64,
    /// See `soft_contact_distance`.
    pub soft_contact_angle: f64,
    /// Mass distribution criterion: largest OBB volume ratio (3).
    pub max_volume_ratio: f64,
    /// Gravity (world), for the soft contact criterion.
    pub gravity: Vector3<f64>,
}

impl Default for DetectParams {
    fn default() -> Self {
        Self {
            gripper: GripperParams::default(),
            n_interest: 128,
            rolls: (0..6).map(|k| k as f64 * FRAC_PI_6).collect(),
            openings: vec![FRAC_PI_6, FRAC_PI_3],
            depths: vec![0.02, 0.04],
            min_score: 0.5,
            max_angle: FRAC_PI_3,
            collision_margin: 0.002,
            contact_patch: 0.003,
            voxel: 0.004,
            frame_radius: 0.01,
            min_normal_agreement: 0.95,
            soft_contact_distance: 0.05,
            soft_contact_angle: FRAC_PI_3,
            max_volume_ratio: 3.0,
            gravity: Vector3::new(0.0, 0.0, -9.81),
        }
    }
}

impl DetectParams {
    /// Checks every parameter's domain.
    pub fn validate(&self) -> Result<()> {
        self.gripper.validate()?;
        ensure_arg!(self.n_interest >= 1, "n_interest must be at least 1, got {}", self.n_interest);
        ensure_arg!(
            !self.rolls.is_empty() && self.rolls.iter().all(|r| r.is_finite()),
            "rolls must be a non-empty list of finite angles, got {:?}",
            self.rolls
        );
        ensure_arg!(
            !self.openings.is_empty()
                && self
                    .openings
                    .iter()
                    .all(|o| *o > self.gripper.closed_angle() && *o <= self.gripper.max_opening),
            "openings must be a non-empty list of angles in ({:.3}, {:.3}] rad, got {:?}",
            self.gripper.closed_angle(),
            self.gripper.max_opening,
            self.openings
        );
        ensure_arg!(
            !self.depths.is_empty()
                && self.depths.iter().all(|d| d.is_finite() && *d >= 0.0 && *d < self.gripper.finger_length),
            "depths must be a non-empty list in [0, finger_length = {}) m, got {:?}",
            self.gripper.finger_length,
            self.depths
        );
        let nonneg =
            [self.collision_margin, self.contact_patch, self.frame_radius, self.soft_contact_distance];
        ensure_arg!(
            nonneg.iter().all(|v| v.is_finite() && *v >= 0.0)
                && self.contact_patch > 0.0
                && self.frame_radius > 0.0,
            "collision_margin, soft_contact_distance, voxel must be >= 0 and contact_patch, frame_radius > 0 (m)"
        );
        ensure_arg!(
            self.min_score.is_finite() && self.max_angle.is_finite() && self.soft_contact_angle.is_finite(),
            "min_score, max_angle and soft_contact_angle must be finite"
        );
        ensure_arg!(
            (0.0..=1.0).contains(&self.min_normal_agreement),
            "min_normal_agreement must lie in [0, 1], got {}",
            self.min_normal_agreement
        );
        ensure_arg!(
            self.max_volume_ratio >= 1.0,
            "max_volume_ratio must be at least 1, got {}",
            self.max_volume_ratio
        );
        ensure_arg!(self.gravity.iter().all(|v| v.is_finite()), "gravity must be finite");
        Ok(())
    }
}

/// Detects grasps on a cloud (Alg. 2), best score first. With `com` (the object's centre of mass,
/// world) the soft contact and mass distribution criteria apply too.
pub fn detect(cloud: &GraspCloud, com: Option<&Point3<f64>>, params: &DetectParams) -> Result<Vec<Grasp>> {
    params.validate()?;
    let cloud = &cloud.with_voxel(params.voxel);
    if let Some(c) = com {
        ensure_arg!(c.coords.iter().all(|v| v.is_finite()), "com must be finite, got {c:?}");
    }
    let obb = com.and_then(|_| Obb::from_points(cloud.points()));
    let interest = farthest_point_indices(cloud.points(), params.n_interest.min(cloud.len()), 0);
    let mut grasps: Vec<Grasp> =
        interest.par_iter().flat_map_iter(|&i| grasps_at(cloud, i, com, obb.as_ref(), params)).collect();
    grasps.sort_by(|a, b| b.score.total_cmp(&a.score));
    Ok(grasps)
}

/// The accepted grasps at interest point `i` (Alg. 2 lines 2–9).
fn grasps_at(
    cloud: &GraspCloud,
    i: usize,
    com: Option<&Point3<f64>>,
    obb: Option<&Obb>,
    params: &DetectParams,
) -> Vec<Grasp> {
    let g = &params.gripper;
    let p = cloud.points()[i];
    let frame = cloud.darboux_frame(i, params.frame_radius);
    let max_depth = params.depths.iter().copied().fold(0.0, f64::max);
    let reach = g.bounding_radius() + max_depth + params.collision_margin;
    // neighbours in the Darboux frame (origin p, x along the normal)
    let x_lo = -max_depth - g.finger_thickness - params.collision_margin;
    let x_hi = g.finger_length + 2.0 * g.palm_half.x + params.collision_margin;
    let axis_reach = {
        let y = (g.pivot_half_separation + g.finger_length + g.finger_thickness).max(g.palm_half.y);
        let z = g.palm_half.z.max(g.finger_width / 2.0);
        (y + params.collision_margin).hypot(z + params.collision_margin)
    };
    // only points in the cylinder about the approach axis that any roll and depth can reach
    let near: Vec<(Vector3<f64>, u32)> = cloud
        .coarse_within(&p, reach)
        .into_iter()
        .map(|j| (frame.transpose() * (cloud.points()[j as usize] - p), j))
        .filter(|(l, _)| l.x >= x_lo && l.x <= x_hi && l.y.hypot(l.z) <= axis_reach)
        .collect();
    let z_reach = g.palm_half.z.max(g.finger_width / 2.0) + params.collision_margin;
    let x_top = g.finger_length + 2.0 * g.palm_half.x + params.collision_margin;
    let x_bottom = -g.finger_thickness - params.collision_margin;
    let mut out = Vec::new();
    let y_reach = g.pivot_half_separation + g.finger_length + g.finger_thickness + params.collision_margin;
    let y_reach = y_reach.max(g.palm_half.y + params.collision_margin);
    let mut slab = Vec::with_capacity(near.len());
    for &roll in &params.rolls {
        let (s, c) = roll.sin_cos();
        let rot = frame * Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
        for &depth in &params.depths {
            slab.clear();
            for (l, j) in &near {
                let z = -s * l.y + c * l.z;
                let x = l.x + depth;
                let y = c * l.y + s * l.z;
                if z.abs() <= z_reach && y.abs() <= y_reach && x <= x_top && x >= x_bottom {
                    slab.push(LocalPoint { p: Point3::new(x, y, z), index: *j });
                }
            }
            let pose = Pose::from_parts(
                Translation3::from(p.coords - frame.matrix().column(0) * depth),
                UnitQuaternion::from_rotation_matrix(&rot),
            );
            for &opening in &params.openings {
                let Placement::Grasps(touches) = place(g, &slab, opening, params.collision_margin) else {
                    continue;
                };
                if let Some(grasp) =
                    finish(cloud, &pose, &touches, [opening, depth, roll], i, com, obb, params)
                {
                    out.push(grasp);
                }
            }
        }
    }
    out
}

/// GraspRefine, the score and the criteria for one placement that passed Contact_Filter.
#[allow(clippy::too_many_arguments)]
fn finish(
    cloud: &GraspCloud,
    pose: &Pose,
    touches: &[(Point3<f64>, f64); 2],
    [opening, depth, roll]: [f64; 3],
    interest_point: usize,
    com: Option<&Point3<f64>>,
    obb: Option<&Obb>,
    params: &DetectParams,
) -> Option<Grasp> {
    let g = &params.gripper;
    let patches = [0, 1].map(|k| {
        // the full cloud's points near the first touch, on the pad there (GraspRefine)
        let side = Side::BOTH[k];
        let (touch, theta) = touches[k];
        let local = |q: &Point3<f64>| pose.inverse_transform_point(q);
        let (pivot, pad) = (g.pivot(side), g.pad_normal(side, theta));
        let r = params.contact_patch;
        cloud
            .within(&(pose * touch), r)
            .into_iter()
            .filter(|&j| {
                let q = local(&cloud.points()[j as usize]);
                q.z.abs() <= g.finger_width / 2.0 && (q - pivot).dot(&pad).abs() <= r
            })
            .collect::<Vec<u32>>()
    });
    let (e1, n1, agree1) = refine(cloud.points(), cloud.normals(), &patches[0]);
    let (e2, n2, agree2) = refine(cloud.points(), cloud.normals(), &patches[1]);
    // a patch whose normals disagree sits on an edge or corner, where the contact normal is
    // undefined: not a grasp
    if agree1.min(agree2) < params.min_normal_agreement {
        return None;
    }
    let a = antipodal(&e1, &n1, &e2, &n2)?;
    if !quality_ok(&a, params.min_score, params.max_angle) {
        return None;
    }
    if let Some(c) = com {
        let mid = Point3::from((e1.coords + e2.coords) / 2.0);
        let y = pose.rotation * Vector3::y();
        let ok = soft_contact_ok(
            &mid,
            c,
            &params.gravity,
            &y,
            params.soft_contact_distance,
            params.soft_contact_angle,
        );
        if !ok {
            return None;
        }
        if let Some(obb) = obb {
            let z = pose.rotation * Vector3::z();
            let centre = Point3::from(pose.translation.vector);
            if !mass_distribution_ok(obb, &centre, &z, params.max_volume_ratio) {
                return None;
            }
        }
    }
    Some(Grasp {
        pose: *pose,
        opening,
        depth,
        roll: roll.rem_euclid(2.0 * PI),
        score: a.score,
        alpha: a.alpha,
        beta: a.beta,
        contacts: [e1, e2],
        contact_normals: [n1, n2],
        interest_point,
    })
}
