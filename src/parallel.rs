//! The crate's thread pool, one per process, so that a `fork`ed child works.
//!
//! rayon's global pool does not survive `fork`: the child inherits the pool's bookkeeping but not
//! its threads, so the first parallel call in the child waits forever (this is what hung
//! `gymnasium.vector.AsyncVectorEnv` and SB3's `SubprocVecEnv` with the default `fork` start
//! method once the parent had stepped an env). Every parallel region of the crate that Python can
//! reach runs inside [`install`], which uses a pool owned by the *current* process: a child
//! notices the changed process id and builds its own pool on first use.
use std::cell::Cell;
use std::sync::{Arc, Mutex};

use rayon::{ThreadPool, ThreadPoolBuilder};

static POOL: Mutex<Option<(u32, Arc<ThreadPool>)>> = Mutex::new(None);

/// The current process's pool (built on first use in each process; one thread per core, or
/// `RAYON_NUM_THREADS`).
pub fn pool() -> Arc<ThreadPool> {
    let pid = std::process::id();
    // A poisoned lock only means a panic elsewhere while holding it; the pool itself is fine.
    let mut slot = POOL.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((owner, pool)) = slot.as_ref() {
        if *owner == pid {
            return Arc::clone(pool);
        }
        // Inherited across fork: its threads do not exist here. Leak it rather than drop it,
        // since dropping would try to signal threads that are not there.
        if let Some((_, stale)) = slot.take() {
            std::mem::forget(stale);
        }
    }
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let pool = Arc::new(
        ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("fistd-{i}"))
            .build()
            .expect("building a thread pool only fails when threads cannot be spawned"),
    );
    *slot = Some((pid, Arc::clone(&pool)));
    pool
}

/// Runs `f` on this process's pool: parallel iterators and faer's `Par::rayon` inside it use
/// that pool, never rayon's global one. Cheap when already on one of its threads.
pub fn install<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        // Already on a pool thread of this process (nested call): stay there.
        return f();
    }
    pool().install(f)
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
    if rayon::current_thread_index().is_some() {
        rayon::current_num_threads()
    } else {
        pool().current_num_threads()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    #[test]
    fn installs_run_on_the_process_pool() {
        let names: Vec<String> = install(|| {
            (0..64).into_par_iter().map(|_| std::thread::current().name().unwrap_or("").to_string()).collect()
        });
        assert!(names.iter().all(|n| n.starts_with("fistd-")), "{names:?}");
        assert_eq!(install(|| install(|| 3)), 3);
        assert!(threads() >= 1);
    }
}
