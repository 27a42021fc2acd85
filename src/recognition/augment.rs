//! Alg. 1 of the paper ("Generate Training Data"): partial observations made from a full CAD mesh.
//!
//! `Expand` collects mesh vertices breadth-first over the vertex adjacency from `M` anchor vertices
//! until a fraction `r_t` of all vertices is taken; `Erosion` then removes a fraction `r_s` of the
//! expanded set, breadth-first (inside the expanded set) from `k` anchors drawn among its vertices.
//! The sample is `n_points` surface points (with face normals) drawn by area from the faces whose
//! three vertices survived, then rotated by a uniform SO(3) rotation (Section IV-B, IV-E).
//!
//! Both breadth-first searches are multi-source; when the frontier empties before the quota is
//! reached (a mesh with several connected components), a new source is drawn among the vertices
//! not yet reached, so the ratios hold exactly: `round(r_t · V)` vertices are expanded and
//! `round(r_s · round(r_t · V))` of them eroded.
use std::collections::VecDeque;

use nalgebra::{Point3, Vector3};

use crate::geometry::TriMesh;
use crate::rng::Rng;
use crate::{ensure_arg, Result};

/// Vertex adjacency of a mesh in compressed rows (neighbours of `i` are
/// `neighbours[offsets[i]..offsets[i + 1]]`).
#[derive(Clone, Debug)]
pub struct MeshGraph {
    offsets: Vec<u32>,
    neighbours: Vec<u32>,
}

impl MeshGraph {
    /// The adjacency of the mesh's edges (each face contributes its three edges, deduplicated).
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.vertices().len();
        let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
        for f in mesh.faces() {
            for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
                adj[a as usize].push(b);
                adj[b as usize].push(a);
            }
        }
        let mut offsets = Vec::with_capacity(n + 1);
        let mut neighbours = Vec::new();
        offsets.push(0);
        for mut a in adj {
            a.sort_unstable();
            a.dedup();
            neighbours.extend_from_slice(&a);
            offsets.push(neighbours.len() as u32);
        }
        Self { offsets, neighbours }
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Whether the graph has no vertex.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The neighbours of vertex `i`.
    pub fn neighbours(&self, i: u32) -> &[u32] {
        &self.neighbours[self.offsets[i as usize] as usize..self.offsets[i as usize + 1] as usize]
    }

    /// Multi-source breadth-first search over the vertices with `allowed[v]`, from `sources`,
    /// visiting exactly `quota` vertices (fewer only if fewer are allowed). Returns them in visit
    /// order. When the frontier empties, a random allowed, unvisited vertex becomes a new source.
    fn bfs(&self, allowed: &[bool], sources: &[u32], quota: usize, rng: &mut Rng) -> Vec<u32> {
        let mut seen = vec![false; self.len()];
        let mut order = Vec::with_capacity(quota);
        let mut queue = VecDeque::new();
        for &s in sources {
            if allowed[s as usize] && !seen[s as usize] {
                seen[s as usize] = true;
                queue.push_back(s);
            }
        }
        let mut pool: Option<Vec<u32>> = None;
        while order.len() < quota {
            let Some(v) = queue.pop_front() else {
                // Frontier exhausted: restart from a random allowed vertex not yet reached.
                let p = pool
                    .get_or_insert_with(|| (0..self.len() as u32).filter(|&v| allowed[v as usize]).collect());
                p.retain(|&v| !seen[v as usize]);
                if p.is_empty() {
                    break;
                }
                let s = p[rng.below(p.len())];
                seen[s as usize] = true;
                queue.push_back(s);
                continue;
            };
            order.push(v);
            for &w in self.neighbours(v) {
                if allowed[w as usize] && !seen[w as usize] {
                    seen[w as usize] = true;
                    queue.push_back(w);
                }
            }
        }
        order
    }

    /// `Expand(M, P_A, r_t)`: the `round(ratio · V)` vertices nearest (in breadth-first order) to
    /// the anchors.
    pub fn expand(&self, anchors: &[u32], ratio: f64, rng: &mut Rng) -> Vec<u32> {
        let quota = (ratio.clamp(0.0, 1.0) * self.len() as f64).round() as usize;
        self.bfs(&vec![true; self.len()], anchors, quota, rng)
    }

    /// `Erosion(P_s, P_A², r_s)`: `set` minus the `round(ratio · |set|)` vertices of `set` nearest
    /// (breadth-first inside `set`) to the anchors. Returns the survivors in `set`'s order.
    pub fn erode(&self, set: &[u32], anchors: &[u32], ratio: f64, rng: &mut Rng) -> Vec<u32> {
        let mut allowed = vec![false; self.len()];
        for &v in set {
            allowed[v as usize] = true;
        }
        let quota = (ratio.clamp(0.0, 1.0) * set.len() as f64).round() as usize;
        let removed = self.bfs(&allowed, anchors, quota, rng);
        for v in removed {
            allowed[v as usize] = false;
        }
        set.iter().copied().filter(|&v| allowed[v as usize]).collect()
    }
}

/// Parameters of Alg. 1 and of the sample drawn from its result.
#[derive(Clone, Debug, PartialEq)]
pub struct AugmentParams {
    /// Choices of the number of anchors `M` (one drawn uniformly per sample); paper: {3, 4, 5}.
    pub anchor_counts: Vec<usize>,
    /// Choices of the number of erosion anchors `k` (one drawn per sample); here {3, 4, 5} too.
    pub erosion_anchor_counts: Vec<usize>,
    /// `r_t`, the fraction of all vertices that `Expand` collects (0.6).
    pub expand_ratio: f64,
    /// `r_s`, the fraction of the expanded vertices that `Erosion` removes (0.4).
    pub erode_ratio: f64,
    /// Points per sample (512).
    pub n_points: usize,
    /// Apply Alg. 1 (`false`: sample the full model, the paper's "w/o aug").
    pub partial: bool,
    /// Apply a uniform SO(3) rotation (both settings of Table I do).
    pub rotate: bool,
}

impl Default for AugmentParams {
    fn default() -> Self {
        Self {
            anchor_counts: vec![3, 4, 5],
            erosion_anchor_counts: vec![3, 4, 5],
            expand_ratio: 0.6,
            erode_ratio: 0.4,
            n_points: 512,
            partial: true,
            rotate: true,
        }
    }
}

impl AugmentParams {
    /// Checks the ranges; the error names the valid ones.
    pub fn validate(&self) -> Result<()> {
        ensure_arg!(
            !self.anchor_counts.is_empty() && self.anchor_counts.iter().all(|&m| m >= 1),
            "anchor_counts must be a non-empty list of positive integers, got {:?}",
            self.anchor_counts
        );
        ensure_arg!(
            !self.erosion_anchor_counts.is_empty() && self.erosion_anchor_counts.iter().all(|&m| m >= 1),
            "erosion_anchor_counts must be a non-empty list of positive integers, got {:?}",
            self.erosion_anchor_counts
        );
        ensure_arg!(
            self.expand_ratio > 0.0 && self.expand_ratio <= 1.0,
            "expand_ratio (r_t) must be in (0, 1], got {}",
            self.expand_ratio
        );
        ensure_arg!(
            (0.0..1.0).contains(&self.erode_ratio),
            "erode_ratio (r_s) must be in [0, 1), got {}",
            self.erode_ratio
        );
        ensure_arg!(self.n_points >= 3, "n_points must be at least 3, got {}", self.n_points);
        Ok(())
    }
}

/// A point cloud with one unit normal per point.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OrientedCloud {
    /// Points, metres.
    pub points: Vec<Point3<f64>>,
    /// Unit normals, one per point.
    pub normals: Vec<Vector3<f64>>,
}

/// Draws Alg. 1 samples from one mesh; holds the mesh's adjacency so that sampling is cheap.
#[derive(Clone, Debug)]
pub struct Augmenter {
    mesh: TriMesh,
    graph: MeshGraph,
    areas: Vec<f64>,
}

impl Augmenter {
    /// Prepares a mesh (which must have at least one face).
    pub fn new(mesh: &TriMesh) -> Result<Self> {
        ensure_arg!(!mesh.faces().is_empty(), "the mesh has no faces");
        let areas = (0..mesh.faces().len()).map(|f| mesh.face_area(f)).collect();
        Ok(Self { mesh: mesh.clone(), graph: MeshGraph::new(mesh), areas })
    }

    /// The vertex adjacency.
    pub fn graph(&self) -> &MeshGraph {
        &self.graph
    }

    /// The vertices Alg. 1 keeps (expanded, then eroded), with its anchors drawn from `rng`.
    pub fn kept_vertices(&self, params: &AugmentParams, rng: &mut Rng) -> Vec<u32> {
        let n = self.graph.len();
        let m = params.anchor_counts[rng.below(params.anchor_counts.len())];
        let anchors: Vec<u32> = (0..m).map(|_| rng.below(n) as u32).collect();
        let expanded = self.graph.expand(&anchors, params.expand_ratio, rng);
        let k = params.erosion_anchor_counts[rng.below(params.erosion_anchor_counts.len())];
        let anchors2: Vec<u32> = (0..k).map(|_| expanded[rng.below(expanded.len())]).collect();
        self.graph.erode(&expanded, &anchors2, params.erode_ratio, rng)
    }

    /// One training sample: Alg. 1 (if `params.partial`), `n_points` area-weighted surface points
    /// of the surviving faces with their face normals, and a uniform rotation (if `params.rotate`).
    pub fn sample(&self, params: &AugmentParams, rng: &mut Rng) -> Result<OrientedCloud> {
        params.validate()?;
        let faces = self.mesh.faces();
        let mut cdf: Vec<(f64, u32)> = Vec::with_capacity(faces.len());
        let mut acc = 0.0;
        if params.partial {
            let mut keep = vec![false; self.graph.len()];
            for v in self.kept_vertices(params, rng) {
                keep[v as usize] = true;
            }
            for (f, tri) in faces.iter().enumerate() {
                if tri.iter().all(|&v| keep[v as usize]) && self.areas[f] > 0.0 {
                    acc += self.areas[f];
                    cdf.push((acc, f as u32));
                }
            }
        }
        if cdf.is_empty() {
            // No face survived whole (or no augmentation): use the full surface.
            for (f, &a) in self.areas.iter().enumerate() {
                if a > 0.0 {
                    acc += a;
                    cdf.push((acc, f as u32));
                }
            }
        }
        ensure_arg!(!cdf.is_empty(), "the mesh has no face of positive area");
        let rot = if params.rotate { rng.rotation() } else { nalgebra::UnitQuaternion::identity() };
        let mut out = OrientedCloud {
            points: Vec::with_capacity(params.n_points),
            normals: Vec::with_capacity(params.n_points),
        };
        for _ in 0..params.n_points {
            let r = rng.uniform() * acc;
            let i = cdf.partition_point(|c| c.0 < r).min(cdf.len() - 1);
            let f = cdf[i].1 as usize;
            let [a, b, c] = self.mesh.triangle(f);
            let (mut u, mut v) = (rng.uniform(), rng.uniform());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            let p = a + (b - a) * u + (c - a) * v;
            out.points.push(rot * p);
            out.normals.push(rot * self.mesh.face_normal(f));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(nx: usize, ny: usize) -> TriMesh {
        let mut v = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                v.push(Point3::new(i as f64, j as f64, 0.0));
            }
        }
        let mut f = Vec::new();
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let a = (j * nx + i) as u32;
                f.push([a, a + 1, a + nx as u32 + 1]);
                f.push([a, a + nx as u32 + 1, a + nx as u32]);
            }
        }
        TriMesh::new(v, f).unwrap()
    }

    #[test]
    fn expand_is_breadth_first_from_the_anchor() {
        // A 1-D strip: from vertex 0 the BFS takes the nearest columns first.
        let m = grid(10, 2);
        let g = MeshGraph::new(&m);
        let got = g.expand(&[0], 0.3, &mut Rng::new(1));
        assert_eq!(got.len(), 6);
        let mut cols: Vec<u32> = got.iter().map(|v| v % 10).collect();
        cols.sort_unstable();
        assert_eq!(cols, vec![0, 0, 1, 1, 2, 2]);
    }

    #[test]
    fn erosion_stays_inside_the_set_and_counts_exactly() {
        let m = grid(20, 20);
        let g = MeshGraph::new(&m);
        let mut rng = Rng::new(5);
        let s = g.expand(&[0, 399], 0.6, &mut rng);
        assert_eq!(s.len(), 240);
        let kept = g.erode(&s, &[s[3], s[100]], 0.4, &mut rng);
        assert_eq!(kept.len(), 240 - 96);
        assert!(kept.iter().all(|v| s.contains(v)));
    }
}
