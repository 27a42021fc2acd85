//! N exploration envs stepped together, in parallel over the cores (EnvPool-style): the native
//! half of `fistd.TactileExploreVectorEnv`.
//!
//! A batch step validates every action first, so a bad action anywhere changes nothing anywhere;
//! then each slot either steps or — when the caller asks, for the autoreset modes of Gymnasium's
//! vector API — starts a new episode, all slots at once on the process's thread pool
//! ([`crate::parallel`]). Each slot keeps its last observation, so the caller reads the stacked
//! arrays once per batch step.
use rayon::prelude::*;

use super::action;
use super::episode::ExploreEnv;
use super::observation::{KeySpec, Observation};
use crate::error::{FistdError, Result};

/// What one slot does in a batch step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SlotCommand {
    /// Apply the slot's row of the action batch.
    Step,
    /// Start a new episode with this candidate object and pose seed (the action row is ignored).
    Reset {
        /// Candidate object index.
        object: usize,
        /// Pose seed.
        seed: u64,
    },
}

/// What happened in one slot.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SlotOutcome {
    /// The step's reward (0 for a reset).
    pub reward: f64,
    /// Whether the episode terminated.
    pub terminated: bool,
    /// Whether the episode was truncated (touch budget spent).
    pub truncated: bool,
    /// Whether the slot was reset instead of stepped.
    pub reset: bool,
}

/// N envs with the same spaces.
pub struct ExploreBatch {
    envs: Vec<ExploreEnv>,
    last: Vec<Option<Observation>>,
}

impl ExploreBatch {
    /// A batch over `envs` (at least one, all with the same observation and action spaces).
    pub fn new(envs: Vec<ExploreEnv>) -> Result<Self> {
        let first = envs.first().ok_or_else(|| crate::invalid_arg!("a batch needs at least one env"))?;
        let (specs, dim) = (first.observation_specs().to_vec(), first.config().action_mode.action_dim());
        for (i, e) in envs.iter().enumerate() {
            crate::ensure_arg!(
                e.observation_specs() == specs.as_slice() && e.config().action_mode.action_dim() == dim,
                "env {i} of the batch has other spaces than env 0"
            );
        }
        let last = vec![None; envs.len()];
        Ok(Self { envs, last })
    }

    /// Number of slots.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether the batch has no slots (never: [`new`](Self::new) refuses).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The slots' envs.
    pub fn envs(&self) -> &[ExploreEnv] {
        &self.envs
    }

    /// The observation spaces (every slot's).
    pub fn observation_specs(&self) -> &[KeySpec] {
        self.envs[0].observation_specs()
    }

    /// The action length.
    pub fn action_dim(&self) -> usize {
        self.envs[0].config().action_mode.action_dim()
    }

    /// Each slot's last observation (`None` before its first reset).
    pub fn observations(&self) -> &[Option<Observation>] {
        &self.last
    }

    /// Resets the slots `(slot, object, seed)` in parallel. Everything is checked first; on an
    /// error nothing changed.
    pub fn reset(&mut self, which: &[(usize, usize, u64)]) -> Result<()> {
        let mut commands = vec![SlotCommand::Step; self.len()];
        let mut touched = vec![false; self.len()];
        for &(slot, object, seed) in which {
            crate::ensure_arg!(slot < self.len(), "slot {slot} is out of range; valid: 0..{}", self.len());
            crate::ensure_arg!(!touched[slot], "slot {slot} is reset twice in one call");
            touched[slot] = true;
            commands[slot] = SlotCommand::Reset { object, seed };
        }
        self.check_objects(&commands)?;
        let envs = &mut self.envs;
        let results: Vec<Option<Result<Observation>>> = crate::parallel::install(|| {
            envs.par_iter_mut()
                .zip(&commands)
                .zip(&touched)
                .with_max_len(1)
                .map(|((env, c), &t)| match (*c, t) {
                    (SlotCommand::Reset { object, seed }, true) => Some(env.reset(object, seed)),
                    _ => None,
                })
                .collect()
        });
        for (slot, r) in results.into_iter().enumerate() {
            if let Some(r) = r {
                self.last[slot] = Some(r?);
            }
        }
        Ok(())
    }

    fn check_objects(&self, commands: &[SlotCommand]) -> Result<()> {
        for (slot, c) in commands.iter().enumerate() {
            if let SlotCommand::Reset { object, .. } = *c {
                let n = self.envs[slot].objects().len();
                crate::ensure_arg!(
                    object < n,
                    "slot {slot}: object index {object} is out of range; valid: 0..{n}"
                );
            }
        }
        Ok(())
    }

    /// One batch step: `actions` holds one row of [`action_dim`](Self::action_dim) numbers per
    /// slot (row-major); `commands[i]` says whether slot `i` steps or resets. Every stepping
    /// slot's action and episode are checked before any slot changes, so an error here changes
    /// nothing. A failure inside one slot's step (which leaves that slot's episode as it was) is
    /// reported as an error naming the slot, after the other slots have stepped.
    pub fn step(&mut self, actions: &[f64], commands: &[SlotCommand]) -> Result<Vec<SlotOutcome>> {
        self.step_into(actions, commands, &mut [])
    }

    /// [`step`](Self::step), and each slot also writes its new observation into `out` on the
    /// thread that stepped it, while the data are still in that core's cache: `out[k]` is key
    /// `k`'s (in [`observation_specs`](Self::observation_specs) order) stacked array, `N × size`
    /// values, slot-major. Empty `out` writes nothing. A stacked copy made afterwards on one
    /// thread ([`observations`](Self::observations)) reads every slot's observation from memory
    /// again, serially: ~60 µs a batch step of 16 envs with the variance observed.
    pub fn step_into(
        &mut self,
        actions: &[f64],
        commands: &[SlotCommand],
        out: &mut [&mut [f32]],
    ) -> Result<Vec<SlotOutcome>> {
        let (n, dim) = (self.len(), self.action_dim());
        crate::ensure_arg!(commands.len() == n, "the batch has {n} slots, got {} commands", commands.len());
        crate::ensure_arg!(
            actions.len() == n * dim,
            "the actions must have shape ({n}, {dim}), got {} numbers",
            actions.len()
        );
        self.check_objects(commands)?;
        for (slot, (c, row)) in commands.iter().zip(actions.chunks_exact(dim)).enumerate() {
            if *c == SlotCommand::Step {
                action::clipped(row, dim).map_err(|e| crate::invalid_arg!("slot {slot}: {e}"))?;
                if !self.envs[slot].is_running() {
                    return Err(FistdError::InvalidState(format!(
                        "slot {slot}: its episode is over or was never started; reset it (autoreset does this)"
                    )));
                }
            }
        }
        let sinks = slot_sinks(out, self.observation_specs(), n)?;
        let mut items: Vec<(&mut ExploreEnv, Vec<&mut [f32]>)> = self.envs.iter_mut().zip(sinks).collect();
        // With a slot per thread or more, the slots keep every core busy; their inner parallel
        // regions would only add scheduling.
        let one_slot_per_thread = n >= crate::parallel::threads();
        let results: Vec<Result<(Observation, SlotOutcome)>> =
            crate::parallel::map_with_caller(&mut items, |slot, (env, sink)| {
                let r = step_slot(env, slot, commands[slot], actions, dim, one_slot_per_thread);
                if let Ok((obs, _)) = &r {
                    for (dst, (_, src)) in sink.iter_mut().zip(&obs.entries) {
                        dst.copy_from_slice(src);
                    }
                }
                r
            });
        let mut outcomes = Vec::with_capacity(n);
        let mut first_error = None;
        for (slot, r) in results.into_iter().enumerate() {
            match r {
                Ok((obs, out)) => {
                    self.last[slot] = Some(obs);
                    outcomes.push(out);
                }
                Err(e) => {
                    first_error.get_or_insert((slot, e));
                    outcomes.push(SlotOutcome::default());
                }
            }
        }
        if let Some((slot, e)) = first_error {
            return Err(match e {
                FistdError::InvalidArgument(m) => FistdError::InvalidArgument(format!("slot {slot}: {m}")),
                FistdError::Numerical(m) => FistdError::Numerical(format!("slot {slot}: {m}")),
                other => FistdError::InvalidState(format!("slot {slot}: {other}")),
            });
        }
        Ok(outcomes)
    }

    /// The slot's env (for its `info`).
    pub fn env(&self, slot: usize) -> Result<&ExploreEnv> {
        self.envs
            .get(slot)
            .ok_or_else(|| crate::invalid_arg!("slot {slot} is out of range; valid: 0..{}", self.len()))
    }
}

/// One slot's part of a batch step: its step (with its own parallel regions only when the batch
/// leaves cores free) or its reset.
fn step_slot(
    env: &mut ExploreEnv,
    slot: usize,
    command: SlotCommand,
    actions: &[f64],
    dim: usize,
    one_slot_per_thread: bool,
) -> Result<(Observation, SlotOutcome)> {
    match command {
        SlotCommand::Step => {
            let row = &actions[slot * dim..(slot + 1) * dim];
            // Fewer slots than threads leave cores for a slot's own parallel step.
            if !one_slot_per_thread && env.next_step_may_run_parallel() {
                crate::parallel::install(|| env.step(row))
            } else {
                crate::parallel::sequential(|| env.step(row))
            }
            .map(|o| {
                let out = SlotOutcome {
                    reward: o.reward,
                    terminated: o.terminated,
                    truncated: o.truncated,
                    reset: false,
                };
                (o.observation, out)
            })
        }
        SlotCommand::Reset { object, seed } => {
            env.reset(object, seed).map(|o| (o, SlotOutcome { reset: true, ..Default::default() }))
        }
    }
}

/// Splits the stacked output arrays into each slot's pieces (`sinks[slot][k]`: key `k`'s values
/// of that slot); no output gives every slot an empty list.
fn slot_sinks<'a>(out: &'a mut [&mut [f32]], specs: &[KeySpec], n: usize) -> Result<Vec<Vec<&'a mut [f32]>>> {
    let mut sinks: Vec<Vec<&mut [f32]>> = (0..n).map(|_| Vec::with_capacity(out.len())).collect();
    if out.is_empty() {
        return Ok(sinks);
    }
    crate::ensure_arg!(
        out.len() == specs.len(),
        "the output needs one array per observation key ({}), got {}",
        specs.len(),
        out.len()
    );
    for (buf, spec) in out.iter_mut().zip(specs) {
        let size: usize = spec.shape.iter().product();
        crate::ensure_arg!(
            buf.len() == n * size,
            "the output array of '{}' must hold {n} x {size} values, got {}",
            spec.key.name(),
            buf.len()
        );
        let mut rest: &mut [f32] = buf;
        for sink in sinks.iter_mut() {
            let (mine, tail) = std::mem::take(&mut rest).split_at_mut(size);
            sink.push(mine);
            rest = tail;
        }
    }
    Ok(sinks)
}
