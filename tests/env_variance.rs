//! The env's uGPIS variance observation: incremental updates after every touch equal a uGPIS fitted
//! from scratch on the same observations, and the variance reward adds up.
mod common;

use _core::env::assets::ycb_assets;
use _core::env::variance::cube_grid;
use _core::env::{ExploreConfig, ExploreEnv, ObservationKey, RewardKind};
use _core::surface::{Ugpis, UgpisParams};

#[test]
fn incremental_variance_equals_a_fit_from_scratch() {
    let lib = common::ycb();
    let assets = ycb_assets(&lib, "025_mug", 0.01).unwrap();
    let config = ExploreConfig { reward: RewardKind::Variance, variance_grid: 8, ..Default::default() };
    let mut env = ExploreEnv::new(config, vec![assets]).unwrap();
    let obs0 = env.reset(0, 3).unwrap();
    let v0 = obs0.get(ObservationKey::Variance).unwrap().to_vec();
    assert_eq!(v0.len(), 512);
    let mut rng = _core::rng::Rng::new(9);
    let mut total = 0.0;
    for _ in 0..10 {
        let a: Vec<f64> =
            (0..4).map(|i| rng.uniform_range(-1.0, 1.0) * if i >= 2 { 0.3 } else { 1.0 }).collect();
        // uGPIS removes grid points U near new observations, so one touch can raise the variance
        // of some cells; the reward is then negative.
        let out = env.step(&a).unwrap();
        total += out.reward;
    }
    let obs = env.step(&[0.0, 1.0, 0.0, 0.0]).unwrap();
    total += obs.reward;
    let v = obs.observation.get(ObservationKey::Variance).unwrap().to_vec();
    assert!(v.iter().all(|x| (0.0..=1.0).contains(x)));
    assert_ne!(v, v0, "touches must change the variance field");

    let inc = env.ugpis().unwrap().expect("variance is observed");
    let r = env.workspace_radius();
    let params = UgpisParams { bounds: Some(([-r; 3], [r; 3])), train_epochs: 0, ..Default::default() };
    let mut scratch = Ugpis::fit(inc.contacts(), inc.free_points(), params).unwrap();
    scratch.gp_mut().set_variance_grid(&cube_grid(r, 8)).unwrap();
    let (a, b) = (inc.gp().grid_variance().unwrap(), scratch.gp().grid_variance().unwrap());
    let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    // The incremental products run in single precision (the cache is f32, as is the
    // observation): agreement to 1e-5 of the prior variance, not to f64 rounding.
    let os = inc.gp().hyper().outputscale;
    assert!(worst < 1e-5 * os, "incremental and from-scratch grid variance differ by {worst} (prior {os})");
    // The rewards are the drop of the summed variance relative to the episode's start.
    let start: f64 = v0.iter().map(|&x| x as f64).sum();
    let end: f64 = v.iter().map(|&x| x as f64).sum();
    assert!((total - (1.0 - end / start)).abs() < 1e-5, "{total} vs {}", 1.0 - end / start);
}

#[test]
fn variance_can_be_dropped_from_the_observation() {
    let lib = common::ycb();
    let assets = ycb_assets(&lib, "011_banana", 0.01).unwrap();
    let config = ExploreConfig { observe_variance: false, ..Default::default() };
    let mut env = ExploreEnv::new(config, vec![assets]).unwrap();
    let obs = env.reset(0, 0).unwrap();
    assert!(obs.get(ObservationKey::Variance).is_none());
    assert!(env.ugpis().unwrap().is_none());
}
