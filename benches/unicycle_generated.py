"""The unicycle planner on generated inputs nobody tuned: first plans from
random beliefs, far goals, random landmark layouts, forward-only robots facing
away from the goal, and random starts and goals across the two walls.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benches/unicycle_generated.py [--seed 0] [--cases 60]
        [--particles 1000] [--timeout 20] [--workers 1] [--json PATH] [--case CATEGORY/INDEX]
        [--settings JSON]

``--settings '{"closed_loop_search": false}'`` plans with those SqpSettings
fields instead of the defaults (to measure what a setting changes).

Every input is drawn from ``--seed`` (case i of a category from the seed, the
category and i alone: the same seed gives the same inputs whatever ``--cases``
is). Each case is the built-in ``unicycle-landmarks`` or
``unicycle-two-walls`` changed by ``Scenario.replace(toml=...)`` (every
generated number rounded, so the printed reproduction is exact), N particles
from its initial mixture (``initial_belief(N, seed=s)``), and one cold
``bp.Planner(sc).plan(belief, K)`` with the default settings. The categories:

- ``beliefs``: unicycle-landmarks, goal (6, 0), K = 30; a Gaussian mixture of
  1-3 components, each mean's position uniform within 3 m of the default start
  (0, 0), its heading uniform in (-pi, pi], a random covariance (position std
  0.05-0.6 m, heading std 0.05-1 rad, random correlations).
- ``far``: unicycle-landmarks with its own belief; the goal 5-15 m from (0, 0)
  in a random direction; K cycles through 20, 30, 60, 100.
- ``landmarks``: unicycle-landmarks with 1-4 landmarks uniform in
  [-2, 8] x [-4, 4], at least 0.5 m from the start's modes and from the goal;
  goal (6, 0), K = 30, random belief seed.
- ``forward``: unicycle-landmarks with ``control_lower`` v = 0 (no reversing);
  a random mixture within 1.5 m of (0, 0) whose headings face away from a goal
  4-10 m off in a random direction (heading = bearing to the goal + pi +- 0.6);
  K in 30, 60.
- ``walls``: unicycle-two-walls; a random mixture with every mean in
  [-2.5, 1.2] x [-2.5, 2.5] (left of the walls, >= 0.6 m from them; position
  std 0.05-0.3 m, any heading), the goal in [4.8, 8.5] x [-2.5, 2.5] (right
  of them); K in 40, 60, 100.
- ``walls-forward``: as ``walls``, with v >= 0 and every heading facing away
  from the goal (an extra: both difficulties at once).

Every plan runs in a worker process with a wall-clock ``--timeout`` (a hang
is killed and reported; so is a worker that dies, e.g. of a panic that aborts).
Per case: the status and message, SQP iterations (over every solve for
two-walls), the wall time of ``plan``, the goal error at t = K (max |.| on the
goal's components), the largest bound violation (box bounds and u_max),
non-finite numbers, and with obstacles ``collision_free`` and this script's
own check (``geometry.path_collisions`` of the MAP path, the true shapes).

Reachability, from the plan's start (the belief's MAP) without noise:
``unreachable`` when the goal is further than v_max dt K (no control sequence
gets there); ``reachable`` when an explicit control sequence does (turn on the
spot, drive straight; around the walls along the shortest global route at the
obstacles' margin, turning on the spot at its vertices), checked by simulating
it (goal to 1e-9, bounds, no collision); else ``undetermined``.

A failure is: an exception other than a ValueError, a ValueError on a
``reachable`` input, a hang, a dead worker, a non-finite number, a ``solved``
plan that misses the goal (> 1e-6), violates a bound (> 1e-9) or crosses an
obstacle (by either check), a bound violated by any returned plan, the two
collision checks disagreeing, or a plan not solved on a ``reachable`` or
``undetermined`` input. An ``unreachable`` input that is not solved is
expected (listed with how it ended, not counted as a failure).

The script prints a table per category and, for every failure, a one-line
reproduction, grouped by status and message (digits masked). ``--case
walls/7`` reruns one case in this process and prints its PlanResult.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import multiprocessing as mp
import os
import re
import sys
import time
from collections import Counter, defaultdict
from multiprocessing.connection import wait

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

LANDMARKS = "unicycle-landmarks"
WALLS = "unicycle-two-walls"
CATEGORIES = ["beliefs", "far", "landmarks", "forward", "walls", "walls-forward"]
GOAL_TOL = 1e-6
BOUND_TOL = 1e-9
PI = math.pi


# ---------------------------------------------------------------- generation


def _r(x, digits: int = 4):
    """Rounded (to a float or nested lists of floats), so the printed reproduction is exact."""
    a = np.round(np.asarray(x, dtype=float), digits)
    return a.tolist()


def _wrap(a: float) -> float:
    return (a + PI) % (2 * PI) - PI


def _covariance(rng, pos_std: tuple[float, float], head_std: tuple[float, float]) -> list:
    """A random SPD 3 x 3 covariance on (x, y, heading), rounded, well conditioned enough to stay PSD."""
    while True:
        s = np.array([rng.uniform(*pos_std), rng.uniform(*pos_std), rng.uniform(*head_std)])
        m = rng.normal(size=(3, 3))
        m = m @ m.T + 0.5 * np.eye(3)
        d = 1.0 / np.sqrt(np.diag(m))
        corr = d[:, None] * m * d[None, :]
        c = np.array(_r(s[:, None] * corr * s[None, :], 6))
        c = (c + c.T) / 2
        if np.linalg.eigvalsh(c).min() > 1e-3 * s.min() ** 2:
            return np.round(c, 6).tolist()


def _mixture(rng, centre, radius, pos_std, head_std, heading=None, box=None) -> list:
    """1-3 components: means uniform in a disc (or ``box``), headings uniform or from ``heading(mean)``."""
    k = int(rng.integers(1, 4))
    w = rng.dirichlet(np.ones(k)) * 0.9 + 0.1 / k
    comps = []
    for i in range(k):
        if box is None:
            r, a = radius * math.sqrt(rng.uniform()), rng.uniform(-PI, PI)
            p = np.asarray(centre) + r * np.array([math.cos(a), math.sin(a)])
        else:
            p = np.array([rng.uniform(*box[0]), rng.uniform(*box[1])])
        th = rng.uniform(-PI, PI) if heading is None else heading(p, rng)
        if th <= -PI:
            th += 2 * PI
        comps.append(
            {"weight": _r(w[i]), "mean": _r([p[0], p[1], th]), "covariance": _covariance(rng, pos_std, head_std)}
        )
    return comps


def _components_toml(comps) -> dict:
    return {"extends_replace": ["initial_belief.components"], "initial_belief": {"components": comps}}


def _away(goal):
    """Headings facing away from ``goal`` (bearing to it + pi, +- 0.6 rad)."""

    def heading(p, rng):
        return _wrap(math.atan2(goal[1] - p[1], goal[0] - p[0]) + PI + rng.uniform(-0.6, 0.6))

    return heading


def generate(category: str, seed: int, i: int) -> dict:
    """Case i of a category: the scenario, its TOML changes, the belief seed and K."""
    rng = np.random.default_rng([seed, CATEGORIES.index(category), i])
    bseed = int(rng.integers(0, 2**31))
    toml: dict = {}
    if category == "beliefs":
        name, k = LANDMARKS, 30
        toml = _components_toml(_mixture(rng, (0.0, 0.0), 3.0, (0.05, 0.6), (0.05, 1.0)))
    elif category == "far":
        name, k = LANDMARKS, [20, 30, 60, 100][i % 4]
        d, a = rng.uniform(5.0, 15.0), rng.uniform(-PI, PI)
        toml = {"goal": {"state": _r([d * math.cos(a), d * math.sin(a)])}}
    elif category == "landmarks":
        name, k = LANDMARKS, 30
        avoid = [np.array([0.0, 0.4]), np.array([0.0, -0.4]), np.array([6.0, 0.0])]
        marks = []
        for _ in range(int(rng.integers(1, 5))):
            while True:
                p = np.array(_r([rng.uniform(-2.0, 8.0), rng.uniform(-4.0, 4.0)], 3))
                if all(np.linalg.norm(p - q) >= 0.5 for q in avoid):
                    break
            marks.append(p.tolist())
        toml = {"sensor": {"landmarks": marks}}
    elif category == "forward":
        name, k = LANDMARKS, [30, 60][i % 2]
        d, a = rng.uniform(4.0, 10.0), rng.uniform(-PI, PI)
        goal = _r([d * math.cos(a), d * math.sin(a)])
        comps = _mixture(rng, (0.0, 0.0), 1.5, (0.05, 0.4), (0.05, 0.5), heading=_away(goal))
        toml = {"goal": {"state": goal}, "planner": {"control_lower": [0.0, -1.0]}, **_components_toml(comps)}
    elif category in ("walls", "walls-forward"):
        name, k = WALLS, [40, 60, 100][i % 3]
        goal = _r([rng.uniform(4.8, 8.5), rng.uniform(-2.5, 2.5)])
        fwd = category == "walls-forward"
        comps = _mixture(
            rng, None, None, (0.05, 0.3), (0.05, 0.5 if fwd else 1.0),
            heading=_away(goal) if fwd else None, box=((-2.5, 1.2), (-2.5, 2.5)),
        )  # fmt: skip
        toml = {"goal": {"state": goal}, **_components_toml(comps)}
        if fwd:
            toml["planner"] = {"control_lower": [0.0, -1.5]}
    else:
        raise ValueError(f"unknown category {category!r}")
    return {
        "id": f"{category}/{i}",
        "category": category,
        "scenario": name,
        "toml": toml,
        "belief_seed": bseed,
        "horizon": k,
    }


def reproduction(case: dict, particles: int) -> str:
    return (
        f'OPENBLAS_NUM_THREADS=1 .venv/bin/python -c "import beliefplan as bp; '
        f"sc = bp.load_scenario('{case['scenario']}').replace(toml={case['toml']!r}); "
        f'print(bp.Planner(sc).plan(sc.initial_belief({particles}, seed={case["belief_seed"]}), {case["horizon"]}))"'
    )


# ---------------------------------------------------------------- reachability


def _simulate(x0, controls, dt):
    xs = [np.asarray(x0, dtype=float)]
    for v, w in controls:
        x = xs[-1]
        xs.append(np.array([x[0] + dt * v * math.cos(x[2]), x[1] + dt * v * math.sin(x[2]), x[2] + dt * w]))
    return np.array(xs)


def reachability(sc, start, k: int) -> dict:
    """``unreachable`` (further than v_max dt K), ``reachable`` (an explicit, simulated control
    sequence gets there clear of the obstacles within the bounds) or ``undetermined``."""
    from beliefplan.geometry import global_routes, path_collisions

    dt = sc.dt
    lo, hi = np.asarray(sc.control_lower), np.asarray(sc.control_upper)
    vmax, wmax = max(abs(lo[0]), abs(hi[0])), min(abs(lo[1]), abs(hi[1]))
    if sc.u_max is not None:
        vmax, wmax = min(vmax, sc.u_max), min(wmax, sc.u_max)
    goal = sc.goal[:2]
    dist = float(np.linalg.norm(goal - start[:2]))
    out = {"distance": round(dist, 4), "reach": round(vmax * dt * k, 4), "needed_steps": None}
    if dist > vmax * dt * k * (1 + 1e-12):
        return {**out, "class": "unreachable"}
    if sc.obstacles:
        try:
            routes = global_routes(
                start[:2], goal, sc.obstacles, margin=float(sc.data["obstacles"].get("margin", 0.1)), k=1
            )
            pts = routes.routes[0].points
        except ValueError:
            return {**out, "class": "undetermined"}
    else:
        pts = np.array([start[:2], goal])
    reverse, fwd_speed, rev_speed = lo[0] < 0, hi[0], -lo[0]
    controls, th = [], float(start[2])
    for j in range(len(pts) - 1):
        seg = pts[j + 1] - pts[j]
        length = float(np.linalg.norm(seg))
        if length < 1e-12:
            continue
        bearing = math.atan2(seg[1], seg[0])
        turn_f = _wrap(bearing - th)
        turn_r = _wrap(bearing + PI - th)
        backwards = reverse and rev_speed > 0 and (fwd_speed <= 0 or abs(turn_r) < abs(turn_f))
        turn = turn_r if backwards else turn_f
        speed = -rev_speed if backwards else fwd_speed
        if speed == 0:
            return {**out, "class": "undetermined"}
        nt = math.ceil(abs(turn) / (wmax * dt) - 1e-9) if abs(turn) > 1e-12 else 0
        nd = math.ceil(length / (abs(speed) * dt) - 1e-9)
        controls += [(0.0, turn / (nt * dt))] * nt
        controls += [(math.copysign(length / (nd * dt), speed), 0.0)] * nd
        th += turn
    out["needed_steps"] = len(controls)
    if len(controls) > k:
        return {**out, "class": "undetermined"}
    controls += [(0.0, 0.0)] * (k - len(controls))
    u = np.array(controls)
    xs = _simulate(start, u, dt)
    ok = np.abs(xs[-1, :2] - goal).max() <= 1e-9 and np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
    if sc.u_max is not None:
        ok = ok and np.linalg.norm(u, axis=1).max() <= sc.u_max + 1e-12
    if sc.obstacles:
        ok = ok and not path_collisions(xs[:, :2], sc.obstacles)
    return {**out, "class": "reachable" if ok else "undetermined"}


# ---------------------------------------------------------------- one case


def run_case(case: dict, particles: int, verbose: bool = False) -> dict:
    import beliefplan as bp
    from beliefplan.geometry import path_collisions

    rec = {"id": case["id"], "category": case["category"]}
    try:
        sc = bp.load_scenario(case["scenario"]).replace(toml=case["toml"])
        belief = sc.initial_belief(particles, seed=case["belief_seed"])
        start = sc.map_estimate(belief)
        rec.update(reachability(sc, start, case["horizon"]))
        planner = bp.Planner(sc, json.loads(os.environ.get("UNICYCLE_BENCH_SETTINGS", "{}")) or None)
    except Exception as e:  # the generator's fault, not the planner's
        return {**rec, "outcome": "setup_error", "error": f"{type(e).__name__}: {e}"}
    t0 = time.perf_counter()
    try:
        p = planner.plan(belief, case["horizon"])
    except ValueError as e:
        return {**rec, "outcome": "value_error", "time": time.perf_counter() - t0, "error": str(e)}
    except BaseException as e:  # a pyo3 PanicException derives from BaseException
        if isinstance(e, KeyboardInterrupt):
            raise
        return {**rec, "outcome": "exception", "time": time.perf_counter() - t0, "error": f"{type(e).__name__}: {e}"}
    seconds = time.perf_counter() - t0
    if verbose:
        print(p)
    u, xs = np.asarray(p.controls), np.asarray(p.states)
    finite = bool(np.all(np.isfinite(u)) and np.all(np.isfinite(xs)) and np.isfinite(p.cost))
    ix = list(sc.goal_indices)
    d = xs[-1, ix] - sc.goal[ix]
    for j, c in enumerate(ix):
        if c in sc.angles:
            d[j] = _wrap(d[j])
    viol = 0.0
    if sc.control_lower is not None:
        viol = max(viol, float(np.max(sc.control_lower - u)), float(np.max(u - sc.control_upper)))
    if sc.u_max is not None:
        viol = max(viol, float(np.linalg.norm(u, axis=1).max() - sc.u_max))
    own_clear = None
    if sc.obstacles and finite:
        own_clear = not path_collisions(xs[:, :2], sc.obstacles)
    return {
        **rec,
        "outcome": "plan",
        "status": p.status,
        "message": p.message,
        "iterations": int(p.iterations),
        "time": seconds,
        "goal_error": float(np.abs(d).max()) if finite else float("nan"),
        "bound_violation": max(viol, 0.0) if finite else float("nan"),
        "finite": finite,
        "collision_free": p.collision_free,
        "own_collision_free": own_clear,
        "start": np.round(start, 4).tolist(),
        # The robot parked or nearly so (|v| <= 1e-3 v_max), and sign changes of v (reversing).
        "dwell_stages": int(np.sum(np.abs(u[:, 0]) <= 1e-3 * float(np.max(np.abs(sc.control_upper)))))
        if finite
        else -1,
        "v_sign_changes": int(np.sum(np.diff(np.sign(u[np.abs(u[:, 0]) > 1e-3, 0])) != 0)) if finite else -1,
    }


def _worker(conn, particles: int) -> None:
    import beliefplan  # noqa: F401  (imported once, before the first case's clock)

    while True:
        case = conn.recv()
        if case is None:
            return
        conn.send(run_case(case, particles))


# ---------------------------------------------------------------- running


class Pool:
    """Worker processes, one case each at a time, killed and replaced on a timeout."""

    def __init__(self, workers: int, particles: int, timeout: float):
        self.ctx = mp.get_context("spawn")
        self.particles, self.timeout = particles, timeout
        self.slots = [self._start() for _ in range(workers)]

    def _start(self):
        parent, child = self.ctx.Pipe()
        proc = self.ctx.Process(target=_worker, args=(child, self.particles), daemon=True)
        proc.start()
        child.close()
        return {"proc": proc, "conn": parent, "case": None, "t0": 0.0}

    def _replace(self, i: int) -> None:
        s = self.slots[i]
        if s["proc"].is_alive():
            s["proc"].kill()
        s["proc"].join()
        s["conn"].close()
        self.slots[i] = self._start()

    def run(self, cases: list, on_done) -> None:
        todo = list(cases)
        while todo or any(s["case"] is not None for s in self.slots):
            for s in self.slots:
                if s["case"] is None and todo:
                    s["case"], s["t0"] = todo.pop(0), time.perf_counter()
                    s["conn"].send(s["case"])
            busy = [s for s in self.slots if s["case"] is not None]
            wait([s["conn"] for s in busy] + [s["proc"].sentinel for s in busy], timeout=0.5)
            for i, s in enumerate(self.slots):
                case = s["case"]
                if case is None:
                    continue
                rec = None
                if s["conn"].poll():
                    try:
                        rec = s["conn"].recv()
                    except EOFError:
                        rec = None
                if rec is not None:
                    s["case"] = None
                    on_done(case, rec)
                elif not s["proc"].is_alive():
                    on_done(case, _lost(case, "crash", f"worker died, exit code {s['proc'].exitcode}"))
                    self._replace(i)
                elif time.perf_counter() - s["t0"] > self.timeout:
                    on_done(case, _lost(case, "hang", f"no answer in {self.timeout:g} s, killed"))
                    self._replace(i)

    def close(self) -> None:
        for s in self.slots:
            with contextlib.suppress(BrokenPipeError, OSError):
                s["conn"].send(None)
            s["proc"].join(timeout=5)
            if s["proc"].is_alive():
                s["proc"].kill()
                s["proc"].join()


def _lost(case: dict, outcome: str, error: str) -> dict:
    return {"id": case["id"], "category": case["category"], "outcome": outcome, "error": error, "class": "?"}


# ---------------------------------------------------------------- judging and tables


def problems(rec: dict) -> list[str]:
    """Why a case is a failure (empty: it is not)."""
    o, cls = rec["outcome"], rec.get("class")
    if o in ("hang", "crash", "setup_error", "exception"):
        return [o]
    if o == "value_error":
        return ["ValueError on a reachable input"] if cls == "reachable" else []
    out = []
    if not rec["finite"]:
        out.append("non-finite numbers")
    if rec["bound_violation"] > BOUND_TOL:
        out.append("bound violated")
    checked = rec["collision_free"] is not None and rec["own_collision_free"] is not None
    if checked and bool(rec["collision_free"]) != bool(rec["own_collision_free"]):
        out.append("collision checks disagree")
    if rec["status"] == "solved":
        if not rec["goal_error"] <= GOAL_TOL:
            out.append("solved but misses the goal")
        if rec["collision_free"] is False or rec["own_collision_free"] is False:
            out.append("solved but collides")
    elif cls != "unreachable":
        out.append(f"not solved ({cls} input)")
    return out


def _pct(a, b) -> str:
    return "-" if b == 0 else f"{100.0 * a / b:.0f} %"


def table(recs: list) -> str:
    head = (
        "| category | cases | reachable / undet. / unreachable | solved | solved of reachable | "
        "goal err max (solved) | bound viol max | collision-free | iterations p50 / max | "
        "time p50 / p99 (ms) | ValueError | failures |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for cat in CATEGORIES:
        rs = [r for r in recs if r["category"] == cat]
        if not rs:
            continue
        plans = [r for r in rs if r["outcome"] == "plan"]
        solved = [r for r in plans if r["status"] == "solved"]
        reach = [r for r in rs if r.get("class") == "reachable"]
        reach_solved = [r for r in reach if r["outcome"] == "plan" and r["status"] == "solved"]
        cls = Counter(r.get("class") for r in rs)
        gerr = max((r["goal_error"] for r in solved), default=float("nan"))
        viol = max((r["bound_violation"] for r in plans), default=float("nan"))
        walls = [r for r in plans if r["collision_free"] is not None]
        clear = (
            "-"
            if not walls
            else _pct(sum(bool(r["collision_free"]) and bool(r["own_collision_free"]) for r in walls), len(walls))
        )
        its = np.array([r["iterations"] for r in plans]) if plans else np.array([0])
        ts = np.array([r["time"] for r in plans]) * 1e3 if plans else np.array([np.nan])
        verr = sum(r["outcome"] == "value_error" for r in rs)
        fails = sum(bool(problems(r)) for r in rs)
        lines.append(
            f"| {cat} | {len(rs)} | {cls['reachable']} / {cls['undetermined']} / {cls['unreachable']} | "
            f"{_pct(len(solved), len(rs))} | {_pct(len(reach_solved), len(reach))} | {gerr:.1e} | {viol:.1e} | {clear} | "
            f"{np.median(its):.0f} / {its.max()} | {np.median(ts):.1f} / {np.percentile(ts, 99):.1f} | {verr} | {fails} |"
        )
    return "\n".join(lines)


def _cause(rec: dict) -> str:
    if rec["outcome"] == "plan":
        msg = rec["message"] or "-"
        head = f"status {rec['status']}: {msg}"
    else:
        head = f"{rec['outcome']}: {rec.get('error', '')}"
    return re.sub(r"\d+(\.\d+)?(e[-+]?\d+)?", "#", head)[:220]


def report(recs: list, cases: dict, particles: int, seed: int) -> str:
    out = []
    groups = defaultdict(list)
    expected = defaultdict(list)
    for r in recs:
        why = problems(r)
        if why:
            groups[(", ".join(why), _cause(r))].append(r)
        elif r.get("class") == "unreachable" and not (r["outcome"] == "plan" and r["status"] == "solved"):
            expected[_cause(r)].append(r)
    n = sum(len(v) for v in groups.values())
    out.append(f"\nFailures: {n} of {len(recs)} cases, {len(groups)} groups (by what failed, then status and message)")
    for (why, cause), rs in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        out.append(f"\n## {why} -- {cause}  [{len(rs)} cases]")
        for r in sorted(rs, key=lambda r: (CATEGORIES.index(r["category"]), int(r["id"].split("/")[1]))):
            extra = ""
            if r["outcome"] == "plan":
                extra = (
                    f"its {r['iterations']}, goal err {r['goal_error']:.2e}, {r['time'] * 1e3:.0f} ms, "
                    f"parked {r['dwell_stages']}, message {r['message']!r}, "
                )
            elif r["outcome"] != "plan":
                extra = f"{r.get('error', '')!r}, "
            out.append(
                f"- {r['id']} [{r.get('class')}: dist {r.get('distance')}, reach {r.get('reach')}, "
                f"explicit steps {r.get('needed_steps')}, K {cases[r['id']]['horizon']}] {extra}"
                f"rerun: --seed {seed} --case {r['id']}"
            )
            out.append(f"    {reproduction(cases[r['id']], particles)}")
    plans = [r for r in recs if r["outcome"] == "plan" and r.get("class") == "reachable"]
    if plans:
        out.append(
            "\nReachable inputs, solved against not solved (medians; slack = K / the explicit sequence's steps):"
        )
        for label, rs in (
            ("solved", [r for r in plans if r["status"] == "solved"]),
            ("not solved", [r for r in plans if r["status"] != "solved"]),
        ):
            if not rs:
                continue
            slack = np.median([cases[r["id"]]["horizon"] / max(r["needed_steps"], 1) for r in rs])
            out.append(
                f"- {label}: {len(rs)} plans, slack {slack:.1f}, parked stages (|v| <= 1e-3) {np.median([r['dwell_stages'] for r in rs]):.0f}, "
                f"with >= 3 parked stages {_pct(sum(r['dwell_stages'] >= 3 for r in rs), len(rs))}, "
                f"v sign changes {np.median([r['v_sign_changes'] for r in rs]):.0f}"
            )
    if expected:
        out.append("\nUnreachable inputs (goal further than v_max dt K), not failures; how they ended:")
        for cause, rs in sorted(expected.items(), key=lambda kv: -len(kv[1])):
            out.append(f"- {len(rs)} x {cause}: {', '.join(r['id'] for r in rs)}")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cases", type=int, default=60, help="cases per category")
    ap.add_argument("--categories", default=",".join(CATEGORIES))
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--timeout", type=float, default=20.0, help="seconds per plan before it counts as a hang")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", help="write every case's record here")
    ap.add_argument("--case", help="rerun one case (CATEGORY/INDEX) here and print its PlanResult")
    ap.add_argument("--settings", default="{}", help="SqpSettings fields as JSON (default: the defaults)")
    args = ap.parse_args()

    os.environ["UNICYCLE_BENCH_SETTINGS"] = args.settings  # the workers inherit it
    if args.case:
        cat, idx = args.case.split("/")
        case = generate(cat, args.seed, int(idx))
        print(reproduction(case, args.particles))
        print(json.dumps(run_case(case, args.particles, verbose=True), indent=1, default=str))
        return

    cats = [c for c in args.categories.split(",") if c]
    for c in cats:
        if c not in CATEGORIES:
            ap.error(f"unknown category {c!r}; the categories are {', '.join(CATEGORIES)}")
    cases = {c["id"]: c for cat in cats for c in (generate(cat, args.seed, i) for i in range(args.cases))}
    recs = []
    t0 = time.perf_counter()

    def done(case, rec):
        recs.append(rec)
        if len(recs) % 50 == 0:
            print(f"  {len(recs)} / {len(cases)} cases, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)

    pool = Pool(args.workers, args.particles, args.timeout)
    try:
        pool.run(list(cases.values()), done)
    finally:
        pool.close()
    import beliefplan as bp

    print(
        f"benches/unicycle_generated.py --seed {args.seed} --cases {args.cases} --particles {args.particles} "
        f"--settings '{args.settings}' "
        f"(beliefplan {bp.__version__}, {len(recs)} cases in {time.perf_counter() - t0:.0f} s, {args.workers} worker(s))\n"
    )
    print(table(recs))
    print(report(recs, cases, args.particles, args.seed))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "records": recs, "cases": list(cases.values())}, f, indent=1, default=str)


if __name__ == "__main__":
    main()
