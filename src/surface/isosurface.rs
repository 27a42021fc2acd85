//! From a fitted GP to a surface (shared by uGPIS and GPIS so both compare on equal terms):
//! the GP mean on a grid over a padded box, its level set by marching tetrahedra, normals as
//! `−∂f/∂x` normalised (Section III-B), and an area-uniform upsampled cloud optionally
//! projected onto the level set by one Newton step along the gradient.
use super::gp::ExactGp;
use super::marching_cubes::{marching_cubes, tri_area, Grid3, TriMesh};
use crate::{ensure_arg, Result};

/// How to turn an implicit function into a mesh and a cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtractOptions {
    /// Samples along the longest axis of the box (cells are cubes), >= 2. Default 64.
    pub resolution: usize,
    /// Number of upsampled surface points (0 for none). Default 16384, as Section IV-D.
    pub n_points: usize,
    /// Whether to move each sampled point onto the level set with one Newton step. Default true.
    pub project: bool,
    /// Seed of the area sampling (same seed, same cloud).
    pub seed: u64,
}

impl Default for ExtractOptions {
    fn default() -> Self {
        ExtractOptions { resolution: 64, n_points: 16384, project: true, seed: 0 }
    }
}

/// A reconstructed surface.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImplicitSurface {
    /// The level that was extracted (`c` of Eq. 5 for uGPIS, 0 for GPIS).
    pub level: f64,
    /// Welded triangle mesh, triangles counter-clockwise seen from outside.
    pub mesh: TriMesh,
    /// Unit normals `−∇f / |∇f|` at the mesh vertices.
    pub vertex_normals: Vec<[f64; 3]>,
    /// Upsampled surface points.
    pub points: Vec<[f64; 3]>,
    /// Unit normals `−∇f / |∇f|` at `points`.
    pub normals: Vec<[f64; 3]>,
}

/// SplitMix64: a tiny deterministic generator, enough for area sampling.
struct SplitMix(u64);

impl SplitMix {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn normalize_neg(g: [f64; 3], fallback: [f64; 3]) -> [f64; 3] {
    let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    if n > 0.0 && n.is_finite() {
        [-g[0] / n, -g[1] / n, -g[2] / n]
    } else {
        fallback
    }
}

/// The sampling grid over `[lo, hi]`: cubic cells, `resolution` samples on the longest axis.
pub fn box_grid(lo: [f64; 3], hi: [f64; 3], resolution: usize) -> Result<Grid3> {
    ensure_arg!(resolution >= 2, "resolution must be >= 2 samples per axis, got {resolution}");
    ensure_arg!(
        (0..3).all(|d| lo[d].is_finite() && hi[d].is_finite() && hi[d] > lo[d]),
        "box must be finite with hi > lo on every axis, got lo {lo:?} hi {hi:?}"
    );
    let ext = (0..3).map(|d| hi[d] - lo[d]).fold(0.0, f64::max);
    let h = ext / (resolution - 1) as f64;
    let dims = [0, 1, 2].map(|d| (((hi[d] - lo[d]) / h).ceil() as usize + 1).max(2));
    // Centre the (slightly larger) grid on the box.
    let origin = [0, 1, 2].map(|d| 0.5 * (lo[d] + hi[d]) - 0.5 * (dims[d] - 1) as f64 * h);
    Ok(Grid3 { origin, spacing: [h; 3], dims })
}

/// Extracts the `level` set of the GP mean over the box `[lo, hi]` (see the module docs).
pub fn extract(
    gp: &ExactGp,
    lo: [f64; 3],
    hi: [f64; 3],
    level: f64,
    opts: &ExtractOptions,
) -> Result<ImplicitSurface> {
    extract_sampling(gp, lo, hi, level, opts, |_| Ok(None))
}

/// [`extract`], with the upsampled cloud drawn only from the faces `keep` marks: it is given the
/// extracted mesh and its vertex normals and returns one flag per face, or `None` for all of
/// them. The mesh itself stays whole. When no marked face has area, every face is sampled.
pub fn extract_sampling(
    gp: &ExactGp,
    lo: [f64; 3],
    hi: [f64; 3],
    level: f64,
    opts: &ExtractOptions,
    keep: impl FnOnce(&ImplicitSurface) -> Result<Option<Vec<bool>>>,
) -> Result<ImplicitSurface> {
    ensure_arg!(level.is_finite(), "iso level must be finite, got {level}");
    let grid = box_grid(lo, hi, opts.resolution)?;
    let values = gp.mean_on_grid(&grid);
    let mesh = marching_cubes(&values, &grid, level)?;
    let (_, vg) = gp.mean_and_gradient(&mesh.vertices)?;
    let vertex_normals = vg.iter().map(|g| normalize_neg(*g, [0.0, 0.0, 1.0])).collect();
    let mut out = ImplicitSurface { level, mesh, vertex_normals, ..Default::default() };
    if opts.n_points == 0 || out.mesh.faces.is_empty() {
        return Ok(out);
    }
    // Area-uniform sampling: pick a face by cumulative area, then a uniform barycentric point.
    let v = &out.mesh.vertices;
    let mut areas: Vec<f64> = out.mesh.faces.iter().map(|f| tri_area(v, f)).collect();
    if let Some(m) = keep(&out)? {
        ensure_arg!(m.len() == areas.len(), "face mask has {} flags for {} faces", m.len(), areas.len());
        let masked: Vec<f64> = areas.iter().zip(&m).map(|(a, k)| if *k { *a } else { 0.0 }).collect();
        if masked.iter().sum::<f64>() > 0.0 {
            areas = masked;
        }
    }
    let mut total = 0.0;
    let cum: Vec<f64> = areas
        .iter()
        .map(|a| {
            total += a;
            total
        })
        .collect();
    if total.is_nan() || total <= 0.0 {
        return Ok(out);
    }
    let mut rng = SplitMix(opts.seed ^ 0xD1B5_4A32_D192_ED03);
    let mut pts = Vec::with_capacity(opts.n_points);
    let mut face_of = Vec::with_capacity(opts.n_points);
    for _ in 0..opts.n_points {
        let t = rng.next_f64() * total;
        // `<=`: a face outside the mask adds no area, so it is never the first sum above `t`.
        let fi = cum.partition_point(|c| *c <= t).min(cum.len() - 1);
        let [a, b, c] = out.mesh.faces[fi].map(|i| v[i as usize]);
        let (r1, r2) = (rng.next_f64().sqrt(), rng.next_f64());
        let (wa, wb, wc) = (1.0 - r1, r1 * (1.0 - r2), r1 * r2);
        pts.push([0, 1, 2].map(|d| wa * a[d] + wb * b[d] + wc * c[d]));
        face_of.push(fi);
    }
    if opts.project {
        // Up to three damped Newton steps along the gradient: near Eq. 5's level the field is
        // close to its ridge, so single full steps can overshoot; a step is capped at half a
        // cell and kept only if it reduces |f - level|.
        let cap = 0.5 * grid.spacing[0];
        let (mut m, mut g) = gp.mean_and_gradient(&pts)?;
        for _ in 0..3 {
            let trial: Vec<[f64; 3]> = pts
                .iter()
                .zip(&m)
                .zip(&g)
                .map(|((p, mi), gi)| {
                    let g2 = gi[0] * gi[0] + gi[1] * gi[1] + gi[2] * gi[2];
                    if g2.is_nan() || g2 <= 0.0 || g2.is_infinite() {
                        return *p;
                    }
                    let mut step = (mi - level) / g2;
                    let len = step.abs() * g2.sqrt();
                    if len > cap {
                        step *= cap / len;
                    }
                    [0, 1, 2].map(|d| p[d] - step * gi[d])
                })
                .collect();
            let (mt, gt) = gp.mean_and_gradient(&trial)?;
            for i in 0..pts.len() {
                if (mt[i] - level).abs() < (m[i] - level).abs() {
                    pts[i] = trial[i];
                    m[i] = mt[i];
                    g[i] = gt[i];
                }
            }
        }
        out.normals = normals_from(&g, &face_of, &out);
        out.points = pts;
        return Ok(out);
    }
    let (_, g) = gp.mean_and_gradient(&pts)?;
    out.normals = normals_from(&g, &face_of, &out);
    out.points = pts;
    Ok(out)
}

/// `−∇f / |∇f|`, falling back to the sampled face's first vertex normal where ∇f vanishes.
fn normals_from(g: &[[f64; 3]], face_of: &[usize], s: &ImplicitSurface) -> Vec<[f64; 3]> {
    g.iter()
        .zip(face_of)
        .map(|(gi, &fi)| normalize_neg(*gi, s.vertex_normals[s.mesh.faces[fi][0] as usize]))
        .collect()
}
