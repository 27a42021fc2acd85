//! What an exploration frame shows: the object (or not: in the concealed setting the operator
//! does not see it), the probe and its path, the contacts with their normals, the free space the
//! probe crossed, and the variance field, from a fixed or an orbiting camera.
use std::f64::consts::PI;

use nalgebra::{Point3, Vector3};

use super::raster::{Camera, Frame, Rgb};
use crate::ensure_arg;
use crate::error::Result;
use crate::geometry::{Pose, TriMesh};
use crate::sim::Contact;

/// How a frame is drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Image width in pixels (16..=4096). Default 320.
    pub width: usize,
    /// Image height in pixels (16..=4096). Default 240.
    pub height: usize,
    /// Draw the object's mesh (false: the concealed setting, only what was sensed). Default true.
    pub show_object: bool,
    /// Draw the contact normals. Default true.
    pub show_normals: bool,
    /// Draw the free-space points the probe passed through. Default false.
    pub show_free: bool,
    /// Draw the cells of the variance field the probe has made known (variance below 0.5) as
    /// translucent green splats. Default false.
    pub show_variance: bool,
    /// Camera azimuth about the world z axis, radians. Default 0.6.
    pub azimuth: f64,
    /// Camera elevation above the xy plane, radians. Default 0.45.
    pub elevation: f64,
    /// Radians the camera turns about z per touch (0: fixed camera). Default 0.
    pub orbit_per_touch: f64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            width: 320,
            height: 240,
            show_object: true,
            show_normals: true,
            show_free: false,
            show_variance: false,
            azimuth: 0.6,
            elevation: 0.45,
            orbit_per_touch: 0.0,
        }
    }
}

impl RenderOptions {
    /// Checks sizes and angles, naming the valid ranges.
    pub fn validate(&self) -> Result<()> {
        ensure_arg!(
            (16..=4096).contains(&self.width) && (16..=4096).contains(&self.height),
            "render width and height must be in 16..=4096, got {}x{}",
            self.width,
            self.height
        );
        ensure_arg!(
            self.azimuth.is_finite() && self.elevation.is_finite() && self.orbit_per_touch.is_finite(),
            "render angles must be finite"
        );
        ensure_arg!(
            self.elevation.abs() < 0.5 * PI,
            "render elevation must be in (-pi/2, pi/2), got {}",
            self.elevation
        );
        Ok(())
    }
}

/// Everything a frame is drawn from (world frame, metres).
pub struct SceneView<'a> {
    /// The object's mesh in its object frame and its pose.
    pub object: (&'a TriMesh, &'a Pose),
    /// Contacts so far.
    pub contacts: &'a [Contact],
    /// Free-space probe centres so far.
    pub free: &'a [Point3<f64>],
    /// The probe centre.
    pub probe: Point3<f64>,
    /// Probe radius.
    pub probe_radius: f64,
    /// The segments the probe travelled, one per step.
    pub path: &'a [[Point3<f64>; 2]],
    /// Workspace radius (centre: the origin).
    pub workspace: f64,
    /// The variance field and its cells per axis, when the env keeps one.
    pub variance: Option<(&'a [f32], usize)>,
    /// Touches so far (turns an orbiting camera).
    pub touches: usize,
    /// The table top's height under the object, when it rests on one.
    pub table: Option<f64>,
}

const BACKGROUND: Rgb = [0.11, 0.12, 0.14];
const OBJECT: Rgb = [0.72, 0.74, 0.78];
const CONTACT: Rgb = [0.95, 0.2, 0.15];
const NORMAL: Rgb = [0.98, 0.85, 0.2];
const PROBE: Rgb = [0.62, 0.3, 0.85];
const PATH: Rgb = [0.55, 0.4, 0.7];
const FREE: Rgb = [0.35, 0.6, 0.95];
const RIM: Rgb = [0.3, 0.32, 0.36];
const TABLE: Rgb = [0.45, 0.36, 0.26];

/// Draws the scene.
pub fn draw(scene: &SceneView, opts: &RenderOptions) -> Result<Frame> {
    opts.validate()?;
    let r = scene.workspace;
    let az = opts.azimuth + opts.orbit_per_touch * scene.touches as f64;
    let dir =
        Vector3::new(opts.elevation.cos() * az.cos(), opts.elevation.cos() * az.sin(), opts.elevation.sin());
    let fov = 0.7f64;
    // Far enough that the whole workspace sphere fits the shorter image side.
    let aspect = opts.width as f64 / opts.height as f64;
    let half = 0.5 * fov * aspect.min(1.0);
    let dist = 1.08 * r / half.sin();
    let cam = Camera::look_at(
        Point3::from(dir * dist),
        Point3::origin(),
        Vector3::z(),
        fov,
        opts.width,
        opts.height,
    );
    let mut f = Frame::new(opts.width, opts.height, BACKGROUND);
    // The workspace sphere's silhouette, for scale.
    let (e1, e2) = (dir.cross(&Vector3::z()).normalize(), dir.cross(&dir.cross(&Vector3::z())).normalize());
    let rim = r * (1.0 - (r / dist).powi(2)).sqrt();
    let c0 = Point3::from(dir * (r * r / dist));
    let n = 96;
    for i in 0..n {
        let (a, b) = (2.0 * PI * i as f64 / n as f64, 2.0 * PI * (i + 1) as f64 / n as f64);
        f.line(
            &cam,
            &(c0 + (e1 * a.cos() + e2 * a.sin()) * rim),
            &(c0 + (e1 * b.cos() + e2 * b.sin()) * rim),
            1.0,
            RIM,
        );
    }
    if let Some(h) = scene.table {
        // the table top inside the workspace, as a square the sphere's width
        let v = [(-r, -r), (r, -r), (r, r), (-r, r)].map(|(x, y)| Point3::new(x, y, h));
        f.mesh(&cam, &v, &[[0, 1, 2], [0, 2, 3]], TABLE);
    }
    if opts.show_object {
        let (mesh, pose) = scene.object;
        let v: Vec<Point3<f64>> = mesh.vertices().iter().map(|p| pose * p).collect();
        f.mesh(&cam, &v, mesh.faces(), OBJECT);
    }
    for [a, b] in scene.path {
        f.line(&cam, a, b, 1.0, PATH);
    }
    if opts.show_free {
        for p in scene.free {
            f.disc(&cam, p, 0.0, 1.0, FREE, false);
        }
    }
    let normal_len = 0.12 * r;
    for c in scene.contacts {
        if opts.show_normals {
            f.line(&cam, &c.point, &(c.point + c.normal * normal_len), 1.0, NORMAL);
        }
        // A touch of bias towards the camera keeps a contact visible on the surface it lies on.
        let lifted = c.point - cam.forward() * (0.01 * r);
        f.disc(&cam, &lifted, 0.0, 2.0, CONTACT, true);
    }
    f.disc(&cam, &scene.probe, scene.probe_radius, 4.0, PROBE, true);
    if opts.show_variance {
        if let Some((v, g)) = scene.variance {
            let cell = 2.0 * r / g as f64;
            let c = |i: usize| -r + (i as f64 + 0.5) * cell;
            for ix in 0..g {
                for iy in 0..g {
                    for iz in 0..g {
                        let x = v[(ix * g + iy) * g + iz];
                        let p = Point3::new(c(ix), c(iy), c(iz));
                        if x >= 0.5 || p.coords.norm() >= r {
                            continue;
                        }
                        let col = [0.25, 0.85, 0.45];
                        let px = cam.pixels(0.5 * cell, cam.project(&p).depth).max(2.0);
                        f.splat(&cam, &p, px, col, 0.25 * (1.0 - 2.0 * x));
                    }
                }
            }
        }
    }
    Ok(f)
}
