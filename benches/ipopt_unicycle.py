"""First plans of the unicycle scenarios: ours against CasADi + IPOPT on the identical problem, in the same run.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benches/ipopt_unicycle.py [--seeds 10] [--form lifted|shooting]

(``.venv/bin/python -m pip install casadi`` first.) On "unicycle-landmarks" and "unicycle-two-walls", for each
belief seed (0..seeds-1, N = 1000), after one untimed warm-up, interleaved (the order alternating by seed):
ours, ``bp.Planner(sc).plan(b)`` (default settings, timed around the call), and IPOPT through CasADi (exact
derivatives by AD, default options but ``tol``/``max_iter``, timed around the solve; the graph and ``nlpsol``
build apart) from the straight line: turn in place toward the goal at the largest rate (v = 0), then drive
straight at the constant speed that ends on it. On two-walls also from the shortest global route
(``geometry.global_routes`` at the margin) followed by pure pursuit, as our planner starts from routes.

IPOPT minimises what ``bp.evaluate_cost(sc, b, u)`` computes by default, in CasADi: from the MAP x_0 (heading
on the circle) and the scatter S (wrapped differences), sum_{t=1..K} rho tr(W(x_t) Sigma_t), Sigma_t = Phi_t S
Phi_t^T along the controls' own rollout (the default nominal is the controls; the terminal stage included,
the goal leaving the heading free), W = H^T R H of the range-bearing sensor (range w_r r^2, bearing w_b r^p
with the heading), plus u^T V u; on two-walls beta times the berth (coverings grown by s Sigma'_t, the EKF
spread along the rollout) and the segment samples, m = ceil(4 max_t |(x, y)_t+1 - (x, y)_t| / a_min) held at the
start's value as our SQP holds it per solve. Constraints: (x, y)_K = goal, control_lower <= u <= upper (IPOPT's
variable bounds). ``--form lifted`` (default) adds states and spreads as variables tied by equality rows.

The CasADi objective (m from each sequence's rollout) is checked against ``bp.evaluate_cost`` at random
controls, the starts and both plans: above 1e-10 relative the run stops. IPOPT is solved at Solve_Succeeded;
cost ratios are over the seeds where both plans are solved and collision-free. Our SQP holds the spread along
each solve's start (the paper's): its plan is not a stationary point of the cost compared here.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter

import numpy as np

import beliefplan as bp
from beliefplan.geometry import covering_ellipses, global_routes, path_collisions

CHECK_TOLERANCE = 1e-10


def _data(sc) -> dict:
    """What the cost needs from the scenario; the ellipsoids checked against the core's penalty."""
    s, pl = sc.data["sensor"], sc.data["planner"]
    if sc.sensor_spec.kind != "range-bearing" or sc.dynamics_spec.kind != "unicycle" or sc.u_max is not None:
        raise SystemExit(f"{sc.name}: this benchmark writes the unicycle, range-bearing, no u_max only")
    if list(s.get("position", [0, 1])) != [0, 1] or s.get("heading", 2) != 2:
        raise SystemExit(f"{sc.name}: expects the position in (0, 1) and the heading in 2")
    lm = np.asarray(sc.sensor_spec.landmarks, float)
    var = [
        np.broadcast_to(np.asarray(s.get(k, v), float), (len(lm),)) ** 2 for k, v in (("sigma0", 0.05), ("sigma1", 0.1))
    ]
    d = {"L": lm, "var0": var[0], "var1": var[1], "wr": float(s.get("range_weight", 1.0)), "dt": float(sc.dt)}
    d.update(wb=float(s.get("bearing_weight", 1.0)), power=int(s.get("power", 4)), V=np.asarray(sc.control_weight))
    d.update(rho=float(pl.get("information_scale", 1.0)), Q=sc.process_noise, beta=0.0)
    if not sc.obstacles:
        return d
    ob = sc.data["obstacles"]
    margin, pb, eps = (
        float(ob.get(k, v)) for k, v in (("margin", 0.1), ("boundary_value", 100), ("margin_value", 1e-6))
    )
    c, a, kap, semis = [], [], [], []
    for shape in sc.obstacles:  # as ObstaclePenalty.add_from_geometry, the heading unbounded
        for center, semi, axes in covering_ellipses(shape, sc.obstacle_max_aspect):
            ratio = min((x + margin) / x for x in semi)
            kap.append(np.log(pb / eps) / (ratio * ratio - 1.0))
            c.append(center)
            a.append(axes @ np.diag(kap[-1] / semi**2) @ axes.T)
            semis.append(semi.min())
    d.update(c=np.array(c), A=0.5 * (np.array(a) + np.transpose(a, (0, 2, 1))), kappa=np.array(kap), pb=pb)
    d.update(logm=np.log(pb) + d["kappa"], beta=float(sc.problem.penalty_weight), margin=margin)
    d.update(scale=float(sc.penalty.covariance_scale), feature=min(semis), m_fixed=ob.get("segment_samples"))
    rng = np.random.default_rng(0)
    pts = rng.uniform([-1, -3, -4], [7, 3, 4], size=(400, 3))
    pts[:100, :2] = d["c"][np.arange(100) % len(c)] + rng.normal(scale=0.2, size=(100, 2))
    dp = pts[:, None, :2] - d["c"]
    mine, ours = np.exp(d["logm"] - np.einsum("nei,eij,nej->ne", dp, d["A"], dp)).sum(axis=1), sc.penalty.values(pts)
    if not np.all(np.abs(mine - ours) <= 1e-12 * np.abs(ours) + 1e-18):
        raise SystemExit(f"{sc.name}: the ellipsoids rebuilt here differ from the core's penalty")
    return d


def step(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    return x + dt * np.array([u[0] * np.cos(x[2]), u[0] * np.sin(x[2]), u[1]])


def rollout(x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    xs = [np.asarray(x0, float)]
    for ut in u:
        xs.append(step(xs[-1], ut, dt))
    return np.array(xs)


def segment_samples(d: dict, x0: np.ndarray, u: np.ndarray) -> int:
    """``PlanningProblem::segment_samples_for(2 L)``, L the rollout's longest step in (x, y) (no u_max): ceil(4 L / a_min)."""
    if d["beta"] == 0.0:
        return 1
    if d["m_fixed"] is not None:
        return int(d["m_fixed"])
    longest = np.linalg.norm(np.diff(rollout(x0, u, d["dt"])[:, :2], axis=0), axis=1).max()  # on the position
    return int(np.clip(np.ceil(2.0 * 2.0 * longest / d["feature"]), 1, 64))


def _graph(d: dict, k: int, goal: np.ndarray, m: int, lifted: bool) -> dict:
    """The NLP in CasADi SX: variables x = (u[, lifted states and spreads]), parameters p = (x_0, triu(S))."""
    import casadi as ca

    dt, lm, mul = d["dt"], d["L"], ca.mtimes
    u, x0, s6 = ca.SX.sym("u", 2, k), ca.SX.sym("x0", 3), ca.SX.sym("S", 6)
    iu = list(zip(*np.triu_indices(3), strict=True))

    def sym(v):  # the symmetric 3 x 3 matrix of its upper triangle
        return ca.vertcat(ca.horzcat(v[0], v[1], v[2]), ca.horzcat(v[1], v[3], v[4]), ca.horzcat(v[2], v[4], v[5]))

    w, eqs, exprs = [ca.vec(u)], [], []

    def lift(e):  # lifted: a new variable tied to e by equality rows; shooting: e itself
        if not lifted:
            return e
        z = ca.SX.sym("z", e.shape[0])
        w.append(z), eqs.append(z - e), exprs.append(e)
        return z

    x, sig, ekf, xs, f = x0, sym(s6), sym(s6), [x0], 0
    for t in range(k):
        v, om = u[0, t], u[1, t]
        c, s = ca.cos(x[2]), ca.sin(x[2])
        a = ca.SX.eye(3)  # A_t at (x_t, u_t)
        a[0, 2], a[1, 2] = -dt * v * s, dt * v * c
        f += mul([u[:, t].T, d["V"], u[:, t]])
        x = lift(ca.vertcat(x[0] + dt * v * c, x[1] + dt * v * s, x[2] + dt * om))
        xs.append(x)
        sig = sym(lift(ca.vertcat(*[mul([a, sig, a.T])[i, j] for i, j in iu])))  # Sigma_t+1 = A Sigma_t A^T
        dx, dy = x[0] - lm[:, 0], x[1] - lm[:, 1]
        r2 = dx * dx + dy * dy
        for j in range(len(lm)):  # rho tr(W Sigma): w_r d^T Sigma_pp d + l^T Sigma l, l = R^1/2 H_bearing
            pd = ca.vertcat(dx[j], dy[j])
            lb = d["wb"] ** 0.5 * r2[j] ** (d["power"] / 4.0) * ca.vertcat(-dy[j] / r2[j], dx[j] / r2[j], -1)
            f += d["rho"] * (d["wr"] * mul([pd.T, sig[:2, :2], pd]) + mul([lb.T, sig, lb]))
        if d["beta"] == 0.0:
            continue
        info = ca.inv_minor(mul([a, ekf, a.T]) + d["Q"])  # the berth's EKF spread, in information form
        for j in range(len(lm)):
            hr, hb = ca.vertcat(dx[j], dy[j], 0) / ca.sqrt(r2[j]), ca.vertcat(-dy[j] / r2[j], dx[j] / r2[j], -1)
            info += (mul(hr, hr.T) + mul(hb, hb.T)) / (d["var0"][j] + d["var1"][j] * r2[j])
        ekf = sym(lift(ca.vertcat(*[ca.inv_minor(info)[i, j] for i, j in iu])))
        cm = d["scale"] * ekf[:2, :2]
        for i, (ci, ai, kap) in enumerate(zip(d["c"], d["A"], d["kappa"], strict=True)):
            # The covering E = kappa A^-1 grown to (1 + rt) E + (1 + 1/rt) C, rt^2 = tr(E^-1 C) / 2.
            rt = ca.sqrt(ca.trace(mul(ai, cm)) / kap / 2.0)
            pd, grown = x[:2] - ci, (1 + rt) * kap * np.linalg.inv(ai) + (1 + 1 / rt) * cm
            f += d["beta"] * ca.exp(d["logm"][i] - kap * mul([pd.T, ca.inv_minor(grown), pd]))
        for j in range(1, m):  # segment samples: the MAP penalty inside segment t, above P_b
            pd = [(1 - j / m) * xs[-2][:2] + (j / m) * x[:2] - ci for ci in d["c"]]
            pen = sum(ca.exp(d["logm"][i] - mul([q.T, d["A"][i], q])) for i, q in enumerate(pd))
            f += d["beta"] / m * ca.fmax(pen - d["pb"], 0) ** 3 / (pen + d["pb"]) ** 2
    g = ca.vertcat(*eqs, xs[-1][:2] - goal[:2])
    return {"x": ca.vertcat(*w), "p": ca.vertcat(x0, s6), "f": f, "g": g, "exprs": exprs}


class Ipopt:
    """IPOPT on one scenario's NLP for one m (the belief's x_0 and S are parameters)."""

    def __init__(self, sc, d: dict, m: int, form: str, tol: float, max_iter: int):
        import casadi as ca

        t0 = time.perf_counter()
        self.k, self.lifted = sc.horizon, form == "lifted"
        gr = _graph(d, self.k, sc.goal, m, self.lifted)
        self.n = gr["x"].shape[0]
        self.lift_fn = ca.Function("lift", [gr["x"], gr["p"]], [ca.vertcat(*gr["exprs"])])
        ipopt = {"print_level": 0, "sb": "yes", "tol": tol, "max_iter": max_iter}
        opts = {"print_time": False, "show_eval_warnings": False, "ipopt": ipopt}  # NaN at trial points: it backtracks
        self.solver = ca.nlpsol("ipopt_unicycle", "ipopt", {key: gr[key] for key in "xpfg"}, opts)
        free = np.full(self.n - 2 * self.k, np.inf)
        self.lbx, self.ubx = (
            np.r_[np.tile(sc.control_lower, self.k), -free],
            np.r_[np.tile(sc.control_upper, self.k), free],
        )
        self.build_time = time.perf_counter() - t0

    def solve(self, u0: np.ndarray, p: np.ndarray) -> tuple:
        w0 = np.concatenate([u0.ravel(), np.zeros(self.n - u0.size)])
        for _ in range(self.k + 1 if self.lifted else 0):  # the lifted values at u0 (stage t needs t - 1's)
            w0[u0.size :] = np.asarray(self.lift_fn(w0, p)).ravel()
        t0 = time.perf_counter()
        r = self.solver(x0=w0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0)
        seconds, st = time.perf_counter() - t0, self.solver.stats()
        u = np.array(r["x"]).ravel()[: u0.size].reshape(-1, 2)
        extra = {"solved": st["return_status"] == "Solve_Succeeded", "own": float(r["f"])}
        return u, st["return_status"], seconds, st["iter_count"], extra


def straight_line(sc, x0: np.ndarray) -> np.ndarray:
    """Turn in place toward the goal at the largest rate the bounds allow, then drive straight to it."""
    k, dt, lo, hi = sc.horizon, sc.dt, sc.control_lower, sc.control_upper
    delta = sc.goal[:2] - x0[:2]
    turn = (np.arctan2(delta[1], delta[0]) - x0[2] + np.pi) % (2 * np.pi) - np.pi
    n = int(np.ceil(abs(turn) / (dt * (hi[1] if turn > 0 else -lo[1])) - 1e-12))
    u = np.zeros((k, 2))
    u[:n, 1] = turn / (max(n, 1) * dt)
    u[n:, 0] = np.linalg.norm(delta) / ((k - n) * dt)
    return u


def route_start(sc, d: dict, x0: np.ndarray) -> np.ndarray:
    """Pure pursuit of the shortest global route, resampled into K + 1 points by arc length: v_t drives to
    point t + 1 along the heading, omega_t aims the next heading at point t + 2 (clipped to the bounds)."""
    pts = global_routes(x0[:2], sc.goal[:2], sc.obstacles, margin=d["margin"], k=1).routes[0].points
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    tg = np.linspace(0.0, s[-1], sc.horizon + 1)
    pts = np.column_stack([np.interp(tg, s, pts[:, 0]), np.interp(tg, s, pts[:, 1]), np.zeros(len(tg))])
    x, u = np.asarray(x0, float), np.zeros((sc.horizon, 2))
    for t in range(sc.horizon):
        u[t, 0] = (pts[t + 1, :2] - x[:2]) @ [np.cos(x[2]), np.sin(x[2])] / sc.dt
        aim = pts[min(t + 2, sc.horizon)] - step(x, u[t], sc.dt)
        u[t, 1] = ((np.arctan2(aim[1], aim[0]) - x[2] + np.pi) % (2 * np.pi) - np.pi) / sc.dt
        u[t] = np.clip(u[t], sc.control_lower, sc.control_upper)
        x = step(x, u[t], sc.dt)
    return u


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def plan_ours(planner, b, x0: np.ndarray) -> dict:
    t0 = time.perf_counter()
    r = planner.plan(b)
    seconds = time.perf_counter() - t0
    if not np.array_equal(r.states[0], x0):
        raise SystemExit(f"our plan starts at {r.states[0]}, the model at {x0}")
    return {"ours": (r.controls, r.status, seconds, r.iterations, {"solved": r.status == "solved", "own": r.cost})}


def run_scenario(name: str, a) -> dict:
    import casadi as ca

    sc = bp.load_scenario(name)
    d, planner, rng = _data(sc), bp.Planner(sc), np.random.default_rng(12)
    lo, hi, k = sc.control_lower, sc.control_upper, sc.horizon
    models, cost_fns, checks, rows = {}, {}, [], {}

    def check(what: str, b, p, u) -> float:  # the CasADi objective (shooting, m from u) against bp.evaluate_cost
        m = segment_samples(d, p[:3], u)
        if m not in cost_fns:
            gr = _graph(d, k, sc.goal, m, False)
            cost_fns[m] = ca.Function("J", [gr["x"], gr["p"]], [gr["f"]])
        ours, mine = bp.evaluate_cost(sc, b, u)[0], float(cost_fns[m](u.ravel(), p))
        checks.append((_rel(ours, mine), f"{name} {what}"))
        if not checks[-1][0] <= CHECK_TOLERANCE:
            raise SystemExit(f"{name}, {what}: CasADi {mine!r} vs bp.evaluate_cost {ours!r}: not the same problem")
        return ours

    for n, seed in enumerate([0, *range(a.seeds)]):  # pass 0: the untimed warm-up
        b = sc.initial_belief(a.particles, seed=seed)
        x0 = np.asarray(b.map_estimate(angles=sc.angles), float)
        p = np.concatenate([x0, np.asarray(b.scatter_about(x0, angles=sc.angles))[np.triu_indices(3)]])
        starts = {"line": straight_line(sc, x0), **({"route": route_start(sc, d, x0)} if sc.obstacles else {})}
        for j in range(3 if n else 0):  # random controls: uniform in the box, and the line perturbed
            check(f"seed {seed} random {j}", b, p, rng.uniform(lo, hi, size=(k, 2)))
            check(f"seed {seed} line + noise {j}", b, p, np.clip(starts["line"] + rng.normal(0, 0.3, (k, 2)), lo, hi))
        ms = {key: segment_samples(d, x0, u) for key, u in starts.items()}
        for key, u in starts.items():
            check(f"seed {seed} {key} start", b, p, u)
            if ms[key] not in models:
                models[ms[key]] = Ipopt(sc, d, ms[key], a.form, a.tol, a.max_iter)
        if seed % 2 == 0:
            res = {**plan_ours(planner, b, x0), **{key: models[ms[key]].solve(u, p) for key, u in starts.items()}}
        else:
            res = {**{key: models[ms[key]].solve(u, p) for key, u in starts.items()}, **plan_ours(planner, b, x0)}
        line = f"{name} seed {seed}"
        for key, (u, status, seconds, iterations, extra) in res.items():
            xs = rollout(x0, u, sc.dt)
            r = {"status": str(status), "time": seconds, "iterations": int(iterations), **extra}
            r["goal_error"] = float(np.abs(xs[-1, :2] - sc.goal[:2]).max())
            r["clear"] = not path_collisions(xs[:, :2], sc.obstacles) if sc.obstacles else True
            r["bound"] = float(max(np.max(lo - u), np.max(u - hi), 0.0))
            r["cost"] = check(f"seed {seed} {key} plan", b, p, u)
            r["ms"], r["good"] = seconds * 1e3, r["solved"] and r["clear"]
            rows.setdefault(key, []).extend([r] if n else [])
            line += f"; {key} {status} {seconds * 1e3:.1f} ms J {r['cost']:.6g}"
        print(line, file=sys.stderr)
    return {"rows": rows, "checks": checks, "builds": {m: mod.build_time for m, mod in models.items()}}


def table(name: str, out: dict) -> None:
    rows, keys = out["rows"], list(out["rows"])
    n, ours = len(rows["ours"]), rows["ours"]
    heads = {"ours": "ours (`bp.Planner.plan`)", "line": "IPOPT, straight-line start", "route": "IPOPT, route start"}

    def pct(rs, key, good=False) -> np.ndarray:  # p50, min, max of the ratio to ours (good: both solved and clear)
        ok = [(r, o) for r, o in zip(rs, ours, strict=True) if not good or (r["good"] and o["good"])]
        return np.percentile([r[key] / o[key] for r, o in ok], [50, 0, 100]) if ok else np.full(3, np.nan)

    def own(rs) -> float:
        return max((_rel(r["own"], r["cost"]) for r in rs if r["solved"]), default=np.nan)

    fmt = "{:.4f} [{:.4f}, {:.4f}]"
    specs = [
        ("solved", lambda rs: f"{sum(r['solved'] for r in rs)} / {n}"),
        ("statuses", lambda rs: ", ".join(f"{s} {c}" for s, c in Counter(r["status"] for r in rs).items())),
        (
            "MAP path collision-free (and solved)",
            lambda rs: f"{sum(r['clear'] for r in rs)} ({sum(r['good'] for r in rs)}) / {n}",
        ),
        ("position error at t = K, max", lambda rs: f"{max(r['goal_error'] for r in rs):.1e}"),
        ("bound violation, max", lambda rs: f"{max(r['bound'] for r in rs):.1e}"),
        ("cost (`bp.evaluate_cost`), p50", lambda rs: f"{np.median([r['cost'] for r in rs]):.5g}"),
        ("cost / ours, both solved and clear: p50 [min, max]", lambda rs: fmt.format(*pct(rs, "cost", True))),
        ("own objective vs `evaluate_cost`, solved: max rel.", lambda rs: f"{own(rs):.1e}"),
        ("iterations, p50", lambda rs: f"{np.median([r['iterations'] for r in rs]):.0f}"),
        ("time p50 / max, ms", lambda rs: f"{np.median([r['ms'] for r in rs]):.1f} / {max(r['ms'] for r in rs):.1f}"),
        ("time / ours per seed, p50 [min, max]", lambda rs: "{:.1f} [{:.1f}, {:.1f}]".format(*pct(rs, "ms"))),
    ]
    print(f"\n### {name} (K = {bp.load_scenario(name).horizon}, {n} belief seeds)\n")
    print("| | " + " | ".join(heads[k] for k in keys) + " |\n" + "|---" * (len(keys) + 1) + "|")
    for label, f in specs:
        print(f"| {label} | " + " | ".join(f(rows[k]) for k in keys) + " |")
    builds = ", ".join(f"{t * 1e3:.0f} ms (m = {m})" for m, t in out["builds"].items())
    print(f"\nCasADi graph + nlpsol build, not in IPOPT's times: {builds}. Own objective: ours the reported cost")
    print("(spread held along the solve's start), IPOPT's its final objective (m held at the start's).")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="belief seeds 0..seeds-1 (default 10)")
    ap.add_argument("--particles", type=int, default=1000, help="N (default 1000)")
    ap.add_argument("--form", choices=("lifted", "shooting"), default="lifted", help="IPOPT's variables")
    ap.add_argument("--tol", type=float, default=1e-8, help="IPOPT's tol (default 1e-8, its own)")
    ap.add_argument("--max-iter", type=int, default=3000, help="IPOPT's max_iter (default 3000, its own)")
    a = ap.parse_args(argv)
    try:
        import casadi  # noqa: F401
    except ImportError:
        print("error: CasADi is not installed: .venv/bin/python -m pip install casadi", file=sys.stderr)
        return 2
    results = {name: run_scenario(name, a) for name in ("unicycle-landmarks", "unicycle-two-walls")}
    checks = [c for r in results.values() for c in r["checks"]]
    rel, where = max(checks)
    print(f"CasADi objective against bp.evaluate_cost at {len(checks)} control sequences: largest relative")
    print(f"difference {rel:.1e} ({where}). IPOPT tol {a.tol:g}, max_iter {a.max_iter}, {a.form}; N = {a.particles}.")
    for name, out in results.items():
        table(name, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
