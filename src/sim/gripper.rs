//! The Taurus two-finger, non-parallel-jaw gripper model (Section III-C, Fig. 4(a)).
//!
//! One geometric model serves grasp detection (boxes and finger closing sweeps in the grasp frame)
//! and grasp trials (rapier bodies and revolute joints, see [`crate::sim::trial`]).
//!
//! # The grasp frame (Fig. 4(a))
//! - **origin**: the grasp centre (tool centre point), midway between the fingertips when the
//!   fingers are parallel. Alg. 2 puts it at `p - d n`, a depth `d` below the interest point `p`
//!   along its outward surface normal `n`.
//! - **x**: the approach axis, pointing from the fingertips back to the palm; the paper aligns it
//!   with the surface normal at the interest point. The gripper approaches the object along `-x`.
//! - **y**: the closing axis. Finger `+1` sits on the `+y` side, finger `-1` on the `-y` side; they
//!   close towards each other along `y`.
//! - **z** = x × y: the direction of both finger pivot axes.
//!
//! # Parameters of a grasp
//! - **opening λ**: the angle (rad) by which each finger is turned outwards from pointing straight
//!   along `-x`, before closing. `λ = 0` means parallel fingers; negative angles close further.
//! - **roll ψ**: the rotation (rad) of the gripper about its x axis, measured from the first
//!   tangent axis of the Darboux frame at the interest point (see [`crate::grasp`]).
//! - **depth d**: the distance (m) from the interest point down to the grasp centre along `-n`.
//!
//! # Geometry
//! Each finger is a box of `finger_length × finger_thickness × finger_width`, hinged at a pivot on
//! the palm's front face (`x = finger_length`, `y = ±pivot_half_separation`). The pivot lies on
//! the finger's *inner* face (the pad facing the other finger), so a point is touched by a closing
//! finger exactly when the pad line, turning about the pivot, passes through it.
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::ensure_arg;
use crate::error::Result;

/// The dimensions and limits of the gripper. All lengths in metres, angles in radians.
///
/// The paper gives no dimensions for the Taurus gripper; the defaults are chosen for a dexterous
/// telepresence gripper handling YCB objects (docs/DEVIATIONS.md).
#[derive(Clone, Debug, PartialEq)]
pub struct GripperParams {
    /// Palm half extents along the grasp frame's (x, y, z).
    pub palm_half: Vector3<f64>,
    /// Finger length from pivot to tip.
    pub finger_length: f64,
    /// Finger thickness (across the pad, in the closing plane).
    pub finger_thickness: f64,
    /// Finger width along z (the pad width).
    pub finger_width: f64,
    /// Half the distance between the two pivots (along y).
    pub pivot_half_separation: f64,
    /// The largest opening λ the fingers can reach.
    pub max_opening: f64,
}

impl Default for GripperParams {
    fn default() -> Self {
        Self {
            palm_half: Vector3::new(0.015, 0.045, 0.025),
            finger_length: 0.08,
            finger_thickness: 0.012,
            finger_width: 0.022,
            pivot_half_separation: 0.025,
            max_opening: std::f64::consts::FRAC_PI_2,
        }
    }
}

/// One of the two fingers: `+1` on the `+y` side, `-1` on the `-y` side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// The finger on the `+y` side.
    Pos,
    /// The finger on the `-y` side.
    Neg,
}

impl Side {
    /// Both fingers, `+y` first.
    pub const BOTH: [Side; 2] = [Side::Pos, Side::Neg];

    /// `+1.0` or `-1.0`.
    pub fn sign(self) -> f64 {
        match self {
            Side::Pos => 1.0,
            Side::Neg => -1.0,
        }
    }
}

/// An oriented box: its centre pose and half extents.
#[derive(Clone, Copy, Debug)]
pub struct GripperBox {
    /// Box frame to the frame it is given in.
    pub pose: Isometry3<f64>,
    /// Half extents along the box's own axes.
    pub half: Vector3<f64>,
}

impl GripperBox {
    /// Whether `p` (same frame as `pose`) lies inside the box grown by `margin`.
    pub fn contains(&self, p: &Point3<f64>, margin: f64) -> bool {
        let l = self.pose.inverse_transform_point(p);
        (0..3).all(|k| l[k].abs() <= self.half[k] + margin)
    }
}

impl GripperParams {
    /// Checks that every dimension is positive and finite and that the fingers can close.
    pub fn validate(&self) -> Result<()> {
        let dims = [
            self.palm_half.x,
            self.palm_half.y,
            self.palm_half.z,
            self.finger_length,
            self.finger_thickness,
            self.finger_width,
            self.pivot_half_separation,
        ];
        ensure_arg!(
            dims.iter().all(|v| v.is_finite() && *v > 0.0),
            "gripper dimensions must be positive and finite, got {self:?}"
        );
        ensure_arg!(
            self.pivot_half_separation < self.finger_length,
            "the fingers must be longer ({}) than half the pivot separation ({}) to close",
            self.finger_length,
            self.pivot_half_separation
        );
        ensure_arg!(
            self.max_opening.is_finite() && self.max_opening > 0.0 && self.max_opening < std::f64::consts::PI,
            "max_opening must lie in (0, π), got {}",
            self.max_opening
        );
        Ok(())
    }

    /// The finger angle at which the two fingertips meet on the grasp frame's xz plane (< 0).
    pub fn closed_angle(&self) -> f64 {
        -(self.pivot_half_separation / self.finger_length).asin()
    }

    /// The pivot of a finger, grasp frame.
    pub fn pivot(&self, side: Side) -> Point3<f64> {
        Point3::new(self.finger_length, side.sign() * self.pivot_half_separation, 0.0)
    }

    /// Unit direction from the pivot to the fingertip at finger angle `theta`.
    pub fn finger_dir(&self, side: Side, theta: f64) -> Vector3<f64> {
        Vector3::new(-theta.cos(), side.sign() * theta.sin(), 0.0)
    }

    /// Unit normal of the finger's pad, pointing towards the other finger.
    pub fn pad_normal(&self, side: Side, theta: f64) -> Vector3<f64> {
        Vector3::new(-theta.sin(), -side.sign() * theta.cos(), 0.0)
    }

    /// The palm box, grasp frame: it spans `x ∈ [finger_length, finger_length + 2 palm_half.x]`.
    pub fn palm_box(&self) -> GripperBox {
        GripperBox {
            pose: Isometry3::translation(self.finger_length + self.palm_half.x, 0.0, 0.0),
            half: self.palm_half,
        }
    }

    /// A finger's box at finger angle `theta`, grasp frame. Its local x runs pivot → tip, local y
    /// away from the pad (outwards), local z along the pivot axis.
    pub fn finger_box(&self, side: Side, theta: f64) -> GripperBox {
        let u = self.finger_dir(side, theta);
        let out = -self.pad_normal(side, theta);
        let w = u.cross(&out);
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            Matrix3::from_columns(&[u, out, w]),
        ));
        let centre = self.pivot(side) + u * (self.finger_length / 2.0) + out * (self.finger_thickness / 2.0);
        GripperBox {
            pose: Isometry3::from_parts(Translation3::from(centre.coords), rot),
            half: Vector3::new(
                self.finger_length / 2.0,
                self.finger_thickness / 2.0,
                self.finger_width / 2.0,
            ),
        }
    }

    /// Palm and both fingers (`+y` first) with the fingers at `opening`, grasp frame.
    pub fn boxes(&self, opening: f64) -> [GripperBox; 3] {
        [self.palm_box(), self.finger_box(Side::Pos, opening), self.finger_box(Side::Neg, opening)]
    }

    /// Whether `p` (grasp frame) lies inside the open gripper (palm or a finger at `opening`),
    /// with every box grown by `margin`.
    pub fn collides(&self, opening: f64, p: &Point3<f64>, margin: f64) -> bool {
        self.boxes(opening).iter().any(|b| b.contains(p, margin))
    }

    /// The finger angle at which a finger closing from `opening` first touches point `p` (grasp
    /// frame), or `None` if the closing finger's pad never sweeps over `p` before the fingertips
    /// meet (`p` beyond the tip, outside the pad's width, or outside the swept wedge).
    pub fn sweep_angle(&self, side: Side, opening: f64, p: &Point3<f64>) -> Option<f64> {
        if p.z.abs() > self.finger_width / 2.0 {
            return None;
        }
        let q = p - self.pivot(side);
        let r2 = q.x * q.x + q.y * q.y;
        if r2 > self.finger_length * self.finger_length || r2 < 1e-12 {
            return None;
        }
        let theta = (side.sign() * q.y).atan2(-q.x);
        (theta >= self.closed_angle() && theta <= opening).then_some(theta)
    }

    /// Radius of a sphere about the grasp centre that holds the whole gripper at any opening up to
    /// `max_opening`.
    pub fn bounding_radius(&self) -> f64 {
        let palm_far =
            Vector3::new(self.finger_length + 2.0 * self.palm_half.x, self.palm_half.y, self.palm_half.z);
        let reach = self.pivot_half_separation + self.finger_length + self.finger_thickness;
        palm_far.norm().max(Vector3::new(self.finger_length, reach, self.finger_width / 2.0).norm())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_6;

    #[test]
    fn finger_box_hangs_from_the_pivot_with_the_pad_inwards() {
        let g = GripperParams::default();
        for side in Side::BOTH {
            for theta in [-0.2, 0.0, FRAC_PI_6, 1.0] {
                let b = g.finger_box(side, theta);
                let pivot = g.pivot(side);
                let tip = pivot + g.finger_dir(side, theta) * g.finger_length;
                // pivot and tip lie on the pad face (a box corner edge), just inside with a margin
                assert!(b.contains(&pivot, 1e-9) && b.contains(&tip, 1e-9));
                // a point just off the pad towards the centre is outside
                let inward = pivot + g.finger_dir(side, theta) * 0.04 + g.pad_normal(side, theta) * 1e-3;
                assert!(!b.contains(&inward, 0.0));
                assert!(b.contains(&(inward - g.pad_normal(side, theta) * 2e-3), 0.0));
            }
        }
        // rotation is proper
        let b = g.finger_box(Side::Pos, 0.3);
        assert!((b.pose.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn sweep_hits_at_the_angle_of_the_point() {
        let g = GripperParams::default();
        let pivot = g.pivot(Side::Pos);
        let p = pivot + g.finger_dir(Side::Pos, 0.2) * 0.05;
        let a = g.sweep_angle(Side::Pos, FRAC_PI_6, &p).unwrap();
        assert!((a - 0.2).abs() < 1e-9);
        assert!(g.sweep_angle(Side::Pos, 0.1, &p).is_none(), "the open finger is already past it");
        assert!(g.sweep_angle(Side::Neg, FRAC_PI_6, &p).is_none(), "the other finger never gets there");
        let beyond = pivot + g.finger_dir(Side::Pos, 0.2) * 0.09;
        assert!(g.sweep_angle(Side::Pos, FRAC_PI_6, &beyond).is_none());
        let off = Point3::new(p.x, p.y, 0.02);
        assert!(g.sweep_angle(Side::Pos, FRAC_PI_6, &off).is_none());
        // fingertips meet on the centre plane at the closed angle
        let tip = g.pivot(Side::Pos) + g.finger_dir(Side::Pos, g.closed_angle()) * g.finger_length;
        assert!(tip.y.abs() < 1e-12);
    }

    #[test]
    fn bad_params_are_rejected() {
        let g = GripperParams { finger_length: 0.01, ..Default::default() };
        assert!(g.validate().is_err());
        let g = GripperParams { finger_width: f64::NAN, ..Default::default() };
        assert!(g.validate().is_err());
        assert!(GripperParams::default().validate().is_ok());
    }
}
