//! A small software rasteriser: a pinhole camera, a depth buffer, flat-shaded triangles, depth-
//! tested discs and lines, and alpha-blended splats. No GPU or GL, so frames render on any
//! headless machine; a 320 × 240 frame of a 16k-face YCB mesh takes about a millisecond.
use nalgebra::{Point3, Vector3};

/// An RGB colour, each channel in [0, 1].
pub type Rgb = [f32; 3];

/// A pinhole camera looking at `target` from `eye`, `up` roughly up, vertical field of view
/// `fov_y` (radians).
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    eye: Point3<f64>,
    right: Vector3<f64>,
    up: Vector3<f64>,
    forward: Vector3<f64>,
    focal: f64,
    width: usize,
    height: usize,
}

/// A projected point: pixel coordinates and its depth along the view direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projected {
    /// Pixel column (0 = left edge).
    pub x: f64,
    /// Pixel row (0 = top edge).
    pub y: f64,
    /// Distance in front of the camera along its axis (> 0 for visible points).
    pub depth: f64,
}

impl Camera {
    /// A camera for a `width` × `height` image.
    pub fn look_at(
        eye: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
        fov_y: f64,
        width: usize,
        height: usize,
    ) -> Self {
        let forward = (target - eye).try_normalize(1e-12).unwrap_or(-Vector3::z());
        let right = forward
            .cross(&up)
            .try_normalize(1e-9)
            .unwrap_or_else(|| forward.cross(&Vector3::x()).normalize());
        let up = right.cross(&forward);
        let focal = 0.5 * height as f64 / (0.5 * fov_y).tan();
        Self { eye, right, up, forward, focal, width, height }
    }

    /// Where `p` lands on the image.
    pub fn project(&self, p: &Point3<f64>) -> Projected {
        let d = p - self.eye;
        let depth = d.dot(&self.forward);
        let inv = if depth > 1e-9 { 1.0 / depth } else { 0.0 };
        Projected {
            x: 0.5 * self.width as f64 + self.focal * d.dot(&self.right) * inv,
            y: 0.5 * self.height as f64 - self.focal * d.dot(&self.up) * inv,
            depth,
        }
    }

    /// The pixel size of a length `r` at depth `depth`.
    pub fn pixels(&self, r: f64, depth: f64) -> f64 {
        if depth > 1e-9 {
            self.focal * r / depth
        } else {
            0.0
        }
    }

    /// The unit direction the camera looks along.
    pub fn forward(&self) -> Vector3<f64> {
        self.forward
    }
}

/// An image being drawn: colour and depth per pixel.
pub struct Frame {
    width: usize,
    height: usize,
    color: Vec<Rgb>,
    /// 1/depth per pixel (0 = infinitely far), so that a triangle's value is affine in x, y.
    inv_depth: Vec<f32>,
}

impl Frame {
    /// A frame filled with `background`, infinitely far.
    pub fn new(width: usize, height: usize, background: Rgb) -> Self {
        Self { width, height, color: vec![background; width * height], inv_depth: vec![0.0; width * height] }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row-major `(height, width, 3)` bytes.
    pub fn rgb8(&self) -> Vec<u8> {
        let mut out = vec![0u8; 3 * self.color.len()];
        for (o, c) in out.chunks_exact_mut(3).zip(&self.color) {
            for k in 0..3 {
                // `as u8` saturates: NaN and negatives become 0, values above 1 become 255.
                o[k] = (c[k] * 255.0 + 0.5) as u8;
            }
        }
        out
    }

    /// The colour at pixel `(x, y)`.
    pub fn pixel(&self, x: usize, y: usize) -> Rgb {
        self.color[y * self.width + x]
    }

    fn plot(&mut self, x: usize, y: usize, depth: f32, c: Rgb) {
        let i = y * self.width + x;
        let inv = 1.0 / depth;
        if inv > self.inv_depth[i] {
            self.inv_depth[i] = inv;
            self.color[i] = c;
        }
    }

    fn blend(&mut self, x: usize, y: usize, depth: f32, c: Rgb, alpha: f32) {
        let i = y * self.width + x;
        if 1.0 / depth > self.inv_depth[i] {
            let d = &mut self.color[i];
            for k in 0..3 {
                d[k] += alpha * (c[k] - d[k]);
            }
        }
    }

    /// A flat-shaded triangle (both sides lit): Lambert from a light at the camera, plus ambient.
    pub fn triangle(&mut self, cam: &Camera, v: [Point3<f64>; 3], base: Rgb) {
        self.projected_triangle(cam, v, v.map(|q| cam.project(&q)), base);
    }

    /// A mesh of triangles `faces` over `vertices` (each vertex projected once).
    pub fn mesh(&mut self, cam: &Camera, vertices: &[Point3<f64>], faces: &[[u32; 3]], base: Rgb) {
        let p: Vec<Projected> = vertices.iter().map(|q| cam.project(q)).collect();
        for t in faces {
            let [a, b, c] = t.map(|i| i as usize);
            self.projected_triangle(cam, [vertices[a], vertices[b], vertices[c]], [p[a], p[b], p[c]], base);
        }
    }

    fn projected_triangle(&mut self, cam: &Camera, v: [Point3<f64>; 3], p: [Projected; 3], base: Rgb) {
        if p.iter().any(|q| q.depth <= 1e-6) {
            return;
        }
        let n = (v[1] - v[0]).cross(&(v[2] - v[0]));
        let Some(n) = n.try_normalize(1e-30) else { return };
        let lambert = n.dot(&cam.forward()).abs() as f32;
        let shade = 0.25 + 0.75 * lambert;
        let c = base.map(|x| x * shade);
        let area = (p[1].x - p[0].x) * (p[2].y - p[0].y) - (p[2].x - p[0].x) * (p[1].y - p[0].y);
        if area.abs() < 1e-12 {
            return;
        }
        let (x0, x1) = (
            p.iter().map(|q| q.x).fold(f64::INFINITY, f64::min),
            p.iter().map(|q| q.x).fold(f64::NEG_INFINITY, f64::max),
        );
        let (y0, y1) = (
            p.iter().map(|q| q.y).fold(f64::INFINITY, f64::min),
            p.iter().map(|q| q.y).fold(f64::NEG_INFINITY, f64::max),
        );
        let (Some((xa, xb)), Some((ya, yb))) =
            (centres_within(x0, x1, self.width), centres_within(y0, y1, self.height))
        else {
            return; // no pixel centre inside the bounding box (most faces of a fine mesh at a distance)
        };
        let inv_area = 1.0 / area;
        // The barycentric weights and 1/depth (perspective-correct) are affine in the pixel
        // position: w = a·x + b·y + c, so each pixel costs a few multiply-adds.
        let edge = |i: usize, j: usize| {
            let (a, b) = (p[i], p[j]);
            ((a.y - b.y) * inv_area, (b.x - a.x) * inv_area, (a.x * b.y - b.x * a.y) * inv_area)
        };
        let (e0, e1) = (edge(1, 2), edge(2, 0));
        let iz = p.map(|q| 1.0 / q.depth);
        let za = e0.0 * (iz[0] - iz[2]) + e1.0 * (iz[1] - iz[2]);
        let zb = e0.1 * (iz[0] - iz[2]) + e1.1 * (iz[1] - iz[2]);
        let zc = e0.2 * (iz[0] - iz[2]) + e1.2 * (iz[1] - iz[2]) + iz[2];
        for y in ya..=yb {
            let py = y as f64 + 0.5;
            let row = y * self.width;
            for x in xa..=xb {
                let px = x as f64 + 0.5;
                let w0 = e0.0 * px + e0.1 * py + e0.2;
                let w1 = e1.0 * px + e1.1 * py + e1.2;
                if w0 < 0.0 || w1 < 0.0 || w0 + w1 > 1.0 {
                    continue;
                }
                let inv_depth = (za * px + zb * py + zc) as f32;
                let i = row + x;
                if inv_depth > self.inv_depth[i] {
                    self.inv_depth[i] = inv_depth;
                    self.color[i] = c;
                }
            }
        }
    }

    /// A depth-tested disc at `centre` of world radius `radius` (at least `min_px` pixels),
    /// shaded as a sphere when `sphere`.
    pub fn disc(
        &mut self,
        cam: &Camera,
        centre: &Point3<f64>,
        radius: f64,
        min_px: f64,
        c: Rgb,
        sphere: bool,
    ) {
        let p = cam.project(centre);
        if p.depth <= 1e-6 {
            return;
        }
        let r = cam.pixels(radius, p.depth).max(min_px);
        let (Some((xa, xb)), Some((ya, yb))) =
            (centres_within(p.x - r, p.x + r, self.width), centres_within(p.y - r, p.y + r, self.height))
        else {
            return;
        };
        for y in ya..=yb {
            for x in xa..=xb {
                let (dx, dy) = ((x as f64 + 0.5 - p.x) / r, (y as f64 + 0.5 - p.y) / r);
                let q = dx * dx + dy * dy;
                if q > 1.0 {
                    continue;
                }
                let h = (1.0 - q).sqrt();
                let (shade, z) = if sphere {
                    (0.35 + 0.65 * h as f32, p.depth - radius * h)
                } else {
                    (1.0, p.depth - radius)
                };
                self.plot(x, y, z as f32, c.map(|v| v * shade));
            }
        }
    }

    /// A depth-tested line of `px` pixels width from `a` to `b`.
    pub fn line(&mut self, cam: &Camera, a: &Point3<f64>, b: &Point3<f64>, px: f64, c: Rgb) {
        let (pa, pb) = (cam.project(a), cam.project(b));
        if pa.depth <= 1e-6 || pb.depth <= 1e-6 {
            return;
        }
        let len = ((pb.x - pa.x).powi(2) + (pb.y - pa.y).powi(2)).sqrt();
        let steps = (len.ceil() as usize).clamp(1, 4 * (self.width + self.height));
        let half = (0.5 * px).max(0.5);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (pa.x + t * (pb.x - pa.x), pa.y + t * (pb.y - pa.y));
            let z = (pa.depth + t * (pb.depth - pa.depth)) as f32;
            let (Some((xa, xb)), Some((ya, yb))) = (
                centres_within(x - half, x + half, self.width),
                centres_within(y - half, y + half, self.height),
            ) else {
                continue;
            };
            for yy in ya..=yb {
                for xx in xa..=xb {
                    self.plot(xx, yy, z, c);
                }
            }
        }
    }

    /// An alpha-blended square splat of `px` pixels (depth tested, not written: splats are seen
    /// through and do not hide what is drawn after them).
    pub fn splat(&mut self, cam: &Camera, p: &Point3<f64>, px: f64, c: Rgb, alpha: f32) {
        let q = cam.project(p);
        if q.depth <= 1e-6 {
            return;
        }
        let half = 0.5 * px;
        let (Some((xa, xb)), Some((ya, yb))) = (
            centres_within(q.x - half, q.x + half, self.width),
            centres_within(q.y - half, q.y + half, self.height),
        ) else {
            return;
        };
        for y in ya..=yb {
            for x in xa..=xb {
                self.blend(x, y, q.depth as f32, c, alpha);
            }
        }
    }
}

/// The pixels `i` (clipped to `0..n`) whose centre `i + 0.5` lies in `[lo, hi]`, if any.
fn centres_within(lo: f64, hi: f64, n: usize) -> Option<(usize, usize)> {
    // Clamped first, so the casts below never overflow; `as i64` truncates towards zero, so the
    // floor and ceil are corrected by hand (libm's are calls on baseline x86-64).
    let lo = (lo - 0.5).clamp(-1.0, n as f64);
    let hi = (hi - 0.5).clamp(-1.0, n as f64);
    let mut first = lo as i64;
    if (first as f64) < lo {
        first += 1;
    }
    let mut last = hi as i64;
    if (last as f64) > hi {
        last -= 1;
    }
    let (first, last) = (first.max(0), last.min(n as i64 - 1));
    (first <= last).then_some((first as usize, last as usize))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera::look_at(Point3::new(0.0, 0.0, 5.0), Point3::origin(), Vector3::y(), 0.8, 64, 48)
    }

    #[test]
    fn projection_is_a_pinhole() {
        let cam = camera();
        let c = cam.project(&Point3::origin());
        assert!((c.x - 32.0).abs() < 1e-9 && (c.y - 24.0).abs() < 1e-9 && (c.depth - 5.0).abs() < 1e-12);
        // A point at the edge of the vertical field of view lands on the top edge.
        let top = cam.project(&Point3::new(0.0, 5.0 * (0.4f64).tan(), 0.0));
        assert!(top.y.abs() < 1e-9, "{top:?}");
        let right = cam.project(&Point3::new(1.0, 0.0, 0.0));
        assert!(right.x > 32.0);
    }

    #[test]
    fn nearer_triangles_hide_farther_ones_and_cover_their_area() {
        let cam = camera();
        let mut f = Frame::new(64, 48, [0.0; 3]);
        let far = [Point3::new(-2.0, -2.0, -1.0), Point3::new(2.0, -2.0, -1.0), Point3::new(0.0, 2.0, -1.0)];
        let near = [Point3::new(-1.0, -1.0, 1.0), Point3::new(1.0, -1.0, 1.0), Point3::new(0.0, 1.0, 1.0)];
        f.triangle(&cam, near, [1.0, 0.0, 0.0]);
        f.triangle(&cam, far, [0.0, 1.0, 0.0]);
        let centre = f.pixel(32, 24);
        assert!(centre[0] > 0.5 && centre[1] == 0.0, "near red must win, got {centre:?}");
        // Covered pixels of the near triangle match its projected area to a pixel rim.
        let p = near.map(|q| cam.project(&q));
        let area =
            0.5 * ((p[1].x - p[0].x) * (p[2].y - p[0].y) - (p[2].x - p[0].x) * (p[1].y - p[0].y)).abs();
        let mut g = Frame::new(64, 48, [0.0; 3]);
        g.triangle(&cam, near, [1.0, 1.0, 1.0]);
        let covered = (0..48)
            .flat_map(|y| (0..64).map(move |x| (x, y)))
            .filter(|&(x, y)| g.pixel(x, y)[0] > 0.0)
            .count();
        assert!((covered as f64 - area).abs() < 0.15 * area + 20.0, "{covered} px vs area {area}");
    }

    #[test]
    fn pixel_spans_hold_exactly_the_centres_inside() {
        assert_eq!(centres_within(0.4, 2.6, 10), Some((0, 2)));
        assert_eq!(centres_within(0.6, 1.4, 10), None);
        assert_eq!(centres_within(-5.0, 100.0, 10), Some((0, 9)));
        assert_eq!(centres_within(-3.2, -0.7, 10), None);
        assert_eq!(centres_within(9.5, 9.5, 10), Some((9, 9)));
        for (lo, hi) in [(0.3, 4.9), (-1.2, 3.3), (2.5, 2.5), (7.7, 12.0)] {
            let want: Vec<usize> = (0..10).filter(|&i| (lo..=hi).contains(&(i as f64 + 0.5))).collect();
            let got: Vec<usize> = centres_within(lo, hi, 10).map_or(vec![], |(a, b)| (a..=b).collect());
            assert_eq!(got, want, "[{lo}, {hi}]");
        }
    }

    #[test]
    fn splats_blend_and_discs_are_round() {
        let cam = camera();
        let mut f = Frame::new(64, 48, [0.0; 3]);
        f.splat(&cam, &Point3::origin(), 5.0, [1.0, 1.0, 1.0], 0.5);
        assert!((f.pixel(32, 24)[0] - 0.5).abs() < 1e-6);
        let mut g = Frame::new(64, 48, [0.0; 3]);
        g.disc(&cam, &Point3::origin(), 0.0, 6.0, [1.0; 3], false);
        assert!(
            g.pixel(32, 24)[0] == 1.0 && g.pixel(32 + 5, 24)[0] == 1.0 && g.pixel(32 + 5, 24 + 5)[0] == 0.0
        );
        assert_eq!(g.rgb8().len(), 64 * 48 * 3);
    }
}
