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

use rayon::prelude::*;

/// Below this many elementary operations (roughly nanoseconds of work) a job
/// runs in the calling thread.
pub const PARALLEL_MIN_WORK: usize = 200_000;

/// Whether a job of `n_items` items of `work_per_item` operations each is
/// worth spreading over the current rayon pool.
pub fn worth_parallel(n_items: usize, work_per_item: usize) -> bool {
    n_items > 1
        && rayon::current_num_threads() > 1
        && n_items.saturating_mul(work_per_item) >= PARALLEL_MIN_WORK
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
