//! A fixed team of threads for the engine's fork-join sections.
//!
//! Hand-written rather than rayon because of the size of a clock step: a
//! step of a few thousand neurons takes a couple of microseconds, and a
//! rayon fork-join per step costs about as much again (its idle workers
//! yield and fall asleep between steps), so a second core made such a
//! network slower. The team's helpers spin on a shared counter for a while
//! after each section, so the next step's hand-off is a few cache-line
//! transfers; when no section comes they park.
//!
//! Work is split statically: section part `i` runs on thread `i` (part 0
//! on the caller), so which thread computes what is fixed, and results
//! never depend on timing. Every engine section writes disjoint outputs
//! per part, so they do not depend on the thread count either.

use std::cell::UnsafeCell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use crate::error::{Error, Result};

/// Spin-loop rounds a helper waits for the next section before it starts
/// yielding: ~65 us on the Zen 5 host of BENCHMARKS.md (a `spin_loop`
/// hint there takes ~32 ns), longer than the gaps between the sections
/// of a step-by-step run.
const SPIN_ROUNDS: u32 = 1 << 11;
/// Yields after the spinning before a helper parks.
const YIELD_ROUNDS: u32 = 64;

type Job = &'static (dyn Fn(usize) + Sync);

/// A value on cache lines of its own (two 64-byte lines: the adjacent-line
/// prefetcher pairs them), so that the caller's writes and the helpers'
/// writes do not invalidate each other's lines.
#[repr(align(128))]
struct Line<T>(T);

impl<T> std::ops::Deref for Line<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

struct Shared {
    /// Sections started; a helper runs its part once per increment.
    epoch: Line<AtomicU64>,
    /// A section is under way (a second caller, from another thread or
    /// from inside a part, is refused: it would overwrite `job`).
    busy: AtomicBool,
    /// The current section's work; written by the caller before it bumps
    /// `epoch`, read by helpers after they see the bump.
    job: UnsafeCell<Option<Job>>,
    /// Parts of the current section (helpers with a higher index idle).
    parts: AtomicUsize,
    /// Helpers not yet done with the current section.
    pending: Line<AtomicUsize>,
    stop: AtomicBool,
    /// Per helper: it is parked or about to park (the caller unparks it).
    sleeping: Vec<AtomicBool>,
    /// A helper's part panicked in the current section.
    panicked: AtomicBool,
}

// SAFETY: `job` is written only by the one caller that holds `busy`,
// between sections (no helper reads it then: `pending` is 0 and `epoch`
// unchanged), and read by helpers only during a section, after the
// `epoch` release/acquire pair.
unsafe impl Sync for Shared {}

/// `threads - 1` helper threads and the caller: [`Team::run`] splits a
/// section over them.
pub(crate) struct Team {
    shared: Arc<Shared>,
    helpers: Vec<JoinHandle<()>>,
}

impl Team {
    /// Starts `threads - 1` helpers (none for one thread).
    pub(crate) fn new(threads: usize) -> Result<Self> {
        let n = threads.saturating_sub(1);
        let shared = Arc::new(Shared {
            epoch: Line(AtomicU64::new(0)),
            busy: AtomicBool::new(false),
            job: UnsafeCell::new(None),
            parts: AtomicUsize::new(0),
            pending: Line(AtomicUsize::new(0)),
            stop: AtomicBool::new(false),
            sleeping: (0..n).map(|_| AtomicBool::new(false)).collect(),
            panicked: AtomicBool::new(false),
        });
        let mut team = Team {
            shared,
            helpers: Vec::with_capacity(n),
        };
        for h in 0..n {
            let shared = Arc::clone(&team.shared);
            let handle = std::thread::Builder::new()
                .name(format!("spikemap-snn-{}", h + 1))
                .spawn(move || helper(&shared, h))
                .map_err(|e| Error::param("threads", e))?;
            team.helpers.push(handle);
        }
        Ok(team)
    }

    /// Threads of the team, the caller included.
    pub(crate) fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    /// Runs `f(i)` for every part `i < parts` (`parts <= threads`), part
    /// `i` on thread `i`, and returns when all are done. A panic in any
    /// part is raised here after every part has finished.
    pub(crate) fn run<F: Fn(usize) + Sync>(&self, parts: usize, f: F) {
        assert!(parts <= self.threads(), "more parts than threads");
        if parts <= 1 {
            if parts == 1 {
                f(0);
            }
            return;
        }
        let s = &*self.shared;
        assert!(
            !s.busy.swap(true, Ordering::Acquire),
            "a team runs one section at a time"
        );
        let job: &(dyn Fn(usize) + Sync) = &f;
        // SAFETY: the reference outlives every use: helpers call it only
        // before they decrement `pending`, and `Wait` (also on unwind)
        // returns only once `pending` is 0, clearing the slot first.
        let job: Job = unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), Job>(job) };
        // SAFETY: between sections no helper reads `job` (see `Shared`).
        unsafe { *s.job.get() = Some(job) };
        s.parts.store(parts, Ordering::Relaxed);
        s.panicked.store(false, Ordering::Relaxed);
        s.pending.store(self.helpers.len(), Ordering::Relaxed);
        s.epoch.fetch_add(1, Ordering::SeqCst);
        for (h, handle) in self.helpers.iter().enumerate() {
            if s.sleeping[h].swap(false, Ordering::SeqCst) {
                handle.thread().unpark();
            }
        }
        struct Wait<'a>(&'a Shared);
        impl Drop for Wait<'_> {
            fn drop(&mut self) {
                let mut rounds = 0u32;
                while self.0.pending.load(Ordering::Acquire) != 0 {
                    rounds = rounds.saturating_add(1);
                    if rounds < SPIN_ROUNDS {
                        std::hint::spin_loop();
                    } else {
                        std::thread::yield_now();
                    }
                }
                // SAFETY: every helper is done with this section.
                unsafe { *self.0.job.get() = None };
                self.0.busy.store(false, Ordering::Release);
            }
        }
        let wait = Wait(s);
        f(0);
        drop(wait);
        if s.panicked.swap(false, Ordering::Relaxed) {
            panic!("a part of a parallel section panicked on a team thread");
        }
    }

    /// Calls `f(i, &mut items[i])` for every item, item `i` on thread `i`
    /// (`items.len() <= threads`).
    pub(crate) fn for_each_mut<T: Send, F: Fn(usize, &mut T) + Sync>(&self, items: &mut [T], f: F) {
        struct Base<T>(*mut T);
        // SAFETY: each part dereferences a different element (below).
        unsafe impl<T: Send> Sync for Base<T> {}
        let base = Base(items.as_mut_ptr());
        let base = &base;
        self.run(items.len(), |i| {
            // SAFETY: `i < items.len()` and each `i` runs exactly once, so
            // the references are to distinct elements of `items`, which
            // `run` outlives.
            let item = unsafe { &mut *base.0.add(i) };
            f(i, item);
        });
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        let s = &*self.shared;
        s.stop.store(true, Ordering::SeqCst);
        s.epoch.fetch_add(1, Ordering::SeqCst);
        for handle in &self.helpers {
            handle.thread().unpark();
        }
        for handle in self.helpers.drain(..) {
            let _ = handle.join();
        }
    }
}

/// Helper `h` (thread `h + 1` of the team): waits for a section, runs its
/// part, reports it done.
fn helper(s: &Shared, h: usize) {
    let mut seen = 0u64;
    loop {
        let mut rounds = 0u32;
        loop {
            let e = s.epoch.load(Ordering::Acquire);
            if e != seen {
                seen = e;
                break;
            }
            rounds = rounds.saturating_add(1);
            if rounds < SPIN_ROUNDS {
                std::hint::spin_loop();
            } else if rounds < SPIN_ROUNDS + YIELD_ROUNDS {
                std::thread::yield_now();
            } else {
                // Announce the nap, then look once more: a section started
                // after this store unparks us, one started before it is seen.
                s.sleeping[h].store(true, Ordering::SeqCst);
                if s.epoch.load(Ordering::SeqCst) == seen {
                    std::thread::park();
                }
                s.sleeping[h].store(false, Ordering::SeqCst);
            }
        }
        if s.stop.load(Ordering::Acquire) {
            return;
        }
        let part = h + 1;
        if part < s.parts.load(Ordering::Relaxed) {
            // SAFETY: set before the epoch bump we acquired; cleared only
            // after we decrement `pending`.
            if let Some(job) = unsafe { *s.job.get() } {
                if catch_unwind(AssertUnwindSafe(|| job(part))).is_err() {
                    s.panicked.store(true, Ordering::Relaxed);
                }
            }
        }
        s.pending.fetch_sub(1, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs a section of `parts` parts that each count themselves (and
    /// check that their index is one of the section's).
    fn parts_run(team: &Team, parts: usize) -> usize {
        let hits = AtomicUsize::new(0);
        team.run(parts, |i| {
            assert!(i < parts);
            hits.fetch_add(1, Ordering::Relaxed);
        });
        hits.into_inner()
    }

    #[test]
    fn every_part_runs_once_on_its_own_thread() {
        let team = Team::new(3).unwrap();
        for round in 0..200u64 {
            let mut items = vec![(0u64, None::<std::thread::ThreadId>); 3];
            team.for_each_mut(&mut items, |i, it| {
                *it = (round * 10 + i as u64, Some(std::thread::current().id()));
            });
            let ids: Vec<u64> = items.iter().map(|it| it.0).collect();
            assert_eq!(ids, vec![round * 10, round * 10 + 1, round * 10 + 2]);
            let threads: std::collections::HashSet<_> = items.iter().map(|it| it.1).collect();
            assert_eq!(threads.len(), 3, "three parts on three threads");
            assert_eq!(items[0].1, Some(std::thread::current().id()));
        }
    }

    #[test]
    fn helpers_wake_from_their_nap() {
        let team = Team::new(2).unwrap();
        for _ in 0..3 {
            // Long enough for the helper to spin out, yield and park.
            std::thread::sleep(std::time::Duration::from_millis(50));
            assert_eq!(parts_run(&team, 2), 2);
        }
    }

    #[test]
    fn a_panic_on_a_helper_reaches_the_caller_after_every_part() {
        let team = Team::new(2).unwrap();
        let done = AtomicUsize::new(0);
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.run(2, |i| {
                if i == 1 {
                    panic!("boom");
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
                done.fetch_add(1, Ordering::Relaxed);
            })
        }));
        assert!(r.is_err());
        assert_eq!(done.load(Ordering::Relaxed), 1);
        // The team still works afterwards.
        assert_eq!(parts_run(&team, 2), 2);
    }

    #[test]
    fn a_second_section_while_one_runs_is_refused() {
        let team = Team::new(2).unwrap();
        let refused = AtomicUsize::new(0);
        let inner = &team;
        std::thread::scope(|scope| {
            // The team is Sync, so another thread may hold it: its section
            // while the first runs must panic, not race on the job.
            team.run(2, |i| {
                if i == 0 {
                    let h = scope.spawn(|| catch_unwind(AssertUnwindSafe(|| inner.run(2, |_| {}))));
                    if h.join().unwrap().is_err() {
                        refused.fetch_add(1, Ordering::Relaxed);
                    }
                }
            });
        });
        assert_eq!(refused.load(Ordering::Relaxed), 1);
        assert_eq!(parts_run(&team, 2), 2);
    }

    #[test]
    fn fewer_parts_than_threads_leave_the_rest_idle() {
        let team = Team::new(4).unwrap();
        assert_eq!(parts_run(&team, 2), 2);
        team.run(0, |_| unreachable!());
    }
}
