//! An object on a table in the env: it rests on the table top, the probe never goes below it,
//! touches push a movable object (and only a movable one), and episodes are deterministic.
mod common;

use std::sync::Arc;

use _core::env::assets::{ycb_assets, ObjectAssets};
use _core::env::config::{TableOptions, TouchPush};
use _core::env::{ActionMode, ExploreConfig, ExploreEnv};
use _core::geometry::pose;
use _core::rng::Rng;
use _core::sim::table::lowest_point;

fn assets(ids: &[&str]) -> Vec<Arc<ObjectAssets>> {
    let lib = common::ycb();
    ids.iter().map(|id| ycb_assets(&lib, id, 0.01).unwrap()).collect()
}

fn env(objects: &[Arc<ObjectAssets>], mode: ActionMode, push: Option<TouchPush>) -> ExploreEnv {
    let config = ExploreConfig {
        action_mode: mode,
        observe_variance: false,
        table: Some(TableOptions { friction: 0.5, push }),
        ..Default::default()
    };
    ExploreEnv::new(config, objects.to_vec()).unwrap()
}

/// Runs `touches` seeded random actions; returns the per-step object displacement.
fn run(env: &mut ExploreEnv, object: usize, seed: u64, touches: usize) -> Vec<f64> {
    env.reset(object, seed).unwrap();
    let dim = env.config().action_mode.action_dim();
    let mut rng = Rng::new(seed ^ 0xacc);
    (0..touches)
        .map(|_| {
            let a: Vec<f64> = (0..dim).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
            env.step(&a).unwrap();
            env.object_displacement().unwrap()
        })
        .collect()
}

#[test]
fn the_object_rests_on_the_table_and_the_probe_stays_above_it() {
    let objects = assets(&["025_mug", "037_scissors", "006_mustard_bottle"]);
    for mode in [ActionMode::Poke, ActionMode::Move] {
        let mut e = env(&objects, mode, None);
        for seed in 0..6 {
            let object = seed as usize % objects.len();
            let moved = run(&mut e, object, seed, 24);
            assert!(moved.iter().all(|&d| d == 0.0), "a fixed object moved: {moved:?}");
            let table = e.table_height().unwrap().expect("a table");
            let (_, p) = e.object().unwrap();
            // dropped 1 mm above the table, it came down onto it (and not through it)
            let low = lowest_point(&objects[object].model.mesh, &p);
            assert!((low - table).abs() < 1.5e-3, "lowest point {low}, table {table}");
            // the centre of mass is level with the workspace centre
            assert!(p.translation.vector.z.abs() < 1e-9);
            let floor = table + e.config().probe_radius;
            let cloud = e.tactile_cloud().unwrap();
            assert!(cloud.free.iter().all(|f| f.z >= floor - 1e-9), "a probe centre below the table");
            assert!(cloud.contacts.iter().all(|c| c.point.z >= table - 1e-3));
        }
    }
}

#[test]
fn touches_push_a_movable_object_and_episodes_repeat_per_seed() {
    let objects = assets(&["037_scissors", "025_mug"]);
    // a hard push moves light objects; no force leaves them where they settled
    let hard = Some(TouchPush { force: 5.0, depth: 0.01 });
    let mut e = env(&objects, ActionMode::Poke, hard);
    let mut largest: f64 = 0.0;
    for seed in 0..4 {
        let moved = run(&mut e, seed as usize % 2, seed, 16);
        largest = largest.max(*moved.last().unwrap());
        let cloud = e.tactile_cloud().unwrap().clone();
        let pose_now = pose::to_array(&e.object().unwrap().1);
        let again = run(&mut e, seed as usize % 2, seed, 16);
        assert_eq!(moved, again, "seed {seed}: not deterministic");
        assert_eq!(pose_now, pose::to_array(&e.object().unwrap().1));
        let c2 = e.tactile_cloud().unwrap();
        assert_eq!(cloud.contacts, c2.contacts);
    }
    assert!(largest > 0.01, "5 N pushes moved nothing more than {largest} m");
    let mut soft = env(&objects, ActionMode::Poke, Some(TouchPush { force: 0.0, depth: 0.002 }));
    for seed in 0..4 {
        let moved = run(&mut soft, seed as usize % 2, seed, 16);
        assert!(moved.iter().all(|&d| d == 0.0), "0 N touches moved the object: {moved:?}");
    }
}
