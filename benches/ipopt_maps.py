"""First plans on generated maps: ours against CasADi + IPOPT on the identical problem, in the same run.

    .venv/bin/python benches/ipopt_maps.py [--maps 10] [--beliefs 2] [--max-iter 3000]
        [--spread rollout|start] [--form lifted|shooting]

(``.venv/bin/python -m pip install casadi`` first.) For each map
``beliefplan.scenarios.random_map(seed)`` (seeds 0..maps-1, default ``covariance_scale`` 16) and
each initial-belief seed (0..beliefs-1, N = 1000 particles, K = 40), one first plan three ways:

1. ours: ``bp.plan(sc, b)`` with the default settings, timed around the call (MAP and scatter,
   convex phase, global routes, continuation, collision check);
2. IPOPT (through CasADi, exact first and second derivatives by AD, default options but
   ``tol``/``max_iter``) from the straight-line controls u_t = B^+ (goal - x_0) / K;
3. IPOPT from the shortest global route's controls, the first route our planner starts from
   (``beliefplan.geometry.global_routes`` with the scenario's margin, ``routes[0].controls``).

IPOPT minimises the cost ``bp.evaluate_cost`` computes, rewritten in CasADi: the belief term
sum_t trace(W(x_t) Phi_t S Phi_t^T) of the range sensor, the control cost u^T V u, the berth (each
covering ellipsoid grown by s Sigma_t, sqrt(s) standard deviations of the extended Kalman filter's
predicted spread Sigma_t, at every MAP state x_1..x_K) and the segment samples (the MAP penalty at the m - 1
interior points of every segment, counted above P_b as (pen - P_b)^3 / (pen + P_b)^2 / m), subject
to x_K = goal and |u_t|_2 <= u_max (written u_t^T u_t <= u_max^2). With ``--spread rollout`` (the
default) Sigma_t follows the controls, so the objective is ``bp.evaluate_cost(sc, b, u)`` at every
u; with ``--spread start`` it is frozen along the rollout of IPOPT's start, as our SQP freezes it
along each of its solves' starts. ``--form lifted`` (default) gives IPOPT the MAP states (and the
spreads) as variables tied by equality rows, a sparse Hessian; ``--form shooting`` the controls
only, as our SQP. Before any timing the CasADi objective is checked against ``bp.evaluate_cost``
at the straight line, the route start and our plan, and later at IPOPT's solutions: a relative
difference above 1e-9 stops the run, naming the plan.

The CasADi model (one per map; the belief's MAP and scatter are parameters) is built once; its
build time (graph and ``nlpsol``) is reported apart from IPOPT's solve times. Success: solved and
every segment of the MAP path clear of the true shapes (``beliefplan.geometry.path_collisions``).
IPOPT counts as solved at ``Solve_Succeeded`` only; its other statuses are listed.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter

import numpy as np

import beliefplan as bp
from beliefplan.geometry import covering_ellipses, global_routes, path_collisions
from beliefplan.scenarios import random_map

#: The largest relative difference between our cost and the CasADi objective the benchmark accepts.
CHECK_TOLERANCE = 1e-9


# ---------------------------------------------------------------- the problem's data, from the scenario


def _ellipsoids(sc) -> dict:
    """The covering ellipsoids as the core builds them (``ObstaclePenalty.add_from_geometry``):
    centre c, shape A = kappa R diag(1 / a^2) R^T, log M = ln P_b + kappa, kappa = ln(P_b / eps) /
    (r^2 - 1), r = min_j (a_j + delta) / a_j; checked against the core's penalty at random points."""
    ob = sc.data["obstacles"]
    margin = float(ob.get("margin", 0.1))
    pb = float(ob.get("boundary_value", 100.0))
    eps = float(ob.get("margin_value", 1e-6))
    centers, shapes, log_scales, semis, kappas = [], [], [], [], []
    for shape in sc.obstacles:
        for center, semi, axes in covering_ellipses(shape, sc.obstacle_max_aspect):
            ratio = min((a + margin) / a for a in semi)
            kappa = np.log(pb / eps) / (ratio * ratio - 1.0)
            a = axes @ np.diag(kappa / semi**2) @ axes.T
            centers.append(center)
            shapes.append(0.5 * (a + a.T))
            log_scales.append(np.log(pb) + kappa)
            semis.append(semi.min())
            kappas.append(kappa)
    e = {
        "c": np.array(centers),
        "A": np.array(shapes),
        "logm": np.array(log_scales),
        "kappa": np.array(kappas),
        "pb": pb,
        "scale": float(sc.penalty.covariance_scale),
        "min_semi": float(min(semis)),
    }
    rng = np.random.default_rng(0)
    pts = np.vstack([e["c"] + rng.normal(scale=0.3, size=e["c"].shape), rng.uniform(0, 10, size=(200, 2))])
    ours = np.asarray(sc.penalty.values(pts))
    mine = _penalty_np(e, pts)
    rel = np.abs(ours - mine) / np.maximum(np.abs(ours), 1e-300)
    if not np.all((rel <= 1e-12) | (np.abs(ours - mine) <= 1e-18)):
        raise SystemExit(f"{sc.name}: the ellipsoids rebuilt here differ from the core's penalty ({rel.max():.1e})")
    return e


def _penalty_np(e: dict, pts: np.ndarray) -> np.ndarray:
    d = pts[:, None, :] - e["c"][None, :, :]
    q = np.einsum("nei,eij,nej->ne", d, e["A"], d)
    return np.exp(e["logm"][None, :] - q).sum(axis=1)


def _sensor(sc) -> dict:
    """The range sensor: landmarks, noise variance sigma0^2 + sigma1^2 r^2, cost weight w (W = w sum_k d_k d_k^T)."""
    if sc.sensor_spec.kind != "range":
        raise SystemExit(f"{sc.name}: this benchmark writes the range sensor only, got {sc.sensor_spec.kind!r}")
    s = sc.data["sensor"]
    lm = np.asarray(sc.sensor_spec.landmarks, float)
    k = len(lm)
    s0 = np.broadcast_to(np.asarray(s.get("sigma0", 0.05), float), (k,))
    s1 = np.broadcast_to(np.asarray(s.get("sigma1", 0.1), float), (k,))
    pos = s.get("position", [0, 1])
    if list(pos) != [0, 1]:
        raise SystemExit(f"{sc.name}: this benchmark expects the position in state components 0 and 1")
    return {"L": lm, "v0": s0**2, "v1": s1**2, "w": float(s.get("weight", 1.0))}


def _segment_samples(sc, e: dict) -> int:
    """m as ``PlanningProblem::segment_samples_for``: the scenario's, else ceil(2 L / a_min), L =
    |B|_2 u_max the one-step reach, a_min the smallest covering semi-axis, in 1..64."""
    m = sc.data["obstacles"].get("segment_samples")
    if m is not None:
        return int(m)
    reach = np.linalg.norm(sc.dynamics_spec.b, 2) * sc.u_max
    return int(np.clip(np.ceil(2.0 * reach / e["min_semi"]), 1, 64))


def _moments(b) -> tuple[np.ndarray, np.ndarray]:
    """The planner's x_0 (the belief's MAP, default estimator) and the scatter about it."""
    x0 = np.asarray(b.map_estimate(), float)
    return x0, np.asarray(b.scatter_about(x0), float)


def _spread_np(sc, sens: dict, x0: np.ndarray, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``cost::predicted_spread`` in NumPy (innovation form, as the core): Sigma_1..Sigma_K, (K, 2, 2)."""
    dyn = sc.dynamics_spec
    gqg = dyn.g @ dyn.q @ dyn.g.T
    x, sigma, out = x0.copy(), s.copy(), []
    for ut in u:
        prior = dyn.a @ sigma @ dyn.a.T + gqg
        prior = 0.5 * (prior + prior.T)
        x = dyn.a @ x + dyn.b @ ut
        d = x[None, :] - sens["L"]
        r2 = (d * d).sum(axis=1)
        h = d / np.maximum(np.sqrt(r2), 1e-12)[:, None]
        ph = prior @ h.T
        post = prior - ph @ np.linalg.solve(h @ ph + np.diag(sens["v0"] + sens["v1"] * r2), ph.T)
        sigma = 0.5 * (post + post.T)
        out.append(sigma)
    return np.array(out)


# ---------------------------------------------------------------- the CasADi model


def _inv2(m00, m01, m11):
    """Inverse of the symmetric 2 x 2 matrix [[m00, m01], [m01, m11]]: (i00, i01, i11, det)."""
    det = m00 * m11 - m01 * m01
    return m11 / det, -m01 / det, m00 / det, det


class CasadiModel:
    """The first-plan problem of one map in CasADi (SX). ``form="shooting"``: the K n_u controls are
    the variables (single shooting, as our SQP); ``form="lifted"``: the MAP states x_1..x_K too
    (and with ``spread="rollout"`` the spreads Sigma_1..Sigma_K), tied to the controls by equality
    rows (the same problem, a sparse Hessian). Parameters p = (x_0, S_00, S_01, S_11[, Sigma_t for
    t = 1..K with ``spread="start"``])."""

    def __init__(self, sc, spread: str = "rollout", form: str = "lifted", max_iter: int = 3000, tol: float = 1e-8):
        import casadi as ca

        t0 = time.perf_counter()
        dyn = sc.dynamics_spec
        if not np.array_equal(dyn.a, np.eye(2)) or sc.control_dim != 2 or sc.state_dim != 2:
            raise SystemExit(f"{sc.name}: this benchmark writes x' = x + B u in the plane only")
        self.sc, self.spread, self.form, self.k = sc, spread, form, sc.horizon
        self.ell, self.sens = _ellipsoids(sc), _sensor(sc)
        self.m = _segment_samples(sc, self.ell)
        e, sens, k = self.ell, self.sens, self.k
        v, bmat = np.asarray(sc.control_weight, float), np.asarray(dyn.b, float)
        gqg = dyn.g @ dyn.q @ dyn.g.T
        tau, w_seg = e["pb"], 1.0 / self.m
        a_inv = np.linalg.inv(e["A"])
        lifted, frozen = form == "lifted", spread == "start"

        u = ca.SX.sym("u", 2 * k)
        xv = ca.SX.sym("x", 2 * k) if lifted else None
        sv = ca.SX.sym("Sigma", 3 * k) if lifted and not frozen else None
        x0 = ca.SX.sym("x0", 2)
        s = ca.SX.sym("S", 3)
        sig_p = ca.SX.sym("Sigma", 3 * k) if frozen else None
        params = [x0, s] + ([sig_p] if frozen else [])
        eqs = []

        def q_num(i, px, py):  # (p - c_i)^T A_i (p - c_i), ellipsoid i's numeric shape
            dx, dy = px - e["c"][i, 0], py - e["c"][i, 1]
            a = e["A"][i]
            return a[0, 0] * dx * dx + 2.0 * a[0, 1] * dx * dy + a[1, 1] * dy * dy

        def ekf(sig, px, py):
            """Prior Sigma + G Q G^T, update in information form (P^-1 + sum_k h_k h_k^T / n_k)^-1."""
            p00, p01, p11 = sig[0] + gqg[0, 0], sig[1] + 0.5 * (gqg[0, 1] + gqg[1, 0]), sig[2] + gqg[1, 1]
            i00, i01, i11, _ = _inv2(p00, p01, p11)
            for (lx, ly), v0, v1 in zip(sens["L"], sens["v0"], sens["v1"], strict=True):
                dx, dy = px - lx, py - ly
                r2 = dx * dx + dy * dy
                c = 1.0 / (r2 * (v0 + v1 * r2))
                i00, i01, i11 = i00 + c * dx * dx, i01 + c * dx * dy, i11 + c * dy * dy
            return _inv2(i00, i01, i11)[:3]

        xs = [(x0[0], x0[1])]
        for t in range(k):
            ux, uy = u[2 * t], u[2 * t + 1]
            px, py = xs[-1]
            nx_, ny_ = px + bmat[0, 0] * ux + bmat[0, 1] * uy, py + bmat[1, 0] * ux + bmat[1, 1] * uy
            if lifted:
                eqs += [xv[2 * t] - nx_, xv[2 * t + 1] - ny_]
                xs.append((xv[2 * t], xv[2 * t + 1]))
            else:
                xs.append((nx_, ny_))

        f = 0
        for t in range(k):  # control cost u^T V u
            ux, uy = u[2 * t], u[2 * t + 1]
            f += v[0, 0] * ux * ux + (v[0, 1] + v[1, 0]) * ux * uy + v[1, 1] * uy * uy
        sig = (s[0], s[1], s[2])  # the berth's spread, from the scatter along the rollout
        for t in range(1, k + 1):
            px, py = xs[t]
            # Belief term: w sum_k d_k^T S d_k (A = I: Phi_t S Phi_t^T = S).
            f += sens["w"] * sum(
                s[0] * (px - lx) ** 2 + 2.0 * s[1] * (px - lx) * (py - ly) + s[2] * (py - ly) ** 2
                for lx, ly in sens["L"]
            )
            if frozen:
                sig = (sig_p[3 * (t - 1)], sig_p[3 * (t - 1) + 1], sig_p[3 * (t - 1) + 2])
            elif lifted:
                new = ekf(sig, px, py)
                sig = (sv[3 * (t - 1)], sv[3 * (t - 1) + 1], sv[3 * (t - 1) + 2])
                eqs += [sig[j] - new[j] for j in range(3)]
            else:
                sig = ekf(sig, px, py)
            # Berth: each covering E = kappa A^-1 grown to E' = (1 + 1/p) E + (1 + p) C,
            # C = s Sigma_t, 1/p^2 = tr(E^-1 C) / 2, the penalty M exp(-kappa d^T E'^-1 d).
            c00, c01, c11 = (e["scale"] * z for z in sig)
            for i in range(len(e["c"])):
                dx, dy = px - e["c"][i, 0], py - e["c"][i, 1]
                if e["scale"] == 0.0:
                    f += ca.exp(e["logm"][i] - q_num(i, px, py))
                    continue
                ai, kap = e["A"][i], e["kappa"][i]
                rt = ca.sqrt((ai[0, 0] * c00 + (ai[0, 1] + ai[1, 0]) * c01 + ai[1, 1] * c11) / kap / 2.0)
                alpha, beta = 1.0 + rt, 1.0 + 1.0 / rt
                b00 = alpha * kap * a_inv[i, 0, 0] + beta * c00
                b01 = alpha * kap * 0.5 * (a_inv[i, 0, 1] + a_inv[i, 1, 0]) + beta * c01
                b11 = alpha * kap * a_inv[i, 1, 1] + beta * c11
                j00, j01, j11, _ = _inv2(b00, b01, b11)
                q = kap * (j00 * dx * dx + 2.0 * j01 * dx * dy + j11 * dy * dy)
                f += ca.exp(e["logm"][i] - q)
        for t in range(1, k + 1):  # segment samples: the MAP penalty between x_{t-1} and x_t
            (ax, ay), (bx, by) = xs[t - 1], xs[t]
            for j in range(1, self.m):
                r = j / self.m
                px, py = (1.0 - r) * ax + r * bx, (1.0 - r) * ay + r * by
                pen = sum(ca.exp(e["logm"][i] - q_num(i, px, py)) for i in range(len(e["c"])))
                f += w_seg * ca.fmax(pen - tau, 0.0) ** 3 / (pen + tau) ** 2
        xk = ca.vertcat(*xs[-1])
        g = ca.vertcat(*eqs, xk - ca.DM(sc.goal), *[u[2 * t] ** 2 + u[2 * t + 1] ** 2 for t in range(k)])
        w = ca.vertcat(u, *([xv] if lifted else []), *([sv] if sv is not None else []))
        p = ca.vertcat(*params)
        self.graph_time = time.perf_counter() - t0
        self.cost_fn = ca.Function("J", [w, p], [f])
        self.solver = ca.nlpsol(
            "ipopt_map",
            "ipopt",
            {"x": w, "p": p, "f": f, "g": g},
            {
                "print_time": False,
                "show_eval_warnings": False,  # NaN at trial points (lifted spreads off the PD cone): IPOPT backtracks
                "ipopt": {"print_level": 0, "sb": "yes", "tol": tol, "max_iter": int(max_iter)},
            },
        )
        self.n_eq = len(eqs) + 2
        self.lbg = np.concatenate([np.zeros(self.n_eq), np.full(k, -np.inf)])
        self.ubg = np.concatenate([np.zeros(self.n_eq), np.full(k, sc.u_max**2)])
        self.build_time = time.perf_counter() - t0

    def _spread(self, x0, s, u) -> np.ndarray:
        sig = _spread_np(self.sc, self.sens, x0, s, u)
        return np.column_stack([sig[:, 0, 0], sig[:, 0, 1], sig[:, 1, 1]]).ravel()

    def lift(self, x0, s, u: np.ndarray) -> np.ndarray:
        """The decision vector of controls u: u, and when lifted their rollout (and spreads)."""
        w = [np.ravel(u)]
        if self.form == "lifted":
            w.append(np.ravel(x0 + np.cumsum(u @ self.sc.dynamics_spec.b.T, axis=0)))
            if self.spread == "rollout":
                w.append(self._spread(x0, s, u))
        return np.concatenate(w)

    def params(self, x0: np.ndarray, s: np.ndarray, nominal: np.ndarray) -> np.ndarray:
        """p for a belief (x_0, S); with ``spread="start"``, Sigma_t along the rollout of ``nominal``."""
        p = [x0, [s[0, 0], 0.5 * (s[0, 1] + s[1, 0]), s[1, 1]]]
        if self.spread == "start":
            p.append(self._spread(x0, s, nominal))
        return np.concatenate([np.ravel(z) for z in p])

    def cost(self, x0, s, u: np.ndarray, nominal=None) -> float:
        """The CasADi objective at controls u (spread frozen along ``nominal``, default u)."""
        return float(self.cost_fn(self.lift(x0, s, u), self.params(x0, s, u if nominal is None else nominal)))

    def solve(self, x0, s, u_init: np.ndarray) -> dict:
        p = self.params(x0, s, u_init)
        t0 = time.perf_counter()
        r = self.solver(x0=self.lift(x0, s, u_init), p=p, lbg=self.lbg, ubg=self.ubg)
        dt = time.perf_counter() - t0
        st = self.solver.stats()
        u = np.array(r["x"]).ravel()[: 2 * self.k].reshape(-1, 2)
        # The MAP path is the controls' rollout (lifted: IPOPT's states agree to its tolerance).
        states = np.vstack([x0, x0 + np.cumsum(u @ self.sc.dynamics_spec.b.T, axis=0)])
        return {
            "time": dt,
            "status": str(st.get("return_status")),
            "solved": st.get("return_status") == "Solve_Succeeded",
            "iterations": int(st.get("iter_count", -1)),
            "cost": float(r["f"]),
            "controls": u,
            "states": states,
            "terminal_violation": float(np.abs(states[-1] - self.sc.goal).max()),
            "bound_violation": float(max(0.0, np.linalg.norm(u, axis=1).max() - self.sc.u_max)),
        }


# ---------------------------------------------------------------- the benchmark


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def _check(model: CasadiModel, sc, b, x0, s, name: str, u: np.ndarray) -> float:
    """Relative difference of the CasADi objective and ``bp.evaluate_cost`` at u; stops the run above the tolerance."""
    ours, _ = bp.evaluate_cost(sc, b, u)
    mine = model.cost(x0, s, u)
    rel = _rel(ours, mine)
    if not rel <= CHECK_TOLERANCE:
        raise SystemExit(
            f"{sc.name}, {name}: CasADi objective {mine!r} against bp.evaluate_cost {ours!r} "
            f"(relative difference {rel:.2e} > {CHECK_TOLERANCE:g}): not the same problem, no benchmark"
        )
    return rel


def _record(solved: bool, states, sc, cost: float, iterations: int, seconds: float, status: str, **extra) -> dict:
    free = bool(np.all(np.isfinite(states))) and not path_collisions(states, sc.obstacles)
    return {
        "solved": bool(solved),
        "free": bool(free),
        "success": bool(solved and free),
        "cost": cost,
        "iterations": int(iterations),
        "time": seconds,
        "status": status,
        **extra,
    }


def _row(name: str, rs: list[dict]) -> str:
    t = np.array([r["time"] for r in rs]) * 1e3
    return (
        f"| {name} | {len(rs)} | {100 * np.mean([r['solved'] for r in rs]):.0f} % | "
        f"{100 * np.mean([r['success'] for r in rs]):.0f} % | {np.median([r['iterations'] for r in rs]):.0f} | "
        f"{np.percentile(t, 50):.1f} | {np.percentile(t, 99):.1f} |"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=10, help="random maps, seeds 0..maps-1 (default 10)")
    ap.add_argument("--beliefs", type=int, default=2, help="initial-belief seeds per map (default 2)")
    ap.add_argument("--particles", type=int, default=1000, help="N (default 1000)")
    ap.add_argument("--max-iter", type=int, default=3000, help="IPOPT's max_iter (default 3000, IPOPT's own)")
    ap.add_argument("--tol", type=float, default=1e-8, help="IPOPT's tol (default 1e-8, IPOPT's own)")
    ap.add_argument(
        "--spread",
        choices=("rollout", "start"),
        default="rollout",
        help="the berth's spread in IPOPT's objective: along the controls (= bp.evaluate_cost, default) "
        "or frozen along the IPOPT start's rollout (as our SQP freezes it per solve)",
    )
    ap.add_argument(
        "--form",
        choices=("lifted", "shooting"),
        default="lifted",
        help="IPOPT's variables: the controls and the MAP states (and spreads) tied by equality rows "
        "(default: a sparse Hessian, IPOPT's faster form here) or the controls only (single shooting)",
    )
    a = ap.parse_args(argv)
    if a.maps < 1 or a.beliefs < 1 or a.particles < 1 or a.max_iter < 1:
        print("error: --maps, --beliefs, --particles and --max-iter must be >= 1", file=sys.stderr)
        return 2
    try:
        import casadi  # noqa: F401
    except ImportError:
        print("error: CasADi is not installed: .venv/bin/python -m pip install casadi", file=sys.stderr)
        return 2

    methods = {"ours": "ours: `bp.plan` (default settings)", "line": "IPOPT, straight-line start"}
    methods["route"] = "IPOPT, global-route start"
    out: dict[str, list[dict]] = {key: [] for key in methods}
    builds, checks, cost_ratio = [], [], {"line": [], "route": []}
    k_routes = bp.SqpSettings().global_routes
    samples = []
    for seed in range(a.maps):
        sc = random_map(seed)
        model = CasadiModel(sc, a.spread, a.form, a.max_iter, a.tol)
        builds.append(model.build_time)
        samples.append(model.m)
        margin = float(sc.data["obstacles"]["margin"])
        for bs in range(a.beliefs):
            b = sc.initial_belief(a.particles, seed=bs)
            x0, s = _moments(b)
            line = np.tile(np.linalg.pinv(sc.dynamics_spec.b) @ (sc.goal - x0) / sc.horizon, (sc.horizon, 1))
            # The routes our planner starts from (the same call as the core's, k = its global_routes): the shortest.
            routes = global_routes(
                x0, sc.goal, sc.obstacles, margin=margin, k=k_routes, horizon=sc.horizon, u_max=sc.u_max
            )
            route = routes.routes[0].controls
            t0 = time.perf_counter()
            r = bp.plan(sc, b)
            dt = time.perf_counter() - t0
            if not np.array_equal(r.states[0], x0):
                raise SystemExit(f"{sc.name} belief {bs}: our plan starts at {r.states[0]}, the model at {x0}")
            ours_eval = bp.evaluate_cost(sc, b, r.controls)[0]
            # The check, before IPOPT's timing: the same objective at three control sequences.
            for name, u in (("straight line", line), ("route start", route), ("our plan", r.controls)):
                checks.append((_check(model, sc, b, x0, s, name, u), f"{sc.name} belief {bs} {name}"))
            out["ours"].append(
                _record(r.status == "solved", r.states, sc, ours_eval, r.iterations, dt, r.status, reported_cost=r.cost)
            )
            for key, u_init in (("line", line), ("route", route)):
                d = model.solve(x0, s, u_init)
                cost = float("nan")
                if np.all(np.isfinite(d["controls"])):
                    _check(model, sc, b, x0, s, f"IPOPT's solution from the {key} start", d["controls"])
                    cost = bp.evaluate_cost(sc, b, d["controls"])[0]
                violation = max(d["terminal_violation"], d["bound_violation"])
                out[key].append(
                    _record(
                        d["solved"], d["states"], sc, cost, d["iterations"], d["time"], d["status"], violation=violation
                    )
                )
                if out[key][-1]["success"] and out["ours"][-1]["success"]:
                    cost_ratio[key].append(out[key][-1]["cost"] / ours_eval)
            print(
                f"{sc.name} belief {bs}: ours {r.status} {dt * 1e3:.0f} ms, "
                + ", ".join(
                    f"IPOPT {k} {out[k][-1]['status']} {out[k][-1]['time'] * 1e3:.0f} ms" for k in ("line", "route")
                ),
                file=sys.stderr,
                flush=True,
            )

    worst = max(checks)
    print(
        f"\n{a.maps} random maps x {a.beliefs} belief seeds, N = {a.particles}, K = {sc.horizon}, "
        f"u_max {sc.u_max}, covariance_scale {model.ell['scale']:g}; IPOPT tol {a.tol:g}, max_iter {a.max_iter}, "
        f"spread {a.spread!r}, form {a.form!r}; segment samples m = {min(samples)}-{max(samples)}\n"
    )
    print(
        f"Objective check: CasADi against bp.evaluate_cost at {len(checks)} control sequences, "
        f"largest relative difference {worst[0]:.2e} ({worst[1]})\n"
    )
    print(
        "| method | plans | solved % | success (solved and collision-free) % | iterations p50 | time p50 ms | time p99 ms |"
    )
    print("|---|---|---|---|---|---|---|")
    for key, name in methods.items():
        print(_row(name, out[key]))
    t_ours = np.median([r["time"] for r in out["ours"]])
    print()
    build_ms = np.array(builds) * 1e3
    print(
        f"CasADi graph and nlpsol build, once per map (not in IPOPT's times): "
        f"p50 {np.median(build_ms):.0f} ms, max {build_ms.max():.0f} ms"
    )
    for key in ("line", "route"):
        t = np.median([r["time"] for r in out[key]])
        good = [r["time"] for r in out[key] if r["success"]]
        ratio = cost_ratio[key]
        print(
            f"{methods[key]}: median time / ours = {t / t_ours:.2f}x (ours {t_ours * 1e3:.1f} ms, IPOPT {t * 1e3:.1f} ms"
            + (f"; IPOPT over its {len(good)} successes {np.median(good) * 1e3:.1f} ms" if good else "")
            + "); "
            f"statuses {dict(Counter(r['status'] for r in out[key]))}; largest constraint violation "
            f"{max(r['violation'] for r in out[key]):.1e}"
            + (
                f"; cost / ours where both succeed: median {np.median(ratio):.4f} (min {min(ratio):.4f}, "
                f"max {max(ratio):.4f}, {len(ratio)} plans)"
                if ratio
                else ""
            )
        )
    print(f"ours: statuses {dict(Counter(r['status'] for r in out['ours']))}")
    drift = [_rel(r["cost"], r["reported_cost"]) for r in out["ours"]]
    print(
        "ours: costs above are bp.evaluate_cost at the plan (the berth's spread along the plan); "
        f"the plan's own reported cost (spread frozen along its last solve's start) differs by up to {max(drift):.1e} relative"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
