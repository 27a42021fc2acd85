//! A uniform-grid spatial hash for fixed-radius neighbour queries: the coverage map and the even
//! contact subset ask "which points lie within r of q" with one r known in advance, where a hash
//! with cells of size r visits 27 cells and beats a k-d tree.
use std::collections::HashMap;

use nalgebra::Point3;

/// Points bucketed in cubic cells of a fixed size.
#[derive(Clone, Debug)]
pub struct GridIndex {
    cell: f64,
    cells: HashMap<[i32; 3], Vec<u32>>,
    points: Vec<Point3<f64>>,
}

impl GridIndex {
    /// Indexes `points` with cells of edge `cell` (> 0): queries of radius ≤ `cell` are fastest.
    pub fn new(points: Vec<Point3<f64>>, cell: f64) -> Self {
        let mut g = Self { cell, cells: HashMap::new(), points: Vec::new() };
        for p in points {
            g.insert(p);
        }
        g
    }

    fn key(&self, p: &Point3<f64>) -> [i32; 3] {
        [(p.x / self.cell).floor() as i32, (p.y / self.cell).floor() as i32, (p.z / self.cell).floor() as i32]
    }

    /// Adds a point; its index is the number of points before it.
    pub fn insert(&mut self, p: Point3<f64>) -> u32 {
        let i = self.points.len() as u32;
        let k = self.key(&p);
        self.cells.entry(k).or_default().push(i);
        self.points.push(p);
        i
    }

    /// The cell edge length.
    pub fn cell(&self) -> f64 {
        self.cell
    }

    /// The indexed points.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// Calls `f(index)` for every point within `radius` of `q`.
    pub fn for_each_within(&self, q: &Point3<f64>, radius: f64, mut f: impl FnMut(u32)) {
        let reach = (radius / self.cell).ceil() as i32;
        let [cx, cy, cz] = self.key(q);
        let r2 = radius * radius;
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                for dz in -reach..=reach {
                    if let Some(ids) = self.cells.get(&[cx + dx, cy + dy, cz + dz]) {
                        for &i in ids {
                            if (self.points[i as usize] - q).norm_squared() <= r2 {
                                f(i);
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn radius_queries_match_brute_force() {
        let mut rng = Rng::new(5);
        let pts: Vec<Point3<f64>> = (0..3000).map(|_| Point3::from(rng.in_ball(0.1))).collect();
        let g = GridIndex::new(pts.clone(), 0.01);
        for _ in 0..200 {
            let q = Point3::from(rng.in_ball(0.12));
            for r in [0.004, 0.01, 0.025] {
                let mut got = Vec::new();
                g.for_each_within(&q, r, |i| got.push(i));
                got.sort();
                let want: Vec<u32> =
                    (0..pts.len() as u32).filter(|&i| (pts[i as usize] - q).norm() <= r).collect();
                assert_eq!(got, want);
            }
        }
    }
}
