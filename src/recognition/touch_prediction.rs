//! What a poke would sense if the object were a given support-set model at a given pose: the
//! probe's predicted travel along candidate poke lines, per hypothesis. Touch selection compares
//! these predictions across the registered candidates and pokes where they disagree most
//! (hypothesis-disambiguating touches; Hsiao, Kaelbling and Lozano-Pérez, RSS 2010; Javdani et al.,
//! ICRA 2013), which `fistd.policies.Disambiguate` builds on.
use nalgebra::{Point3, Vector3};

use super::registration::Similarity;
use crate::error::Result;
use crate::geometry::Pose;
use crate::sim::world::ObjectShape;
use crate::{ensure_arg, parallel};

/// A straight poke: the probe centre starts at `start` and travels along the unit `direction`
/// for at most `length` metres (what `src/env/action.rs` makes of a poke action).
#[derive(Clone, Copy, Debug)]
pub struct PokeLine {
    pub start: Point3<f64>,
    pub direction: Vector3<f64>,
    pub length: f64,
}

/// One candidate explanation of the cloud: support-set model `model` (an index into the shapes)
/// and the similarity that registration found, mapping the tactile (world) frame into the
/// model's frame (`x ↦ sRx + t`, as `registration::register` returns it).
#[derive(Clone, Copy, Debug)]
pub struct Hypothesis {
    pub model: usize,
    pub to_model: Similarity,
}

/// The probe's travel along each line until it touches each hypothesised object, row-major
/// `hypotheses.len() × lines.len()`, `f64::INFINITY` where it would pass without a touch.
///
/// The hypothesised object is the model scaled by `1/s`; instead of scaling the mesh, each line
/// and the probe radius go into the model frame (lengths times `s`) and the travel comes back
/// divided by `s`. The cast is [`ObjectShape::cast_ball`], the env's own probe cast.
pub fn predicted_travel(
    shapes: &[ObjectShape],
    hypotheses: &[Hypothesis],
    lines: &[PokeLine],
    probe_radius: f64,
) -> Result<Vec<f64>> {
    check(shapes, hypotheses, lines, probe_radius)?;
    let n = hypotheses.len() * lines.len();
    Ok(parallel::install(|| {
        use rayon::prelude::*;
        (0..n)
            .into_par_iter()
            .map(|k| travel(shapes, &hypotheses[k / lines.len()], &lines[k % lines.len()], probe_radius))
            .collect()
    }))
}

/// What the env's sensor would record at a predicted touch (`src/sim/probe.rs`): the point of the
/// hypothesised surface nearest the probe centre where it stops, and the smooth surface normal
/// there, facing the probe; both in the world (tactile) frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PredictedContact {
    /// How far the probe travelled along its line before the touch, metres.
    pub travel: f64,
    pub point: Point3<f64>,
    pub normal: Vector3<f64>,
}

/// The contact each line would record on each hypothesised object, row-major
/// `hypotheses.len() × lines.len()`, `None` where the probe would pass without a touch: the travel
/// of [`predicted_travel`], then the env's own contact (closest point and smooth normal) computed
/// in the model frame and mapped back by the inverse similarity.
pub fn predicted_contacts(
    shapes: &[ObjectShape],
    hypotheses: &[Hypothesis],
    lines: &[PokeLine],
    probe_radius: f64,
) -> Result<Vec<Option<PredictedContact>>> {
    check(shapes, hypotheses, lines, probe_radius)?;
    let identity = Pose::identity();
    let contact = |k: usize| {
        let h = &hypotheses[k / lines.len()];
        let l = &lines[k % lines.len()];
        let t = travel(shapes, h, l, probe_radius);
        if !t.is_finite() {
            return None;
        }
        let centre = h.to_model.apply(&(l.start + l.direction * t));
        let s = shapes[h.model].closest_point(&identity, &centre);
        // model → world: x ↦ R⁻¹(x - t)/s; normals by R⁻¹ alone.
        let inv = h.to_model.isometry.inverse();
        let point = Point3::from((inv * s.point).coords / h.to_model.scale);
        Some(PredictedContact { travel: t, point, normal: inv.rotation * s.normal_towards(&centre) })
    };
    let n = hypotheses.len() * lines.len();
    Ok(parallel::install(|| {
        use rayon::prelude::*;
        (0..n).into_par_iter().map(contact).collect()
    }))
}

/// Refuses hypotheses, lines or radii the casts cannot use, naming what is valid.
fn check(
    shapes: &[ObjectShape],
    hypotheses: &[Hypothesis],
    lines: &[PokeLine],
    probe_radius: f64,
) -> Result<()> {
    ensure_arg!(probe_radius > 0.0 && probe_radius.is_finite(), "probe_radius must be positive");
    for h in hypotheses {
        ensure_arg!(h.model < shapes.len(), "model index {} must be below {}", h.model, shapes.len());
        ensure_arg!(
            h.to_model.scale > 0.0 && h.to_model.scale.is_finite(),
            "a hypothesis' scale must be positive and finite, got {}",
            h.to_model.scale
        );
    }
    for l in lines {
        ensure_arg!(
            l.length >= 0.0 && l.length.is_finite() && (l.direction.norm() - 1.0).abs() < 1e-6,
            "poke lines need a unit direction and a finite length >= 0"
        );
    }
    Ok(())
}

/// One line's travel against one hypothesis: the line and the probe radius go into the model
/// frame (lengths times `s`), the travel comes back divided by `s`; inf on a miss.
fn travel(shapes: &[ObjectShape], h: &Hypothesis, l: &PokeLine, probe_radius: f64) -> f64 {
    let s = h.to_model.scale;
    let start = h.to_model.apply(&l.start);
    let dir = h.to_model.isometry.rotation * l.direction;
    shapes[h.model]
        .cast_ball(&Pose::identity(), probe_radius * s, &start, &dir, l.length * s)
        .map_or(f64::INFINITY, |t| t / s)
}

#[cfg(test)]
mod tests {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    use super::*;
    use crate::geometry::TriMesh;
    use crate::sim::world::TactileWorld;

    fn line(start: [f64; 3], dir: [f64; 3], length: f64) -> PokeLine {
        PokeLine { start: Point3::from(start), direction: Vector3::from(dir).normalize(), length }
    }

    #[test]
    fn a_rigid_hypothesis_predicts_what_the_env_senses() {
        // The same box placed in a world at pose P: the env's cast from there must equal the
        // prediction for the hypothesis "this box, seen through P⁻¹".
        let mesh = TriMesh::cuboid(Vector3::new(0.03, 0.05, 0.02));
        let shape = ObjectShape::new(&mesh).unwrap();
        let pose = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.005),
            UnitQuaternion::from_euler_angles(0.3, -0.5, 1.1),
        );
        let world = TactileWorld::new(shape.clone(), pose, 0.005, Point3::new(0.0, 0.0, 0.3));
        let h = Hypothesis { model: 0, to_model: Similarity { isometry: pose.inverse(), scale: 1.0 } };
        let lines = [
            line([0.2, 0.0, 0.0], [-1.0, 0.0, 0.0], 0.4),
            line([0.0, 0.2, 0.05], [0.0, -1.0, -0.2], 0.4),
            line([0.0, 0.0, 0.2], [0.0, 0.0, -1.0], 0.4),
            line([0.2, 0.2, 0.2], [1.0, 1.0, 1.0], 0.4), // away from the box: a miss
        ];
        let got = predicted_travel(&[shape], &[h], &lines, 0.005).unwrap();
        for (l, g) in lines.iter().zip(&got) {
            let want = world.cast_probe(&l.start, &l.direction, l.length).unwrap_or(f64::INFINITY);
            assert!((g - want).abs() < 1e-6 || (g.is_infinite() && want.is_infinite()), "{g} vs {want}");
        }
        assert!(got[..3].iter().all(|g| g.is_finite()) && got[3].is_infinite(), "{got:?}");
    }

    #[test]
    fn a_scaled_hypothesis_is_the_model_scaled_by_one_over_s() {
        // Closed form: a ball of radius r travelling at a sphere of radius ρ/s centred on its path
        // touches after |start - centre| - ρ/s - r (the uv sphere's facets are inside the true
        // sphere by at most ρ(1 - cos(π/segments)), so allow that).
        let rho = 0.04;
        let mesh = TriMesh::uv_sphere(rho, 48, 96).unwrap();
        let shape = ObjectShape::new(&mesh).unwrap();
        let r = 0.005;
        for s in [0.8, 1.0, 1.25] {
            // World → model: x ↦ s·x + t, so the sphere sits at c = -t/s in the world.
            let t = Vector3::new(0.02, -0.01, 0.03);
            let h = Hypothesis {
                model: 0,
                to_model: Similarity {
                    isometry: Isometry3::from_parts(Translation3::from(t), UnitQuaternion::identity()),
                    scale: s,
                },
            };
            let c = -t / s;
            let start = Point3::from(c + Vector3::new(0.0, 0.0, 0.2));
            let got = predicted_travel(
                std::slice::from_ref(&shape),
                &[h],
                &[line(start.into(), [0.0, 0.0, -1.0], 0.4)],
                r,
            )
            .unwrap();
            let want = 0.2 - rho / s - r;
            let slack = rho / s * (1.0 - (std::f64::consts::PI / 48.0).cos()) + 1e-6;
            assert!(got[0] >= want - 1e-6 && got[0] <= want + slack, "s = {s}: {} vs {want}", got[0]);
        }
    }

    #[test]
    fn a_predicted_contact_is_what_the_env_senses_at_the_true_pose() {
        // Scaled and rotated: the world object is the box scaled by 1/s at pose P, the
        // hypothesis maps world → model by x ↦ s·P⁻¹x. The contact the world's probe records
        // (closest point and smooth normal at its stop) must equal the prediction.
        let mesh = TriMesh::cuboid(Vector3::new(0.03, 0.05, 0.02));
        let s = 1.25;
        let world_mesh = TriMesh::cuboid(Vector3::new(0.03, 0.05, 0.02) / s);
        let pose = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.005),
            UnitQuaternion::from_euler_angles(0.3, -0.5, 1.1),
        );
        let inv = pose.inverse();
        let to_model = Similarity {
            isometry: Isometry3::from_parts(Translation3::from(inv.translation.vector * s), inv.rotation),
            scale: s,
        };
        let world = TactileWorld::new(
            ObjectShape::new(&world_mesh).unwrap(),
            pose,
            0.005,
            Point3::new(0.0, 0.0, 0.3),
        );
        let lines = [
            line([0.2, 0.01, 0.0], [-1.0, 0.0, 0.0], 0.4),
            line([0.0, 0.2, 0.05], [0.0, -1.0, -0.2], 0.4),
            line([0.2, 0.2, 0.2], [1.0, 1.0, 1.0], 0.4), // a miss
        ];
        let h = Hypothesis { model: 0, to_model };
        let got = predicted_contacts(&[ObjectShape::new(&mesh).unwrap()], &[h], &lines, 0.005).unwrap();
        for (l, g) in lines.iter().zip(&got) {
            match (world.cast_probe(&l.start, &l.direction, l.length), g) {
                (Some(t), Some(g)) => {
                    let centre = l.start + l.direction * t;
                    let want = world.closest_point(&centre);
                    let n = if want.normal.dot(&(centre - want.point)) >= 0.0 {
                        want.normal
                    } else {
                        -want.normal
                    };
                    assert!((g.travel - t).abs() < 1e-6, "{} vs {t}", g.travel);
                    assert!((g.point - want.point).norm() < 1e-6, "{:?} vs {:?}", g.point, want.point);
                    // A box's smooth normals turn by ~1 rad over a face: a point equal to 1e-6 m
                    // gives a normal equal to a few 1e-5.
                    assert!((g.normal - n).norm() < 1e-4, "{:?} vs {n:?}", g.normal);
                }
                (None, None) => {}
                (w, g) => panic!("the world says {w:?}, the prediction {g:?}"),
            }
        }
        assert!(got[0].is_some() && got[1].is_some() && got[2].is_none());
    }

    #[test]
    fn bad_input_is_refused_with_what_is_valid() {
        let shape = ObjectShape::new(&TriMesh::cuboid(Vector3::new(0.01, 0.01, 0.01))).unwrap();
        let ok =
            Hypothesis { model: 0, to_model: Similarity { isometry: Isometry3::identity(), scale: 1.0 } };
        let l = [line([0.0, 0.0, 0.1], [0.0, 0.0, -1.0], 0.2)];
        let bad_model = Hypothesis { model: 1, ..ok };
        let e = predicted_travel(std::slice::from_ref(&shape), &[bad_model], &l, 0.005).unwrap_err();
        assert!(e.to_string().contains("below 1"), "{e}");
        let bad_scale = Hypothesis { to_model: Similarity { scale: 0.0, ..ok.to_model }, ..ok };
        assert!(predicted_travel(std::slice::from_ref(&shape), &[bad_scale], &l, 0.005).is_err());
        let bad_line = [PokeLine { direction: Vector3::new(0.0, 0.0, -2.0), ..l[0] }];
        assert!(predicted_travel(std::slice::from_ref(&shape), &[ok], &bad_line, 0.005).is_err());
        assert!(predicted_travel(&[shape], &[ok], &l, 0.0).is_err());
    }
}
