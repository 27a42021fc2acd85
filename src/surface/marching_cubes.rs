//! Iso-surface extraction on a regular 3-D grid (the "Marching Cubes [28]" step of Section
//! III-B), implemented as marching *tetrahedra*.
//!
//! Each cell is split into the six tetrahedra of the Kuhn (Freudenthal) decomposition around
//! its main diagonal. Adjacent cells then split their shared faces along the same diagonal, and
//! inside a tetrahedron the linear interpolant has exactly one, unambiguous iso-patch (a
//! triangle or a quad). So, unlike the 15-case Lorensen tables whose ambiguous faces need the
//! asymptotic decider to avoid holes, the result is watertight by construction for a closed
//! surface inside the grid, and its orientation is decided per tetrahedron from the grid
//! geometry alone. The price is ~2x more (and slightly less regular) triangles.
//!
//! Convention: triangles are counter-clockwise seen from the side of *decreasing* value, i.e.
//! their right-hand normals point towards lower values (outwards for an occupancy or an
//! inside-positive distance field). A grid vertex counts as "inside" when its value is
//! strictly greater than the iso level.
use crate::{ensure_arg, Result};

/// A regular grid: `dims[0] * dims[1] * dims[2]` samples, point `(i, j, k)` at
/// `origin + (i, j, k) * spacing`, stored with `i` fastest (`index = i + nx (j + ny k)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid3 {
    /// Position of sample `(0, 0, 0)`.
    pub origin: [f64; 3],
    /// Distance between neighbouring samples along each axis (> 0).
    pub spacing: [f64; 3],
    /// Number of samples along each axis (>= 2 for a non-empty surface).
    pub dims: [usize; 3],
}

impl Grid3 {
    /// Total number of samples.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    /// Whether the grid has no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Position of sample `(i, j, k)`.
    pub fn point(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        [
            self.origin[0] + i as f64 * self.spacing[0],
            self.origin[1] + j as f64 * self.spacing[1],
            self.origin[2] + k as f64 * self.spacing[2],
        ]
    }

    /// All sample positions in storage order.
    pub fn points(&self) -> Vec<[f64; 3]> {
        let [nx, ny, nz] = self.dims;
        let mut out = Vec::with_capacity(self.len());
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    out.push(self.point(i, j, k));
                }
            }
        }
        out
    }

    fn validate(&self) -> Result<()> {
        ensure_arg!(
            self.origin.iter().all(|v| v.is_finite()),
            "grid origin must be finite, got {:?}",
            self.origin
        );
        ensure_arg!(
            self.spacing.iter().all(|v| v.is_finite() && *v > 0.0),
            "grid spacing must be finite and > 0 on every axis, got {:?}",
            self.spacing
        );
        ensure_arg!(
            self.dims.iter().all(|d| *d >= 2),
            "grid needs at least 2 samples per axis, got {:?}",
            self.dims
        );
        ensure_arg!(
            self.dims
                .iter()
                .try_fold(1usize, |a, d| a.checked_mul(*d))
                .is_some_and(|n| n < u32::MAX as usize / 8),
            "grid of {:?} samples is too large (vertex ids are u32)",
            self.dims
        );
        Ok(())
    }
}

/// An indexed triangle mesh with shared (welded) vertices.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.faces.iter().map(|f| tri_area(&self.vertices, f)).sum()
    }

    /// Area-weighted unit vertex normals from the face normals (outward for outward-oriented
    /// faces; `[0, 0, 0]` for a vertex without a face of positive area).
    pub fn vertex_normals(&self) -> Vec<[f64; 3]> {
        let mut n = vec![[0.0; 3]; self.vertices.len()];
        for f in &self.faces {
            let [a, b, c] = f.map(|i| self.vertices[i as usize]);
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let fnrm = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
            for i in f {
                for d in 0..3 {
                    n[*i as usize][d] += fnrm[d];
                }
            }
        }
        for v in &mut n {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if l > 0.0 {
                v.iter_mut().for_each(|c| *c /= l);
            }
        }
        n
    }

    /// Signed enclosed volume (divergence theorem); positive for an outward-oriented closed mesh.
    pub fn signed_volume(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| self.vertices[i as usize]);
                (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]))
                    / 6.0
            })
            .sum()
    }
}

/// Area of one triangle.
pub(crate) fn tri_area(v: &[[f64; 3]], f: &[u32; 3]) -> f64 {
    let [a, b, c] = f.map(|i| v[i as usize]);
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
    0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
}

/// The six Kuhn tetrahedra of a cell, as chains of corner bitmasks (bit 0 = +x, 1 = +y,
/// 2 = +z): every pair of corners in a chain is ordered by inclusion, so an edge is identified
/// by its lower corner and the bits it adds.
const TETS: [[u8; 4]; 6] =
    [[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]];

/// The iso-patch of one tetrahedron for one pattern of inside corners: the cycle of its edges
/// (as pairs of chain positions) and whether its triangles must be flipped to face the low side.
#[derive(Clone, Copy, Default)]
struct Patch {
    len: usize,
    edges: [(usize, usize); 4],
    flip: bool,
}

/// `PATCHES[t][mask]` for tetrahedron `t` of [`TETS`] and `mask` (bit `v` set when chain
/// position `v` is inside), built once: the per-cell work is then table look-ups.
fn patches() -> &'static [[Patch; 16]; 6] {
    static TABLE: std::sync::OnceLock<[[Patch; 16]; 6]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut table = [[Patch::default(); 16]; 6];
        for (t, tet) in TETS.iter().enumerate() {
            for (mask, patch) in table[t].iter_mut().enumerate().take(15).skip(1) {
                let inside: [bool; 4] = std::array::from_fn(|v| mask >> v & 1 == 1);
                let ins: Vec<usize> = (0..4).filter(|&v| inside[v]).collect();
                let out: Vec<usize> = (0..4).filter(|&v| !inside[v]).collect();
                // A triangle around the lone corner, or a quad for two against two.
                let cycle: Vec<(usize, usize)> = match ins.len() {
                    1 => out.iter().map(|&o| (ins[0], o)).collect(),
                    3 => ins.iter().map(|&o| (out[0], o)).collect(),
                    _ => vec![(ins[0], out[0]), (ins[0], out[1]), (ins[1], out[1]), (ins[1], out[0])],
                };
                patch.len = cycle.len();
                patch.edges[..cycle.len()].copy_from_slice(&cycle);
                patch.flip = !faces_low_side(tet, &cycle, &inside);
            }
        }
        table
    })
}

/// Extracts the `iso` level set of `values` sampled on `grid` (see the module docs for the
/// method and orientation). Returns an empty mesh when the level is not crossed.
pub fn marching_cubes(values: &[f64], grid: &Grid3, iso: f64) -> Result<TriMesh> {
    grid.validate()?;
    ensure_arg!(
        values.len() == grid.len(),
        "expected {} grid values for dims {:?}, got {}",
        grid.len(),
        grid.dims,
        values.len()
    );
    ensure_arg!(iso.is_finite(), "iso level must be finite, got {iso}");
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(crate::invalid_arg!("grid value {i} is {}; all values must be finite", values[i]));
    }
    let [nx, ny, nz] = grid.dims;
    let gidx = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
    let table = patches();
    // Offsets of the cell's eight corners from its lowest one, by corner bitmask.
    let offset: [usize; 8] = std::array::from_fn(|c| gidx(c & 1, (c >> 1) & 1, (c >> 2) & 1));
    let mut mesh = TriMesh::default();
    // Vertex ids of the edges whose lower corner lies in z-layer k (`layers[0]`) or k + 1
    // (`layers[1]`), seven edge directions per grid point; rolled as k advances.
    let unset = u32::MAX;
    let layer_len = nx * ny * 7;
    let mut layers = [vec![unset; layer_len], vec![unset; layer_len]];
    // The slots set in each layer: clearing only those keeps the roll O(surface), not O(nx ny).
    let mut touched: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
    for k in 0..nz - 1 {
        if k > 0 {
            layers.swap(0, 1);
            touched.swap(0, 1);
            for &slot in &touched[1] {
                layers[1][slot] = unset;
            }
            touched[1].clear();
        }
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let base = gidx(i, j, k);
                let vals: [f64; 8] = std::array::from_fn(|c| values[base + offset[c]]);
                // Skip cells entirely on one side (the common case).
                let n_in = vals.iter().filter(|v| **v > iso).count();
                if n_in == 0 || n_in == 8 {
                    continue;
                }
                for (t, tet) in TETS.iter().enumerate() {
                    let f = tet.map(|c| vals[c as usize]);
                    let mask = (0..4).fold(0usize, |m, v| m | ((f[v] > iso) as usize) << v);
                    let patch = &table[t][mask];
                    if patch.len == 0 {
                        continue;
                    }
                    // Vertex on the tet edge between chain positions p < q (chains are ordered by
                    // inclusion, so the lower corner and the added bits name the edge).
                    let mut vid = |(p, q): (usize, usize)| -> u32 {
                        let (p, q) = if p < q { (p, q) } else { (q, p) };
                        let (lo, hi) = (tet[p] as usize, tet[q] as usize);
                        let (a, b, d) = (i + (lo & 1), j + ((lo >> 1) & 1), (lo >> 2) & 1);
                        let at = (a + nx * b) * 7 + ((lo ^ hi) - 1);
                        let slot = &mut layers[d][at];
                        if *slot == unset {
                            touched[d].push(at);
                            let (a2, b2, d2) = (i + (hi & 1), j + ((hi >> 1) & 1), k + ((hi >> 2) & 1));
                            let (pa, pb) = (grid.point(a, b, k + d), grid.point(a2, b2, d2));
                            let tt = ((iso - f[p]) / (f[q] - f[p])).clamp(0.0, 1.0);
                            mesh.vertices.push([0, 1, 2].map(|x| pa[x] + tt * (pb[x] - pa[x])));
                            *slot = (mesh.vertices.len() - 1) as u32;
                        }
                        *slot
                    };
                    let ids: [u32; 4] =
                        std::array::from_fn(|e| if e < patch.len { vid(patch.edges[e]) } else { 0 });
                    let mut push = |a: u32, b: u32, c: u32| {
                        mesh.faces.push(if patch.flip { [a, c, b] } else { [a, b, c] });
                    };
                    push(ids[0], ids[1], ids[2]);
                    if patch.len == 4 {
                        push(ids[0], ids[2], ids[3]);
                    }
                }
            }
        }
    }
    Ok(mesh)
}

/// Whether the patch through the midpoints of `cycle`'s edges, in cycle order, has its
/// right-hand normal pointing from the inside corners to the outside ones. Decided on the
/// unit-cell corner coordinates (positive axis scaling preserves the sign), so it never
/// depends on degenerate interpolated positions.
fn faces_low_side(tet: &[u8; 4], cycle: &[(usize, usize)], inside: &[bool; 4]) -> bool {
    let pos = |c: u8| [(c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64];
    let mid = |(p, q): (usize, usize)| {
        let (a, b) = (pos(tet[p]), pos(tet[q]));
        [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2])]
    };
    let (m0, m1, m2) = (mid(cycle[0]), mid(cycle[1]), mid(cycle[2]));
    let u = [m1[0] - m0[0], m1[1] - m0[1], m1[2] - m0[2]];
    let w = [m2[0] - m0[0], m2[1] - m0[1], m2[2] - m0[2]];
    let n = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
    let (mut ci, mut co) = ([0.0; 3], [0.0; 3]);
    for v in 0..4 {
        let p = pos(tet[v]);
        let acc = if inside[v] { &mut ci } else { &mut co };
        for d in 0..3 {
            acc[d] += p[d];
        }
    }
    let ni = inside.iter().filter(|b| **b).count() as f64;
    let dir: Vec<f64> = (0..3).map(|d| co[d] / (4.0 - ni) - ci[d] / ni).collect();
    n[0] * dir[0] + n[1] * dir[1] + n[2] * dir[2] > 0.0
}
