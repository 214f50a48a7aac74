"""Issue 10's benchmark on generated maps: first plans (ours, ours from the paper's start, CasADi + IPOPT) and the closed loop, in one run.

    .venv/bin/python benches/maps.py [--maps 50] [--beliefs 2] [--particles 1000] [--horizon 40]
        [--closed-loop-maps 20] [--runs 10] [--peer ipopt|none] [--peer-maps M] [--max-iter 3000]
        [--covariance-scale 16] [--json PATH] [--quick]

Maps: ``beliefplan.scenarios.random_map(seed, horizon=K, covariance_scale=s)``, seeds 0..maps-1
(10 x 10, 5-8 rectangles and a convex polygon, range beacons, the goal behind the obstacles, a
free route guaranteed; u_max 0.5). For every map and initial-belief seed 0..beliefs-1 (N
particles), one first plan by each of

1. ours, ``bp.plan`` with the default settings (the global routes when the convex start's plan
   is not solved and clear);
2. ours with ``global_routes = 0``: the paper's start (the convex plan, then the continuation);
3. the peer, CasADi + IPOPT on the identical problem, on the first ``--peer-maps`` maps: the
   penalty form (the obstacles as the same penalty terms in the objective as ours, no collision
   constraints; benches/ipopt_maps.py's ``CasadiModel``, lifted variables, the berth's spread
   along the controls, so its objective is ``bp.evaluate_cost``) from the straight line
   u_t = B^+ (goal - x_0) / K. Before IPOPT's timing its objective is checked against
   ``bp.evaluate_cost`` at the straight line and at our plan, afterwards at its solution (relative
   difference above ``ipopt_maps.CHECK_TOLERANCE`` stops the run). The model's build (CasADi graph
   and ``nlpsol``, once per map) is reported apart from IPOPT's solve times.

Every method's plan gets the same test (benches/ipopt_maps.py's ``_record``): solved (ours:
status ``solved``; IPOPT: ``Solve_Succeeded``), collision-free (every segment of the MAP path
clear of the true shapes, ``beliefplan.geometry.path_collisions``, the core's exact check) and
success = both; for ours it is checked to agree with ``PlanResult.success``. Times are wall
times around ``bp.plan`` and around IPOPT's solve. The speed ratio is IPOPT's median time over
each row's median time on the same plans (the peer's maps x beliefs) of this run.

Closed loop: ``bp.evaluate`` (belief policy, shrinking horizon, N particles, run seeds
``run_seed(0, i)``) on maps 0..closed-loop-maps-1, ``--runs`` runs each, as
benches/closed_loop_maps.py; success, runs whose *true* path touched an obstacle, the plans'
times, the wall time. Everything but the times is deterministic per seed.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import beliefplan as bp
import first_plans
import ipopt_maps
from beliefplan.evaluation import default_executor, terminate_workers, to_jsonable
from beliefplan.scenarios import random_map

OURS = "ours: `bp.plan` (default settings)"
PAPER = "ours, `global_routes = 0` (the paper's start)"
PEER = "CasADi + IPOPT, straight-line start (penalty form)"
SHORT = {OURS: "ours", PAPER: "ours global_routes=0", PEER: "IPOPT"}
QUICK = {"maps": 3, "beliefs": 1, "closed_loop_maps": 1, "runs": 2, "peer_maps": 1}
DEFAULTS = {"maps": 50, "beliefs": 2, "closed_loop_maps": 20, "runs": 10, "peer_maps": None}


def _parse(argv) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, help="random maps for the first plans, seeds 0..maps-1 (default 50)")
    ap.add_argument("--beliefs", type=int, help="initial-belief seeds per map (default 2)")
    ap.add_argument("--particles", type=int, default=1000, help="N, first plans and closed loop (default 1000)")
    ap.add_argument("--horizon", type=int, default=40, help="K, written into the maps (default 40)")
    ap.add_argument("--covariance-scale", type=float, default=16.0, help="the maps' berth (0: the paper's MAP penalty)")
    ap.add_argument("--closed-loop-maps", type=int, help="maps 0..M-1 for the closed loop (default 20; 0: none)")
    ap.add_argument("--runs", type=int, help="closed-loop runs per map (default 10)")
    ap.add_argument("--peer", choices=("ipopt", "none"), help="default: ipopt when casadi imports, else none")
    ap.add_argument("--peer-maps", type=int, help="the peer on maps 0..M-1 (default: all the maps)")
    ap.add_argument("--max-iter", type=int, default=3000, help="IPOPT's max_iter (default 3000, IPOPT's own)")
    ap.add_argument("--json", metavar="PATH", help="write every per-plan and per-run record to PATH")
    ap.add_argument(
        "--quick", action="store_true", help="a smoke test: " + ", ".join(f"{k} {v}" for k, v in QUICK.items())
    )
    a = ap.parse_args(argv)
    for key, value in (QUICK if a.quick else DEFAULTS).items():
        if getattr(a, key) is None:
            setattr(a, key, value)
    if a.peer_maps is None or a.peer_maps > a.maps:
        a.peer_maps = a.maps
    if (
        min(a.maps, a.beliefs, a.particles, a.horizon, a.runs, a.max_iter) < 1
        or min(a.closed_loop_maps, a.peer_maps) < 0
    ):
        ap.error("--maps, --beliefs, --particles, --horizon, --runs and --max-iter must be >= 1, the map counts >= 0")
    return a


def _peer(a) -> tuple[str, str]:
    """The peer to run and the line that says so."""
    try:
        import casadi
    except ImportError as e:
        if a.peer == "ipopt":
            print(
                f"error: --peer ipopt, but CasADi does not import ({e}): .venv/bin/python -m pip install casadi",
                file=sys.stderr,
            )
            raise SystemExit(2) from None
        return (
            "none",
            f"peer: none (CasADi does not import: {e}; `.venv/bin/python -m pip install casadi` for the peer)",
        )
    if a.peer == "none" or a.peer_maps == 0:
        return "none", "peer: none (" + ("--peer none)" if a.peer == "none" else "--peer-maps 0)")
    return "ipopt", (
        f"peer: CasADi {casadi.__version__} + IPOPT on maps 0..{a.peer_maps - 1}, tol 1e-8, max_iter {a.max_iter}, "
        "lifted variables, spread along the controls"
    )


def _header(a, peer_line: str) -> dict:
    """Prints the date, the command line, the machine and its load; returns them for the JSON."""
    exe = os.path.relpath(sys.executable)
    exe = sys.executable if exe.startswith("..") else exe
    about = {
        "date": datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "command": shlex.join([exe, *sys.argv]),
        "load_average_start": list(os.getloadavg()),
        "machine": platform.node(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "beliefplan": _version(),
        "peer_line": peer_line,
    }
    load = about["load_average_start"]
    print(f"date: {about['date']}")
    print(f"command: `{about['command']}`")
    print(
        f"machine: {about['machine']}, {about['cpus']} CPUs, load average {load[0]:.2f} / {load[1]:.2f} / "
        f"{load[2]:.2f} (1 / 5 / 15 min) at the start; Python {about['python']}, beliefplan {about['beliefplan']}"
    )
    cl = f"maps 0..{a.closed_loop_maps - 1} x {a.runs} runs" if a.closed_loop_maps else "not run"
    print(
        f"maps: random_map seeds 0..{a.maps - 1} x belief seeds 0..{a.beliefs - 1}, N = {a.particles}, "
        f"K = {a.horizon}, covariance_scale {a.covariance_scale:g}; closed loop: {cl}"
    )
    print(peer_line, flush=True)
    return about


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("beliefplan")
    except PackageNotFoundError:
        return "(not installed as a distribution)"


def _straight_line(sc, x0: np.ndarray) -> np.ndarray:
    """u_t = B^+ (goal - x_0) / K, as benches/ipopt_maps.py starts IPOPT."""
    return np.tile(np.linalg.pinv(sc.dynamics_spec.b) @ (sc.goal - x0) / sc.horizon, (sc.horizon, 1))


def _ours(sc, b, settings, name: str, key: dict) -> tuple[dict, bp.PlanResult]:
    """One first plan of ours, timed around ``bp.plan``, as a record (the same test as the peer's)."""
    t0 = time.perf_counter()
    r = bp.plan(sc, b, settings=settings)
    dt = time.perf_counter() - t0
    cost = bp.evaluate_cost(sc, b, r.controls)[0]
    rec = ipopt_maps._record(
        r.status == "solved",
        r.states,
        sc,
        cost,
        r.iterations,
        dt,
        r.status,
        reported_cost=r.cost,
        plan_success=bool(r.success),
        start=r.candidates[r.chosen]["start"] if r.candidates else None,
    )
    return {**key, "method": name, **rec}, r


def _first_plans(a, peer: str) -> tuple[list[dict], dict]:
    configs = {OURS: bp.SqpSettings(), PAPER: bp.SqpSettings(global_routes=0)}
    records: list[dict] = []
    about = {"builds": [], "checks": [], "samples": []}
    for seed in range(a.maps):
        sc = random_map(seed, horizon=a.horizon, covariance_scale=a.covariance_scale)
        model = None
        if peer == "ipopt" and seed < a.peer_maps:
            model = ipopt_maps.CasadiModel(sc, "rollout", "lifted", a.max_iter, 1e-8)
            about["builds"].append(model.build_time)
            about["samples"].append(model.m)
        for bs in range(a.beliefs):
            key = {"map": seed, "belief": bs}
            b = sc.initial_belief(a.particles, seed=bs)
            line = []
            plans = {}
            for name, settings in configs.items():
                rec, plans[name] = _ours(sc, b, settings, name, key)
                records.append(rec)
                line.append(f"{SHORT[name]} {rec['status']} {rec['time'] * 1e3:.0f} ms")
            if model is not None:
                x0, s = ipopt_maps._moments(b)
                if not np.array_equal(plans[OURS].states[0], x0):
                    raise SystemExit(
                        f"{sc.name} belief {bs}: our plan starts at {plans[OURS].states[0]}, the model at {x0}"
                    )
                u_line = _straight_line(sc, x0)
                for what, u in (("straight line", u_line), ("our plan", plans[OURS].controls)):
                    rel = ipopt_maps._check(model, sc, b, x0, s, what, u)
                    about["checks"].append((rel, f"{sc.name} belief {bs} {what}"))
                d = model.solve(x0, s, u_line)
                cost = float("nan")
                if np.all(np.isfinite(d["controls"])):
                    what = f"{sc.name} belief {bs} IPOPT's solution"
                    about["checks"].append((ipopt_maps._check(model, sc, b, x0, s, what, d["controls"]), what))
                    cost = bp.evaluate_cost(sc, b, d["controls"])[0]
                violation = max(d["terminal_violation"], d["bound_violation"])
                rec = ipopt_maps._record(
                    d["solved"], d["states"], sc, cost, d["iterations"], d["time"], d["status"], violation=violation
                )
                records.append({**key, "method": PEER, **rec})
                line.append(f"IPOPT {rec['status']} {rec['time'] * 1e3:.0f} ms")
            print(f"{sc.name} belief {bs}: " + ", ".join(line), file=sys.stderr, flush=True)
    return records, about


def _ms(rs: list[dict], p: float) -> float:
    return float(np.percentile([r["time"] for r in rs], p)) * 1e3


def _first_plan_table(records: list[dict], peer: str) -> list[str]:
    peer_rs = [r for r in records if r["method"] == PEER]
    peer_keys = {(r["map"], r["belief"]) for r in peer_rs}
    t_peer = np.median([r["time"] for r in peer_rs]) if peer_rs else float("nan")
    lines = [
        "| method | plans | solved | collision-free | success (solved, every segment clear) | iterations p50 "
        "| time p50 | time p99 | IPOPT p50 / this p50, same plans |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in (OURS, PAPER, PEER):
        rs = [r for r in records if r["method"] == name]
        if not rs:
            lines.append(f"| {name} | 0 (not run, peer: {peer}) | | | | | | | |")
            continue
        if name == PEER:
            ratio = "1x"
        elif peer_rs:
            same = [r["time"] for r in rs if (r["map"], r["belief"]) in peer_keys]
            ratio = f"{t_peer / np.median(same):.3g}x over {len(same)}"
        else:
            ratio = "-"
        lines.append(
            f"| {name} | {len(rs)} | {first_plans._pct(rs, 'solved'):.0f} % | {first_plans._pct(rs, 'free'):.0f} % | "
            f"{first_plans._pct(rs, 'success'):.0f} % | {np.median([r['iterations'] for r in rs]):.0f} | "
            f"{_ms(rs, 50):.0f} ms | {_ms(rs, 99):.0f} ms | {ratio} |"
        )
    return lines


def _first_plan_notes(records: list[dict], about: dict) -> list[str]:
    out = []
    for name in (OURS, PAPER, PEER):
        rs = [r for r in records if r["method"] == name]
        if not rs:
            continue
        note = f"{name}: statuses {dict(Counter(r['status'] for r in rs))}"
        if name != PEER:
            note += f", kept from {dict(Counter(r['start'] for r in rs))}"
            wrong = [f"map {r['map']} belief {r['belief']}" for r in rs if r["plan_success"] != r["success"]]
            if wrong:
                note += f"; PlanResult.success disagrees with the segment check on {', '.join(wrong)}"
        else:
            note += f", largest constraint violation {max(r['violation'] for r in rs):.1e}"
            good = {(r["map"], r["belief"]): r["time"] for r in rs if r["success"]}
            ours = [r["time"] for r in records if r["method"] == OURS and (r["map"], r["belief"]) in good]
            if good:
                t_peer, t_ours = np.median(list(good.values())), np.median(ours)
                note += (
                    f"; over its {len(good)} successes IPOPT p50 {t_peer * 1e3:.0f} ms, ours p50 on the same plans "
                    f"{t_ours * 1e3:.0f} ms ({t_peer / t_ours:.3g}x)"
                )
        out.append(note)
    if about["builds"]:
        worst = max(about["checks"])
        build = np.array(about["builds"]) * 1e3
        out.append(
            f"CasADi objective against bp.evaluate_cost at {len(about['checks'])} control sequences: largest relative "
            f"difference {worst[0]:.1e} ({worst[1]}); segment samples m = {min(about['samples'])}-"
            f"{max(about['samples'])}; CasADi graph and nlpsol build once per map, not in IPOPT's times: p50 "
            f"{np.median(build):.0f} ms, max {build.max():.0f} ms"
        )
    return out


def _closed_loop(a) -> tuple[list[dict], list[dict], float]:
    records, failed = [], []
    if a.closed_loop_maps == 0:
        return records, failed, 0.0
    t0 = time.perf_counter()
    ex = default_executor()
    try:
        for seed in range(a.closed_loop_maps):
            sc = random_map(seed, horizon=a.horizon, covariance_scale=a.covariance_scale)
            ev = bp.evaluate(sc, "belief", runs=a.runs, seed=0, executor=ex, progress=False, n_particles=a.particles)
            records += [{"map": seed, **r} for r in ev.records]
            failed += [{"map": seed, **r} for r in ev.failed]
            s = ev.summary()
            print(
                f"closed loop map {seed:2d}: success {s['success_rate']:.0%}, collided {s['runs_with_collision']}, "
                f"plan p50 {s['plan_time_ms_p50']:.1f} ms, {s['statuses']}",
                file=sys.stderr,
                flush=True,
            )
    except KeyboardInterrupt:
        terminate_workers(ex)
        raise
    finally:
        ex.shutdown(cancel_futures=True)
    return records, failed, time.perf_counter() - t0


def _closed_loop_table(a, records: list[dict], failed: list[dict], seconds: float) -> list[str]:
    n = len(records)
    pt = np.concatenate([r["plan_times"] for r in records]) * 1e3 if records else np.zeros(1) * np.nan
    collided = sum(r["collisions"] > 0 for r in records)
    lines = [
        "| policy | maps x runs | success | reached | runs whose true path touched an obstacle | plan p50 | plan p99 | time |",
        "|---|---|---|---|---|---|---|---|",
        f"| belief, shrinking horizon | {a.closed_loop_maps} x {a.runs} | {first_plans._pct(records, 'success'):.1f} % | "
        f"{first_plans._pct(records, 'reached'):.1f} % | {collided} of {n} | {np.percentile(pt, 50):.0f} ms | "
        f"{np.percentile(pt, 99):.0f} ms | {seconds:.0f} s |",
    ]
    statuses = dict(Counter(r["status"] for r in records))
    outside = sum(r["reached"] and r["collisions"] == 0 and not r["success"] for r in records)
    lines.append(
        f"\nclosed loop: statuses {statuses}; {outside} runs stopped by the rule without a collision but with the "
        f"true state outside the goal region; {len(failed)} runs failed to finish"
    )
    return lines


def main(argv=None) -> int:
    a = _parse(argv)
    peer, peer_line = _peer(a)
    header = _header(a, peer_line)
    t0 = time.perf_counter()
    plans, about = _first_plans(a, peer)
    t_plans = time.perf_counter() - t0
    runs, failed, t_loop = _closed_loop(a)
    print(f"\nFirst plans ({t_plans:.0f} s in all):\n")
    print("\n".join(_first_plan_table(plans, peer)))
    print()
    print("\n".join(_first_plan_notes(plans, about)))
    if a.closed_loop_maps:
        print("\nClosed loop:\n")
        print("\n".join(_closed_loop_table(a, runs, failed, t_loop)))
    load = os.getloadavg()
    print(f"\nload average at the end: {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}")
    if a.json:
        out = {
            **header,
            "load_average_end": list(load),
            "argv": [sys.executable, *sys.argv],
            "options": vars(a),
            "peer": peer,
            "first_plans": plans,
            "closed_loop": runs,
            "closed_loop_failed": failed,
            "closed_loop_seconds": t_loop,
        }
        Path(a.json).write_text(json.dumps(to_jsonable(out, strict=True), allow_nan=False))
        print(f"records: {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
