//! The fixed-size contact buffer the agent observes. Until it is full it keeps every contact in
//! arrival order; after that it keeps a spatially even subset: a new contact replaces one of the
//! two closest kept contacts whenever its own distance to the kept set is larger than theirs, so
//! the smallest spacing in the buffer never shrinks (a greedy max-min subset).
use nalgebra::Point3;

use crate::sim::Contact;

/// Up to `capacity` contacts, spread out.
#[derive(Clone, Debug)]
pub struct ContactBuffer {
    capacity: usize,
    kept: Vec<Contact>,
    /// Squared distance from each kept contact to its nearest kept neighbour.
    nearest: Vec<f64>,
}

fn d2(a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    (a - b).norm_squared()
}

impl ContactBuffer {
    /// An empty buffer of the given capacity (> 0).
    pub fn new(capacity: usize) -> Self {
        Self { capacity, kept: Vec::with_capacity(capacity), nearest: Vec::with_capacity(capacity) }
    }

    /// The kept contacts.
    pub fn contacts(&self) -> &[Contact] {
        &self.kept
    }

    fn recompute(&mut self, i: usize) {
        let p = self.kept[i].point;
        self.nearest[i] = self
            .kept
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, c)| d2(&p, &c.point))
            .fold(f64::INFINITY, f64::min);
    }

    /// Offers a contact to the buffer; returns whether it was kept.
    pub fn push(&mut self, c: Contact) -> bool {
        let dists: Vec<f64> = self.kept.iter().map(|k| d2(&k.point, &c.point)).collect();
        let mine = dists.iter().copied().fold(f64::INFINITY, f64::min);
        if self.kept.len() < self.capacity {
            for (n, d) in self.nearest.iter_mut().zip(&dists) {
                *n = n.min(*d);
            }
            self.kept.push(c);
            self.nearest.push(mine);
            return true;
        }
        let (worst, &worst_d) = self
            .nearest
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .expect("a full buffer has contacts");
        // Replacing `worst` removes the closest pair; the newcomer must sit farther from the rest.
        let mine_without = dists
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != worst)
            .map(|(_, d)| *d)
            .fold(f64::INFINITY, f64::min);
        if mine_without <= worst_d {
            return false;
        }
        let old = self.kept[worst].point;
        self.kept[worst] = c;
        for j in 0..self.kept.len() {
            if j == worst {
                continue;
            }
            let dn = d2(&self.kept[j].point, &c.point);
            if (self.nearest[j] - d2(&self.kept[j].point, &old)).abs() <= f64::EPSILON * self.nearest[j] {
                self.recompute(j); // its nearest neighbour was the replaced contact
            } else if dn < self.nearest[j] {
                self.nearest[j] = dn;
            }
        }
        self.recompute(worst);
        true
    }

    /// The smallest distance between two kept contacts.
    pub fn min_spacing(&self) -> f64 {
        self.nearest.iter().copied().fold(f64::INFINITY, f64::min).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use nalgebra::Vector3;

    fn c(p: Point3<f64>) -> Contact {
        Contact { point: p, normal: Vector3::z() }
    }

    #[test]
    fn spacing_never_shrinks_once_full_and_bookkeeping_is_exact() {
        let mut rng = Rng::new(11);
        let mut b = ContactBuffer::new(32);
        let mut last = 0.0;
        for i in 0..2000 {
            b.push(c(Point3::from(rng.in_ball(0.1))));
            if i >= 32 {
                assert!(b.min_spacing() >= last - 1e-15);
            }
            last = b.min_spacing();
            // The cached nearest distances equal a brute-force recomputation.
            let k = b.contacts();
            for (j, cj) in k.iter().enumerate() {
                let brute = k
                    .iter()
                    .enumerate()
                    .filter(|(l, _)| *l != j)
                    .map(|(_, cl)| d2(&cj.point, &cl.point))
                    .fold(f64::INFINITY, f64::min);
                assert!(b.nearest[j] == brute || (b.nearest[j] - brute).abs() < 1e-15);
            }
        }
        assert_eq!(b.contacts().len(), 32);
        // 32 points spread in a 10 cm ball: far better than the ~3 mm of a random subset.
        assert!(b.min_spacing() > 0.03, "{}", b.min_spacing());
    }
}
