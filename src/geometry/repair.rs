//! Mesh repair: what exported and scanned meshes get wrong, put right where it can be and counted
//! where it cannot, so an object's volume, inertia and normals mean what they say.
//!
//! [`repair`] works on a welded mesh (see [`TriMesh::welded`]) in this order:
//! 1. faces with a repeated corner are dropped;
//! 2. faces over the same three vertices are reduced: copies in the same winding to one, pairs in
//!    opposite windings (a zero-thickness fin, which cancels in every volume integral but not in
//!    the area) dropped both;
//! 3. faces are turned so that every manifold edge is crossed in opposite directions by its two
//!    faces (one breadth-first walk per connected component);
//! 4. simple holes (boundary loops through distinct vertices) are closed by a fan around the loop's
//!    centroid;
//! 5. each closed component is turned inside out if its signed volume is negative, so normals point
//!    outward (a component nested inside another, the wall of a cavity, is turned outward too: the
//!    meshes this crate handles are solids without cavities).
//!
//! What stays wrong is reported: boundary edges that no simple loop closes, edges shared by more
//! than two faces, and components that cannot be oriented (a Möbius strip).
use std::collections::{HashMap, VecDeque};

use nalgebra::{Point3, Vector3};

use super::TriMesh;
use crate::error::Result;

/// What [`repair`] changed, and what it left.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RepairReport {
    /// Faces dropped because two of their corners are one vertex.
    pub degenerate_faces: usize,
    /// Faces dropped because another face has the same vertices in the same winding.
    pub duplicate_faces: usize,
    /// Faces dropped in pairs over the same vertices in opposite windings.
    pub cancelling_faces: usize,
    /// Faces whose winding was reversed (to agree with their neighbours, or to face outward).
    pub flipped_faces: usize,
    /// Holes closed.
    pub filled_holes: usize,
    /// Faces added by hole filling.
    pub added_faces: usize,
    /// Boundary edges left open (0 for a closed mesh).
    pub open_edges: usize,
    /// Edges shared by more than two faces.
    pub nonmanifold_edges: usize,
    /// Connected components that admit no consistent orientation.
    pub unorientable_components: usize,
    /// Connected components (over shared edges).
    pub components: usize,
    /// Rounding step (m) of the coordinates as the file stored them (0 when stored in f64 or
    /// text): float32 files far from the origin lose the shape to this.
    pub storage_rounding: f64,
}

impl RepairReport {
    /// Whether the mesh was changed.
    pub fn changed(&self) -> bool {
        self.degenerate_faces
            + self.duplicate_faces
            + self.cancelling_faces
            + self.flipped_faces
            + self.added_faces
            > 0
    }

    /// Whether the repaired mesh is a closed, oriented surface (every edge shared by two faces).
    pub fn is_closed(&self) -> bool {
        self.open_edges == 0 && self.nonmanifold_edges == 0 && self.unorientable_components == 0
    }

    /// One line on what was done and left, e.g. for a warning; empty when nothing was.
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        let mut say = |n: usize, what: &str| {
            if n > 0 {
                parts.push(format!("{n} {what}"));
            }
        };
        say(self.degenerate_faces, "degenerate faces dropped");
        say(self.duplicate_faces, "duplicated faces dropped");
        say(self.cancelling_faces, "opposite face pairs (zero-thickness fins) dropped");
        say(self.flipped_faces, "faces turned to face outward");
        say(self.filled_holes, "holes closed");
        say(self.open_edges, "boundary edges left open");
        say(self.nonmanifold_edges, "edges shared by more than two faces");
        say(self.unorientable_components, "unorientable components");
        parts.join(", ")
    }
}

/// Whether face `f`'s winding runs along the directed edge `a → b`.
fn has_directed(f: &[u32; 3], a: u32, b: u32) -> bool {
    (0..3).any(|k| f[k] == a && f[(k + 1) % 3] == b)
}

/// The winding-independent key of a face and whether its winding is the canonical one.
fn canonical(f: &[u32; 3]) -> ([u32; 3], bool) {
    let k = (0..3).min_by_key(|&k| f[k]).expect("three corners");
    let rotated = [f[k], f[(k + 1) % 3], f[(k + 2) % 3]];
    if rotated[1] < rotated[2] {
        (rotated, true)
    } else {
        ([rotated[0], rotated[2], rotated[1]], false)
    }
}

fn flip(f: &mut [u32; 3]) {
    f.swap(1, 2);
}

/// Undirected edge → the faces that use it.
fn edge_faces(faces: &[[u32; 3]]) -> HashMap<(u32, u32), Vec<usize>> {
    let mut map: HashMap<(u32, u32), Vec<usize>> = HashMap::with_capacity(faces.len() * 3 / 2);
    for (i, f) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            map.entry((a.min(b), a.max(b))).or_default().push(i);
        }
    }
    map
}

/// Steps 1–2: drop faces with a repeated corner, reduce faces over one vertex triple.
fn dedup_faces(faces: &[[u32; 3]], report: &mut RepairReport) -> Vec<[u32; 3]> {
    let mut groups: HashMap<[u32; 3], (Vec<usize>, Vec<usize>)> = HashMap::with_capacity(faces.len());
    let mut order = Vec::with_capacity(faces.len());
    for (i, f) in faces.iter().enumerate() {
        if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
            report.degenerate_faces += 1;
            continue;
        }
        let (key, forward) = canonical(f);
        let g = groups.entry(key).or_insert_with(|| {
            order.push(key);
            (Vec::new(), Vec::new())
        });
        if forward {
            g.0.push(i)
        } else {
            g.1.push(i)
        };
    }
    let mut keep = vec![false; faces.len()];
    for key in &order {
        let (fwd, bwd) = &groups[key];
        let pairs = fwd.len().min(bwd.len());
        report.cancelling_faces += 2 * pairs;
        let rest = if fwd.len() > bwd.len() { &fwd[pairs..] } else { &bwd[pairs..] };
        if let Some(&first) = rest.first() {
            keep[first] = true;
            report.duplicate_faces += rest.len() - 1;
        }
    }
    faces.iter().zip(keep).filter(|(_, k)| *k).map(|(f, _)| *f).collect()
}

/// Step 3: a breadth-first walk per component turning faces to agree across manifold edges.
/// Returns each face's component.
fn orient_consistently(
    faces: &mut [[u32; 3]],
    edges: &HashMap<(u32, u32), Vec<usize>>,
    report: &mut RepairReport,
) -> Vec<usize> {
    let mut component = vec![usize::MAX; faces.len()];
    let mut queue = VecDeque::new();
    for start in 0..faces.len() {
        if component[start] != usize::MAX {
            continue;
        }
        let c = report.components;
        report.components += 1;
        component[start] = c;
        queue.push_back(start);
        let mut orientable = true;
        while let Some(f) = queue.pop_front() {
            for k in 0..3 {
                let (a, b) = (faces[f][k], faces[f][(k + 1) % 3]);
                let users = &edges[&(a.min(b), a.max(b))];
                if users.len() != 2 {
                    continue; // open or non-manifold: no neighbour to agree with
                }
                let g = if users[0] == f { users[1] } else { users[0] };
                // Agreeing neighbours cross the shared edge the other way: b → a.
                let agrees = !has_directed(&faces[g], a, b);
                if component[g] == usize::MAX {
                    component[g] = c;
                    if !agrees {
                        flip(&mut faces[g]);
                    }
                    queue.push_back(g);
                } else if !agrees {
                    orientable = false;
                }
            }
        }
        if !orientable {
            report.unorientable_components += 1;
        }
    }
    component
}

/// Step 4: closes each boundary loop through distinct vertices with a fan around its centroid
/// (a triangle closes with one face). Loops through a pinched vertex are left open.
fn fill_holes(
    edges: &HashMap<(u32, u32), Vec<usize>>,
    vertices: &mut Vec<Point3<f64>>,
    faces: &mut Vec<[u32; 3]>,
    component: &mut Vec<usize>,
    report: &mut RepairReport,
) {
    // For a boundary edge a → b of its one face, the filling crosses it b → a.
    let mut next: HashMap<u32, u32> = HashMap::new();
    let mut pinched = std::collections::HashSet::new();
    let mut owner: HashMap<u32, usize> = HashMap::new();
    for (&(lo, hi), users) in edges {
        if users.len() != 1 {
            continue;
        }
        let f = faces[users[0]];
        let (a, b) = if has_directed(&f, lo, hi) { (lo, hi) } else { (hi, lo) };
        if next.insert(b, a).is_some() {
            pinched.insert(b);
        }
        owner.insert(b, component[users[0]]);
    }
    let mut seen = std::collections::HashSet::new();
    let mut starts: Vec<u32> = next.keys().copied().collect();
    starts.sort_unstable(); // a deterministic order of the added faces
    for start in starts {
        if seen.contains(&start) {
            continue;
        }
        let mut ring = vec![start];
        let mut v = start;
        let closed = loop {
            seen.insert(v);
            if pinched.contains(&v) {
                break false;
            }
            let Some(&w) = next.get(&v) else { break false };
            if w == start {
                break true;
            }
            if seen.contains(&w) {
                break false;
            }
            ring.push(w);
            v = w;
        };
        if !closed || ring.len() < 3 {
            continue;
        }
        let c = owner[&start];
        let added = if ring.len() == 3 {
            faces.push([ring[0], ring[1], ring[2]]);
            1
        } else {
            let centre =
                ring.iter().map(|&i| vertices[i as usize].coords).sum::<Vector3<f64>>() / ring.len() as f64;
            let ci = vertices.len() as u32;
            vertices.push(Point3::from(centre));
            for k in 0..ring.len() {
                faces.push([ring[k], ring[(k + 1) % ring.len()], ci]);
            }
            ring.len()
        };
        component.extend(std::iter::repeat_n(c, added));
        report.filled_holes += 1;
        report.added_faces += added;
    }
}

/// Signed volume of the faces in `members`, about `reference` (far from the origin, tetrahedra
/// from the origin would cancel to nothing in f64).
fn signed_volume(
    vertices: &[Point3<f64>],
    faces: &[[u32; 3]],
    members: &[usize],
    reference: &Point3<f64>,
) -> f64 {
    members
        .iter()
        .map(|&f| {
            let [a, b, c] = faces[f].map(|i| vertices[i as usize] - reference);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum()
}

/// Repairs `mesh` (see the module documentation) and reports what was done and what is left.
pub fn repair(mesh: &TriMesh) -> Result<(TriMesh, RepairReport)> {
    let mut report = RepairReport::default();
    let mut vertices = mesh.vertices().to_vec();
    // Each input vertex triple and the windings it came in, to count the faces turned.
    let mut input: HashMap<[u32; 3], (bool, bool)> = HashMap::with_capacity(mesh.faces().len());
    for f in mesh.faces() {
        let (key, forward) = canonical(f);
        let seen = input.entry(key).or_default();
        if forward {
            seen.0 = true
        } else {
            seen.1 = true
        };
    }
    let mut faces = dedup_faces(mesh.faces(), &mut report);
    // Turning faces keeps each edge's faces, so one edge map serves orienting and hole filling.
    let edges = edge_faces(&faces);
    let mut component = orient_consistently(&mut faces, &edges, &mut report);
    fill_holes(&edges, &mut vertices, &mut faces, &mut component, &mut report);

    let mut members = vec![Vec::new(); report.components];
    for (f, &c) in component.iter().enumerate() {
        members[c].push(f);
    }
    for m in &members {
        let (lo, hi) = m.iter().flat_map(|&f| faces[f]).fold(
            (Point3::from(Vector3::repeat(f64::INFINITY)), Point3::from(Vector3::repeat(f64::NEG_INFINITY))),
            |(lo, hi), i| (lo.inf(&vertices[i as usize]), hi.sup(&vertices[i as usize])),
        );
        let reference = nalgebra::center(&lo, &hi);
        if signed_volume(&vertices, &faces, m, &reference) < 0.0 {
            m.iter().for_each(|&f| flip(&mut faces[f]));
        }
    }
    report.flipped_faces = faces
        .iter()
        .filter(|f| {
            let (key, forward) = canonical(f);
            input.get(&key).is_some_and(|&(fwd, bwd)| if forward { !fwd && bwd } else { fwd && !bwd })
        })
        .count();
    for users in edge_faces(&faces).values() {
        match users.len() {
            1 => report.open_edges += 1,
            2 => {}
            _ => report.nonmanifold_edges += 1,
        }
    }
    let (vertices, faces) = without_unused(vertices, faces);
    Ok((TriMesh::new(vertices, faces)?, report))
}

/// Drops the vertices no face uses (a dropped fin's tip), keeping the others in their order so a
/// mesh that needed no repair comes back identical.
fn without_unused(vertices: Vec<Point3<f64>>, mut faces: Vec<[u32; 3]>) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let mut used = vec![false; vertices.len()];
    faces.iter().flatten().for_each(|&i| used[i as usize] = true);
    if used.iter().all(|&u| u) {
        return (vertices, faces);
    }
    let mut new_index = vec![u32::MAX; vertices.len()];
    let mut kept = Vec::with_capacity(vertices.len());
    for (i, v) in vertices.into_iter().enumerate() {
        if used[i] {
            new_index[i] = kept.len() as u32;
            kept.push(v);
        }
    }
    faces.iter_mut().flatten().for_each(|i| *i = new_index[*i as usize]);
    (kept, faces)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> TriMesh {
        TriMesh::cuboid(Vector3::new(0.5, 0.5, 0.5))
    }

    #[test]
    fn a_closed_outward_mesh_is_left_alone() {
        let (m, r) = repair(&cube()).unwrap();
        assert_eq!(m, cube());
        assert!(!r.changed() && r.is_closed(), "{r:?}");
        assert_eq!(r.components, 1);
        assert_eq!(r.summary(), "");
    }

    #[test]
    fn duplicates_and_fins_are_dropped() {
        let c = cube();
        let mut f = c.faces().to_vec();
        f.push(f[0]); // a copy
        f.push([f[3][0], f[3][2], f[3][1]]); // a reversed copy: cancels with face 3
        let (m, r) = repair(&TriMesh::new(c.vertices().to_vec(), f).unwrap()).unwrap();
        assert_eq!((r.duplicate_faces, r.cancelling_faces), (1, 2));
        // Face 3 and its reversed copy are gone, which leaves a triangular hole, closed again.
        assert_eq!((r.filled_holes, r.added_faces), (1, 1));
        assert!(r.is_closed());
        assert!((m.mass_properties(1.0).unwrap().volume - 1.0).abs() < 1e-12);
        assert!((m.area() - 6.0).abs() < 1e-12);
    }

    #[test]
    fn inside_out_and_mixed_windings_face_outward() {
        let c = cube();
        // All reversed, and separately a checkerboard of reversed faces.
        for pick in [|_: usize| true, |i: usize| i.is_multiple_of(3)] {
            let f: Vec<[u32; 3]> = c
                .faces()
                .iter()
                .enumerate()
                .map(|(i, &[a, b, d])| if pick(i) { [a, d, b] } else { [a, b, d] })
                .collect();
            let flipped = f.iter().zip(c.faces()).filter(|(x, y)| x != y).count();
            let (m, r) = repair(&TriMesh::new(c.vertices().to_vec(), f).unwrap()).unwrap();
            assert_eq!(r.flipped_faces, flipped);
            assert_eq!(m.faces(), c.faces());
        }
    }

    #[test]
    fn a_box_without_its_lid_is_closed_with_a_fan() {
        let c = cube();
        // Drop the two faces whose centroids are on top (z = +0.5).
        let f: Vec<[u32; 3]> =
            (0..c.faces().len()).filter(|&i| c.face_centroid(i).z < 0.49).map(|i| c.faces()[i]).collect();
        let open = TriMesh::new(c.vertices().to_vec(), f).unwrap();
        let (m, r) = repair(&open).unwrap();
        assert_eq!((r.filled_holes, r.added_faces), (1, 4), "{r:?}");
        assert!(r.is_closed(), "{r:?}");
        let p = m.mass_properties(2.0).unwrap();
        assert!((p.volume - 1.0).abs() < 1e-12);
        assert!((p.inertia[(0, 0)] - 2.0 / 6.0).abs() < 1e-12);
    }

    #[test]
    fn an_open_sheet_that_no_loop_closes_is_reported() {
        // Two triangles meeting at one vertex: the boundary passes the shared vertex twice.
        let p = |x: f64, y: f64| Point3::new(x, y, 0.0);
        let v = vec![p(0.0, 0.0), p(1.0, 0.0), p(0.0, 1.0), p(-1.0, 0.0), p(0.0, -1.0)];
        let (_, r) = repair(&TriMesh::new(v, vec![[0, 1, 2], [0, 3, 4]]).unwrap()).unwrap();
        assert_eq!(r.open_edges, 6);
        assert!(!r.is_closed());
    }
}
