//! The crate's thread pool, one per process, so that a `fork`ed child works.
//!
//! rayon's global pool does not survive `fork`: the child inherits the pool's bookkeeping but not
//! its threads, so the first parallel call in the child waits forever (this is what hung
//! `gymnasium.vector.AsyncVectorEnv` and SB3's `SubprocVecEnv` with the default `fork` start
//! method once the parent had stepped an env). Every parallel region of the crate that Python can
//! reach runs inside [`install`], which uses a pool owned by the *current* process: a child
//! notices the changed process id and builds its own pool on first use. The batch's helper
//! threads ([`map_with_caller`], `helpers.rs`) are per process in the same way.
use std::cell::Cell;
use std::sync::{Arc, Mutex};

use rayon::{ThreadPool, ThreadPoolBuilder};

mod helpers;
use helpers::Helpers;

static POOL: Mutex<Option<(u32, Arc<ThreadPool>)>> = Mutex::new(None);
static HELPERS: Mutex<Option<(u32, Arc<Helpers>)>> = Mutex::new(None);

/// The current process's pool (built on first use in each process; one thread per core, or
/// `RAYON_NUM_THREADS`).
pub fn pool() -> Arc<ThreadPool> {
    per_process(&POOL, || {
        let threads = std::env::var("RAYON_NUM_THREADS")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            .filter(|&n| n > 0)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("fistd-{i}"))
            .build()
            .expect("building a thread pool only fails when threads cannot be spawned")
    })
}

/// The threads that step batch slots beside the calling thread ([`map_with_caller`]): one fewer
/// than [`pool`]'s, of this process (started on first use in each process, as the pool is).
fn helpers() -> Arc<Helpers> {
    per_process(&HELPERS, || Helpers::start(pool().current_num_threads().saturating_sub(1)))
}

/// What `slot` holds if this process built it, else a new one from `build`.
fn per_process<T>(slot: &Mutex<Option<(u32, Arc<T>)>>, build: impl FnOnce() -> T) -> Arc<T> {
    let pid = std::process::id();
    // A poisoned lock only means a panic elsewhere while holding it; the value itself is fine.
    let mut slot = slot.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((owner, value)) = slot.as_ref() {
        if *owner == pid {
            return Arc::clone(value);
        }
        // Inherited across fork: its threads do not exist here. Leak it rather than drop it,
        // since dropping would try to signal threads that are not there.
        if let Some((_, stale)) = slot.take() {
            std::mem::forget(stale);
        }
    }
    let value = Arc::new(build());
    *slot = Some((pid, Arc::clone(&value)));
    value
}

/// Runs `f` on this process's pool: parallel iterators and faer's `Par::rayon` inside it use
/// that pool, never rayon's global one. Cheap when already on one of its threads.
pub fn install<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    let pool = pool();
    if pool.current_thread_index().is_some() {
        // Already on one of its threads (nested call): stay there.
        return f();
    }
    // From any other thread, the batch's helpers included: hand over to the pool.
    pool.install(f)
}

/// Maps `f` over `items` with the calling thread taking part: it and `threads - 1` helper threads
/// ([`helpers`]: they spin briefly between calls, so a batch stepped in a loop finds them awake)
/// share the items. Thread `t` of `T` takes the items `i ≡ t (mod T)` first, in order, then
/// takes over what is left of the others' from the far end. So in a batch stepped in a loop each
/// env stays on one core from step to step, with its state in that core's cache (with a shared
/// queue a slot cost 13–28 % more than the same step on a thread of its own, docs/PERFORMANCE.md),
/// and a thread that finishes early still helps with the rest. The caller starts on its first item at
/// once, where `install` would wake a pool thread for the caller and then the others, and wake
/// the caller again at the end. `f` runs on threads outside the pool too, so its parallel regions
/// must enter the pool through [`install`] or stay sequential ([`sequential`]). Results are in
/// the items' order; a panic in `f` is re-raised here once every thread has stopped.
pub fn map_with_caller<T: Send, R: Send>(items: &mut [T], f: impl Fn(usize, &mut T) -> R + Sync) -> Vec<R> {
    use std::sync::atomic::{AtomicBool, Ordering};
    let n = items.len();
    // Each item is claimed once; its lock only passes the `&mut` to the thread that claimed it.
    let slots: Vec<Mutex<(&mut T, Option<R>)>> = items.iter_mut().map(|t| Mutex::new((t, None))).collect();
    let claimed: Vec<AtomicBool> = (0..n).map(|_| AtomicBool::new(false)).collect();
    let threads = threads().max(1);
    let work = |thread: usize| {
        let mine = thread % threads;
        let own = (mine..n).step_by(threads);
        let others = (0..n).rev().filter(|i| i % threads != mine);
        for i in own.chain(others) {
            if claimed[i].swap(true, Ordering::Relaxed) {
                continue;
            }
            let mut slot = slots[i].lock().unwrap_or_else(|e| e.into_inner());
            let r = f(i, slot.0);
            slot.1 = Some(r);
        }
    };
    if n < 2 {
        work(0);
    } else {
        helpers().run(&work);
    }
    slots
        .into_iter()
        .map(|m| {
            let (_, r) = m.into_inner().unwrap_or_else(|e| e.into_inner());
            r.expect("every item is claimed once")
        })
        .collect()
}

thread_local! {
    static SEQUENTIAL: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with the crate's inner parallel regions turned off on this thread: a batch of envs
/// already keeps every core busy with one env each, and splitting each env's GP update over the
/// same cores again only adds scheduling.
pub fn sequential<R>(f: impl FnOnce() -> R) -> R {
    let before = SEQUENTIAL.with(|s| s.replace(true));
    let out = f();
    SEQUENTIAL.with(|s| s.set(before));
    out
}

/// Whether a parallel region may split its work here (false inside [`sequential`]).
pub fn inner_parallelism() -> bool {
    !SEQUENTIAL.with(Cell::get)
}

/// The number of threads parallel work is split over.
pub fn threads() -> usize {
    pool().current_num_threads()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    /// Held by the tests that need the helpers to themselves (a second caller runs alone).
    static HELPERS_TO_ONESELF: Mutex<()> = Mutex::new(());

    #[test]
    fn installs_run_on_the_process_pool() {
        let names: Vec<String> = install(|| {
            (0..64).into_par_iter().map(|_| std::thread::current().name().unwrap_or("").to_string()).collect()
        });
        assert!(names.iter().all(|n| n.starts_with("fistd-")), "{names:?}");
        assert_eq!(install(|| install(|| 3)), 3);
        assert!(threads() >= 1);
    }

    #[test]
    fn map_with_caller_runs_every_item_once_in_order_and_shares_them_with_the_helpers() {
        for n in [0usize, 1, 2, 3, 8, 17] {
            let mut items: Vec<usize> = (0..n).collect();
            let out = map_with_caller(&mut items, |i, x| {
                *x += 100;
                i
            });
            assert_eq!(items, (100..100 + n).collect::<Vec<_>>(), "each item mutated exactly once");
            assert_eq!(out, (0..n).collect::<Vec<_>>());
        }
        // Equal 20 ms items: the caller and the helper threads share them, called from outside the
        // pool and nested in it (as inside `install`).
        let _alone = HELPERS_TO_ONESELF.lock().unwrap_or_else(|e| e.into_inner());
        if threads() >= 2 {
            for nested in [false, true] {
                let mut items = vec![(); 8];
                let mut run = || {
                    map_with_caller(&mut items, |_, _| {
                        std::thread::sleep(std::time::Duration::from_millis(20));
                        std::thread::current().name().map(str::to_string)
                    })
                };
                let names = if nested { install(run) } else { run() };
                let pooled = names
                    .iter()
                    .filter(|n| n.as_deref().is_some_and(|n| n.starts_with("fistd-helper-")))
                    .count();
                assert!(pooled >= 1, "no item ran on a helper: {names:?}");
                if !nested {
                    assert!(pooled < 8, "the caller ran none: {names:?}");
                }
            }
        }
    }

    /// Thread `t` runs its own items (`i ≡ t mod T`) from the front; what it did not get to was
    /// taken by others from the back, so in every owner's list the items its owner ran come first.
    /// Uneven items (the caller's own are slow) make the helpers take some of the caller's.
    #[test]
    fn map_with_caller_keeps_items_on_their_thread_and_steals_from_the_far_end() {
        let t = threads();
        let index = || match std::thread::current().name() {
            Some(n) if n.starts_with("fistd-helper-") => {
                1 + n["fistd-helper-".len()..].parse::<usize>().unwrap()
            }
            _ => 0,
        };
        let _alone = HELPERS_TO_ONESELF.lock().unwrap_or_else(|e| e.into_inner());
        let mut stolen_from_caller = 0;
        for round in 0..20 {
            let mut items = vec![(); 12];
            let ran = map_with_caller(&mut items, |i, _| {
                let ms = if i % t == 0 && round % 2 == 0 { 6 } else { 1 };
                std::thread::sleep(std::time::Duration::from_millis(ms));
                index()
            });
            for owner in 0..t {
                let by_owner: Vec<bool> = (owner..12).step_by(t).map(|i| ran[i] == owner).collect();
                let first_stolen = by_owner.iter().position(|own| !own).unwrap_or(by_owner.len());
                assert!(
                    by_owner[first_stolen..].iter().all(|own| !own),
                    "round {round}: thread {owner} ran its items out of order: {ran:?}"
                );
            }
            stolen_from_caller += (0..12).step_by(t).filter(|&i| ran[i] != 0).count();
        }
        if t >= 2 {
            assert!(stolen_from_caller > 0, "no helper took over any of the caller's slow items");
        } else {
            assert_eq!(stolen_from_caller, 0);
        }
    }

    #[test]
    fn map_with_caller_reraises_a_panic_and_keeps_working() {
        let _alone = HELPERS_TO_ONESELF.lock().unwrap_or_else(|e| e.into_inner());
        let mut items: Vec<usize> = (0..8).collect();
        let hit = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            map_with_caller(&mut items, |i, _| {
                std::thread::sleep(std::time::Duration::from_millis(2));
                assert!(i != 5, "item 5 fails");
                i
            })
        }));
        assert!(hit.is_err(), "the panic of item 5 must reach the caller");
        // The helpers survive it, and also wake from their sleep (a pause longer than their spin).
        std::thread::sleep(std::time::Duration::from_millis(5));
        assert_eq!(map_with_caller(&mut items, |i, _| i * 2), (0..8).map(|i| i * 2).collect::<Vec<_>>());
    }

    #[test]
    fn concurrent_callers_each_get_all_their_items() {
        let _alone = HELPERS_TO_ONESELF.lock().unwrap_or_else(|e| e.into_inner());
        // Two threads mapping at once: one has the helpers, the other runs its items itself.
        let run = |offset: usize| {
            std::thread::spawn(move || {
                (0..200)
                    .map(|_| {
                        let mut items: Vec<usize> = (offset..offset + 6).collect();
                        map_with_caller(&mut items, |_, x| {
                            *x += 1;
                            *x
                        })
                    })
                    .all(|out| out == (offset + 1..offset + 7).collect::<Vec<_>>())
            })
        };
        let (a, b) = (run(0), run(1000));
        assert!(a.join().unwrap() && b.join().unwrap());
    }
}
