//! A dense uniform grid over a fixed point set (cells in one array, points sorted by cell) for the
//! many fixed-radius queries of grasp detection: no hashing, and each cell's points are contiguous.
use nalgebra::Point3;

/// The most cells a grid may have; a finer requested cell is coarsened to stay below it.
const MAX_CELLS: usize = 1 << 21;

/// Indices of a point set bucketed in cubic cells over the set's bounding box.
#[derive(Clone, Debug)]
pub struct DenseGrid {
    origin: Point3<f64>,
    cell: f64,
    dims: [usize; 3],
    /// `starts[c]..starts[c + 1]` are cell `c`'s entries in `ids`.
    starts: Vec<u32>,
    /// Point indices (into the slice given to [`DenseGrid::new`]), ascending within each cell.
    ids: Vec<u32>,
}

impl DenseGrid {
    /// Buckets `points` in cells of edge about `cell` (> 0; coarsened if the box would need more
    /// than about two million cells).
    pub fn new(points: &[Point3<f64>], cell: f64) -> Self {
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if points.is_empty() {
            lo = Point3::origin();
            hi = Point3::origin();
        }
        let mut cell = cell;
        let dims = loop {
            let d = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / cell).floor() as usize + 1);
            if d[0] * d[1] * d[2] <= MAX_CELLS {
                break d;
            }
            cell *= 1.25;
        };
        let mut g = Self { origin: lo, cell, dims, starts: Vec::new(), ids: Vec::new() };
        let keys: Vec<usize> = points.iter().map(|p| g.key(p)).collect();
        let mut starts = vec![0u32; dims[0] * dims[1] * dims[2] + 1];
        for &k in &keys {
            starts[k + 1] += 1;
        }
        for c in 1..starts.len() {
            starts[c] += starts[c - 1];
        }
        let mut fill = starts.clone();
        let mut ids = vec![0u32; points.len()];
        for (i, &k) in keys.iter().enumerate() {
            ids[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        g.starts = starts;
        g.ids = ids;
        g
    }

    fn coord(&self, v: f64, k: usize) -> usize {
        (((v - self.origin[k]) / self.cell).floor().max(0.0) as usize).min(self.dims[k] - 1)
    }

    fn key(&self, p: &Point3<f64>) -> usize {
        let [x, y, z] = [0, 1, 2].map(|k| self.coord(p[k], k));
        (x * self.dims[1] + y) * self.dims[2] + z
    }

    /// Calls `f(index)` for every point of `points` (the slice the grid was built on) within
    /// `radius` of `q`, by the test `(p − q)·(p − q) ≤ radius²`, in no particular order.
    pub fn for_each_within(
        &self,
        points: &[Point3<f64>],
        q: &Point3<f64>,
        radius: f64,
        mut f: impl FnMut(u32),
    ) {
        let r2 = radius * radius;
        let lo = [0, 1, 2].map(|k| self.coord(q[k] - radius, k));
        let hi = [0, 1, 2].map(|k| self.coord(q[k] + radius, k));
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                let row = (x * self.dims[1] + y) * self.dims[2];
                let (a, b) = (self.starts[row + lo[2]] as usize, self.starts[row + hi[2] + 1] as usize);
                for &i in &self.ids[a..b] {
                    if (points[i as usize] - q).norm_squared() <= r2 {
                        f(i);
                    }
                }
            }
        }
    }

    /// The indices within `radius` of `q` (see [`DenseGrid::for_each_within`]), ascending.
    pub fn within(&self, points: &[Point3<f64>], q: &Point3<f64>, radius: f64) -> Vec<u32> {
        let mut out = Vec::new();
        self.for_each_within(points, q, radius, |i| out.push(i));
        out.sort_unstable();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn radius_queries_match_brute_force() {
        let mut rng = Rng::new(9);
        let pts: Vec<Point3<f64>> = (0..4000).map(|_| Point3::from(rng.in_ball(0.1))).collect();
        for cell in [0.003, 0.02, 1e-6] {
            let g = DenseGrid::new(&pts, cell);
            for _ in 0..100 {
                // queries inside, on the edge and outside the box
                let q = Point3::from(rng.in_ball(0.15));
                for r in [0.003, 0.01, 0.05, 0.3] {
                    let got = g.within(&pts, &q, r);
                    let want: Vec<u32> = (0..pts.len() as u32)
                        .filter(|&i| (pts[i as usize] - q).norm_squared() <= r * r)
                        .collect();
                    assert_eq!(got, want, "cell {cell} r {r}");
                }
            }
        }
        // a tiny requested cell is coarsened to a bounded number of cells
        let g = DenseGrid::new(&pts, 1e-6);
        assert!(g.starts.len() <= MAX_CELLS + 1);
        let empty = DenseGrid::new(&[], 0.01);
        assert!(empty.within(&[], &Point3::origin(), 1.0).is_empty());
    }
}
