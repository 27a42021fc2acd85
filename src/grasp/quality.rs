//! Grasp quality: the antipodal score of Eq. 7 and the three criteria of Section III-C.
use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};

/// The antipodal score `s = cos α · cos β` (Eq. 7) and its two angles.
///
/// `α` is the angle between the inward normal `-n1` at `E1` and the line `E1 → E2`, `β` the angle
/// between `-n2` and `E2 → E1` (Fig. 4(b)); normals are outward unit surface normals. A perfect
/// antipodal pair has `α = β = 0` and `s = 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Antipodal {
    /// `cos α · cos β`.
    pub score: f64,
    /// α (rad), in [0, π].
    pub alpha: f64,
    /// β (rad), in [0, π].
    pub beta: f64,
}

/// Scores a contact pair; `None` when the contacts coincide (no closing line).
pub fn antipodal(
    e1: &Point3<f64>,
    n1: &Vector3<f64>,
    e2: &Point3<f64>,
    n2: &Vector3<f64>,
) -> Option<Antipodal> {
    let line = (e2 - e1).try_normalize(1e-9)?;
    let (n1, n2) = (n1.try_normalize(1e-12)?, n2.try_normalize(1e-12)?);
    let ca = (-n1).dot(&line).clamp(-1.0, 1.0);
    let cb = n2.dot(&line).clamp(-1.0, 1.0);
    Some(Antipodal { score: ca * cb, alpha: ca.acos(), beta: cb.acos() })
}

/// Grasp Quality Criterion (Section III-C): `s ≥ min_score` and both angles below `max_angle`
/// (the paper: 0.5 and π/3).
pub fn quality_ok(a: &Antipodal, min_score: f64, max_angle: f64) -> bool {
    a.score >= min_score && a.alpha < max_angle && a.beta < max_angle
}

/// Soft Contact Criterion (Section III-C): a grasp is discarded when the centre of mass `com` is
/// more than `max_distance` (5 cm) from the contacts' midpoint `E_m` **and** the gravity torque
/// axis `g × (E_m − C_m)` lies within `max_angle` (π/3) of the closing axis `y` (as a line), a
/// torque that soft finger contacts resist poorly. Returns whether the grasp passes.
pub fn soft_contact_ok(
    e_mid: &Point3<f64>,
    com: &Point3<f64>,
    gravity: &Vector3<f64>,
    closing_axis: &Vector3<f64>,
    max_distance: f64,
    max_angle: f64,
) -> bool {
    let arm = e_mid - com;
    if arm.norm() <= max_distance {
        return true;
    }
    let Some(torque) = gravity.cross(&arm).try_normalize(1e-12) else {
        return true; // the centre of mass hangs straight below or above: no torque
    };
    let Some(y) = closing_axis.try_normalize(1e-12) else { return true };
    let angle = torque.dot(&y).abs().clamp(0.0, 1.0).acos();
    angle >= max_angle
}

/// An oriented bounding box (principal axes of a point set).
#[derive(Clone, Copy, Debug)]
pub struct Obb {
    /// Box centre.
    pub centre: Point3<f64>,
    /// Unit axes as columns.
    pub axes: Matrix3<f64>,
    /// Half extents along the axes.
    pub half: Vector3<f64>,
}

impl Obb {
    /// The box along the principal axes of `points` (covariance eigenvectors) holding them all.
    /// `None` for an empty set.
    pub fn from_points(points: &[Point3<f64>]) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        let n = points.len() as f64;
        let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
        let cov = points.iter().fold(Matrix3::zeros(), |a, p| {
            let d = p.coords - mean;
            a + d * d.transpose()
        }) / n;
        let axes = SymmetricEigen::new(cov).eigenvectors;
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in points {
            let l = axes.transpose() * (p.coords - mean);
            lo = lo.inf(&l);
            hi = hi.sup(&l);
        }
        let centre = Point3::from(mean + axes * ((lo + hi) / 2.0));
        Some(Self { centre, axes, half: (hi - lo) / 2.0 })
    }

    /// The volumes of the box on either side of the plane through `origin` with `normal`,
    /// estimated on a regular `res³` lattice of cell centres (exact up to `1/res` per axis).
    pub fn split_volumes(&self, origin: &Point3<f64>, normal: &Vector3<f64>, res: usize) -> (f64, f64) {
        let res = res.max(2);
        let volume = 8.0 * self.half.x * self.half.y * self.half.z;
        // signed distance of a lattice point = base + Σ_k a_k·t_k, linear in the lattice coordinates
        let base = normal.dot(&(self.centre - origin));
        let a = self.axes.transpose() * normal;
        let step = |k: usize, i: usize| self.half[k] * (2.0 * (i as f64 + 0.5) / res as f64 - 1.0) * a[k];
        let mut above = 0usize;
        for i in 0..res {
            let di = base + step(0, i);
            for j in 0..res {
                let dj = di + step(1, j);
                for k in 0..res {
                    if dj + step(2, k) > 0.0 {
                        above += 1;
                    }
                }
            }
        }
        let frac = above as f64 / (res * res * res) as f64;
        (volume * frac, volume * (1.0 - frac))
    }
}

/// Mass Distribution Criterion (Section III-C): the gripper's xy plane (through the grasp centre,
/// normal to the pivot axis z) splits the object's OBB in two; the grasp passes when the larger
/// part is at most `max_ratio` (3) times the smaller.
pub fn mass_distribution_ok(
    obb: &Obb,
    grasp_centre: &Point3<f64>,
    z_axis: &Vector3<f64>,
    max_ratio: f64,
) -> bool {
    let (a, b) = obb.split_volumes(grasp_centre, z_axis, 16);
    let (big, small) = if a > b { (a, b) } else { (b, a) };
    small > 0.0 && big <= max_ratio * small
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obb_split_matches_the_exact_volume() {
        let pts: Vec<Point3<f64>> = [-1.0, 1.0]
            .iter()
            .flat_map(|&x| {
                [-1.0, 1.0]
                    .into_iter()
                    .flat_map(move |y| [-1.0, 1.0].map(|z| Point3::new(x * 0.2, y * 0.1, z * 0.05)))
            })
            .collect();
        let obb = Obb::from_points(&pts).unwrap();
        let mut half: Vec<f64> = obb.half.iter().copied().collect();
        half.sort_by(f64::total_cmp);
        assert!(
            (half[0] - 0.05).abs() < 1e-9 && (half[1] - 0.1).abs() < 1e-9 && (half[2] - 0.2).abs() < 1e-9
        );
        // a plane x = 0.1 leaves 1/4 of the box above it
        let (above, below) = obb.split_volumes(&Point3::new(0.1, 0.0, 0.0), &Vector3::x(), 16);
        let v = 0.4 * 0.2 * 0.1;
        assert!((above - v / 4.0).abs() < v * 0.01, "{above}");
        assert!((below - 3.0 * v / 4.0).abs() < v * 0.01);
        // ratio exactly 3 at x = 0.1: just passes; at x = 0.12 it fails; at the centre it passes
        assert!(mass_distribution_ok(&obb, &Point3::new(0.0, 0.0, 0.0), &Vector3::x(), 3.0));
        assert!(!mass_distribution_ok(&obb, &Point3::new(0.12, 0.0, 0.0), &Vector3::x(), 3.0));
        assert!(mass_distribution_ok(&obb, &Point3::new(0.09, 0.0, 0.0), &Vector3::x(), 3.0));
        assert!(!mass_distribution_ok(&obb, &Point3::new(0.3, 0.0, 0.0), &Vector3::x(), 3.0));
    }
}
