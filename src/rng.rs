//! A small, fast, seedable generator (xoshiro256++ seeded through SplitMix64), so that an
//! episode is bit-identical for a seed on every platform, with no dependency on `rand`'s
//! version-to-version stream changes.
use nalgebra::{UnitQuaternion, Vector3};

/// xoshiro256++ (Blackman & Vigna): 256 bits of state, period 2^256 − 1.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// Seeds the state with SplitMix64, as the xoshiro authors recommend.
    pub fn new(seed: u64) -> Self {
        let mut x = seed;
        let mut next = || {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        Self { s: [next(), next(), next(), next()] }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn uniform_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in [0, n); `n` must be positive.
    pub fn below(&mut self, n: usize) -> usize {
        debug_assert!(n > 0);
        // Lemire's multiply-shift; the bias is below 2^-64 * n, irrelevant here.
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Standard normal by Box–Muller.
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// A rotation drawn uniformly from SO(3) (Shoemake's subgroup algorithm).
    pub fn rotation(&mut self) -> UnitQuaternion<f64> {
        let (u1, u2, u3) = (self.uniform(), self.uniform(), self.uniform());
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let (t2, t3) = (std::f64::consts::TAU * u2, std::f64::consts::TAU * u3);
        let q = nalgebra::Quaternion::new(b * t3.cos(), a * t2.sin(), a * t2.cos(), b * t3.sin());
        UnitQuaternion::new_normalize(q)
    }

    /// A point drawn uniformly from the ball of the given radius.
    pub fn in_ball(&mut self, radius: f64) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                self.uniform_range(-1.0, 1.0),
                self.uniform_range(-1.0, 1.0),
                self.uniform_range(-1.0, 1.0),
            );
            if v.norm_squared() <= 1.0 {
                return v * radius;
            }
        }
    }

    /// A unit vector drawn uniformly from the sphere.
    pub fn on_sphere(&mut self) -> Vector3<f64> {
        loop {
            let v = self.in_ball(1.0);
            let n = v.norm();
            if n > 1e-6 {
                return v / n;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_uniform_mean() {
        let (mut a, mut b) = (Rng::new(7), Rng::new(7));
        let xs: Vec<f64> = (0..10_000).map(|_| a.uniform()).collect();
        assert!(xs.iter().zip((0..10_000).map(|_| b.uniform())).all(|(x, y)| *x == y));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.01, "mean {mean}");
        assert!(xs.iter().all(|x| (0.0..1.0).contains(x)));
    }

    #[test]
    fn rotations_are_uniform_enough() {
        // For a uniform rotation R, E[R e_z] = 0 and E[(R e_z)_z^2] = 1/3.
        let mut r = Rng::new(1);
        let n = 20_000;
        let (mut m, mut zz) = (Vector3::zeros(), 0.0);
        for _ in 0..n {
            let v = r.rotation() * Vector3::z();
            m += v;
            zz += v.z * v.z;
        }
        assert!((m / n as f64).norm() < 0.02);
        assert!((zz / n as f64 - 1.0 / 3.0).abs() < 0.01);
    }
}
