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
/// This is the direct form of the test; detection runs the same arithmetic as [`PalmTest`] and
/// [`place_fingers`] on points it has already culled.
pub fn place(g: &GripperParams, pts: &[LocalPoint], opening: f64, margin: f64) -> Placement {
    let palm = PalmTest::new(g, margin);
    if pts.iter().any(|lp| palm.hits(&lp.p)) {
        return Placement::Collides;
    }
    let mut slab = Slab::default();
    for lp in pts {
        slab.push(lp.p.x, lp.p.y, lp.p.z);
    }
    place_fingers(g, slab.coords(slab.len()), 0.0, [f64::NEG_INFINITY, f64::INFINITY], opening, margin)
}

/// The palm box grown by a margin, grasp frame.
#[derive(Clone, Copy, Debug)]
pub struct PalmTest {
    x_lo: f64,
    x_hi: f64,
    y: f64,
    z: f64,
}

impl PalmTest {
    /// The palm of `g` grown by `margin`.
    pub fn new(g: &GripperParams, margin: f64) -> Self {
        Self {
            x_lo: g.finger_length - margin,
            x_hi: g.finger_length + 2.0 * g.palm_half.x + margin,
            y: g.palm_half.y + margin,
            z: g.palm_half.z + margin,
        }
    }

    /// Half extent along y of the grown palm.
    pub fn y(&self) -> f64 {
        self.y
    }

    /// Half extent along z of the grown palm.
    pub fn z(&self) -> f64 {
        self.z
    }

    /// Whether `x` (grasp frame) lies in the grown palm's extent along the approach axis.
    #[inline]
    pub fn hits_x(&self, x: f64) -> bool {
        (x >= self.x_lo) & (x <= self.x_hi)
    }

    /// Whether `p` (grasp frame) lies in the grown palm.
    #[inline]
    pub fn hits(&self, p: &Point3<f64>) -> bool {
        self.hits_x(p.x) && p.y.abs() <= self.y && p.z.abs() <= self.z
    }
}

/// Points as separate coordinate arrays, in the order they were pushed:
/// the layout the per-point loops of detection run fastest on.
#[derive(Clone, Debug, Default)]
pub struct Slab {
    /// x coordinates.
    pub x: Vec<f64>,
    /// y coordinates.
    pub y: Vec<f64>,
    /// z coordinates.
    pub z: Vec<f64>,
}

impl Slab {
    /// Appends a point.
    pub fn push(&mut self, x: f64, y: f64, z: f64) {
        self.x.push(x);
        self.y.push(y);
        self.z.push(z);
    }

    /// `n` points at the origin, to be overwritten.
    pub fn zeros(n: usize) -> Self {
        Self { x: vec![0.0; n], y: vec![0.0; n], z: vec![0.0; n] }
    }

    /// Removes every point, keeping the allocations.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// The first `n` points' x, y and z arrays.
    pub fn coords(&self, n: usize) -> [&[f64]; 3] {
        [&self.x[..n], &self.y[..n], &self.z[..n]]
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// [`place`] without the palm test, on the points `[x, y, z]` shifted by `shift` along x, of which
/// only those with shifted `x` in `[x_window[0], x_window[1]]` count: whether one lies in a grown
/// finger box, else the first touches (grasp frame, shifted). `place` = the palm test, then this.
/// The outcome does not depend on the points' order except that of two points touched at exactly
/// the same finger angle the earlier one is the touch.
pub fn place_fingers(
    g: &GripperParams,
    [xs, ys, zs]: [&[f64]; 3],
    shift: f64,
    x_window: [f64; 2],
    opening: f64,
    margin: f64,
) -> Placement {
    let (len, thick, half_w) = (g.finger_length, g.finger_thickness, g.finger_width / 2.0);
    let fingers = [FingerTest::new(g, Side::Pos, opening), FingerTest::new(g, Side::Neg, opening)];
    // best tan(θ) of a swept point per finger, and which point
    let mut first = [(f64::NEG_INFINITY, usize::MAX); 2];
    let n = xs.len().min(ys.len()).min(zs.len());
    let (xs, ys, zs) = (&xs[..n], &ys[..n], &zs[..n]);
    let (lo, hi) = (-margin, len + margin);
    let (b_hi, len2) = (thick + margin, len * len);
    // the conditions are combined with `&` rather than `&&` and the best touch is kept by selects:
    // the outcomes vary from point to point, and mispredicted branches cost more than the arithmetic
    for (i, ((&x0, &y), &z)) in xs.iter().zip(ys).zip(zs).enumerate() {
        let x = x0 + shift;
        let counts = (x <= x_window[1]) & (x >= x_window[0]) & (z.abs() <= half_w + margin);
        let qx = x - len;
        // the pad can sweep the point only below the pivots and inside the pad width
        let sweepable = counts & (z.abs() <= half_w) & (qx < 0.0);
        for (k, f) in fingers.iter().enumerate() {
            let qy = y - f.pivot_y;
            let a = qx * f.u[0] + qy * f.u[1];
            let b = qx * f.out[0] + qy * f.out[1];
            if counts & (a >= lo) & (a <= hi) & (b >= lo) & (b <= b_hi) {
                return Placement::Collides;
            }
            // the pad sweeps the point when it lies within reach, below the pivot and inside the
            // wedge between the open finger and the closed one: tan θ = σ qy / (−qx)
            let t = f.sign * qy / -qx;
            let swept = sweepable
                & (qx * qx + qy * qy <= len2)
                & (t >= f.tan_lo)
                & (t <= f.tan_hi)
                & (t > first[k].0);
            first[k] = if swept { (t, i) } else { first[k] };
        }
    }
    for (k, side) in Side::BOTH.into_iter().enumerate() {
        if first[k].1 == usize::MAX {
            return Placement::Misses(side);
        }
    }
    let touches = [0, 1].map(|k| {
        let i = first[k].1;
        (Point3::new(xs[i] + shift, ys[i], zs[i]), first[k].0.atan())
    });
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
