//! The spherical tactile probe and its two motion primitives (Section IV-A): a straight *poke*
//! and a teleoperated *move* with move-and-slide (the continuous contacts of Fig. 1(c)).
use nalgebra::{Point3, Vector3};

use super::world::TactileWorld;
use crate::ensure_arg;
use crate::error::Result;

/// One tactile reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// The touched point on the object's surface (world, metres).
    pub point: Point3<f64>,
    /// Unit surface normal at `point`, on the side the probe touched from: the mesh's smooth
    /// (Phong) normal there, so that edges and vertices of a scan get the normal of the surface
    /// it approximates rather than the direction the probe happened to come from.
    pub normal: Vector3<f64>,
}

/// What a poke sensed.
#[derive(Clone, Debug, Default)]
pub struct PokeResult {
    /// The contact, if the probe touched the object before leaving the workspace.
    pub contact: Option<Contact>,
    /// Probe centres along the path (start to end), at most one probe diameter apart: space the
    /// probe passed through, hence free of the object.
    pub free: Vec<Point3<f64>>,
    /// Where the probe stopped.
    pub end: Point3<f64>,
}

/// What a move sensed.
#[derive(Clone, Debug, Default)]
pub struct MoveResult {
    /// Contacts made while sliding, in order.
    pub contacts: Vec<Contact>,
    /// Probe centres visited (free space), at most one probe diameter apart.
    pub free: Vec<Point3<f64>>,
    /// Where the probe stopped.
    pub end: Point3<f64>,
}

/// The probe's sensing parameters.
#[derive(Clone, Copy, Debug)]
pub struct Probe {
    /// A contact registers while the probe's surface is within this distance of the object (m).
    pub skin: f64,
}

impl Default for Probe {
    fn default() -> Self {
        Self { skin: 1e-4 }
    }
}

/// Probe centres from `a` to `b` spaced at most `spacing` apart, both ends included.
fn centres_between(a: &Point3<f64>, b: &Point3<f64>, spacing: f64) -> impl Iterator<Item = Point3<f64>> {
    let (a, d) = (*a, b - a);
    let n = (d.norm() / spacing).ceil().max(1.0) as usize;
    (0..=n).map(move |i| a + d * (i as f64 / n as f64))
}

impl Probe {
    fn contact_at(&self, world: &TactileWorld, centre: &Point3<f64>) -> Option<Contact> {
        let s = world.closest_point(centre);
        if s.distance > world.probe_radius() + self.skin || s.distance < 1e-12 {
            return None;
        }
        Some(Contact { point: s.point, normal: s.normal_towards(centre) })
    }

    /// Pokes from `start` along `dir` for at most `max_dist` metres: the probe stops at the first
    /// touch. A probe already touching at `start` senses the contact there without moving.
    pub fn poke(
        &self,
        world: &mut TactileWorld,
        start: &Point3<f64>,
        dir: &Vector3<f64>,
        max_dist: f64,
    ) -> Result<PokeResult> {
        ensure_arg!(
            max_dist.is_finite() && max_dist >= 0.0,
            "poke length must be finite and non-negative, got {max_dist}"
        );
        let dir = dir.try_normalize(1e-12).ok_or_else(|| {
            crate::invalid_arg!("poke direction must be a non-zero finite vector, got {dir:?}")
        })?;
        // A table stops the probe a probe radius above its top (it senses no object there).
        let limit = match world.probe_floor() {
            Some(floor) if dir.z < 0.0 => ((floor - start.z) / dir.z).clamp(0.0, max_dist),
            Some(floor) if start.z < floor => 0.0,
            _ => max_dist,
        };
        let travelled = world.cast_probe(start, &dir, limit).unwrap_or(limit);
        let end = start + dir * travelled;
        world.set_probe_position(end);
        let spacing = 2.0 * world.probe_radius();
        Ok(PokeResult {
            contact: self.contact_at(world, &end),
            free: centres_between(start, &end, spacing).collect(),
            end,
        })
    }

    /// Moves the probe by `displacement` with move-and-slide: the motion is cut into sub-steps of
    /// half a probe radius (so even a zero-thickness sheet cannot be tunnelled through), and after
    /// each one a probe inside the object is pushed back out along the contact normal, keeping the
    /// tangential part of the motion. Contacts are the exact closest points on the mesh.
    pub fn move_and_slide(
        &self,
        world: &mut TactileWorld,
        displacement: &Vector3<f64>,
    ) -> Result<MoveResult> {
        ensure_arg!(
            displacement.iter().all(|c| c.is_finite()),
            "displacement must be finite, got {displacement:?}"
        );
        let r = world.probe_radius();
        let start = world.probe_position();
        let substeps = (displacement.norm() / (0.5 * r)).ceil().max(1.0) as usize;
        let step = displacement / substeps as f64;
        let mut p = start;
        let mut out = MoveResult::default();
        let mut last_free = start;
        out.free.push(start);
        for _ in 0..substeps {
            let mut q = p + step;
            // A few projection rounds settle the probe in concave corners.
            for _ in 0..4 {
                let s = world.closest_point(&q);
                if s.distance >= r {
                    break;
                }
                let n = (q - s.point).try_normalize(1e-12).unwrap_or_else(|| -step.normalize());
                q = s.point + n * (r + 0.25 * self.skin);
            }
            if let Some(floor) = world.probe_floor() {
                q.z = q.z.max(floor); // slides on the table top
            }
            if world.closest_point(&q).distance < r - 0.5 * self.skin {
                break; // Wedged: stay where the probe last was free rather than penetrate.
            }
            p = q;
            if let Some(c) = self.contact_at(world, &p) {
                if out.contacts.last().is_none_or(|l: &Contact| (l.point - c.point).norm() > 1e-6) {
                    out.contacts.push(c);
                }
            }
            if (p - last_free).norm() >= r {
                out.free.push(p);
                last_free = p;
            }
        }
        if last_free != p {
            out.free.push(p);
        }
        world.set_probe_position(p);
        out.end = p;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::TriMesh;
    use crate::sim::world::ObjectShape;
    use nalgebra::Isometry3;

    fn world_with(mesh: &TriMesh) -> TactileWorld {
        let shape = ObjectShape::new(mesh).unwrap();
        TactileWorld::new(shape, Isometry3::identity(), 0.005, Point3::new(0.0, 0.0, 0.3))
    }

    #[test]
    fn pokes_stop_touching_without_penetrating() {
        let sphere = TriMesh::uv_sphere(0.05, 64, 128).unwrap();
        let mut w = world_with(&sphere);
        let probe = Probe::default();
        let mut rng = crate::rng::Rng::new(0);
        for _ in 0..200 {
            let u = rng.on_sphere();
            let aim = rng.in_ball(0.04);
            let start = Point3::from(u * 0.2 + aim - u * u.dot(&aim));
            let res = probe.poke(&mut w, &start, &(-u), 0.4).unwrap();
            let c = res.contact.expect("aimed within the sphere's silhouette");
            let gap = w.closest_point(&res.end).distance;
            assert!((gap - 0.005).abs() < 2e-5, "probe centre {gap} m from the surface");
            assert!((c.point.coords.norm() - 0.05).abs() < 2e-4);
            assert!(c.normal.dot(&c.point.coords.normalize()) > 0.999);
        }
    }
}
