//! One entry into the thread pool for a plan's O(N) passes.
//!
//! A parallel pass started from a thread outside rayon's pool hands its work
//! to the pool's threads and sleeps until they are done: a wake-up and a
//! sleep each way, 10-30 us a pass on a loaded two-core machine, and the
//! pool's threads still spinning while the caller goes on alone (three
//! threads on two cores). A plan of a large belief makes two or more such
//! passes (the summary, the MAP's binning) and then its SQP, so it enters the
//! pool once, for all of them, and runs the SQP on the thread that made the
//! passes. The passes' sums are fixed chunk by chunk: the same bits on any
//! thread.

use super::summary::PARALLEL_MIN;

/// `f()`, run on one of rayon's threads when `particles` is large enough for
/// the parallel passes (at least [`PARALLEL_MIN`]), the pool has more than
/// one thread and the caller is not already one of them; on the caller
/// otherwise (a small belief pays no hand-over).
pub fn in_pool_for_large<R: Send>(particles: usize, f: impl FnOnce() -> R + Send) -> R {
    if particles >= PARALLEL_MIN && rayon::current_num_threads() > 1 && rayon::current_thread_index().is_none() {
        rayon::scope(|_| f())
    } else {
        f()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_work_runs_on_a_pool_thread_and_small_work_on_the_caller() {
        let threads = rayon::current_num_threads();
        let small = in_pool_for_large(PARALLEL_MIN - 1, rayon::current_thread_index);
        assert_eq!(small, None);
        let large = in_pool_for_large(PARALLEL_MIN, rayon::current_thread_index);
        assert_eq!(large.is_some(), threads > 1);
        // Already on a pool thread: no second hand-over.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let (outer, inner) = pool.install(|| (rayon::current_thread_index(), in_pool_for_large(PARALLEL_MIN, rayon::current_thread_index)));
        assert_eq!(outer, inner);
    }
}
