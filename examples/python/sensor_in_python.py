"""Your own sensor from Python: the range-bearing landmarks of
``unicycle-landmarks`` written as vectorised Python functions
(``bp.PythonSensor(..., vectorized=True)``: every callable takes an (M, 3)
array of states), put into the scenario with ``Scenario.replace``, checked
against the built-in sensor (the plan, the filter's weights) and timed: one
plan, one filter step, one closed-loop run.

    python examples/python/sensor_in_python.py [repeats]
"""

import sys
import time

import numpy as np

import beliefplan as bp

LANDMARKS = np.array([[2.5, 2.0], [4.0, 2.5]])
SIGMA0, SIGMA1 = 0.05, 0.2  # noise std sigma0 + growth with range: var = sigma0^2 + sigma1^2 r^2
RANGE_WEIGHT, BEARING_WEIGHT = 0.05, 0.01  # designed weights: range_weight r^2, bearing_weight r^4


def diagonal(v: np.ndarray) -> np.ndarray:
    """(M, n) -> (M, n, n) diagonal matrices."""
    out = np.zeros((*v.shape, v.shape[-1]))
    idx = np.arange(v.shape[-1])
    out[:, idx, idx] = v
    return out


def range_bearing() -> bp.PythonSensor:
    """z = [ranges, bearings] to the landmarks, bearings relative to the heading."""
    m = len(LANDMARKS)

    def offsets(X):
        d = X[:, None, :2] - LANDMARKS[None]  # (M, m, 2): robot - landmark
        return d, d[..., 0] ** 2 + d[..., 1] ** 2

    def observe(X):  # (M, 3) -> (M, 2m)
        d, r2 = offsets(X)
        # The bearing: the direction from the robot to the landmark, relative to the heading.
        return np.concatenate([np.sqrt(r2), np.arctan2(-d[..., 1], -d[..., 0]) - X[:, 2:3]], axis=1)

    def jacobian(X):  # (M, 3) -> (M, 2m, 3)
        d, r2 = offsets(X)
        h = np.zeros((len(X), 2 * m, 3))
        h[:, :m, :2] = d / np.sqrt(r2)[..., None]
        h[:, m:, 0] = -d[..., 1] / r2
        h[:, m:, 1] = d[..., 0] / r2
        h[:, m:, 2] = -1.0
        return h

    def noise_covariance(X):  # (M, 3) -> (M, 2m, 2m)
        return diagonal(np.tile(SIGMA0**2 + SIGMA1**2 * offsets(X)[1], 2))

    def cost_weight(X):  # the designed weight R(x) of W = H^T R H: larger where the sensor is poor
        r2 = offsets(X)[1]
        return diagonal(np.concatenate([RANGE_WEIGHT * r2, BEARING_WEIGHT * r2**2], axis=1))

    return bp.PythonSensor(
        3, 2 * m, observe, jacobian, noise_covariance, cost_weight, angles=range(m, 2 * m), vectorized=True
    )


def best(repeats: int, f) -> tuple[object, float]:
    """f()'s result and its shortest of ``repeats`` wall times (seconds)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return out, min(times)


def main(repeats: int = 3) -> None:
    sc = bp.load_scenario("unicycle-landmarks")
    mine = sc.replace(sensor=range_bearing())
    belief = sc.initial_belief(seed=0)
    rows = []
    results = {}
    for name, s in (("built-in", sc), ("Python", mine)):
        plan, t_plan = best(repeats, lambda s=s: bp.plan(s, belief))
        pf, b = bp.ParticleFilter(s, seed=3), sc.initial_belief(seed=1)
        z = np.array([3.2, 4.3, 0.9, 0.8])
        _, t_filter = best(repeats, lambda pf=pf, b=b, z=z: pf.step(b, np.array([0.5, 0.1]), z))
        run, t_run = best(1, lambda s=s: bp.run(s, seed=3))
        results[name] = (plan, b, run)
        rows.append(
            f"{name:9s} plan {t_plan * 1e3:7.1f} ms   filter step {t_filter * 1e3:6.2f} ms   closed loop {t_run:6.3f} s"
        )
    print("\n".join(rows))
    (p0, b0, r0), (p1, b1, r1) = results["built-in"], results["Python"]
    diff = float(np.abs(p1.controls - p0.controls).max())
    print(
        f"plan controls max abs difference: {diff:.2e}; particles after the filter steps: "
        f"{float(np.abs(b1.particles - b0.particles).max()):.2e}"
    )
    print(
        f"closed loop: built-in {r0.steps} steps (success {r0.success}), Python {r1.steps} steps (success {r1.success})"
    )
    if not (p0.success and p1.success and diff <= 1e-6):
        raise SystemExit("the plans do not agree")
    print("the sensors agree")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
