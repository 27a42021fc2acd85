//! The threads that step batch slots beside the calling thread ([`super::map_with_caller`]).
//!
//! A batch step is short (0.2–2 ms) and comes back every few hundred microseconds, so how fast an
//! idle helper starts matters: a helper asleep on a futex took ~70 µs to wake on this 2-vCPU VM
//! (a halted vCPU has to be scheduled again by the host), a large share of a batch step with the
//! variance off. These helpers spin for [`SPIN`] after each job before they sleep, so a batch
//! stepped in a loop finds them awake, and they do not spin for longer, so an idle process costs
//! nothing. rayon's idle workers spin too, but with `sched_yield` and for less time than the
//! Python between two batch steps.
use std::any::Any;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering::SeqCst};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, TryLockError};
use std::time::{Duration, Instant};

/// How long a helper keeps looking for the next job before it sleeps, counted from the end of
/// the last job (not from the helper's last item: see [`LONG_ITEM`]).
pub const SPIN: Duration = Duration::from_micros(150);

/// A helper that ran out of items waits for the caller to finish its own before the spin starts
/// counting (the next job cannot come sooner), unless that takes longer than this: then the
/// caller is on a long item (a grasp trial) and the helper goes to sleep after its spin.
const LONG_ITEM: Duration = Duration::from_millis(2);

/// A job's closure, type-erased and with its lifetime erased: [`Helpers::run`] does not return
/// until every helper is done with it.
#[derive(Clone, Copy)]
struct JobPtr(*const (dyn Fn(usize) + Sync));
// SAFETY: the closure is `Sync`, and `run` keeps it alive while any helper may call it.
unsafe impl Send for JobPtr {}

struct Shared {
    /// Bumped once per job; a helper runs a job when it sees a new value.
    epoch: AtomicU64,
    job: Mutex<Option<JobPtr>>,
    /// Helpers still running the current job.
    remaining: AtomicUsize,
    /// Whether a job is under way on the caller (from its start until every thread is done).
    active: AtomicBool,
    /// Helpers asleep on `wake` (or about to be).
    sleepers: AtomicUsize,
    sleep: Mutex<()>,
    wake: Condvar,
    panic: Mutex<Option<Box<dyn Any + Send>>>,
}

/// `count` helper threads of one process (none on one core), and the lock that gives one caller at a time the use of
/// them.
pub struct Helpers {
    shared: Arc<Shared>,
    count: usize,
    caller: Mutex<()>,
}

impl Helpers {
    /// Starts `count` threads named `fistd-helper-<i>` (none if `count` is 0).
    pub fn start(count: usize) -> Self {
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            job: Mutex::new(None),
            remaining: AtomicUsize::new(0),
            active: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            sleep: Mutex::new(()),
            wake: Condvar::new(),
            panic: Mutex::new(None),
        });
        for i in 0..count {
            let s = Arc::clone(&shared);
            std::thread::Builder::new()
                .name(format!("fistd-helper-{i}"))
                .spawn(move || helper_loop(&s, i + 1))
                .expect("spawning a helper thread only fails when threads cannot be spawned");
        }
        Self { shared, count, caller: Mutex::new(()) }
    }

    /// Runs `work` on the calling thread and on every helper at once, and returns when all are
    /// done (re-raising a helper's panic here). Each call gets its thread's index: 0 on the
    /// caller, `1 + i` on helper `i`, the same every time, so work handed out by index stays on
    /// one core from call to call. If another caller is using the helpers (another thread's
    /// batch, or `work` itself reaching here), `work(0)` runs on this thread alone.
    pub fn run(&self, work: &(dyn Fn(usize) + Sync)) {
        if self.count == 0 {
            return work(0);
        }
        let _turn = match self.caller.try_lock() {
            Ok(g) => g,
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) => return work(0),
        };
        let s = &*self.shared;
        // SAFETY (lifetime erasure): `Wait` below blocks until `remaining` is 0, i.e. until no
        // helper can still call `work`, before this frame (and `work`) can go away, unwinding
        // included.
        let erased: &'static (dyn Fn(usize) + Sync) = unsafe { std::mem::transmute(work) };
        *lock(&s.job) = Some(JobPtr(erased));
        s.remaining.store(self.count, SeqCst);
        s.active.store(true, SeqCst);
        s.epoch.fetch_add(1, SeqCst);
        if s.sleepers.load(SeqCst) > 0 {
            let _g = lock(&s.sleep);
            s.wake.notify_all();
        }
        /// Waits for the helpers, also while `work` unwinds on this thread (a helper's panic is
        /// then dropped: this thread's own is the one raised).
        struct Wait<'a>(&'a Shared);
        impl Drop for Wait<'_> {
            fn drop(&mut self) {
                let start = Instant::now();
                while self.0.remaining.load(SeqCst) != 0 {
                    if start.elapsed() < SPIN {
                        std::hint::spin_loop();
                    } else {
                        // A long item (a grasp trial) on a helper: stop burning the core.
                        std::thread::sleep(Duration::from_micros(20));
                    }
                }
                *lock(&self.0.job) = None;
                self.0.active.store(false, SeqCst);
                if std::thread::panicking() {
                    lock(&self.0.panic).take();
                }
            }
        }
        let wait = Wait(s);
        work(0);
        drop(wait);
        if let Some(p) = lock(&s.panic).take() {
            resume_unwind(p);
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A poisoned lock only means a panic elsewhere while holding it; the data is still valid.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn helper_loop(s: &Shared, index: usize) {
    let mut seen = 0u64;
    loop {
        let finished = Instant::now();
        let mut start = finished;
        let mut now = s.epoch.load(SeqCst);
        while now == seen {
            if s.active.load(SeqCst) && finished.elapsed() < LONG_ITEM {
                // The caller is still on the job's last items: the next job is further off.
                start = Instant::now();
            }
            if start.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                let mut g = lock(&s.sleep);
                s.sleepers.fetch_add(1, SeqCst);
                while s.epoch.load(SeqCst) == seen {
                    g = s.wake.wait(g).unwrap_or_else(|e| e.into_inner());
                }
                s.sleepers.fetch_sub(1, SeqCst);
            }
            now = s.epoch.load(SeqCst);
        }
        seen = now;
        let job = *lock(&s.job);
        if let Some(JobPtr(f)) = job {
            // SAFETY: `run` set this job for this epoch and waits for `remaining` to reach 0.
            let f = unsafe { &*f };
            if let Err(p) = catch_unwind(AssertUnwindSafe(|| f(index))) {
                lock(&s.panic).get_or_insert(p);
            }
        }
        s.remaining.fetch_sub(1, SeqCst);
    }
}
