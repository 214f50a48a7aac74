//! A parallel pass that the calling thread makes itself, with rayon's
//! threads joining while work is left.
//!
//! A parallel iterator started from a thread outside rayon's pool hands all
//! of its work to the pool and sleeps until it is done: a wake-up and a sleep
//! each way, 10-30 us on a loaded two-core machine, and the pool's threads
//! still spinning while the caller goes on alone. Started on a pool thread,
//! it splits the work in halves up front, so a helper that wakes late leaves
//! the caller waiting for its half. A plan's O(N) passes (the summary, the
//! MAP's binning) take 20-70 us at 1e5 particles: both costs are of their
//! size.
//!
//! [`share_chunks`] instead runs the chunks of a pass on the calling thread,
//! each claimed from one atomic counter, and asks rayon for helpers that
//! claim chunks from the same counter when they arrive. The caller never
//! waits for a helper to wake: it waits at the end only for the chunks a
//! helper is still working on (at most one each). Which thread makes which
//! chunk then depends on timing, so a pass's results must not: the callers
//! keep per-chunk results by index, or integer sums.
//!
//! A helper that wakes from sleep arrives 20-30 us after it was asked for on
//! this machine (and asking costs the caller ~9 us), as long as a whole pass
//! at 1e5 particles; so a helper, its pass done, waits [`LINGER`] for the
//! next pass posted on a board, spinning with `rayon::yield_now` (which runs
//! the pool's other pending jobs meanwhile), before it returns its thread to
//! the pool. A plan's passes follow one another within that time.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering::SeqCst};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a helper waits for the next pass after its last one.
pub const LINGER: Duration = Duration::from_micros(200);

/// A pass's work on chunk `c` with a participant's state (made on its first chunk).
type Task<'a, S> = dyn Fn(usize, &mut Option<S>) + Sync + 'a;

/// What the caller and its helpers share: the counter of claimed chunks, the
/// count of helpers at work, the task and the helpers' states.
struct Shared<S> {
    chunks: usize,
    next: AtomicUsize,
    active: AtomicUsize,
    panicked: AtomicBool,
    /// The caller's task, its lifetime erased: valid while a claim below
    /// `chunks` can succeed (the caller returns only after every claim has
    /// failed and no helper is at work).
    task: *const Task<'static, S>,
    states: Mutex<Vec<S>>,
}

// SAFETY: `task` is only called through a successful claim, while the caller
// (which owns it, and which is `Sync`) waits in `share_chunks`; the rest is
// atomics and a mutex over `S: Send`.
unsafe impl<S: Send> Send for Shared<S> {}
unsafe impl<S: Send> Sync for Shared<S> {}

impl<S> Shared<S> {
    /// Claims and makes chunks until every one is claimed.
    fn drain(&self, state: &mut Option<S>) {
        loop {
            let c = self.next.fetch_add(1, SeqCst);
            if c >= self.chunks {
                return;
            }
            // SAFETY: the claim succeeded, so the caller is still in
            // `share_chunks`, which keeps the task alive (see `task`).
            unsafe { (*self.task)(c, state) };
        }
    }

    /// Ends the claims (none succeeds after) and waits for the helpers at work.
    fn close(&self) {
        self.next.fetch_max(self.chunks, SeqCst);
        let mut spins = 0u32;
        while self.active.load(SeqCst) != 0 {
            spins += 1;
            if spins < 64 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }
}

/// A helper: counts itself at work, drains, and leaves its state.
fn help<S: Send>(shared: &Shared<S>) {
    shared.active.fetch_add(1, SeqCst);
    let mut state = None;
    if catch_unwind(AssertUnwindSafe(|| shared.drain(&mut state))).is_err() {
        shared.panicked.store(true, SeqCst);
        shared.next.fetch_max(shared.chunks, SeqCst);
    }
    if let Some(s) = state {
        shared.states.lock().unwrap_or_else(|e| e.into_inner()).push(s);
    }
    shared.active.fetch_sub(1, SeqCst);
}

/// A pass a helper can join, whatever its state's type.
trait Pass: Send + Sync {
    fn join(&self);
}

impl<S: Send> Pass for Shared<S> {
    fn join(&self) {
        help(self)
    }
}

/// The pass posted last (for lingering helpers), the count of posts, and the
/// helpers lingering.
struct Board {
    pass: Mutex<Option<Arc<dyn Pass>>>,
    posts: AtomicU64,
    lingering: AtomicUsize,
}

static BOARD: Board = Board { pass: Mutex::new(None), posts: AtomicU64::new(0), lingering: AtomicUsize::new(0) };

impl Board {
    fn slot(&self) -> std::sync::MutexGuard<'_, Option<Arc<dyn Pass>>> {
        self.pass.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Posts `pass`; returns the helpers that were lingering.
    fn post(&self, pass: Arc<dyn Pass>) -> usize {
        *self.slot() = Some(pass);
        self.posts.fetch_add(1, SeqCst);
        self.lingering.load(SeqCst)
    }

    /// Takes `pass` off the board if it is still there.
    fn unpost(&self, pass: *const ()) {
        let mut slot = self.slot();
        if slot.as_ref().is_some_and(|p| Arc::as_ptr(p) as *const () == pass) {
            *slot = None;
        }
    }

    /// Joins `first`, then each pass posted within [`LINGER`] of the last.
    fn serve(&self, first: Arc<dyn Pass>) {
        let mut pass = Some(first);
        while let Some(p) = pass.take() {
            p.join();
            drop(p);
            let seen = self.posts.load(SeqCst);
            self.lingering.fetch_add(1, SeqCst);
            let start = Instant::now();
            while start.elapsed() < LINGER {
                if self.posts.load(SeqCst) != seen {
                    pass = self.slot().clone();
                    break;
                }
                // The pool's pending jobs first, then the machine's other threads.
                if rayon::yield_now() != Some(rayon::Yield::Executed) {
                    std::thread::yield_now();
                }
            }
            self.lingering.fetch_sub(1, SeqCst);
        }
    }
}

/// Closes the claims and waits for the helpers however the caller leaves
/// (also when its own chunk panics: the helpers must not outlive the task).
struct CloseOnDrop<'a, S>(&'a Shared<S>);

impl<S> Drop for CloseOnDrop<'_, S> {
    fn drop(&mut self) {
        self.0.close();
    }
}

/// Runs `work(c, state)` for every chunk `c` in `0..chunks`, on the calling
/// thread and on the helpers (up to one fewer than the current pool's
/// threads) that join while chunks are left; each participant makes its
/// state with `init` on its first chunk. Returns the states of the
/// participants that made a chunk, the caller's first (empty for no chunks).
/// With one thread in the pool or one chunk, the caller makes them all, in
/// order.
pub fn share_chunks<S: Send + 'static>(chunks: usize, init: impl Fn() -> S + Sync, work: impl Fn(usize, &mut S) + Sync) -> Vec<S> {
    let task = |c: usize, state: &mut Option<S>| work(c, state.get_or_insert_with(&init));
    let helpers = rayon::current_num_threads().saturating_sub(1).min(chunks.saturating_sub(1));
    let mut state = None;
    if helpers == 0 {
        (0..chunks).for_each(|c| task(c, &mut state));
        return state.into_iter().collect();
    }
    let local: *const Task<'_, S> = &task;
    // SAFETY: only the lifetime changes (the same fat pointer); see `Shared::task`.
    let erased: *const Task<'static, S> = unsafe { std::mem::transmute(local) };
    let shared = Arc::new(Shared {
        chunks,
        next: AtomicUsize::new(0),
        active: AtomicUsize::new(0),
        panicked: AtomicBool::new(false),
        task: erased,
        states: Mutex::new(Vec::new()),
    });
    // Helpers lingering after an earlier pass join this one from the board;
    // the rest are asked of the pool.
    let lingering = BOARD.post(shared.clone());
    for _ in lingering.min(helpers)..helpers {
        let shared: Arc<dyn Pass> = shared.clone();
        rayon::spawn(move || BOARD.serve(shared));
    }
    {
        let _close = CloseOnDrop(&shared);
        shared.drain(&mut state);
    }
    BOARD.unpost(Arc::as_ptr(&shared) as *const ());
    assert!(!shared.panicked.load(SeqCst), "a helper of a parallel pass panicked");
    let mut states: Vec<S> = state.into_iter().collect();
    states.append(&mut shared.states.lock().unwrap_or_else(|e| e.into_inner()));
    states
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_chunk_is_made_once_whatever_the_threads() {
        for threads in [1, 2, 4] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            for chunks in [0, 1, 2, 3, 100] {
                // From outside the pool and from inside it.
                let states = pool.install(|| share_chunks(chunks, Vec::new, |c, s: &mut Vec<usize>| s.push(c)));
                let mut made: Vec<usize> = states.concat();
                made.sort_unstable();
                assert_eq!(made, (0..chunks).collect::<Vec<_>>(), "threads {threads}, chunks {chunks}");
                let outside = share_chunks(chunks, Vec::new, |c, s: &mut Vec<usize>| s.push(c));
                assert_eq!(outside.concat().len(), chunks);
            }
        }
    }

    #[test]
    fn one_thread_makes_the_chunks_in_order_on_the_calling_thread() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let (caller, states) = pool.install(|| {
            let states =
                share_chunks(5, Vec::new, |c, s: &mut Vec<(usize, std::thread::ThreadId)>| s.push((c, std::thread::current().id())));
            (std::thread::current().id(), states)
        });
        assert_eq!(states.len(), 1);
        assert_eq!(states[0].iter().map(|p| p.0).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4]);
        assert!(states[0].iter().all(|p| p.1 == caller));
    }

    #[test]
    fn the_caller_makes_chunks_itself_and_helpers_join() {
        // Slow chunks: the helper (one of two threads) arrives while chunks are left.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let (caller, states) = pool.install(|| {
            let work = |c: usize, s: &mut Vec<(usize, std::thread::ThreadId)>| {
                std::thread::sleep(std::time::Duration::from_millis(2));
                s.push((c, std::thread::current().id()));
            };
            (std::thread::current().id(), share_chunks(40, Vec::new, work))
        });
        assert!(states[0].iter().all(|p| p.1 == caller), "the caller's state first");
        assert!(!states[0].is_empty());
        assert_eq!(states.len(), 2, "a helper joined within 80 ms");
        assert!(states[1].iter().all(|p| p.1 != caller));
    }

    #[test]
    fn a_panic_in_a_chunk_reaches_the_caller() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        for bad in [0, 7, 63] {
            let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
                pool.install(|| {
                    share_chunks(
                        64,
                        || 0usize,
                        |c, s| {
                            assert!(c != bad, "chunk {c}");
                            *s += 1;
                        },
                    )
                })
            }));
            assert!(r.is_err(), "chunk {bad}");
        }
    }
}
