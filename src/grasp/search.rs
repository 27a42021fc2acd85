//! `Contact_Filter` and `GraspRefine` of Alg. 2 on points expressed in the grasp frame.
//!
//! The tests are written out with dot products (no matrix per point): this loop runs for every
//! point near every candidate and dominates detection time.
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
    /// Both fingers touch: the first point each finger (`+y`, `-y`) touches, grasp frame, and the
    /// finger angle at that moment.
    Grasps([(Point3<f64>, f64); 2]),
}

/// One finger at a fixed opening, reduced to the numbers the per-point tests need.
struct FingerTest {
    sign: f64,
    pivot_y: f64,
    u: [f64; 2],
    out: [f64; 2],
    tan_lo: f64,
    tan_hi: f64,
}

impl FingerTest {
    fn new(g: &GripperParams, side: Side, opening: f64) -> Self {
        let u = g.finger_dir(side, opening);
        let out = -g.pad_normal(side, opening);
        Self {
            sign: side.sign(),
            pivot_y: g.pivot(side).y,
            u: [u.x, u.y],
            out: [out.x, out.y],
            tan_lo: g.closed_angle().tan(),
            tan_hi: if opening < std::f64::consts::FRAC_PI_2 { opening.tan() } else { f64::INFINITY },
        }
    }
}

/// Contact_Filter (Alg. 2 line 7) and the first touches for GraspRefine (line 8): the open
/// gripper at `opening` must hold no point (boxes grown by `margin`), and each finger, closing
/// from `opening`, must meet a point before the fingertips meet.
///
/// Openings of π/2 or more are treated as π/2 for the sweep (the pad then faces straight down).
pub fn place(g: &GripperParams, pts: &[LocalPoint], opening: f64, margin: f64) -> Placement {
    let (len, thick, half_w) = (g.finger_length, g.finger_thickness, g.finger_width / 2.0);
    let palm_lo = g.finger_length - margin;
    let palm_hi = g.finger_length + 2.0 * g.palm_half.x + margin;
    let (palm_y, palm_z) = (g.palm_half.y + margin, g.palm_half.z + margin);
    let fingers = [FingerTest::new(g, Side::Pos, opening), FingerTest::new(g, Side::Neg, opening)];
    // best tan(θ) of a swept point per finger, and which point
    let mut first = [(f64::NEG_INFINITY, usize::MAX); 2];
    for (n, lp) in pts.iter().enumerate() {
        let [x, y, z] = [lp.p.x, lp.p.y, lp.p.z];
        if x >= palm_lo && x <= palm_hi && y.abs() <= palm_y && z.abs() <= palm_z {
            return Placement::Collides;
        }
        if z.abs() > half_w + margin {
            continue;
        }
        let qx = x - len;
        for (k, f) in fingers.iter().enumerate() {
            let qy = y - f.pivot_y;
            let a = qx * f.u[0] + qy * f.u[1];
            let b = qx * f.out[0] + qy * f.out[1];
            if a >= -margin && a <= len + margin && b >= -margin && b <= thick + margin {
                return Placement::Collides;
            }
            // the pad sweeps the point when it lies within reach, below the pivot and inside the
            // wedge between the open finger and the closed one: tan θ = σ qy / (−qx)
            if z.abs() <= half_w && qx < 0.0 && qx * qx + qy * qy <= len * len {
                let t = f.sign * qy / -qx;
                if t >= f.tan_lo && t <= f.tan_hi && t > first[k].0 {
                    first[k] = (t, n);
                }
            }
        }
    }
    for (k, side) in Side::BOTH.into_iter().enumerate() {
        if first[k].1 == usize::MAX {
            return Placement::Misses(side);
        }
    }
    let touches = [0, 1].map(|k| (pts[first[k].1].p, first[k].0.atan()));
    Placement::Grasps(touches)
}

/// GraspRefine (Alg. 2 line 8): the contact point (patch centroid) and unit normal (normalised
/// patch mean) of a contact patch, and the patch's mean resultant length `|Σn| / k` (1 when all
/// its normals agree; about 0.7 on a right-angled edge).
pub fn refine(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    patch: &[u32],
) -> (Point3<f64>, Vector3<f64>, f64) {
    let k = patch.len().max(1) as f64;
    let c = patch.iter().fold(Vector3::zeros(), |a, &i| a + points[i as usize].coords) / k;
    let n = patch.iter().fold(Vector3::zeros(), |a, &i| a + normals[i as usize]);
    let agreement = n.norm() / k;
    (Point3::from(c), n.try_normalize(1e-12).unwrap_or_else(Vector3::zeros), agreement)
}
