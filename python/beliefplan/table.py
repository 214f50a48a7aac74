"""The paper's Table I, regenerated: our planner against Platt's convex RHC
(Problem 1) on light-dark, over the paper's grid, with peers on our own
problem in the same run.

    beliefplan table [--quick] [--peers slsqp,ipopt] [--json FILE] [--markdown FILE] [--plot FILE]
    python benches/table1.py ...        (the same)

Ours: one cold plan (MAP + scatter + SQP from zero controls) on the
light-dark belief of N particles, median of ``repeats``. Platt: its QP built
and solved by Clarabel (sparse), median of up to 3 (1 when a solve takes
over 5 s). Peers (optional extras, ``pip install scipy casadi``): SciPy's
SLSQP and IPOPT (through CasADi) on *our* problem, written in NumPy/CasADi
with exact derivatives, from the same start (zero controls); a cost that
differs from ours by more than 1e-6 (relative) is flagged in the table. Peak memory: the growth of a fresh child process's peak
RSS during one solve (``--memory``).
"""

from __future__ import annotations

import json
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np

__all__ = [
    "GRID",
    "PAPER_OURS",
    "PAPER_PLATT",
    "QUICK_GRID",
    "LightDarkProblem",
    "markdown",
    "plot_table",
    "solve_ipopt",
    "solve_slsqp",
    "table1",
]

#: The paper's grid: (K, N).
GRID = [(20, 100), (20, 1000), (20, 10000), (20, 100000), (10, 1000), (50, 1000), (100, 1000)]
QUICK_GRID = [(20, 100), (20, 1000), (10, 1000)]
#: The paper's Table I for its own method (MATLAB, 2.9 GHz i7): seconds, iterations, variables, constraints.
PAPER_OURS = {
    (20, 100): (0.24, 288, 40, 1),
    (20, 1000): (0.33, 288, 40, 1),
    (20, 10000): (1.11, 288, 40, 1),
    (20, 100000): (10.37, 288, 40, 1),
    (10, 1000): (0.16, 170, 20, 1),
    (50, 1000): (2.30, 1013, 100, 1),
    (100, 1000): (9.22, 2215, 200, 1),
}
#: The paper's figures for Platt's method (its MATLAB implementation): seconds; None = out of memory.
PAPER_PLATT = {(20, 100): 49.0, (20, 1000): 311.0, (20, 10000): None, (20, 100000): None}


@dataclass
class LightDarkProblem:
    """Our light-dark planning problem in NumPy, for the peers: cost
    sum_{t=1..K} trace(W(x_t) S) + sum_t u_t^T V u_t, x_t = x_0 + sum_{s<t} u_s,
    W(x) = I / (1 + 2 max(x_1, 0)), x_K = goal, |u_t| <= u_max."""

    x0: np.ndarray
    scatter: np.ndarray
    horizon: int
    v: float = 0.065
    u_max: float = 3.16
    goal: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self):
        self.tr = float(np.trace(self.scatter))

    def states(self, u: np.ndarray) -> np.ndarray:
        u = u.reshape(self.horizon, 2)
        return self.x0 + np.cumsum(u, axis=0)  # x_1..x_K

    def cost_grad(self, u: np.ndarray) -> tuple[float, np.ndarray]:
        x = self.states(u)
        z = 1.0 + 2.0 * np.maximum(x[:, 0], 0.0)
        f = float(np.sum(self.tr / z)) + self.v * float(u @ u)
        # d/dx_t1 of tr / z = -2 tr / z^2 where x_t1 > 0; x_t depends on u_s, s < t.
        dx1 = np.where(x[:, 0] > 0.0, -2.0 * self.tr / z**2, 0.0)
        g = np.zeros((self.horizon, 2))
        g[:, 0] = np.cumsum(dx1[::-1])[::-1]
        return f, g.ravel() + 2.0 * self.v * u


def _belief_problem(k: int, n: int, seed: int = 0):
    from .scenario import load_scenario

    sc = load_scenario("light-dark")
    b = sc.initial_belief(n, seed=seed)
    x0 = b.map_estimate()
    d = b.particles - x0
    s = (b.weights[:, None] * d).T @ d
    return sc, b, LightDarkProblem(x0=x0, scatter=s, horizon=k)


def solve_slsqp(p: LightDarkProblem, tol: float = 1e-10, max_iterations: int = 2000) -> dict:
    """SciPy's SLSQP on ``p`` from zero controls (exact gradient and Jacobians)."""
    from scipy.optimize import minimize

    k = p.horizon
    jac_eq = np.tile(np.eye(2), (1, k))

    def bound(u):
        u = u.reshape(k, 2)
        return p.u_max**2 - np.sum(u * u, axis=1)

    def bound_jac(u):
        u = u.reshape(k, 2)
        j = np.zeros((k, 2 * k))
        for t in range(k):
            j[t, 2 * t : 2 * t + 2] = -2.0 * u[t]
        return j

    cons = [
        {"type": "eq", "fun": lambda u: p.states(u)[-1] - p.goal, "jac": lambda u: jac_eq},
        {"type": "ineq", "fun": bound, "jac": bound_jac},
    ]
    t = time.perf_counter()
    r = minimize(
        p.cost_grad,
        np.zeros(2 * k),
        jac=True,
        method="SLSQP",
        constraints=cons,
        options={"ftol": tol, "maxiter": max_iterations},
    )
    dt = time.perf_counter() - t
    viol = max(float(np.abs(p.states(r.x)[-1] - p.goal).max()), float(max(0.0, -bound(r.x).min())))
    return {
        "time": dt,
        "cost": float(r.fun),
        "iterations": int(r.nit),
        "success": bool(r.success),
        "violation": viol,
        "message": str(r.message),
    }


def solve_ipopt(p: LightDarkProblem, tol: float = 1e-8, repeats: int = 1) -> dict:
    """IPOPT (through CasADi, exact derivatives by AD) on ``p`` from zero controls;
    the solver is built once, the solve timed."""
    import casadi as ca

    k = p.horizon
    u = ca.SX.sym("u", 2 * k)
    x = ca.SX(p.x0.reshape(2, 1))
    f = ca.SX(0)
    bounds = []
    for t in range(k):
        ut = u[2 * t : 2 * t + 2]
        x = x + ut
        f = f + p.tr / (1 + 2 * ca.fmax(x[0], 0)) + p.v * ca.dot(ut, ut)
        bounds.append(ca.dot(ut, ut))
    g = ca.vertcat(x - ca.DM(p.goal), *bounds)
    solver = ca.nlpsol(
        "s",
        "ipopt",
        {"x": u, "f": f, "g": g},
        {"print_time": False, "ipopt": {"print_level": 0, "tol": tol, "sb": "yes"}},
    )
    lbg = np.concatenate([np.zeros(2), np.full(k, -np.inf)])
    ubg = np.concatenate([np.zeros(2), np.full(k, p.u_max**2)])
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = solver(x0=np.zeros(2 * k), lbg=lbg, ubg=ubg)
        times.append(time.perf_counter() - t0)
    st = solver.stats()
    uo = np.array(r["x"]).ravel()
    viol = float(np.abs(p.states(uo)[-1] - p.goal).max())
    return {
        "time": statistics.median(times),
        "cost": float(r["f"]),
        "iterations": int(st.get("iter_count", -1)),
        "success": bool(st.get("success", False)),
        "violation": viol,
        "message": str(st.get("return_status")),
    }


def _median_time(f, repeats: int):
    out, times = None, []
    for i in range(repeats):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
        if i == 0 and times[0] > 5.0:
            break
    return statistics.median(times), out, len(times)


def measure_ours(k: int, n: int, repeats: int = 20) -> dict:
    from .planning import Planner

    sc, b, _ = _belief_problem(k, n)
    planner = Planner(sc)
    planner.plan(b, k)  # warm the workspace, as the receding-horizon loop does
    solve_times = []

    def once():
        res = planner.plan(b, k)
        solve_times.append(res.solve_time)
        return res

    t, r, reps = _median_time(once, repeats)
    return {
        "time": t,
        "solve_time": statistics.median(solve_times),
        "repeats": reps,
        "status": r.status,
        "iterations": r.iterations,
        "cost": r.cost,
        "kkt": r.kkt_residual,
        "violation": r.constraint_violation,
        "variables": k * 2,
        "constraints": 2 + k,
        "constraint_note": "2 terminal rows + K control cones",
    }


def measure_platt(k: int, n: int, repeats: int = 3, time_limit: float | None = 120.0) -> dict:
    from . import _core

    _, b, _ = _belief_problem(k, n)
    pp = _core.PlattPlanner(time_limit=time_limit)
    try:
        t, d, reps = _median_time(lambda: pp.plan(b._core, k), repeats)
    except (ValueError, RuntimeError) as e:
        v, e_, i_, c_ = pp.counts(n, k)
        return {
            "time": None,
            "status": "refused",
            "message": str(e),
            "variables": v,
            "constraints": e_ + i_ + c_,
            "paper_variables": 2 * k + n,
            "paper_constraints": n * (k - 1) + 1,
        }
    return {
        "time": t,
        "repeats": reps,
        "status": d.status,
        "solver_status": d.solver_status,
        "iterations": d.iterations,
        "objective": d.objective,
        "gap": d.gap,
        "primal_residual": d.primal_residual,
        "violation": d.max_violation,
        "variables": d.variables,
        "constraints": d.constraint_rows,
        "inequalities": d.inequality_constraints,
        "nonzeros": d.nonzeros,
        "paper_variables": d.paper_variables,
        "paper_constraints": d.paper_constraints,
        "matrix_mb": d.matrix_bytes / 1e6,
    }


def _child_memory(method: str, k: int, n: int, time_limit: float | None) -> None:
    """In a fresh process: peak-RSS growth (MB) of one solve, printed as JSON."""
    from . import _core

    sc, b, p = _belief_problem(k, n)
    if method == "ours":
        from .planning import Planner

        solve: Callable[[], object] = partial(Planner(sc).plan, b, k)
    elif method == "platt":
        solve = partial(_core.PlattPlanner(time_limit=time_limit).plan, b._core, k)
    elif method == "slsqp":
        solve = partial(solve_slsqp, p)
    else:
        solve = partial(solve_ipopt, p)
    before = _reset_peak_rss_kb()
    solve()
    after = _peak_rss_kb()
    print(json.dumps({"peak_mb": max(0, after - before) / 1024.0}))


def _reset_peak_rss_kb() -> int:
    """Resets the peak-RSS mark to the current RSS where Linux allows it
    (/proc/self/clear_refs, 5) and returns the mark, so that the growth
    measured after is the solve's own, not hidden by an earlier peak."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass
    return _peak_rss_kb()


def _peak_rss_kb() -> int:
    """The process's peak RSS in kB: VmHWM on Linux (ru_maxrss survives
    fork and exec, so a child would report its parent's peak), else ru_maxrss."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak // 1024 if sys.platform == "darwin" else peak  # bytes on macOS


def peak_memory_mb(method: str, k: int, n: int, time_limit: float | None = 120.0) -> float | None:
    code = (
        f"import sys; from beliefplan.table import _child_memory; _child_memory({method!r}, {k}, {n}, {time_limit!r})"
    )
    try:
        out = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=None if time_limit is None else 10 * time_limit + 60,
        )
        return float(json.loads(out.stdout.strip().splitlines()[-1])["peak_mb"])
    except Exception:  # a child that ran out of memory or time: no figure
        return None


def table1(
    grid=GRID,
    *,
    repeats: int = 20,
    platt: bool = True,
    peers=(),
    memory: bool = False,
    platt_time_limit: float | None = 120.0,
    progress=None,
) -> list[dict]:
    """Measures every cell of ``grid``; returns one row per (K, N).

    ``progress``, when given, is called with the cell (``"K = 20, N = 100"``)
    before each is measured. A peer whose package is missing raises
    ``ImportError`` before any measurement (:func:`check_peers`)."""
    check_peers(peers)
    rows = []
    for k, n in grid:
        if progress:
            progress(f"K = {k}, N = {n}")
        row = {"K": k, "N": n, "ours": measure_ours(k, n, repeats)}
        if platt:
            row["platt"] = measure_platt(k, n, 3, platt_time_limit)
        _, _, p = _belief_problem(k, n)
        for peer in peers:
            row[peer] = solve_slsqp(p) if peer == "slsqp" else solve_ipopt(p, repeats=3)
        if memory:
            for m in ["ours"] + (["platt"] if platt else []) + list(peers):
                if row.get(m, {}).get("time") is not None:
                    row[m]["peak_mb"] = peak_memory_mb(m, k, n, platt_time_limit)
        paper = PAPER_OURS.get((k, n))
        row["paper"] = (
            None if paper is None else dict(zip(["time", "iterations", "variables", "constraints"], paper, strict=True))
        )
        row["paper_platt_time"] = PAPER_PLATT.get((k, n), "n/a")
        rows.append(row)
    return rows


#: The package each peer needs, and how to install it.
PEER_PACKAGES = {"slsqp": ("scipy", "pip install scipy"), "ipopt": ("casadi", "pip install casadi")}


def check_peers(peers) -> None:
    """Raises ``ImportError`` naming every peer whose package is not installed
    (with the command that installs it), before any measurement."""
    import importlib

    missing = []
    for peer in peers:
        module, how = PEER_PACKAGES[peer]
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append((peer, module, how))
    if missing:
        raise ImportError(
            "; ".join(f"--peers {peer} needs {module}, which is not installed: {how}" for peer, module, how in missing)
            + " (or pip install 'beliefplan[bench]')"
        )


def _ms(t):
    if t is None:
        return "-"
    return f"{t * 1e3:.3f}" if t < 0.01 else (f"{t * 1e3:.1f}" if t < 10 else f"{t * 1e3:.0f}")


def markdown(rows: list[dict]) -> str:
    """The paper's layout, ours and Platt's side by side, then the peers."""
    out = [
        "| K | N | ours: ms | iters | KKT | violation | vars | cons | peak MB "
        "| Platt: ms | iters | gap | violation | vars (paper) | cons (paper) | peak MB "
        "| Platt / ours | paper, ours: ms | paper, Platt: s |",
        "|" + "---|" * 19,
    ]
    for r in rows:
        o, p = r["ours"], r.get("platt") or {}
        limited = p.get("solver_status") in ("MaxTime", "MaxIterations")
        ratio = "-" if not p.get("time") else (f"{p['time'] / o['time']:.0f}x" + (" (at least)" if limited else ""))
        pm = lambda d: "-" if d.get("peak_mb") is None else (f"{d['peak_mb']:.1f}" if d["peak_mb"] >= 0.1 else "< 0.1")  # noqa: E731
        paper = r.get("paper") or {}
        pp = r.get("paper_platt_time")
        pps = "out of memory" if pp is None else ("-" if pp == "n/a" else f"{pp:g}")
        pst = (
            ""
            if not p
            else (
                ""
                if p.get("status") == "solved"
                else ("; time limit" if p.get("solver_status") == "MaxTime" else f" ({p.get('status')})")
            )
        )
        ost = "" if o["status"] == "solved" else f" ({o['status']})"
        out.append(
            f"| {r['K']} | {r['N']} | {_ms(o['time'])}{ost} | {o['iterations']} | {o['kkt']:.1e} | {o['violation']:.1e} "
            f"| {o['variables']} | {o['constraints']} | {pm(o)} "
            f"| {_ms(p.get('time'))}{pst} | {p.get('iterations', '-')} | "
            f"{'-' if p.get('gap') is None else format(p['gap'], '.1e')} | "
            f"{'-' if p.get('violation') is None else format(p['violation'], '.1e')} | "
            f"{p.get('variables', '-')} ({p.get('paper_variables', '-')}) | "
            f"{p.get('constraints', '-')} ({p.get('paper_constraints', '-')}) | {pm(p)} | {ratio} "
            f"| {'-' if not paper else format(paper['time'] * 1e3, 'g')} | {pps} |"
        )
    peers = [k for k in ("slsqp", "ipopt") if any(k in r for r in rows)]
    if peers:
        out += [
            "",
            "Peers solve our problem from the scatter S and MAP we hand them, so their times"
            " exclude the O(N) MAP and scatter pass; the ratios compare solve times (ours: the SQP alone).",
            "",
            "| K | N | ours: solve ms (plan ms), cost | "
            + " | ".join(f"{p}: ms, cost, iters | {p} / ours" for p in peers)
            + " |",
            "|" + "---|" * (3 + 2 * len(peers)),
        ]
        for r in rows:
            o = r["ours"]
            cells = []
            for p in peers:
                d = r.get(p, {})
                if d.get("time") is None:
                    cells += [d.get("message", "-"), "-"]
                    continue
                ok = "" if d.get("success") else f" ({d.get('message')})"
                if abs(d["cost"] - o["cost"]) > 1e-6 * max(1.0, abs(o["cost"])):
                    ok += " (a different optimum)"
                cells += [
                    f"{_ms(d['time'])}, {d['cost']:.8g}, {d['iterations']}{ok}",
                    f"{d['time'] / o['solve_time']:.0f}x",
                ]
            out.append(
                f"| {r['K']} | {r['N']} | {_ms(o['solve_time'])} ({_ms(o['time'])}), {o['cost']:.8g} | "
                + " | ".join(cells)
                + " |"
            )
    return "\n".join(out)


def _plain_number(v, _pos=None) -> str:
    """A tick label in plain digits (20, 1000, 0.005), never "2x10^1"."""
    if not np.isfinite(v) or v <= 0:
        return ""
    if v >= 1:
        return f"{v:.0f}"
    return np.format_float_positional(float(v), trim="-")


def _plain_log_ticks(ax, xs, ys) -> None:
    """Log axes labelled in plain numbers: x ticks at the measured values,
    y ticks at 1, 2, 5 per decade over a short range, else at the decades."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, NullFormatter

    ax.xaxis.set_major_locator(FixedLocator(sorted(set(xs))))
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0) if ys and max(ys) / min(ys) < 300 else (1.0,)))
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(FuncFormatter(_plain_number))
        axis.set_minor_formatter(NullFormatter())


def _time_limited(d: dict) -> bool:
    """A Platt solve stopped by its time (or iteration) limit: its time is a lower bound."""
    return d.get("solver_status") in ("MaxTime", "MaxIterations")


def _mark_lower_bounds(ax, pts, color) -> object:
    """Upward triangles, an upward arrow and "≥ t s" at the points whose time
    is a lower bound (a solve stopped by its limit); room is made above them."""
    xs, ys = zip(*pts, strict=True)
    drawn = ax.loglog(
        xs, ys, "^", ms=11, mfc="none", mec=color, mew=1.8, label="Platt stopped by its time limit (a lower bound)"
    )[0]
    for x, y in pts:
        ax.annotate(
            "",
            xy=(x, y * 3.0),
            xytext=(x, y),
            annotation_clip=False,
            arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.5},
        )
        ax.annotate(
            f"≥ {y:.0f} s (time limit)" if y >= 100 else f"≥ {y:.3g} s (time limit)",
            xy=(x, y),
            xytext=(-10, 0),
            textcoords="offset points",
            ha="right",
            va="center",
            fontsize=7,
            color=color,
        )
    ax.set_ylim(top=max(ax.get_ylim()[1], max(ys) * 6.0))
    return drawn


def plot_table(rows: list[dict], path=None, axes=None):
    """Log-log time against N (K = 20) and against K (N = 1000), every method.
    Tick labels are plain numbers; a Platt solve stopped by its time limit is
    drawn as an upward triangle marked "≥ t s" (its time is a lower bound).
    Returns (figure, axes); saves to ``path`` when given."""
    import matplotlib

    if axes is None:
        matplotlib.use("Agg") if path is not None else None
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    else:
        fig = axes[0].figure
    methods = [
        ("ours", "ours (Rust SQP)"),
        ("platt", "Platt Problem 1 (Clarabel)"),
        ("slsqp", "SLSQP on our problem"),
        ("ipopt", "IPOPT on our problem"),
    ]
    panels = [("K", "N", "particles N (K = 20)"), ("N", "K", "horizon K (N = 1000)")]
    # Given axes: as many panels as axes (at most the two).
    for ax, (fixed, var, label) in zip(axes, panels, strict=False):
        sel = [r for r in rows if r[fixed] == (20 if fixed == "K" else 1000)]
        sel.sort(key=lambda r: r[var])
        xs, ys = [], []
        for key, name in methods:
            pts = [(r[var], r[key]["time"]) for r in sel if r.get(key) and r[key].get("time")]
            if not pts:
                continue
            (line,) = ax.loglog(*zip(*pts, strict=True), "o-", label=name)
            bounds = [
                (r[var], r[key]["time"]) for r in sel if r.get(key) and r[key].get("time") and _time_limited(r[key])
            ]
            if bounds:
                _mark_lower_bounds(ax, bounds, line.get_color())
            xs += [x for x, _ in pts]
            ys += [y for _, y in pts]
        pts = [(r[var], r["paper"]["time"]) for r in sel if r.get("paper")]
        if pts:
            ax.loglog(*zip(*pts, strict=True), "k--", label="paper's method (MATLAB, its Table I)")
            xs += [x for x, _ in pts]
            ys += [y for _, y in pts]
        if xs:
            _plain_log_ticks(ax, xs, ys)
        ax.set_xlabel(label)
        ax.set_ylabel("plan time (s)")
        ax.set_title(f"plan time against {var} ({fixed} = {20 if fixed == 'K' else 1000})", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    # One legend for both panels, under them (off the data).
    handles: dict = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.1, 1.0, 1.0))
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig, axes


def main(argv=None) -> int:
    import argparse

    from .cli import human_output

    ap = argparse.ArgumentParser(prog="beliefplan table", description="The paper's Table I: ours vs Platt, with peers.")
    add_arguments(ap)
    a = ap.parse_args(argv)
    with human_output(a):
        return run_from_args(a)


def add_arguments(ap) -> None:
    ap.add_argument("--quick", action="store_true", help="a small grid (K=20 N<=1000, K=10) for a first look")
    ap.add_argument(
        "--grid", metavar="K:N,...", help="cells to measure instead of the paper's grid, e.g. 20:100,10:1000"
    )
    ap.add_argument("--repeats", type=int, default=20, help="repeats of our plan per cell (median; default 20)")
    ap.add_argument("--no-platt", action="store_true", help="leave Platt's method out")
    ap.add_argument("--platt-time-limit", type=float, default=120.0, help="seconds per Platt solve (default 120)")
    ap.add_argument("--peers", default="", help="comma list of slsqp, ipopt (optional extras: scipy, casadi)")
    ap.add_argument("--memory", action="store_true", help="peak memory per solve, each in a fresh process")
    ap.add_argument(
        "--json", metavar="FILE", help="write the rows as JSON ('-': the JSON alone on stdout, the table on stderr)"
    )
    ap.add_argument("--markdown", metavar="FILE", help="write the table as Markdown")
    ap.add_argument("--plot", metavar="FILE", help="log-log figure of time against N and K (PNG)")
    ap.add_argument(
        "--quiet",
        action="store_true",
        help="no progress (by default a bar with the ETA on a terminal, else a line per cell)",
    )


def run_from_args(a) -> int:
    peers = [p for p in a.peers.split(",") if p]
    bad = [p for p in peers if p not in ("slsqp", "ipopt")]
    if bad:
        print(f"error: unknown peer(s) {bad}; choose from slsqp, ipopt", file=sys.stderr)
        return 2
    if a.repeats < 1:
        print("error: --repeats must be >= 1", file=sys.stderr)
        return 2
    try:
        check_peers(peers)
    except ImportError as e:
        print(f"beliefplan table: error: {e}", file=sys.stderr)
        return 2
    grid = QUICK_GRID if a.quick else GRID
    if a.grid:
        try:
            cells = [tuple(int(v) for v in cell.split(":")) for cell in a.grid.split(",")]
            if any(len(c) != 2 or c[0] < 1 or c[1] < 1 for c in cells):
                raise ValueError
            grid = [(c[0], c[1]) for c in cells]
        except ValueError:
            print(f"error: --grid must be K:N pairs >= 1 separated by commas, got {a.grid!r}", file=sys.stderr)
            return 2
    rows = _measure_with_progress(a, grid, peers)
    text = markdown(rows)
    print(text)
    if a.json:
        from .cli import write_json

        write_json(a, rows, indent=1)
    if a.markdown:
        with open(a.markdown, "w") as f:
            f.write(text + "\n")
    if a.plot:
        plot_table(rows, a.plot)
    return 0


def _measure_with_progress(a, grid: list, peers: list) -> list[dict]:
    """``table1`` over ``grid`` with progress on stderr (off with ``--quiet``):
    a bar with the ETA on a terminal, otherwise a line per cell."""
    from .progress import Progress

    bar = Progress(len(grid), "table", not getattr(a, "quiet", False), unit="cells", interval=0.0)
    started = [0]

    def cell(s: str) -> None:
        bar.update(started[0], note=f"now {s}")
        started[0] += 1

    try:
        rows = table1(
            grid,
            repeats=a.repeats,
            platt=not a.no_platt,
            peers=peers,
            memory=a.memory,
            platt_time_limit=a.platt_time_limit,
            progress=cell,
        )
    except BaseException:
        bar.close()
        raise
    bar.update(len(grid))
    return rows


if __name__ == "__main__":
    sys.exit(main())
