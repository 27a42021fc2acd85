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
pub mod grid;
pub mod quality;
pub mod search;

use std::f64::consts::{FRAC_PI_3, FRAC_PI_6, PI};

use nalgebra::{Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

pub use cloud::{GraspCloud, MIN_POINTS};
use grid::DenseGrid;
pub use quality::{antipodal, mass_distribution_ok, quality_ok, soft_contact_ok, Antipodal, Obb};
use search::{place_fingers, refine, PalmTest, Placement, Slab};

use crate::ensure_arg;
use crate::error::Result;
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
    /// Shift (m) of the grasp centre along the closing axis y by GraspRefine's centring (0 when
    /// the placement was not moved): the centre is `p − d n + offset · y`.
    pub offset: f64,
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
    /// GraspRefine centres the fingers on the contacts: a placement whose contacts' midpoint lies
    /// more than this (m) off the approach axis is moved along y to put it on the axis, if the moved
    /// gripper passes Contact_Filter too (0.002; infinity never moves a placement).
    pub centring_tolerance: f64,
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
            centring_tolerance: 0.002,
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
            self.centring_tolerance >= 0.0,
            "centring_tolerance must be >= 0 (m; infinity turns centring off), got {}",
            self.centring_tolerance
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
    if let Some(c) = com {
        ensure_arg!(c.coords.iter().all(|v| v.is_finite()), "com must be finite, got {c:?}");
    }
    let prep = Prepared::new(cloud, params);
    let obb = com.and_then(|_| Obb::from_points(cloud.points()));
    let interest = cloud::farthest_points(cloud.points(), params.n_interest);
    // On the crate's pool even when called from a batch slot run on the caller's thread.
    let mut grasps: Vec<Grasp> = crate::parallel::install(|| {
        interest.par_iter().flat_map_iter(|&i| grasps_at(&prep, i, com, obb.as_ref(), params)).collect()
    });
    grasps.sort_by(|a, b| b.score.total_cmp(&a.score));
    Ok(grasps)
}

/// What every interest point's search reads, built once per cloud: the voxel subset that stands
/// for the cloud in the collision and sweep tests (with a grid of its own) and a fine grid of every
/// point for the contact patches.
struct Prepared<'a> {
    cloud: &'a GraspCloud,
    /// Positions of the voxel subset's points, ascending by cloud index.
    coarse_points: Vec<Point3<f64>>,
    coarse_grid: DenseGrid,
    fine_grid: DenseGrid,
}

impl<'a> Prepared<'a> {
    fn new(cloud: &'a GraspCloud, params: &DetectParams) -> Self {
        let coarse_points: Vec<Point3<f64>> = match params.voxel > 0.0 {
            true => cloud::voxel_subset(cloud.points(), params.voxel)
                .into_iter()
                .map(|j| cloud.points()[j as usize])
                .collect(),
            false => cloud.points().to_vec(),
        };
        let coarse_grid = DenseGrid::new(&coarse_points, search_reach(params) / 2.0);
        let fine_grid = DenseGrid::new(cloud.points(), params.contact_patch);
        Self { cloud, coarse_points, coarse_grid, fine_grid }
    }
}

impl Prepared<'_> {
    /// Indices (into the voxel subset) of its points within `radius` of `q`, ascending.
    fn ball(&self, q: &Point3<f64>, radius: f64) -> Vec<u32> {
        let n = self.coarse_points.len();
        if n <= BRUTE_FORCE_BALL {
            // the ball holds most of a small subset: one ordered pass beats gathering and sorting
            let r2 = radius * radius;
            (0..n as u32).filter(|&k| (self.coarse_points[k as usize] - q).norm_squared() <= r2).collect()
        } else {
            self.coarse_grid.within(&self.coarse_points, q, radius)
        }
    }
}

/// Voxel subsets up to this size are searched point by point for an interest point's neighbours.
const BRUTE_FORCE_BALL: usize = 20_000;

/// Radius about an interest point beyond which no cloud point can meet any candidate gripper.
fn search_reach(params: &DetectParams) -> f64 {
    let max_depth = params.depths.iter().copied().fold(0.0, f64::max);
    params.gripper.bounding_radius() + max_depth + params.collision_margin
}

/// How far (m) GraspRefine's centring may move a placement along its closing axis: the
/// neighbourhood of an interest point is gathered this much wider than the unmoved gripper reaches.
const CENTRING_REACH: f64 = 0.04;

/// The voxel points near interest point `p` in its Darboux frame `frame` (origin p, x along the
/// normal), ascending by cloud index: those in the cylinder about the approach axis that any roll,
/// depth and centring shift of the gripper can reach.
fn neighbourhood(
    prep: &Prepared<'_>,
    p: &Point3<f64>,
    frame: &Rotation3<f64>,
    params: &DetectParams,
) -> Slab {
    let (g, m) = (&params.gripper, params.collision_margin);
    let max_depth = params.depths.iter().copied().fold(0.0, f64::max);
    let shift = if params.centring_tolerance.is_finite() { CENTRING_REACH } else { 0.0 };
    let x_lo = -max_depth - g.finger_thickness - m;
    let x_hi = g.finger_length + 2.0 * g.palm_half.x + m;
    let axis_reach = {
        let y = (g.pivot_half_separation + g.finger_length + g.finger_thickness).max(g.palm_half.y);
        let z = g.palm_half.z.max(g.finger_width / 2.0);
        (y + m).hypot(z + m) + shift
    };
    let axis_reach2 = axis_reach * axis_reach;
    let frame_t = frame.transpose();
    let mut near = Slab::default();
    for k in prep.ball(p, search_reach(params) + shift) {
        let l = frame_t * (prep.coarse_points[k as usize] - p);
        if l.x >= x_lo && l.x <= x_hi && l.y * l.y + l.z * l.z <= axis_reach2 {
            near.push(l.x, l.y, l.z);
        }
    }
    near
}

/// The accepted grasps at interest point `i` (Alg. 2 lines 2–9).
///
/// The neighbourhood within the gripper's reach is gathered and expressed in the Darboux frame once;
/// each roll then rotates it about the approach axis (a 2-D rotation of y and z) and each depth
/// shifts it along x, keeping only the slab the gripper's boxes and sweeps can reach. The points stay
/// in ascending cloud order throughout, so every test sees them as the direct search would.
fn grasps_at(
    prep: &Prepared<'_>,
    i: usize,
    com: Option<&Point3<f64>>,
    obb: Option<&Obb>,
    params: &DetectParams,
) -> Vec<Grasp> {
    let g = &params.gripper;
    let cloud = prep.cloud;
    let p = cloud.points()[i];
    let frame = cloud.darboux_frame(i, params.frame_radius);
    let near = neighbourhood(prep, &p, &frame, params);
    let x_top = g.finger_length + 2.0 * g.palm_half.x + params.collision_margin;
    let x_bottom = -g.finger_thickness - params.collision_margin;
    let mut out = Vec::new();
    let y_reach = g.pivot_half_separation + g.finger_length + g.finger_thickness + params.collision_margin;
    let y_reach = y_reach.max(g.palm_half.y + params.collision_margin);
    let palm = PalmTest::new(g, params.collision_margin);
    let finger_z = g.finger_width / 2.0 + params.collision_margin;
    // per roll: the points in the fingers' closing plane, and whether the palm holds a point at each
    // depth
    let mut fingers = Slab::zeros(near.len());
    let mut palm_hit = vec![false; params.depths.len()];
    let mut palm_x = vec![0.0; near.len()];
    for &roll in &params.rolls {
        let (s, c) = roll.sin_cos();
        let (mut kept, mut in_palm) = (0, 0);
        let [fx, fy, fz] = [&mut fingers.x, &mut fingers.y, &mut fingers.z];
        for ((&lx, &ly), &lz) in near.x.iter().zip(&near.y).zip(&near.z) {
            let z = -s * ly + c * lz;
            let y = c * ly + s * lz;
            // the points across the palm's face, tested per depth below
            palm_x[in_palm] = lx;
            in_palm += usize::from((y.abs() <= palm.y()) & (z.abs() <= palm.z()));
            // branch-free compaction of the points the fingers can reach (`kept` < near.len())
            fx[kept] = lx;
            fy[kept] = y;
            fz[kept] = z;
            kept += usize::from((z.abs() <= finger_z) & (y.abs() <= y_reach));
        }
        let slab = fingers.coords(kept);
        // the palm does not depend on the opening: one test per depth serves both
        let palm_x = &palm_x[..in_palm];
        for (hit, &depth) in palm_hit.iter_mut().zip(&params.depths) {
            *hit = palm_x.iter().any(|&x| palm.hits_x(x + depth));
        }
        let rot = frame * Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
        for (&depth, &hit) in params.depths.iter().zip(&palm_hit) {
            if hit {
                continue;
            }
            let pose = Pose::from_parts(
                Translation3::from(p.coords - frame.matrix().column(0) * depth),
                UnitQuaternion::from_rotation_matrix(&rot),
            );
            for &opening in &params.openings {
                let placement =
                    place_fingers(g, slab, depth, [x_bottom, x_top], opening, params.collision_margin);
                let Placement::Grasps(touches) = placement else {
                    continue;
                };
                let at = [opening, depth, roll];
                out.extend(grasp_refine(prep, &near, [s, c], &pose, touches, at, i, com, obb, params));
            }
        }
    }
    out
}

/// GraspRefine's contacts for first touches `touches` (grasp frame of `pose`): per finger the
/// full cloud's points within `contact_patch` of the touch, on the pad there and facing it (outward
/// normal against the pad normal), reduced to their centroid, mean normal and normal agreement (see
/// [`refine`]).
fn contacts(
    prep: &Prepared<'_>,
    pose: &Pose,
    touches: &[(Point3<f64>, f64); 2],
    params: &DetectParams,
) -> [(Point3<f64>, Vector3<f64>, f64); 2] {
    let g = &params.gripper;
    let cloud = prep.cloud;
    [0, 1].map(|k| {
        let side = Side::BOTH[k];
        let (touch, theta) = touches[k];
        let local = |q: &Point3<f64>| pose.inverse_transform_point(q);
        let (pivot, pad) = (g.pivot(side), g.pad_normal(side, theta));
        let r = params.contact_patch;
        let patch: Vec<u32> = prep
            .fine_grid
            .within(cloud.points(), &(pose * touch), r)
            .into_iter()
            .filter(|&j| {
                // on the pad, and facing it: the far side of a wall thinner than the patch is
                // not where this finger touches
                let q = local(&cloud.points()[j as usize]);
                let facing = pose.inverse_transform_vector(&cloud.normals()[j as usize]).dot(&pad) < 0.0;
                facing && q.z.abs() <= g.finger_width / 2.0 && (q - pivot).dot(&pad).abs() <= r
            })
            .collect();
        refine(cloud.points(), cloud.normals(), &patch)
    })
}

/// GraspRefine's centring: the placement at `pose` moved along its closing axis y so that the
/// contacts' midpoint lies on the approach axis, when it is more than `centring_tolerance` and at
/// most [`CENTRING_REACH`] off and the moved gripper (at `opening`) passes Contact_Filter; `near` is
/// the interest point's [`neighbourhood`], `s`, `c` the roll's sine and cosine. Returns the pose,
/// first touches and shift to use.
///
/// Alg. 2 aligns the approach axis with the normal at the interest point, so one finger can meet
/// the object at once and the other only near the closed position; GraspRefine is not spelt out
/// in the paper, and here it puts the object between the fingers, as a gripper closing both
/// fingers on a resting object would (docs/DEVIATIONS.md).
fn centre(
    prep: &Prepared<'_>,
    near: &Slab,
    [s, c, depth, opening]: [f64; 4],
    pose: &Pose,
    touches: [(Point3<f64>, f64); 2],
    params: &DetectParams,
) -> (Pose, [(Point3<f64>, f64); 2], f64) {
    let unmoved = (*pose, touches, 0.0);
    if !params.centring_tolerance.is_finite() {
        return unmoved;
    }
    let [(e1, ..), (e2, ..)] = contacts(prep, pose, &touches, params);
    let offset = pose.inverse_transform_point(&Point3::from((e1.coords + e2.coords) / 2.0)).y;
    if offset.abs() <= params.centring_tolerance || offset.abs() > CENTRING_REACH {
        return unmoved;
    }
    // the neighbourhood in the moved grasp frame (the roll's rotation, the depth and the shift),
    // tested as `place` does: the palm first, then the fingers
    let [x_bottom, x_top, y_reach, z_reach] = slab_bounds(params);
    let (g, margin) = (&params.gripper, params.collision_margin);
    let palm = PalmTest::new(g, margin);
    let mut pts = Slab::default();
    for i in 0..near.len() {
        let (ly, lz) = (near.y[i], near.z[i]);
        let q = Point3::new(near.x[i] + depth, c * ly + s * lz - offset, -s * ly + c * lz);
        if q.z.abs() <= z_reach && q.y.abs() <= y_reach && q.x <= x_top && q.x >= x_bottom {
            if palm.hits(&q) {
                return unmoved;
            }
            pts.push(q.x, q.y, q.z);
        }
    }
    let all = [f64::NEG_INFINITY, f64::INFINITY];
    match place_fingers(g, pts.coords(pts.len()), 0.0, all, opening, margin) {
        Placement::Grasps(moved) => (pose * Translation3::new(0.0, offset, 0.0), moved, offset),
        _ => unmoved,
    }
}

/// GraspRefine (Alg. 2 line 8) for a placement that passed Contact_Filter: scored and filtered by
/// [`finish`] as found and, if accepted, replaced by the centred placement (see [`centre`]) when
/// that is accepted too.
#[allow(clippy::too_many_arguments)]
fn grasp_refine(
    prep: &Prepared<'_>,
    near: &Slab,
    [s, c]: [f64; 2],
    pose: &Pose,
    touches: [(Point3<f64>, f64); 2],
    [opening, depth, roll]: [f64; 3],
    interest_point: usize,
    com: Option<&Point3<f64>>,
    obb: Option<&Obb>,
    params: &DetectParams,
) -> Option<Grasp> {
    let attempt = |pose: &Pose, touches: &[(Point3<f64>, f64); 2], offset: f64| {
        finish(prep, pose, touches, [opening, depth, roll, offset], interest_point, com, obb, params)
    };
    // only an accepted placement is centred, and the centred one replaces it only if accepted too
    let found = attempt(pose, &touches, 0.0)?;
    let (moved, moved_touches, offset) = centre(prep, near, [s, c, depth, opening], pose, touches, params);
    if offset != 0.0 {
        if let Some(grasp) = attempt(&moved, &moved_touches, offset) {
            return Some(grasp);
        }
    }
    Some(found)
}

/// The grasp-frame box that holds every point a gripper placement's tests can meet:
/// `[x_bottom, x_top, y_reach, z_reach]` (x within `[x_bottom, x_top]`, |y| and |z| within the
/// reaches).
fn slab_bounds(params: &DetectParams) -> [f64; 4] {
    let (g, m) = (&params.gripper, params.collision_margin);
    let x_top = g.finger_length + 2.0 * g.palm_half.x + m;
    let x_bottom = -g.finger_thickness - m;
    let y_reach = (g.pivot_half_separation + g.finger_length + g.finger_thickness + m).max(g.palm_half.y + m);
    let z_reach = g.palm_half.z.max(g.finger_width / 2.0) + m;
    [x_bottom, x_top, y_reach, z_reach]
}

/// The score and the criteria for one placement that passed Contact_Filter (GraspRefine's contacts
/// at its first touches).
#[allow(clippy::too_many_arguments)]
fn finish(
    prep: &Prepared<'_>,
    pose: &Pose,
    touches: &[(Point3<f64>, f64); 2],
    [opening, depth, roll, offset]: [f64; 4],
    interest_point: usize,
    com: Option<&Point3<f64>>,
    obb: Option<&Obb>,
    params: &DetectParams,
) -> Option<Grasp> {
    let [(e1, n1, agree1), (e2, n2, agree2)] = contacts(prep, pose, touches, params);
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
        offset,
        score: a.score,
        alpha: a.alpha,
        beta: a.beta,
        contacts: [e1, e2],
        contact_normals: [n1, n2],
        interest_point,
    })
}

#[cfg(test)]
mod tests {
    use super::search::{place, LocalPoint};
    use super::*;
    use crate::geometry::sampling::sample_surface;
    use crate::geometry::TriMesh;
    use crate::rng::Rng;

    /// Alg. 2 lines 2–9 written directly: for every roll and depth the voxel neighbourhood is
    /// rotated and shifted point by point and handed to [`place`] whole (palm and fingers in one
    /// test). The culled, struct-of-arrays search of [`grasps_at`] must give exactly this.
    fn reference_grasps_at(
        prep: &Prepared<'_>,
        i: usize,
        com: Option<&Point3<f64>>,
        obb: Option<&Obb>,
        params: &DetectParams,
    ) -> Vec<Grasp> {
        let (g, m) = (&params.gripper, params.collision_margin);
        let p = prep.cloud.points()[i];
        let frame = prep.cloud.darboux_frame(i, params.frame_radius);
        let max_depth = params.depths.iter().copied().fold(0.0, f64::max);
        let x_lo = -max_depth - g.finger_thickness - m;
        let x_top = g.finger_length + 2.0 * g.palm_half.x + m;
        let x_bottom = -g.finger_thickness - m;
        let y_reach =
            (g.pivot_half_separation + g.finger_length + g.finger_thickness + m).max(g.palm_half.y + m);
        let z_reach = g.palm_half.z.max(g.finger_width / 2.0) + m;
        let near: Vec<Vector3<f64>> = prep
            .ball(&p, search_reach(params))
            .into_iter()
            .map(|k| frame.transpose() * (prep.coarse_points[k as usize] - p))
            .filter(|l| l.x >= x_lo && l.x <= x_top && l.y.hypot(l.z) <= y_reach.hypot(z_reach))
            .collect();
        let mut out = Vec::new();
        for &roll in &params.rolls {
            let (s, c) = roll.sin_cos();
            let rot = frame * Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
            for &depth in &params.depths {
                let slab: Vec<LocalPoint> = near
                    .iter()
                    .map(|l| Point3::new(l.x + depth, c * l.y + s * l.z, -s * l.y + c * l.z))
                    .filter(|q| {
                        q.z.abs() <= z_reach && q.y.abs() <= y_reach && q.x <= x_top && q.x >= x_bottom
                    })
                    .map(|p| LocalPoint { p, index: 0 })
                    .collect();
                let pose = Pose::from_parts(
                    Translation3::from(p.coords - frame.matrix().column(0) * depth),
                    UnitQuaternion::from_rotation_matrix(&rot),
                );
                for &opening in &params.openings {
                    if let Placement::Grasps(touches) = place(g, &slab, opening, m) {
                        let at = [opening, depth, roll];
                        let wide = neighbourhood(prep, &p, &frame, params);
                        out.extend(grasp_refine(
                            prep,
                            &wide,
                            [s, c],
                            &pose,
                            touches,
                            at,
                            i,
                            com,
                            obb,
                            params,
                        ));
                    }
                }
            }
        }
        out
    }

    #[test]
    fn the_culled_search_equals_the_direct_one() {
        let shapes = [
            TriMesh::cuboid(Vector3::new(0.03, 0.02, 0.015)),
            TriMesh::cylinder(0.035, 0.05, 40).unwrap(),
            TriMesh::cuboid(Vector3::new(0.12, 0.015, 0.015)),
        ];
        let small = DetectParams { voxel: 0.0, n_interest: 24, ..Default::default() };
        let wide = DetectParams {
            openings: vec![0.3, 0.7, 1.2],
            depths: vec![0.0, 0.015, 0.03, 0.05],
            n_interest: 24,
            ..Default::default()
        };
        let mut clouds: Vec<_> = shapes
            .iter()
            .enumerate()
            .map(|(s, mesh)| sample_surface(mesh, 6000, &mut Rng::new(11 + s as u64)))
            .collect();
        // a post standing on a plate: grasps on the plate beside the post meet it with the palm
        let (mut p, mut n) =
            sample_surface(&TriMesh::cuboid(Vector3::new(0.06, 0.06, 0.005)), 5000, &mut Rng::new(3));
        let (q, m) =
            sample_surface(&TriMesh::cuboid(Vector3::new(0.01, 0.012, 0.05)), 3000, &mut Rng::new(4));
        p.extend(q.iter().map(|q| q + Vector3::new(0.02, 0.0, 0.055)));
        n.extend(m);
        clouds.push((p, n));
        let (mut total, mut palm_decides) = (0, false);
        for (s, (p, n)) in clouds.into_iter().enumerate() {
            let cloud = GraspCloud::new(p, n).unwrap();
            let com = Point3::new(0.004, -0.002, 0.001);
            for (params, com) in [(&DetectParams::default(), None), (&small, Some(&com)), (&wide, None)] {
                let prep = Prepared::new(&cloud, params);
                let obb = com.and_then(|_| Obb::from_points(cloud.points()));
                let mut picks = cloud::farthest_points(cloud.points(), params.n_interest);
                // on the post's sides just above the plate the palm meets the plate while the
                // fingers, closing across the post, clear it
                picks.extend((0..cloud.len()).step_by(7).filter(|&j| {
                    let (q, n) = (cloud.points()[j], cloud.normals()[j]);
                    s == 3 && n.z.abs() < 0.1 && q.z > 0.02 && q.z < 0.03
                }));
                for &i in &picks {
                    let fast = grasps_at(&prep, i, com, obb.as_ref(), params);
                    let direct = reference_grasps_at(&prep, i, com, obb.as_ref(), params);
                    assert_eq!(fast, direct, "shape {s}, interest point {i}");
                    total += fast.len();
                    // the same search without the palm finds more: the palm test was exercised
                    let g = GripperParams {
                        palm_half: Vector3::new(0.015, 1e-6, 1e-6),
                        ..params.gripper.clone()
                    };
                    let no_palm = DetectParams { gripper: g, ..params.clone() };
                    palm_decides |=
                        reference_grasps_at(&prep, i, com, obb.as_ref(), &no_palm).len() > fast.len();
                }
            }
        }
        assert!(total > 200, "the comparison must cover many grasps, got {total}");
        assert!(palm_decides, "no placement was decided by the palm alone");
    }
}
