//! Decoding the agent's `Box(-1, 1)` action into probe motion. Out-of-range components are clipped
//! to [-1, 1]; non-finite ones are rejected.
use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Point3, Vector3};

use crate::ensure_arg;
use crate::error::Result;

/// Aim offsets reach this share of the workspace radius across the approach direction.
pub const AIM_SHARE: f64 = 0.8;

/// A poke: where it starts on the workspace sphere, its unit direction and its longest travel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PokeMotion {
    /// Start on the workspace sphere.
    pub start: Point3<f64>,
    /// Unit direction into the workspace.
    pub direction: Vector3<f64>,
    /// Chord length to where the line leaves the workspace again.
    pub length: f64,
}

/// Checks length and finiteness, and clips to [-1, 1].
pub fn clipped(action: &[f64], dim: usize) -> Result<Vec<f64>> {
    ensure_arg!(action.len() == dim, "the action must have {dim} components, got {}", action.len());
    ensure_arg!(
        action.iter().all(|a| a.is_finite()),
        "the action must be finite (NaN and infinity are not valid), got {action:?}"
    );
    Ok(action.iter().map(|a| a.clamp(-1.0, 1.0)).collect())
}

/// Unit vector at azimuth `az` (about z from x) and elevation `el` (from the xy plane).
pub fn spherical(az: f64, el: f64) -> Vector3<f64> {
    Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

/// Two unit vectors completing `u` to a right-handed frame.
pub fn across(u: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let e1 = Vector3::z().cross(u).try_normalize(1e-9).unwrap_or_else(Vector3::x);
    (e1, u.cross(&e1))
}

/// A poke action `[azimuth, elevation, aim_1, aim_2]` in [-1, 1]: azimuth π·a₀, elevation
/// (π/2)·a₁ give the approach side `u`; the aim point (a₂, a₃) in the plane through the centre
/// across `u` (clipped to the unit disc, scaled by [`AIM_SHARE`]·R) shifts the line; the probe
/// enters the sphere on the `u` side and travels along −u.
pub fn poke(a: &[f64], centre: &Point3<f64>, radius: f64) -> PokeMotion {
    poke_from(spherical(PI * a[0], FRAC_PI_2 * a[1]), a, centre, radius)
}

/// [`poke`] over a table: a probe centre cannot go below `floor` (a probe radius above the table
/// top), so pokes come from above. An approach side below the horizon is mirrored above it (the
/// action keeps its meaning for every side above), and a poke whose entry point still lies below
/// the floor (a low aim) starts farther back along its line, at the floor's height: it travels
/// outside the workspace until it would meet the table, as a real probe aimed there would.
pub fn poke_above(a: &[f64], centre: &Point3<f64>, radius: f64, floor: f64) -> PokeMotion {
    let mut u = spherical(PI * a[0], FRAC_PI_2 * a[1]);
    u.z = u.z.abs();
    let mut m = poke_from(u, a, centre, radius);
    if m.start.z < floor {
        if u.z > 1e-9 {
            let back = (floor - m.start.z) / u.z;
            m.start += u * back;
            m.length += back;
        } else {
            m.start.z = floor;
        }
    }
    m
}

fn poke_from(u: Vector3<f64>, a: &[f64], centre: &Point3<f64>, radius: f64) -> PokeMotion {
    let (e1, e2) = across(&u);
    let mut aim = nalgebra::Vector2::new(a[2], a[3]);
    if aim.norm() > 1.0 {
        aim.normalize_mut();
    }
    let q = (e1 * aim.x + e2 * aim.y) * (AIM_SHARE * radius);
    let half_chord = (radius * radius - q.norm_squared()).max(0.0).sqrt();
    PokeMotion { start: centre + q + u * half_chord, direction: -u, length: 2.0 * half_chord }
}

/// A move action in [-1, 1]³ scaled by `max_step` (norm clipped to `max_step`), then shortened
/// so the probe stays inside the workspace sphere.
pub fn displacement(
    a: &[f64],
    max_step: f64,
    probe: &Point3<f64>,
    centre: &Point3<f64>,
    radius: f64,
) -> Vector3<f64> {
    let mut d = Vector3::new(a[0], a[1], a[2]) * max_step;
    if d.norm() > max_step {
        d *= max_step / d.norm();
    }
    let target = probe + d;
    let off = target - centre;
    if off.norm() > radius {
        return (centre + off * (radius / off.norm())) - probe;
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pokes_start_on_the_sphere_and_cross_it() {
        let c = Point3::new(0.1, 0.0, 0.2);
        for a in [[0.0, 0.0, 0.0, 0.0], [0.3, -0.9, 0.5, -0.5], [-1.0, 1.0, 1.0, 1.0], [1.0, 0.2, -0.2, 0.9]]
        {
            let m = poke(&a, &c, 0.2);
            assert!(((m.start - c).norm() - 0.2).abs() < 1e-12);
            let end = m.start + m.direction * m.length;
            assert!(((end - c).norm() - 0.2).abs() < 1e-9);
            assert!((m.direction.norm() - 1.0).abs() < 1e-12);
        }
        // No aim offset: the poke goes through the centre.
        let m = poke(&[0.5, 0.25, 0.0, 0.0], &c, 0.2);
        assert!(((m.start + m.direction * 0.2) - c).norm() < 1e-12);
    }

    #[test]
    fn pokes_over_a_table_come_from_above_it() {
        let c = Point3::origin();
        let floor = -0.05;
        let mut rng = crate::rng::Rng::new(3);
        for _ in 0..500 {
            let a: Vec<f64> = (0..4).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
            let m = poke_above(&a, &c, 0.2, floor);
            assert!(m.start.z >= floor - 1e-12 && m.direction.z <= 1e-12, "{m:?}");
            // the mirror image of a side below the horizon is the poke from above
            let mut mirrored = a.clone();
            mirrored[1] = mirrored[1].abs();
            let above = poke(&mirrored, &c, 0.2);
            if above.start.z >= floor {
                assert!(
                    (above.start - m.start).norm() < 1e-12 && (above.direction - m.direction).norm() < 1e-12
                );
            } else {
                // started farther back on the same line, reaching the floor where the sphere did
                let t = m.direction.dot(&(above.start - m.start));
                assert!((m.start + m.direction * t - above.start).norm() < 1e-9);
                assert!((m.length - above.length - t).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn actions_are_clipped_and_checked() {
        assert_eq!(clipped(&[2.0, -3.0, 0.5], 3).unwrap(), vec![1.0, -1.0, 0.5]);
        assert!(clipped(&[f64::NAN, 0.0, 0.0], 3).unwrap_err().to_string().contains("finite"));
        assert!(clipped(&[0.0; 2], 3).unwrap_err().to_string().contains("3 components"));
        let d = displacement(&[1.0, 1.0, 1.0], 0.01, &Point3::origin(), &Point3::origin(), 1.0);
        assert!((d.norm() - 0.01).abs() < 1e-12);
        let d = displacement(&[1.0, 0.0, 0.0], 0.01, &Point3::new(0.995, 0.0, 0.0), &Point3::origin(), 1.0);
        assert!((d.x - 0.005).abs() < 1e-12);
    }
}
