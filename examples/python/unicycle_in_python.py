"""Your own robot from Python: the unicycle written as Python functions
(``bp.PythonDynamics``), put into the built-in ``unicycle-landmarks``
scenario with ``Scenario.replace``, planned from the same belief as the
built-in model, and timed against it.

    python examples/python/unicycle_in_python.py [repeats]
"""

import sys
import time

import numpy as np

import beliefplan as bp


def unicycle(dt: float, process_noise: np.ndarray) -> bp.PythonDynamics:
    """x' = x + dt v cos(theta), y' = y + dt v sin(theta), theta' = theta + dt omega."""

    def step(X, U):
        # Vectorised over rows: X (M, 3), U (M, 2) -> (M, 3).
        theta, v, omega = X[:, 2], U[:, 0], U[:, 1]
        return X + dt * np.column_stack([v * np.cos(theta), v * np.sin(theta), omega])

    def jacobians(x, u):
        s, c = np.sin(x[2]), np.cos(x[2])
        a = np.array([[1.0, 0.0, -dt * u[0] * s], [0.0, 1.0, dt * u[0] * c], [0.0, 0.0, 1.0]])
        b = np.array([[dt * c, 0.0], [dt * s, 0.0], [0.0, dt]])
        return a, b

    return bp.PythonDynamics(3, 2, step, jacobians, process_noise, angles=[2])


def best_plan(scenario: bp.Scenario, belief: bp.ParticleBelief, repeats: int) -> tuple[bp.PlanResult, float]:
    """The plan and the shortest of ``repeats`` wall times (seconds)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = bp.plan(scenario, belief)
        times.append(time.perf_counter() - t0)
    return result, min(times)


def main(repeats: int = 3) -> None:
    sc = bp.load_scenario("unicycle-landmarks")
    mine = sc.replace(dynamics=unicycle(sc.dt, sc.process_noise))
    belief = sc.initial_belief(seed=0)
    builtin, t_builtin = best_plan(sc, belief, repeats)
    python, t_python = best_plan(mine, belief, repeats)
    diff = float(np.abs(python.controls - builtin.controls).max())
    print(f"built-in unicycle: {builtin.status} in {builtin.iterations} iterations, {t_builtin * 1e3:.1f} ms")
    print(f"Python unicycle:   {python.status} in {python.iterations} iterations, {t_python * 1e3:.1f} ms")
    print(f"time ratio Python / built-in: {t_python / t_builtin:.1f}x")
    print(f"controls max abs difference: {diff:.2e}")
    if not (builtin.success and python.success and diff <= 1e-6):
        raise SystemExit("the plans do not agree")
    print("the plans agree")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
