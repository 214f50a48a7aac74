"""Objects shared between threads (issue 13 item 6): a Planner, a
ParticleFilter or a ParticleBelief used from several threads at once takes
turns (locks waited for with the GIL released) instead of raising pyo3's
"Already borrowed"; results are those of the same calls made in turn."""

from __future__ import annotations

import threading

import numpy as np

import beliefplan as bp


def _in_threads(fns, timeout: float = 120.0) -> list:
    """Runs the callables in threads started together; their results (an exception fails the test)."""
    out: list = [None] * len(fns)
    errors: list = []
    barrier = threading.Barrier(len(fns))

    def body(i, f):
        barrier.wait()
        try:
            out[i] = f()
        except BaseException as e:  # surfaced below
            errors.append(e)

    threads = [threading.Thread(target=body, args=(i, f)) for i, f in enumerate(fns)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout)
        assert not t.is_alive(), "a thread hung"
    if errors:
        raise errors[0]
    return out


def test_a_shared_planner_and_belief_give_the_serial_plans():
    sc = bp.load_scenario("two-walls")
    belief = sc.initial_belief(500, seed=1)
    planner = bp.Planner(sc)
    serial = planner.plan(belief).controls
    results = _in_threads([lambda: [planner.plan(belief).controls for _ in range(3)] for _ in range(4)])
    for per_thread in results:
        for u in per_thread:
            np.testing.assert_array_equal(u, serial)


def test_a_belief_filtered_in_one_thread_and_read_in_others():
    sc = bp.load_scenario("light-dark")
    belief = sc.initial_belief(20_000, seed=2)
    reference = sc.initial_belief(20_000, seed=2)
    steps = [(np.array([0.3, -0.1]), np.array([2.0 + 0.1 * i, 0.5])) for i in range(15)]

    def filter_it():
        f = bp.ParticleFilter(sc, seed=5)
        for u, z in steps:
            f.step(belief, u, z)
        return True

    def read_it():
        planner = bp.Planner(sc)
        for _ in range(5):
            m = belief.map_estimate()
            p = belief.particles
            assert np.all(np.isfinite(m)) and p.shape == (20_000, 2)
            assert planner.plan(belief, 10).status in {"solved", "max_iterations"}
        return True

    assert all(_in_threads([filter_it, read_it, read_it]))
    f = bp.ParticleFilter(sc, seed=5)
    for u, z in steps:
        f.step(reference, u, z)
    np.testing.assert_array_equal(belief.particles, reference.particles)
    np.testing.assert_array_equal(belief.weights, reference.weights)


def test_a_shared_filter_on_two_beliefs():
    sc = bp.load_scenario("light-dark")
    f = bp.ParticleFilter(sc, seed=3)
    beliefs = [sc.initial_belief(5_000, seed=s) for s in range(2)]

    def run(b):
        for i in range(20):
            f.step(b, np.array([0.2, 0.0]), np.array([1.0 + 0.05 * i, 0.2]))
        return b.effective_sample_size()

    ess = _in_threads([lambda b=b: run(b) for b in beliefs])
    assert all(0 < e <= 5_000 for e in ess)


def test_large_plans_on_several_threads_at_once_give_the_serial_plans():
    # Beliefs above the parallel threshold: the passes of the summary and the
    # MAP are shared with rayon's helpers by callers on four threads at once.
    sc = bp.load_scenario("light-dark")
    beliefs = [sc.initial_belief(60_000, seed=s) for s in range(4)]
    serial = [bp.Planner(sc).plan(b).controls for b in beliefs]

    def plans(i):
        planner = bp.Planner(sc)
        return [planner.plan(beliefs[i]).controls for _ in range(3)]

    results = _in_threads([lambda i=i: plans(i) for i in range(4)])
    for i, per_thread in enumerate(results):
        for u in per_thread:
            np.testing.assert_array_equal(u, serial[i])
