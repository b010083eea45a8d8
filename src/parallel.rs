//! Deterministic fork-join over a fixed list of work items.
//!
//! Kernels cut their work into items whose boundaries do not depend on the
//! thread count (frequency-bin chunks, tiles), compute each item on its own
//! and combine the results in item order, so outputs are bitwise identical
//! at any thread count. These helpers add one rule on top: small jobs, and
//! every job when the current pool has a single thread, run in the calling
//! thread. Handing a job to a rayon worker and waiting for it costs tens of
//! microseconds on a busy 2-core machine (a futex wake-up and a context
//! switch each way), more than a small MarsExplorer update takes, and with
//! `RAYON_NUM_THREADS=1` the caller would only sleep while the single
//! worker runs.
//!
//! The global pool itself is built by `adopt_main_thread` where the
//! process's main thread asks for parallel work first: that thread becomes
//! one of the pool's threads, so it works on its share of a job instead of
//! handing the whole job over and sleeping until it is done.

use rayon::prelude::*;
use std::sync::{Once, OnceLock};

/// Builds rayon's global pool with the calling thread as one of its
/// threads (`ThreadPoolBuilder::use_current_thread`), once per process and
/// only if nothing has built the global pool yet, the caller is the
/// process's main thread (Linux) outside any pool, and the pool would have
/// at least two threads (`RAYON_NUM_THREADS`, else the logical CPUs, as
/// rayon counts them). Returns whether this call built it. Every parallel
/// section on the global pool calls it first (through
/// [`global_pool_usable`]), so the pool is still built lazily, at the
/// first parallel job, with the thread count of that moment.
///
/// Why: a job from a thread outside the pool is queued for the workers
/// while the caller sleeps on a latch, and every such hand-off is a
/// wake-up each way (on a virtual machine, of an idle vCPU too): on the
/// race-car update's two parallel sections, two threads that way were no
/// faster than one (BENCHMARKS.md). With the caller in the pool only the
/// other workers are woken; results are the same, since jobs cut their
/// work at boundaries that do not depend on the threads.
/// Other threads' jobs are run by the other workers as before, and a child
/// that the main thread forks has a main thread that runs its jobs itself
/// (the child has none of the pool's workers).
fn adopt_main_thread() -> bool {
    static ONCE: Once = Once::new();
    if ONCE.is_completed() || rayon::current_thread_index().is_some() || !is_main_thread() {
        return false;
    }
    let mut built = false;
    ONCE.call_once(|| {
        let threads = std::env::var("RAYON_NUM_THREADS")
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .filter(|&n| n > 0)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        if threads < 2 {
            return;
        }
        built = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .use_current_thread()
            .build_global()
            .is_ok();
    });
    built
}

/// Whether a parallel section may run on rayon's global pool from this
/// thread (else it runs in the caller, with the same results): first
/// `adopt_main_thread` (which builds the pool with the main thread as one
/// of its threads), then `false` only for a caller outside every pool in a
/// process forked after the global pool's first use. Such a child has
/// none of the pool's threads, and a job queued for them would wait for
/// ever; a worker (the adopted main thread included) runs its own jobs.
/// Every parallel section on the global pool asks it first.
pub fn global_pool_usable() -> bool {
    static FIRST_USE_PID: OnceLock<u32> = OnceLock::new();
    adopt_main_thread();
    let pid = std::process::id();
    let first_use = *FIRST_USE_PID.get_or_init(|| pid);
    rayon::current_thread_index().is_some() || first_use == pid
}

/// Whether the caller is the process's main thread (its thread id is the
/// process id); `false` where that can not be told.
fn is_main_thread() -> bool {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: both calls only read the caller's ids.
        unsafe { libc::gettid() == libc::getpid() }
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

/// Below this many elementary operations (roughly nanoseconds of work) a job
/// runs in the calling thread.
pub const PARALLEL_MIN_WORK: usize = 200_000;

/// Whether a job of `n_items` items of `work_per_item` operations each is
/// worth spreading over the current rayon pool.
pub fn worth_parallel(n_items: usize, work_per_item: usize) -> bool {
    if n_items < 2 || n_items.saturating_mul(work_per_item) < PARALLEL_MIN_WORK {
        return false;
    }
    global_pool_usable() && rayon::current_num_threads() > 1
}

/// `[f(0), ..., f(n_items - 1)]`, in parallel over the current pool when
/// [`worth_parallel`], else in order in the calling thread.
pub fn map_items<T, F>(n_items: usize, work_per_item: usize, f: F) -> Vec<T>
where
    T: Send,
    F: Fn(usize) -> T + Sync + Send,
{
    if worth_parallel(n_items, work_per_item) {
        (0..n_items).into_par_iter().map(f).collect()
    } else {
        (0..n_items).map(f).collect()
    }
}

/// Like [`map_items`], with a scratch value made by `init` per worker (once
/// in the sequential case) and lent to each call of `f`. `f` must not let
/// its result depend on what an earlier item left in the scratch.
pub fn map_items_with<S, T, I, F>(n_items: usize, work_per_item: usize, init: I, f: F) -> Vec<T>
where
    T: Send,
    I: Fn() -> S + Sync + Send,
    F: Fn(&mut S, usize) -> T + Sync + Send,
{
    if worth_parallel(n_items, work_per_item) {
        (0..n_items).into_par_iter().map_init(init, f).collect()
    } else {
        let mut scratch = init();
        (0..n_items).map(|i| f(&mut scratch, i)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_item_order_at_any_thread_count() {
        let square = |i: usize| i * i;
        let want: Vec<usize> = (0..100).map(square).collect();
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            for work in [1, PARALLEL_MIN_WORK] {
                let got = pool.install(|| map_items(100, work, square));
                assert_eq!(got, want, "threads {threads}, work {work}");
                let got = pool.install(|| {
                    map_items_with(100, work, Vec::<usize>::new, |buf, i| {
                        buf.clear();
                        buf.push(i);
                        buf[0] * i
                    })
                });
                assert_eq!(got, want, "threads {threads}, work {work} (scratch)");
            }
        }
    }

    #[test]
    fn only_the_main_thread_outside_any_pool_is_adopted() {
        // A spawned thread is not the process's main thread, and a pool's
        // worker already belongs to its pool: neither builds the global pool.
        assert!(!std::thread::spawn(is_main_thread).join().expect("thread"));
        assert!(!std::thread::spawn(adopt_main_thread)
            .join()
            .expect("thread"));
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("pool");
        assert!(!two.install(adopt_main_thread));
    }

    #[test]
    fn small_jobs_and_single_thread_pools_stay_in_the_caller() {
        let single = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool");
        assert!(!single.install(|| worth_parallel(8, PARALLEL_MIN_WORK)));
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("pool");
        assert!(two.install(|| worth_parallel(8, PARALLEL_MIN_WORK)));
        assert!(!two.install(|| worth_parallel(8, 10)));
        assert!(!two.install(|| worth_parallel(1, PARALLEL_MIN_WORK * 10)));
    }
}
