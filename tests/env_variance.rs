//! The env's variance observation: the occupancy GP conditioned on what was sensed. Its incremental
//! updates equal a GP fitted from scratch on the same points, the field never rises when a touch
//! adds data, and the variance reward is the information gain it promises (≥ 0, summing to the
//! share of the reachable prior variance removed).
mod common;

use _core::env::assets::ycb_assets;
use _core::env::variance::{cube_grid, field_hyper};
use _core::env::{ActionMode, ExploreConfig, ExploreEnv, ObservationKey, RewardKind};
use _core::surface::{ExactGp, UgpisParams};

#[test]
fn incremental_variance_equals_a_fit_from_scratch() {
    incremental_variance_matches_a_fit_from_scratch();
}

/// The same episode with the GP's parallel regions turned off, as a step run where it is called
/// (a single env's default-grid step, a batch slot): the sequential branches of the update must
/// give the same field.
#[test]
fn sequential_incremental_variance_equals_a_fit_from_scratch() {
    _core::parallel::sequential(incremental_variance_matches_a_fit_from_scratch);
}

fn incremental_variance_matches_a_fit_from_scratch() {
    let lib = common::ycb();
    let assets = ycb_assets(&lib, "025_mug", 0.01).unwrap();
    let config =
        ExploreConfig { reward: RewardKind::Variance.into(), variance_grid: 8, ..Default::default() };
    let mut env = ExploreEnv::new(config, vec![assets]).unwrap();
    let obs0 = env.reset(0, 3).unwrap();
    let v0 = obs0.get(ObservationKey::Variance).unwrap().to_vec();
    assert_eq!(v0.len(), 512);
    assert!(v0.iter().all(|&x| x == 1.0), "before any touch the field is the prior everywhere");
    let mut rng = _core::rng::Rng::new(9);
    for _ in 0..10 {
        let a: Vec<f64> =
            (0..4).map(|i| rng.uniform_range(-1.0, 1.0) * if i >= 2 { 0.3 } else { 1.0 }).collect();
        env.step(&a).unwrap();
    }
    let out = env.step(&[0.0, 1.0, 0.0, 0.0]).unwrap();
    let v = out.observation.get(ObservationKey::Variance).unwrap().to_vec();
    assert!(v.iter().all(|x| (0.0..=1.0).contains(x)));
    assert!(v.iter().any(|&x| x < 0.5), "touches must lower the variance near them");

    let state = env.variance_state().unwrap().expect("variance is observed");
    let r = env.workspace_radius();
    let hyper = field_hyper(r, &UgpisParams::default());
    let x: Vec<[f64; 3]> = state.contacts().iter().chain(state.free_points()).copied().collect();
    let y: Vec<f64> =
        state.contacts().iter().map(|_| 1.0).chain(state.free_points().iter().map(|_| 0.0)).collect();
    let mut scratch = ExactGp::fit(&x, &y, hyper).unwrap();
    scratch.set_variance_grid(&cube_grid(r, 8)).unwrap();
    let (a, b) = (state.gp().grid_variance().unwrap(), scratch.grid_variance().unwrap());
    let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    // The incremental updates run in f64 from the kernel's per-axis factors (no V cache):
    // agreement to f64 rounding, amplified by the conditioning of K + s² I.
    assert!(worst < 1e-9 * hyper.outputscale, "incremental and from-scratch variance differ by {worst}");
    // An independent closed form at one cell: k** − k*ᵀ (K + s² I)⁻¹ k* with a dense solve.
    let q = cube_grid(r, 8)[300];
    let k = |p: &[f64; 3], q: &[f64; 3]| {
        let d2: f64 = (0..3).map(|i| (p[i] - q[i]).powi(2)).sum();
        hyper.outputscale * (-0.5 * d2 / (hyper.lengthscale * hyper.lengthscale)).exp()
    };
    let n = x.len();
    let kk =
        nalgebra::DMatrix::from_fn(n, n, |i, j| k(&x[i], &x[j]) + if i == j { hyper.noise } else { 0.0 });
    let ks = nalgebra::DVector::from_fn(n, |i, _| k(&x[i], &q));
    let closed = hyper.outputscale - ks.dot(&kk.cholesky().unwrap().solve(&ks));
    assert!((a[300] - closed).abs() < 1e-9 * hyper.outputscale, "{} vs closed form {closed}", a[300]);
}

/// Every step of long episodes, both action modes, several objects: the summed field and every
/// cell never rise, the reward is ≥ 0, and the episode's rewards sum to the share removed.
#[test]
fn variance_never_rises_and_the_reward_is_information_gain() {
    let lib = common::ycb();
    for (object, mode, steps) in [
        ("025_mug", ActionMode::Poke, 128),
        ("011_banana", ActionMode::Poke, 96),
        ("037_scissors", ActionMode::Move, 160),
        ("004_sugar_box", ActionMode::Move, 96),
    ] {
        let assets = ycb_assets(&lib, object, 0.01).unwrap();
        let config = ExploreConfig {
            reward: RewardKind::Variance.into(),
            action_mode: mode,
            max_touches: steps,
            ..Default::default()
        };
        let mut env = ExploreEnv::new(config, vec![assets]).unwrap();
        let obs = env.reset(0, 11).unwrap();
        let mut prev = obs.get(ObservationKey::Variance).unwrap().to_vec();
        let mut probe = obs.get(ObservationKey::Probe).unwrap().to_vec();
        let mut rng = _core::rng::Rng::new(5);
        let mut total = 0.0;
        let mut last_reward_positive = 0;
        for t in 0..steps {
            let a: Vec<f64> = match mode {
                ActionMode::Poke => {
                    (0..4).map(|i| rng.uniform_range(-1.0, 1.0) * if i >= 2 { 0.4 } else { 1.0 }).collect()
                }
                // Strokes: pushed towards the centre while sliding along a random tangent.
                ActionMode::Move => {
                    let p = nalgebra::Vector3::new(probe[0], probe[1], probe[2]).cast::<f64>();
                    let inward = -p.try_normalize(1e-9).unwrap_or(nalgebra::Vector3::z());
                    let r = rng.on_sphere();
                    let tangent = (r - inward * r.dot(&inward)).try_normalize(1e-9).unwrap_or(r);
                    (inward * 0.6 + tangent * 0.8).iter().copied().collect()
                }
            };
            let out = env.step(&a).unwrap();
            probe = out.observation.get(ObservationKey::Probe).unwrap().to_vec();
            let v = out.observation.get(ObservationKey::Variance).unwrap().to_vec();
            assert!(out.reward >= 0.0, "{object} {mode:?} step {t}: reward {} < 0", out.reward);
            if out.reward > 0.0 {
                last_reward_positive += 1;
            }
            let risen = v.iter().zip(&prev).filter(|(a, b)| a > b).count();
            assert_eq!(risen, 0, "{object} {mode:?} step {t}: {risen} cells rose");
            total += out.reward;
            prev = v;
        }
        assert!(last_reward_positive > steps / 4, "{object}: only {last_reward_positive} informative steps");
        assert!((0.0..=1.0).contains(&total), "{object}: episode sum {total}");
        // The sum telescopes to 1 − the remaining share of the reachable prior variance.
        let field_sum_start = 1.0;
        let state = env.variance_state().unwrap().unwrap();
        let remaining: f64 = {
            let r = env.workspace_radius();
            let v = state.gp().grid_variance().unwrap();
            let cells = cube_grid(r, 16);
            let (mut s, mut n) = (0.0, 0);
            for (c, x) in cells.iter().zip(&v) {
                if c.iter().map(|q| q * q).sum::<f64>() < r * r {
                    s += x;
                    n += 1;
                }
            }
            s / (n as f64 * state.gp().hyper().outputscale)
        };
        assert!(
            (total - (field_sum_start - remaining)).abs() < 1e-9,
            "{object}: {total} vs {}",
            1.0 - remaining
        );
    }
}

#[test]
fn variance_can_be_dropped_from_the_observation() {
    let lib = common::ycb();
    let assets = ycb_assets(&lib, "011_banana", 0.01).unwrap();
    let config = ExploreConfig { observe_variance: false, ..Default::default() };
    let mut env = ExploreEnv::new(config, vec![assets]).unwrap();
    let obs = env.reset(0, 0).unwrap();
    assert!(obs.get(ObservationKey::Variance).is_none());
    assert!(env.variance_state().unwrap().is_none());
}

/// A new episode reuses the finished one's variance memory (`VarianceField::restart`): what it
/// observes must equal, bit for bit, the same episode in an env that never ran another.
#[test]
fn a_restarted_episode_observes_what_a_fresh_env_does() {
    let lib = common::ycb();
    let assets = ycb_assets(&lib, "025_mug", 0.01).unwrap();
    let config = ExploreConfig { variance_grid: 8, max_touches: 64, ..Default::default() };
    let mut used = ExploreEnv::new(config.clone(), vec![assets.clone()]).unwrap();
    let mut fresh = ExploreEnv::new(config, vec![assets]).unwrap();
    let mut rng = _core::rng::Rng::new(4);
    let mut action = || -> Vec<f64> { (0..4).map(|_| rng.uniform_range(-1.0, 1.0)).collect() };
    used.reset(0, 11).unwrap();
    for _ in 0..40 {
        used.step(&action()).unwrap();
    }
    let a0 = used.reset(0, 12).unwrap();
    let b0 = fresh.reset(0, 12).unwrap();
    assert_eq!(a0.get(ObservationKey::Variance), b0.get(ObservationKey::Variance));
    for _ in 0..12 {
        let a = action();
        let (x, y) = (used.step(&a).unwrap(), fresh.step(&a).unwrap());
        assert_eq!(x.observation.get(ObservationKey::Variance), y.observation.get(ObservationKey::Variance));
        assert_eq!(x.reward, y.reward);
    }
    let (s, t) = (used.variance_state().unwrap().unwrap(), fresh.variance_state().unwrap().unwrap());
    assert_eq!(s.contacts(), t.contacts());
    assert_eq!(s.free_points(), t.free_points());
    assert!(!s.contacts().is_empty(), "the episode must have touched the object");
}
