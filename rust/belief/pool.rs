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
//! at 1e5 particles. So for a caller outside every pool (whose helpers are
//! the global pool's threads) a helper, its pass done, waits [`LINGER`] in
//! its mailbox for the next such pass, yielding to the pool's other pending
//! jobs (`rayon::yield_now`) and to the machine's other threads, before it
//! returns its thread to the pool (and at the latest after [`SERVE_LIMIT`]).
//! A plan's passes follow one another within that time. A caller gives its
//! pass to waiting helpers and asks the pool for the rest; a helper it gave
//! the pass to is sure to come (see `Board`).
//! A caller on a pool's thread (a plan inside a parallel loop, or in
//! `ThreadPool::install`) asks that pool for helpers for its one pass, which
//! do not linger: passes of different pools never join each other.
//!
//! After `fork()` a child process's passes are made by its caller alone (the
//! pool's threads are not copied); a fork made from inside a chunk while a
//! helper is at work leaves the child waiting for that helper forever, the
//! usual limit of forking a multithreaded process.

use std::any::Any;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU8, AtomicUsize, Ordering::SeqCst};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

/// How long a helper waits for the next pass after its last one.
pub const LINGER: Duration = Duration::from_micros(200);

/// The longest a helper serves passes before it returns its thread.
pub const SERVE_LIMIT: Duration = Duration::from_millis(2);

/// A pass's work on chunk `c` with a participant's state (made on its first chunk).
type Task<'a, S> = dyn Fn(usize, &mut Option<S>) + Sync + 'a;

/// A panic's payload.
type Payload = Box<dyn Any + Send>;

/// What the caller and its helpers share: the counter of claimed chunks, the
/// count of helpers at work, the task, the helpers' states and the first
/// helper's panic.
struct Shared<S> {
    chunks: usize,
    next: AtomicUsize,
    active: AtomicUsize,
    /// The caller's task, its lifetime erased: valid while a claim below
    /// `chunks` can succeed (the caller returns only after every claim has
    /// failed and no helper is at work).
    task: *const Task<'static, S>,
    states: Mutex<Vec<S>>,
    panic: Mutex<Option<Payload>>,
}

// SAFETY: `task` is only called through a successful claim, while the caller
// (which owns it, and which is `Sync`) waits in `share_chunks`; the rest is
// atomics and mutexes over `S: Send` and a `Send` payload.
unsafe impl<S: Send> Send for Shared<S> {}
unsafe impl<S: Send> Sync for Shared<S> {}

/// A mutex's guard, whether or not a holder panicked.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl<S> Shared<S> {
    /// Claims and makes chunks until every one is claimed.
    fn drain(&self, state: &mut Option<S>) {
        loop {
            // The counter never passes `chunks` (an increment past it could
            // wrap at usize::MAX and let a late claim succeed).
            let Ok(c) = self.next.fetch_update(SeqCst, SeqCst, |n| (n < self.chunks).then_some(n + 1)) else {
                return;
            };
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

/// Counts a helper out of `active` however it leaves (also when dropping a
/// panic's payload panics).
struct LeaveOnDrop<'a>(&'a AtomicUsize);

impl Drop for LeaveOnDrop<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, SeqCst);
    }
}

/// A helper: counts itself at work, drains, and leaves its state (or the
/// first panic's payload, after which no claim succeeds).
fn help<S: Send>(shared: &Shared<S>) {
    shared.active.fetch_add(1, SeqCst);
    let _leave = LeaveOnDrop(&shared.active);
    let mut state = None;
    if let Err(payload) = catch_unwind(AssertUnwindSafe(|| shared.drain(&mut state))) {
        shared.next.fetch_max(shared.chunks, SeqCst);
        lock(&shared.panic).get_or_insert(payload);
    }
    if let Some(s) = state {
        lock(&shared.states).push(s);
    }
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

/// A lingering helper's mailbox: its state and the pass it is given.
struct Mailbox {
    state: AtomicU8,
    pass: Mutex<Option<Arc<dyn Pass>>>,
}

/// Not lingering (working, running another job, or gone).
const IDLE: u8 = 0;
/// Lingering: a caller may give it a pass.
const WAITING: u8 = 1;
/// A caller is putting a pass in (the helper waits for it).
const GIVING: u8 = 2;
/// A pass is in: the helper must join it.
const GIVEN: u8 = 3;

/// The global pool's lingering helpers, one mailbox per pool thread (a
/// helper uses its thread's). A caller outside every pool takes waiting
/// helpers by their mailbox's state, so a helper it counts on is sure to
/// come: a helper leaves only by turning its own mailbox from waiting to
/// idle, which fails once a caller has taken it. Callers on several threads
/// at once each get their own helpers.
struct Board {
    boxes: OnceLock<Box<[Mailbox]>>,
}

static BOARD: Board = Board { boxes: OnceLock::new() };

impl Board {
    /// The mailboxes, one per thread of the global pool.
    fn boxes(&self) -> &[Mailbox] {
        self.boxes.get_or_init(|| {
            let n = rayon::current_num_threads();
            (0..n).map(|_| Mailbox { state: AtomicU8::new(IDLE), pass: Mutex::new(None) }).collect()
        })
    }

    /// Gives `pass` to up to `wanted` lingering helpers; returns how many took it.
    fn give(&self, pass: &Arc<dyn Pass>, wanted: usize) -> usize {
        let mut given = 0;
        for b in self.boxes() {
            if given == wanted {
                break;
            }
            if b.state.compare_exchange(WAITING, GIVING, SeqCst, SeqCst).is_ok() {
                *lock(&b.pass) = Some(Arc::clone(pass));
                b.state.store(GIVEN, SeqCst);
                given += 1;
            }
        }
        given
    }

    /// Joins `first`, then each pass given within [`LINGER`] of the last,
    /// for at most [`SERVE_LIMIT`].
    fn serve(&self, first: Arc<dyn Pass>) {
        thread_local! {
            /// True while this thread serves (its mailbox in use).
            static SERVING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
        }
        /// Clears `SERVING` however `serve` leaves.
        struct Served;
        impl Drop for Served {
            fn drop(&mut self) {
                SERVING.with(|s| s.set(false));
            }
        }
        // A serve job run from an outer one's `rayon::yield_now` joins its pass
        // and returns: lingering there too would nest without bound.
        #[cfg(test)]
        let _depth = tests::Depth::enter();
        if SERVING.with(|s| s.replace(true)) {
            first.join();
            return;
        }
        let _served = Served;
        let begun = Instant::now();
        let mailbox = rayon::current_thread_index().and_then(|i| self.boxes().get(i));
        let mut pass = Some(first);
        while let Some(p) = pass.take() {
            p.join();
            drop(p);
            let Some(b) = mailbox else { return };
            if begun.elapsed() >= SERVE_LIMIT {
                return;
            }
            pass = Self::linger(b);
        }
    }

    /// Waits [`LINGER`] in `b` for a pass; returns the one given.
    fn linger(b: &Mailbox) -> Option<Arc<dyn Pass>> {
        // The mailbox is idle here: its last pass was taken out, and a caller
        // only gives to a waiting one.
        b.state.store(WAITING, SeqCst);
        let start = Instant::now();
        loop {
            let leave = start.elapsed() >= LINGER;
            // Stop waiting (to leave, or to run one of the pool's pending jobs,
            // during which this helper cannot answer); fails once a caller took it.
            if b.state.compare_exchange(WAITING, IDLE, SeqCst, SeqCst).is_err() {
                // The caller is putting the pass in (one store away).
                while b.state.load(SeqCst) != GIVEN {
                    std::thread::yield_now();
                }
                let pass = lock(&b.pass).take();
                b.state.store(IDLE, SeqCst);
                return pass;
            }
            if leave {
                return None;
            }
            let ran = rayon::yield_now() == Some(rayon::Yield::Executed);
            if !ran {
                std::thread::yield_now();
            }
            // A job run above may have lingered here too, and left it idle.
            b.state.store(WAITING, SeqCst);
        }
    }
}

/// Closes the claims and waits for the helpers however the caller leaves
/// (also when its own chunk panics: the helpers must not outlive the task).
struct CloseOnDrop<'a, S: Send + 'static>(&'a Arc<Shared<S>>);

impl<S: Send + 'static> Drop for CloseOnDrop<'_, S> {
    fn drop(&mut self) {
        self.0.close();
    }
}

/// Runs `work(c, state)` for every chunk `c` in `0..chunks`, on the calling
/// thread and on the helpers (up to one fewer than the current pool's
/// threads) that join while chunks are left; each participant makes its
/// state with `init` on its first chunk. Returns the states of the
/// participants that made a chunk, the caller's first when it made one
/// (empty for no chunks). With one thread in the pool or one chunk, the
/// caller makes them all, in order. A panic in a chunk reaches the caller
/// (a helper's with its payload) once no chunk is being made.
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
        task: erased,
        states: Mutex::new(Vec::new()),
        panic: Mutex::new(None),
    });
    {
        let _close = CloseOnDrop(&shared);
        if rayon::current_thread_index().is_none() {
            // Helpers lingering after an earlier pass are given this one;
            // the rest are asked of the global pool, and linger after.
            let pass: Arc<dyn Pass> = shared.clone();
            for _ in BOARD.give(&pass, helpers)..helpers {
                let pass = Arc::clone(&pass);
                rayon::spawn(move || BOARD.serve(pass));
            }
        } else {
            // On a pool's thread: that pool's helpers, for this pass alone.
            for _ in 0..helpers {
                let shared = Arc::clone(&shared);
                rayon::spawn(move || help(&*shared));
            }
        }
        shared.drain(&mut state);
    }
    if let Some(payload) = lock(&shared.panic).take() {
        resume_unwind(payload);
    }
    let mut states: Vec<S> = state.into_iter().collect();
    states.append(&mut lock(&shared.states));
    states
}

/// `f(c, state)` for every chunk `c` in `0..chunks`, shared as by
/// [`share_chunks`] (each participant's state made with `init`); the results
/// in chunk order, whichever thread made them.
pub fn map_chunks<S: Send + 'static, R: Send + 'static>(
    chunks: usize,
    init: impl Fn() -> S + Sync,
    f: impl Fn(usize, &mut S) -> R + Sync,
) -> Vec<R> {
    let states = share_chunks(chunks, || (init(), Vec::new()), |c, (s, out): &mut (S, Vec<(usize, R)>)| out.push((c, f(c, s))));
    let mut made: Vec<(usize, R)> = states.into_iter().flat_map(|s| s.1).collect();
    made.sort_unstable_by_key(|m| m.0);
    debug_assert!(made.iter().enumerate().all(|(i, m)| m.0 == i));
    made.into_iter().map(|m| m.1).collect()
}

/// Chunk `c` of `data` in pieces of `size` (the last one shorter).
pub fn piece<T>(data: &[T], size: usize, c: usize) -> &[T] {
    let start = c.saturating_mul(size).min(data.len());
    &data[start..start + size.min(data.len() - start)]
}

/// A mutable slice in pieces of `size` (the last one shorter) that the
/// participants of a pass take by index, each piece once: the mutable
/// counterpart of [`piece`] for [`share_chunks`] and [`map_chunks`].
pub struct ChunksMut<'a, T> {
    ptr: *mut T,
    len: usize,
    size: usize,
    taken: Vec<std::sync::atomic::AtomicBool>,
    _borrow: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: the pieces are disjoint and each is handed out once (`take`), so
// sharing the splitter hands each `&mut` piece to one thread.
unsafe impl<T: Send> Sync for ChunksMut<'_, T> {}

impl<'a, T> ChunksMut<'a, T> {
    /// `data` in pieces of `size` (> 0).
    pub fn new(data: &'a mut [T], size: usize) -> Self {
        assert!(size > 0, "pieces of size 0");
        let taken = (0..data.len().div_ceil(size)).map(|_| std::sync::atomic::AtomicBool::new(false)).collect();
        Self { ptr: data.as_mut_ptr(), len: data.len(), size, taken, _borrow: std::marker::PhantomData }
    }

    /// The number of pieces.
    pub fn count(&self) -> usize {
        self.taken.len()
    }

    /// Piece `c`, mutably. Panics if `c` is out of range or was taken before.
    pub fn take(&self, c: usize) -> &'a mut [T] {
        assert!(c < self.count(), "piece {c} of {}", self.count());
        assert!(!self.taken[c].swap(true, SeqCst), "piece {c} taken twice");
        let start = c * self.size;
        let end = start + self.size.min(self.len - start);
        // SAFETY: in bounds; piece `c` is disjoint from every other piece and
        // was not handed out before, and `data` stays borrowed for 'a.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(start), end - start) }
    }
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

    /// Who made which chunk.
    type Made = Vec<(usize, std::thread::ThreadId)>;

    /// A chunk's work that makes the caller and a helper meet without timing:
    /// the caller's chunk waits until a helper has started one and a helper's
    /// chunk until the caller has (each at most 10 s, so a pass no helper
    /// joins fails the test instead of hanging it).
    fn meets(caller: std::thread::ThreadId, flags: &[AtomicUsize; 2]) -> impl Fn(usize, &mut Made) + Sync + '_ {
        move |c, s| {
            let me = std::thread::current().id();
            let (mine, theirs) = if me == caller { (0, 1) } else { (1, 0) };
            flags[mine].store(1, SeqCst);
            let start = Instant::now();
            while flags[theirs].load(SeqCst) == 0 && start.elapsed() < Duration::from_secs(10) {
                std::thread::sleep(Duration::from_micros(50));
            }
            s.push((c, me));
        }
    }

    #[test]
    fn the_caller_makes_chunks_itself_and_helpers_join() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let (caller, states) = pool.install(|| {
            let caller = std::thread::current().id();
            let flags = [AtomicUsize::new(0), AtomicUsize::new(0)];
            (caller, share_chunks(40, Vec::new, meets(caller, &flags)))
        });
        assert!(states[0].iter().all(|p| p.1 == caller), "the caller's state first");
        assert!(!states[0].is_empty());
        assert_eq!(states.len(), 2, "the pool's other thread joined");
        assert!(states[1].iter().all(|p| p.1 != caller));
    }

    #[test]
    fn from_outside_the_pools_the_global_pools_helpers_join() {
        if rayon::current_num_threads() < 2 {
            return;
        }
        let caller = std::thread::current().id();
        for _ in 0..3 {
            let flags = [AtomicUsize::new(0), AtomicUsize::new(0)];
            let states = share_chunks(40, Vec::new, meets(caller, &flags));
            let mut made: Vec<usize> = states.iter().flatten().map(|p| p.0).collect();
            made.sort_unstable();
            assert_eq!(made, (0..40).collect::<Vec<_>>());
            assert!(states[0].iter().all(|p| p.1 == caller) && !states[0].is_empty());
            assert!(states.len() >= 2, "a helper joined");
        }
    }

    #[test]
    fn callers_on_several_threads_at_once_each_get_a_helper() {
        if rayon::current_num_threads() < 2 {
            return;
        }
        std::thread::scope(|scope| {
            for _ in 0..4 {
                scope.spawn(|| {
                    let caller = std::thread::current().id();
                    for _ in 0..3 {
                        let flags = [AtomicUsize::new(0), AtomicUsize::new(0)];
                        let states = share_chunks(20, Vec::new, meets(caller, &flags));
                        assert_eq!(states.iter().map(Vec::len).sum::<usize>(), 20);
                        assert!(states.len() >= 2, "a helper joined");
                    }
                });
            }
        });
    }

    #[test]
    fn many_short_passes_at_once_make_every_chunk_once() {
        // Helpers given passes while others linger, leave or run other jobs.
        std::thread::scope(|scope| {
            for t in 0..4 {
                scope.spawn(move || {
                    for pass in 0..300 {
                        let chunks = 1 + (t * 7 + pass) % 9;
                        let states = share_chunks(chunks, Vec::new, |c, s: &mut Vec<usize>| s.push(c));
                        let mut made = states.concat();
                        made.sort_unstable();
                        assert_eq!(made, (0..chunks).collect::<Vec<_>>());
                    }
                });
            }
        });
    }

    #[test]
    fn map_chunks_returns_the_results_in_chunk_order_and_pieces_are_disjoint() {
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut data: Vec<usize> = vec![0; 1000];
            let src: Vec<usize> = (0..1000).collect();
            let pieces = ChunksMut::new(&mut data, 64);
            assert_eq!(pieces.count(), 16);
            let sums = pool.install(|| {
                map_chunks(
                    pieces.count(),
                    || (),
                    |c, _| {
                        let out = pieces.take(c);
                        out.copy_from_slice(piece(&src, 64, c));
                        out.iter().sum::<usize>()
                    },
                )
            });
            let expected: Vec<usize> = (0..16).map(|c| piece(&src, 64, c).iter().sum()).collect();
            assert_eq!(sums, expected, "threads {threads}");
            assert_eq!(data, src);
        }
        assert_eq!(piece(&[1, 2, 3], 2, 1), &[3]);
        assert!(piece(&[1, 2, 3], 2, 5).is_empty());
    }

    #[test]
    fn a_piece_is_handed_out_once() {
        let mut data = vec![0.0; 10];
        let pieces = ChunksMut::new(&mut data, 4);
        assert_eq!(pieces.take(2).len(), 2);
        let again = std::panic::catch_unwind(AssertUnwindSafe(|| pieces.take(2).len()));
        assert!(again.is_err());
        assert!(std::panic::catch_unwind(AssertUnwindSafe(|| pieces.take(3).len())).is_err());
    }

    thread_local! {
        static DEPTH: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
    }
    /// The deepest nesting of `Board::serve` frames seen on any thread.
    pub(super) static MAX_DEPTH: AtomicUsize = AtomicUsize::new(0);

    /// Counts a `serve` frame on this thread while it lives.
    pub(super) struct Depth;

    impl Depth {
        pub(super) fn enter() -> Depth {
            let d = DEPTH.with(|d| {
                d.set(d.get() + 1);
                d.get()
            });
            MAX_DEPTH.fetch_max(d, SeqCst);
            Depth
        }
    }

    impl Drop for Depth {
        fn drop(&mut self) {
            DEPTH.with(|d| d.set(d.get() - 1));
        }
    }

    #[test]
    fn a_serve_job_run_inside_another_joins_and_returns() {
        // Outside callers making short passes with gaps: helpers linger, run
        // other callers' serve jobs from `yield_now`, and must return from them.
        if rayon::current_num_threads() < 2 {
            return;
        }
        let start = Instant::now();
        std::thread::scope(|scope| {
            for t in 0..3u64 {
                scope.spawn(move || {
                    let mut k = 0u64;
                    while start.elapsed() < Duration::from_millis(800) {
                        let states = share_chunks(
                            8,
                            || 0usize,
                            |_, s| {
                                std::hint::black_box((0..300).sum::<u64>());
                                *s += 1
                            },
                        );
                        assert_eq!(states.iter().sum::<usize>(), 8);
                        k += 1;
                        if (k + t).is_multiple_of(2) {
                            std::thread::sleep(Duration::from_micros(30));
                        }
                    }
                });
            }
        });
        // A serve run inside another returns without lingering, so nothing
        // runs inside it from a yield of its own: two frames at most.
        assert!(MAX_DEPTH.load(SeqCst) <= 2, "serve nested {} deep", MAX_DEPTH.load(SeqCst));
    }

    #[test]
    fn a_claim_never_wraps_the_counter() {
        // usize::MAX chunks, the first panicking: the counter stops at the
        // end, so no helper that comes late makes a chunk.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
        let calls = Arc::new(AtomicUsize::new(0));
        for _ in 0..50 {
            let before = calls.load(SeqCst);
            let c2 = Arc::clone(&calls);
            let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
                pool.install(|| {
                    share_chunks(
                        usize::MAX,
                        || (),
                        move |_, _| {
                            c2.fetch_add(1, SeqCst);
                            panic!("stop")
                        },
                    )
                })
            }));
            assert!(r.is_err());
            let at_return = calls.load(SeqCst);
            std::thread::sleep(Duration::from_millis(2));
            assert_eq!(calls.load(SeqCst), at_return, "a chunk made after the caller returned");
            assert!(at_return - before <= 4, "each participant makes at most one panicking chunk");
        }
    }

    #[test]
    fn a_panic_in_a_chunk_reaches_the_caller_with_its_message() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        for bad in [0, 7, 63] {
            let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
                pool.install(|| {
                    share_chunks(
                        64,
                        || 0usize,
                        |c, s| {
                            std::thread::sleep(std::time::Duration::from_micros(200));
                            assert!(c != bad, "chunk {c} is bad");
                            *s += 1;
                        },
                    )
                })
            }));
            let payload = r.expect_err("the panic reaches the caller");
            let message = payload.downcast_ref::<String>().cloned().unwrap_or_default();
            assert_eq!(message, format!("chunk {bad} is bad"));
        }
    }
}
