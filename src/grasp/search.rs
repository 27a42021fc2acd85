//! `Contact_Filter` and `GraspRefine` of Alg. 2 on points expressed in the grasp frame.
use nalgebra::{Point3, Vector3};

use crate::sim::gripper::{GripperParams, Side};

/// A cloud point in the grasp frame with its index in the cloud.
#[derive(Clone, Copy, Debug)]
pub struct LocalPoint {
    /// Grasp-frame position.
    pub p: Point3<f64>,
    /// Index into the cloud.
    pub index: u32,
}

/// What a candidate gripper placement meets.
#[derive(Clone, Debug, PartialEq)]
pub enum Placement {
    /// A cloud point lies inside the open gripper (palm or a finger, grown by the margin).
    Collides,
    /// The finger on this side closes without touching the cloud.
    Misses(Side),
    /// Both fingers touch: the contact patches (cloud indices) of the `+y` and `-y` fingers.
    Grasps([Vec<u32>; 2]),
}

/// Contact_Filter (Alg. 2 line 7) and the contact patches for GraspRefine (line 8): the open
/// gripper at `opening` must hold no point (boxes grown by `margin`), and each finger, closing
/// from `opening`, must meet a point before the fingertips meet. A finger's patch is the points
/// within `patch` of its pad where it first touches.
pub fn place(g: &GripperParams, pts: &[LocalPoint], opening: f64, margin: f64, patch: f64) -> Placement {
    let palm = g.palm_box();
    let fingers = [g.finger_box(Side::Pos, opening), g.finger_box(Side::Neg, opening)];
    let mut first = [f64::NEG_INFINITY; 2];
    for lp in pts {
        if palm.contains(&lp.p, margin) || fingers.iter().any(|f| f.contains(&lp.p, margin)) {
            return Placement::Collides;
        }
        for (k, side) in Side::BOTH.into_iter().enumerate() {
            if let Some(theta) = g.sweep_angle(side, opening, &lp.p) {
                first[k] = first[k].max(theta);
            }
        }
    }
    for (k, side) in Side::BOTH.into_iter().enumerate() {
        if first[k] == f64::NEG_INFINITY {
            return Placement::Misses(side);
        }
    }
    let patches = [0, 1].map(|k| {
        let side = Side::BOTH[k];
        let (pivot, dir, pad) = (g.pivot(side), g.finger_dir(side, first[k]), g.pad_normal(side, first[k]));
        pts.iter()
            .filter(|lp| {
                let q = lp.p - pivot;
                let along = q.dot(&dir);
                lp.p.z.abs() <= g.finger_width / 2.0
                    && (0.0..=g.finger_length).contains(&along)
                    && (-1e-9..=patch).contains(&q.dot(&pad))
            })
            .map(|lp| lp.index)
            .collect::<Vec<u32>>()
    });
    Placement::Grasps(patches)
}

/// GraspRefine (Alg. 2 line 8): the contact point (patch centroid) and unit normal (normalised
/// patch mean) of a contact patch.
pub fn refine(points: &[Point3<f64>], normals: &[Vector3<f64>], patch: &[u32]) -> (Point3<f64>, Vector3<f64>) {
    let k = patch.len().max(1) as f64;
    let c = patch.iter().fold(Vector3::zeros(), |a, &i| a + points[i as usize].coords) / k;
    let n = patch.iter().fold(Vector3::zeros(), |a, &i| a + normals[i as usize]);
    (Point3::from(c), n.try_normalize(1e-12).unwrap_or_else(Vector3::zeros))
}
