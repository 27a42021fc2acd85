//! Rigid poses in the conventions of the Python API: 7 floats (x, y, z, qx, qy, qz, qw), the
//! quaternion scalar-last as scipy writes it. A pose maps a body's own frame to the world.
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::ensure_arg;
use crate::error::Result;

/// A rigid transform, double precision.
pub type Pose = Isometry3<f64>;

/// The pose as (x, y, z, qx, qy, qz, qw).
pub fn to_array(pose: &Pose) -> [f64; 7] {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// Parses (x, y, z, qx, qy, qz, qw); the quaternion must be finite and non-zero and is normalised.
pub fn from_array(a: &[f64]) -> Result<Pose> {
    ensure_arg!(a.len() == 7, "a pose has 7 numbers (x, y, z, qx, qy, qz, qw), got {}", a.len());
    ensure_arg!(a.iter().all(|v| v.is_finite()), "a pose must be finite, got {a:?}");
    let q = Quaternion::new(a[6], a[3], a[4], a[5]);
    ensure_arg!(
        q.norm() > 1e-9,
        "the pose's quaternion (qx, qy, qz, qw) must be non-zero, got {:?}",
        &a[3..]
    );
    Ok(Isometry3::from_parts(Translation3::new(a[0], a[1], a[2]), UnitQuaternion::new_normalize(q)))
}

/// The single-precision parry/rapier pose of a double-precision one.
pub fn to_parry(pose: &Pose) -> parry3d::math::Pose {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    parry3d::math::Pose::from_parts(
        parry3d::math::Vector::new(t.x as f32, t.y as f32, t.z as f32),
        parry3d::math::Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// A point as parry's single-precision vector.
pub fn vec_to_parry(v: &Vector3<f64>) -> parry3d::math::Vector {
    parry3d::math::Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A point as parry's single-precision vector.
pub fn point_to_parry(p: &Point3<f64>) -> parry3d::math::Vector {
    vec_to_parry(&p.coords)
}

/// A parry vector as a double-precision point.
pub fn point_from_parry(v: parry3d::math::Vector) -> Point3<f64> {
    Point3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// A parry/rapier pose as a double-precision one.
pub fn from_parry(p: &parry3d::math::Pose) -> Pose {
    let (t, q) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::new_normalize(Quaternion::new(q.w as f64, q.x as f64, q.y as f64, q.z as f64)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_round_trip_and_parry_agree() {
        let p = from_array(&[0.1, -0.2, 0.3, 0.1, 0.2, 0.3, 0.9]).unwrap();
        let back = from_array(&to_array(&p)).unwrap();
        assert!((p.to_homogeneous() - back.to_homogeneous()).norm() < 1e-12);
        let x = Point3::new(0.01, 0.02, -0.03);
        let ours = p * x;
        let theirs = point_from_parry(to_parry(&p).transform_point(point_to_parry(&x)));
        assert!((ours - theirs).norm() < 1e-6);
        assert!(from_array(&[0.0; 7]).is_err());
        assert!(from_array(&[0.0; 6]).is_err());
    }
}
