//! A tactile sensor's imperfections: the paper names noisy tactile measurements as a risk
//! (Section V); the simulated probe is exact unless these are set.
//!
//! Applied to each step's contacts before anything observes them (the contact buffer, the cloud,
//! the variance field, the classifier, the grasp planner); coverage still counts the surface the
//! probe truly touched. Drawn from the episode's own stream, so episodes stay deterministic per
//! seed, and a noiseless env draws nothing.
use nalgebra::{Point3, UnitQuaternion, Vector3};

use crate::ensure_arg;
use crate::error::Result;
use crate::rng::Rng;
use crate::sim::probe::Contact;

/// Noise of the sensed contacts. The default is an exact sensor.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorNoise {
    /// Standard deviation of each coordinate of a sensed contact point (m), isotropic Gaussian.
    pub position: f64,
    /// Standard deviation (rad) of the tilt of a sensed normal from the true one: the normal is
    /// turned by |N(0, σ)| about a uniformly random axis perpendicular to it.
    pub normal: f64,
    /// Probability that a contact goes unsensed. The touched point is then reported as free
    /// space (false free space: the sensor said "nothing here" where the surface is).
    pub miss_rate: f64,
}

impl SensorNoise {
    /// Checks the ranges: position in [0, 0.05] m, normal in [0, π/2] rad, miss rate in [0, 1).
    pub fn validate(&self) -> Result<()> {
        ensure_arg!(
            (0.0..=0.05).contains(&self.position),
            "contact position noise must be in [0, 0.05] m, got {}",
            self.position
        );
        ensure_arg!(
            (0.0..=std::f64::consts::FRAC_PI_2).contains(&self.normal),
            "contact normal noise must be in [0, 90] degrees, got {} degrees",
            self.normal.to_degrees()
        );
        ensure_arg!(
            (0.0..1.0).contains(&self.miss_rate),
            "miss rate must be in [0, 1), got {}",
            self.miss_rate
        );
        Ok(())
    }

    /// Whether the sensor is exact (nothing to draw).
    pub fn is_exact(&self) -> bool {
        self.position == 0.0 && self.normal == 0.0 && self.miss_rate == 0.0
    }

    /// What the sensor reports of the true `contacts`: the sensed contacts, and the false free
    /// points of the missed ones.
    pub fn sense(&self, rng: &mut Rng, contacts: &[Contact]) -> (Vec<Contact>, Vec<Point3<f64>>) {
        if self.is_exact() {
            return (contacts.to_vec(), Vec::new());
        }
        let mut sensed = Vec::with_capacity(contacts.len());
        let mut false_free = Vec::new();
        for c in contacts {
            // Every contact draws the same numbers whether or not it is missed, so one setting's
            // episodes differ from another's only where the setting acts.
            let missed = rng.uniform() < self.miss_rate;
            let shift = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * self.position;
            let tilt = rng.normal().abs() * self.normal;
            let spin = rng.uniform() * std::f64::consts::TAU;
            if missed {
                false_free.push(c.point);
                continue;
            }
            let normal = if tilt > 0.0 {
                let (e1, e2) = crate::env::action::across(&c.normal);
                let axis = nalgebra::Unit::new_normalize(e1 * spin.cos() + e2 * spin.sin());
                (UnitQuaternion::from_axis_angle(&axis, tilt) * c.normal).normalize()
            } else {
                c.normal // a noiseless normal stays exactly as touched
            };
            sensed.push(Contact { point: c.point + shift, normal });
        }
        (sensed, false_free)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contacts(n: usize) -> Vec<Contact> {
        (0..n)
            .map(|i| Contact { point: Point3::new(i as f64 * 0.01, 0.0, 0.0), normal: Vector3::z() })
            .collect()
    }

    #[test]
    fn an_exact_sensor_reports_the_truth() {
        let c = contacts(5);
        let (s, f) = SensorNoise::default().sense(&mut Rng::new(1), &c);
        assert_eq!(s, c);
        assert!(f.is_empty());
    }

    #[test]
    fn noise_has_the_stated_spread() {
        let noise = SensorNoise { position: 0.002, normal: 10f64.to_radians(), miss_rate: 0.1 };
        let c = contacts(20_000);
        let (s, f) = noise.sense(&mut Rng::new(7), &c);
        let miss = f.len() as f64 / c.len() as f64;
        assert!((miss - 0.1).abs() < 0.01, "{miss}");
        // Per-coordinate standard deviation of the shift.
        let kept: Vec<&Contact> = c.iter().filter(|t| !f.contains(&t.point)).collect();
        assert_eq!(kept.len(), s.len());
        let var: f64 = s.iter().zip(&kept).map(|(a, b)| (a.point - b.point).norm_squared()).sum::<f64>()
            / (3.0 * s.len() as f64);
        assert!((var.sqrt() / 0.002 - 1.0).abs() < 0.03, "{}", var.sqrt());
        // |N(0, σ)| tilt: mean σ·sqrt(2/π); normals stay unit.
        let mean_tilt = s.iter().map(|a| a.normal.z.clamp(-1.0, 1.0).acos()).sum::<f64>() / s.len() as f64;
        let expect = 10f64.to_radians() * (2.0 / std::f64::consts::PI).sqrt();
        assert!((mean_tilt / expect - 1.0).abs() < 0.03, "{mean_tilt} vs {expect}");
        assert!(s.iter().all(|a| (a.normal.norm() - 1.0).abs() < 1e-12));
    }

    #[test]
    fn bad_settings_name_their_range() {
        let e = SensorNoise { position: -1.0, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("[0, 0.05] m"));
        let e = SensorNoise { normal: 2.0, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("[0, 90] degrees"));
        let e = SensorNoise { miss_rate: 1.0, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("[0, 1)"));
    }
}
