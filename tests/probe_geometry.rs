//! The probe's contacts are true to the geometry: checked against a brute-force closest-point
//! search over every triangle of the mesh (independent of parry's BVH and queries).
//!
//! The true surface normal at a point of a triangulated scan is taken as the smooth (Phong) normal:
//! the barycentric blend of the area-weighted vertex normals of the nearest face. On a face
//! interior it is close to the face normal; on the scan's edges and vertices, where the face
//! normal is undefined, it is the normal of the surface the mesh approximates.
mod common;

use std::sync::Arc;

use _core::env::assets::ObjectAssets;
use _core::env::{ActionMode, ExploreConfig, ExploreEnv};
use nalgebra::{Point3, Vector3};

/// Closest point on triangle (a, b, c) to p (Ericson, Real-Time Collision Detection, 5.1.5).
fn closest_on_triangle(p: Point3<f64>, a: Point3<f64>, b: Point3<f64>, c: Point3<f64>) -> Point3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Area-weighted vertex normals.
fn vertex_normals(mesh: &_core::geometry::TriMesh) -> Vec<Vector3<f64>> {
    let mut n = vec![Vector3::zeros(); mesh.vertices().len()];
    for (f, idx) in mesh.faces().iter().enumerate() {
        let [a, b, c] = mesh.triangle(f);
        let w = (b - a).cross(&(c - a));
        for &i in idx {
            n[i as usize] += w;
        }
    }
    n.iter().map(|v| v.normalize()).collect()
}

/// Distance from p to the mesh and the smooth surface normal at the closest point (object frame).
fn nearest_surface(
    mesh: &_core::geometry::TriMesh,
    vn: &[Vector3<f64>],
    p: Point3<f64>,
) -> (f64, Vector3<f64>) {
    let mut best = (f64::INFINITY, 0, p);
    for f in 0..mesh.faces().len() {
        let [a, b, c] = mesh.triangle(f);
        let q = closest_on_triangle(p, a, b, c);
        let d = (q - p).norm();
        if d < best.0 {
            best = (d, f, q);
        }
    }
    let (d, f, q) = best;
    let [a, b, c] = mesh.triangle(f);
    let area = |x: Point3<f64>, y: Point3<f64>, z: Point3<f64>| (y - x).cross(&(z - x)).norm();
    let total = area(a, b, c);
    let w = [area(q, b, c) / total, area(a, q, c) / total, area(a, b, q) / total];
    let idx = mesh.faces()[f];
    let n = (0..3).map(|k| vn[idx[k] as usize] * w[k]).sum::<Vector3<f64>>().normalize();
    (d, n)
}

fn check_contacts(object: &str, mode: ActionMode, steps: usize) {
    let lib = common::ycb();
    let assets = Arc::new(ObjectAssets::new(lib.load(object).unwrap(), 0.01).unwrap());
    let mesh = assets.model.mesh.clone();
    let vn = vertex_normals(&mesh);
    let config = ExploreConfig { action_mode: mode, max_touches: steps, ..Default::default() };
    let mut env = ExploreEnv::new(config, vec![assets]).unwrap();
    let mut rng = _core::rng::Rng::new(42);
    let (mut n, mut good_point, mut good_normal, mut worst_pen) = (0, 0, 0, 0.0f64);
    for episode in 0..3u64 {
        env.reset(0, episode).unwrap();
        let (_, pose) = env.object().unwrap();
        for _ in 0..steps {
            let a: Vec<f64> = match mode {
                // Pokes aimed near the centre so most of them touch.
                ActionMode::Poke => vec![
                    rng.uniform_range(-1.0, 1.0),
                    rng.uniform_range(-1.0, 1.0),
                    rng.uniform_range(-0.3, 0.3),
                    rng.uniform_range(-0.3, 0.3),
                ],
                // Moves that head for the centre with some sideways wobble, so the probe presses and slides.
                ActionMode::Move => {
                    let p = env.world().unwrap().probe_position();
                    let to_c = (-p.coords).normalize() + Vector3::from(rng.in_ball(0.8));
                    to_c.iter().map(|x| x.clamp(-1.0, 1.0)).collect()
                }
            };
            env.step(&a).unwrap();
            let probe = pose.inverse() * env.world().unwrap().probe_position();
            let r = env.config().probe_radius;
            worst_pen = worst_pen.max(r - nearest_surface(&mesh, &vn, probe).0);
        }
        for c in &env.tactile_cloud().unwrap().contacts {
            let p = pose.inverse() * c.point;
            let nrm = pose.inverse() * c.normal;
            let (d, true_n) = nearest_surface(&mesh, &vn, p);
            n += 1;
            good_point += usize::from(d < 5e-4);
            good_normal += usize::from(nrm.dot(&true_n) > 18f64.to_radians().cos());
        }
    }
    assert!(n >= 20, "{object}: only {n} contacts");
    let (sp, sn) = (good_point as f64 / n as f64, good_normal as f64 / n as f64);
    println!("{object} {mode:?}: {n} contacts, {sp:.3} within 0.5 mm, {sn:.3} normals within 18°, worst penetration {worst_pen:.2e} m");
    assert!(sp >= 0.99, "{object}: only {sp} of contacts within 0.5 mm of the surface");
    assert!(sn >= 0.99, "{object}: only {sn} of normals within 18° of the surface normal");
    assert!(worst_pen <= 1e-3, "{object}: the probe penetrated {worst_pen} m");
}

#[test]
fn poke_contacts_lie_on_the_mug_with_true_normals() {
    check_contacts("025_mug", ActionMode::Poke, 32);
}

#[test]
fn poke_contacts_on_a_thin_object() {
    check_contacts("033_spatula", ActionMode::Poke, 32);
}

#[test]
fn sliding_contacts_lie_on_the_banana_and_never_penetrate() {
    check_contacts("011_banana", ActionMode::Move, 60);
}
