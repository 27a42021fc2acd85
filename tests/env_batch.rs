//! The native batch: what `step_into` writes for each slot is the observation the slot holds
//! afterwards, on any number of threads, and an output of the wrong size is an error that
//! changes nothing.
mod common;

use _core::env::assets::ycb_assets;
use _core::env::{ExploreBatch, ExploreConfig, ExploreEnv, SlotCommand};

fn batch(n: usize) -> ExploreBatch {
    let lib = common::ycb();
    let assets = ycb_assets(&lib, "025_mug", 0.01).unwrap();
    let config = ExploreConfig { max_touches: 5, variance_grid: 8, ..Default::default() };
    let envs = (0..n).map(|_| ExploreEnv::new(config.clone(), vec![assets.clone()]).unwrap()).collect();
    let mut b = ExploreBatch::new(envs).unwrap();
    let which: Vec<(usize, usize, u64)> = (0..n).map(|i| (i, 0, 40 + i as u64)).collect();
    b.reset(&which).unwrap();
    b
}

#[test]
fn step_into_writes_each_slots_own_observation() {
    let n = 5;
    let mut b = batch(n);
    let sizes: Vec<usize> = b.observation_specs().iter().map(|s| s.shape.iter().product()).collect();
    let mut rng = _core::rng::Rng::new(3);
    for t in 0..7 {
        let actions: Vec<f64> = (0..n * 4).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
        // Slots whose episode ended start a new one (as the vector env's autoreset does).
        let commands: Vec<SlotCommand> = b
            .envs()
            .iter()
            .enumerate()
            .map(|(i, e)| {
                if e.is_running() {
                    SlotCommand::Step
                } else {
                    SlotCommand::Reset { object: 0, seed: 100 * t + i as u64 }
                }
            })
            .collect();
        let mut bufs: Vec<Vec<f32>> = sizes.iter().map(|s| vec![f32::NAN; n * s]).collect();
        let mut sinks: Vec<&mut [f32]> = bufs.iter_mut().map(|v| &mut v[..]).collect();
        b.step_into(&actions, &commands, &mut sinks).unwrap();
        for (slot, held) in b.observations().iter().enumerate() {
            let held = held.as_ref().expect("every slot was reset");
            for (k, (buf, size)) in bufs.iter().zip(&sizes).enumerate() {
                assert_eq!(
                    &buf[slot * size..(slot + 1) * size],
                    &held.entries[k].1[..],
                    "step {t}, slot {slot}, key {k}"
                );
            }
        }
    }
}

#[test]
fn a_wrong_output_size_is_an_error_that_changes_nothing() {
    let n = 3;
    let mut b = batch(n);
    let sizes: Vec<usize> = b.observation_specs().iter().map(|s| s.shape.iter().product()).collect();
    let before: Vec<usize> = b.envs().iter().map(|e| e.touches().unwrap()).collect();
    let mut bufs: Vec<Vec<f32>> = sizes.iter().map(|s| vec![0.0; n * s]).collect();
    bufs[1].pop();
    let mut sinks: Vec<&mut [f32]> = bufs.iter_mut().map(|v| &mut v[..]).collect();
    let err = b.step_into(&[0.0; 12], &[SlotCommand::Step; 3], &mut sinks).unwrap_err();
    assert!(err.to_string().contains("must hold 3 x"), "{err}");
    let mut two: Vec<&mut [f32]> = bufs.iter_mut().take(2).map(|v| &mut v[..]).collect();
    assert!(b.step_into(&[0.0; 12], &[SlotCommand::Step; 3], &mut two).is_err());
    let after: Vec<usize> = b.envs().iter().map(|e| e.touches().unwrap()).collect();
    assert_eq!(before, after, "no slot may step when the output is refused");
    assert!(b.step(&[0.0; 12], &[SlotCommand::Step; 3]).is_ok());
}
