//! A noisy tactile sensor in the env: deterministic per seed, the sensed cloud off the true one by
//! the stated spread, missed contacts reported as free space, and coverage counting the surface
//! truly touched.
mod common;

use _core::env::assets::ycb_assets;
use _core::env::{ExploreConfig, ExploreEnv, SensorNoise};

fn run(noise: SensorNoise, seed: u64) -> (ExploreEnv, f64) {
    let lib = common::ycb();
    let assets = ycb_assets(&lib, "003_cracker_box", 0.01).unwrap();
    let config = ExploreConfig {
        sensor_noise: noise,
        observe_variance: false,
        max_touches: 200,
        ..Default::default()
    };
    let mut env = ExploreEnv::new(config, vec![assets]).unwrap();
    env.reset(0, seed).unwrap();
    let mut rng = _core::rng::Rng::new(11);
    for _ in 0..200 {
        // Pokes at the box through the centre region from random sides: nearly all hit.
        let a = [rng.uniform_range(-1.0, 1.0), rng.uniform_range(-1.0, 1.0), 0.0, 0.0];
        env.step(&a).unwrap();
    }
    let coverage = env.coverage().unwrap();
    (env, coverage)
}

#[test]
fn a_noisy_sensor_is_seeded_spread_as_stated_and_covers_what_was_touched() {
    let exact = SensorNoise::default();
    let noisy = SensorNoise { position: 0.002, normal: 8f64.to_radians(), miss_rate: 0.0 };
    let (e0, c0) = run(exact, 5);
    let (e1, c1) = run(noisy, 5);
    let (e2, _) = run(noisy, 5);
    let (t0, t1) = (e0.tactile_cloud().unwrap(), e1.tactile_cloud().unwrap());
    assert_eq!(t1.contacts, e2.tactile_cloud().unwrap().contacts, "same seed, same noise");
    // The probe moved as without noise (noise is in the sensing, not the physics): same touches,
    // the same surface covered.
    assert_eq!(t0.contacts.len(), t1.contacts.len());
    assert!(t0.contacts.len() > 150);
    assert_eq!(c0, c1);
    let n = t0.contacts.len() as f64;
    let rms =
        (t0.contacts.iter().zip(&t1.contacts).map(|(a, b)| (a.point - b.point).norm_squared()).sum::<f64>()
            / (3.0 * n))
            .sqrt();
    assert!((rms / 0.002 - 1.0).abs() < 0.15, "per-coordinate rms {rms}");
    let tilt = t0.contacts.iter().zip(&t1.contacts).map(|(a, b)| a.normal.angle(&b.normal)).sum::<f64>() / n;
    let expect = 8f64.to_radians() * (2.0 / std::f64::consts::PI).sqrt();
    assert!((tilt / expect - 1.0).abs() < 0.15, "mean tilt {tilt} vs {expect}");
}

#[test]
fn missed_contacts_become_free_space() {
    let (e0, _) = run(SensorNoise::default(), 8);
    let (e1, _) = run(SensorNoise { miss_rate: 0.3, ..Default::default() }, 8);
    let (t0, t1) = (e0.tactile_cloud().unwrap(), e1.tactile_cloud().unwrap());
    let missed = t0.contacts.len() - t1.contacts.len();
    let share = missed as f64 / t0.contacts.len() as f64;
    // Binomial: within 4 standard deviations of the rate.
    let sd = (0.3 * 0.7 / t0.contacts.len() as f64).sqrt();
    assert!((share - 0.3).abs() < 4.0 * sd, "missed share {share} (sd {sd})");
    assert_eq!(t1.free.len(), t0.free.len() + missed, "each missed contact is one false free point");
    // The kept contacts are exact (no position or normal noise asked for).
    assert!(t1.contacts.iter().all(|c| t0.contacts.contains(c)));
}
