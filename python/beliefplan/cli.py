"""The ``beliefplan`` command-line tool."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .closed_loop import HORIZON_POLICIES, POLICIES, run
from .evaluation import EvaluationInterrupted, evaluate, terminate_workers
from .planning import Planner
from .scenario import ScenarioError, builtin_scenarios, load_scenario


def _to_json(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, dict):
        return {k: _to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_json(v) for v in obj]
    return obj


def _cmd_run(args) -> int:
    sc = load_scenario(args.scenario)
    every = max(1, (sc.horizon if args.horizon is None else args.horizon) // 2)
    r = run(
        sc,
        args.policy,
        n_particles=args.particles,
        seed=args.seed,
        horizon=args.horizon,
        horizon_policy=args.horizon_policy,
        max_steps=args.max_steps,
        record_particles=range(0, args.max_steps + 1, every) if args.plot else (),
    )
    print(f"scenario {sc.name}: policy {r.policy}, horizon policy {r.horizon_policy}, seed {r.seed}")
    print(f"  status               {r.status}" + (f" ({r.message})" if r.message else ""))
    print(f"  steps                {r.steps}  (plans {len(r.plans)})")
    print(f"  P(b, r, goal)        {r.goal_probability[-1]:.3f}  (threshold {sc.goal_threshold})")
    print(f"  true distance        {r.final_true_error:.4f}  (goal radius {r.goal_radius})")
    print(f"  estimate error       {r.final_estimate_error:.4f}  (|x_map - x_true| at the stop)")
    print(f"  control effort       {r.control_effort:.4f}")
    if r.obstacles:
        print(f"  collisions           {r.collisions}  (segments of the true path touching an obstacle)")
    if len(r.plan_times):
        print(
            f"  plan time            median {np.median(r.plan_times) * 1e3:.3f} ms, max {np.max(r.plan_times) * 1e3:.3f} ms"
        )
    print(f"  wall time            {r.wall_time * 1e3:.1f} ms")
    if args.json:
        out = {k: _to_json(v) for k, v in vars(r).items()}
        out.update(success=r.success, final_true_error=r.final_true_error, final_estimate_error=r.final_estimate_error)
        with open(args.json, "w") as f:
            json.dump(out, f)
        print(f"wrote {args.json}")
    if args.plot:
        _save_plot(
            args.plot,
            lambda ax: (
                _plots().plot_scenario(sc, ax, extra_points=[r.true_states, r.map_estimates]),
                _plots().plot_run(r, ax, plans=True),
                ax.legend(loc="best", fontsize=7),
            ),
        )
    if args.gif:
        try:
            import matplotlib

            matplotlib.use("Agg")
        except ImportError:
            raise ValueError("--gif needs matplotlib and Pillow: pip install 'beliefplan[plot]'") from None
        print(f"wrote {_plots().animate_run(r, sc, args.gif)}")
    return 0 if r.success else 1


def _cmd_evaluate(args) -> int:
    from .evaluation import default_executor

    sc = load_scenario(args.scenario)
    policies = args.policy.split(",") if args.policy is not None else ["belief", "baseline"]
    bad = [repr(p) for p in policies if p not in POLICIES]
    if bad:
        raise ValueError(f"--policy: unknown {', '.join(bad)}; choose from {', '.join(POLICIES)} (comma-separated)")
    if len(set(policies)) != len(policies):
        raise ValueError(f"--policy: {args.policy!r} names a policy twice")
    if args.runs < 1:
        raise ValueError(f"--runs must be >= 1, got {args.runs}")
    summaries, evaluations = [], []
    interrupted = None
    ex = default_executor(args.workers)
    try:
        for pol in policies:
            ev = evaluate(
                sc,
                pol,
                runs=args.runs,
                seed=args.seed,
                executor=ex,
                progress=None,
                n_particles=args.particles,
                horizon=args.horizon,
                horizon_policy=args.horizon_policy,
                max_steps=args.max_steps,
            )
            summaries.append(ev.summary())
            evaluations.append(ev)
            if any(f["error"].startswith("BrokenProcessPool") for f in ev.failed):
                # A worker died (the OOM killer): the pool is broken; the next policy gets a new one.
                ex.shutdown(wait=False, cancel_futures=True)
                ex = default_executor(args.workers)
    except EvaluationInterrupted as e:
        # Ctrl-C: the queued runs are cancelled and the workers ended now; the
        # runs that finished are reported (and written to --json).
        terminate_workers(ex)
        interrupted = e.evaluation
        if interrupted.records:
            summaries.append(interrupted.summary())
            evaluations.append(interrupted)
    finally:
        if interrupted is None:
            ex.shutdown()
    if interrupted is not None:
        sys.stderr.write("\n")
    if summaries:
        _print_evaluation_table(sc, args, summaries)
    if args.json:
        with open(args.json, "w") as f:
            # One entry per policy: its summary, its finished runs' records and its failed runs.
            out = [
                {**s, "records": ev.records, "failed": ev.failed} for s, ev in zip(summaries, evaluations, strict=True)
            ]
            json.dump(_to_json(out), f, indent=2)
        print(f"wrote {args.json}")
    if args.plot and evaluations:
        _save_plot(args.plot, lambda ax: _plots().plot_evaluation(evaluations, ax))
    failed = [(ev.policy, f["seed"]) for ev in evaluations for f in ev.failed]
    if failed:
        seeds = ", ".join(f"{pol} seed {seed}" for pol, seed in failed[:10]) + (" ..." if len(failed) > 10 else "")
        first = next(f["error"] for ev in evaluations for f in ev.failed)
        print(f"beliefplan: {len(failed)} runs failed ({seeds}): {first}", file=sys.stderr)
    if interrupted is not None:
        done = sum(len(ev.records) for ev in evaluations)
        print(
            f"beliefplan: interrupted: {done} runs finished ({interrupted.policy}: "
            f"{len(interrupted.records)} of {interrupted.runs})",
            file=sys.stderr,
        )
        return 130
    return 1 if failed else 0


def _print_evaluation_table(sc, args, summaries) -> None:
    print(f"scenario {sc.name}: {args.runs} runs per policy, seed {args.seed}, horizon policy {args.horizon_policy}")
    cols = [
        ("policy", "policy", "{}"),
        ("success", "success_rate", "{:.1%}"),
        ("reached", "reached_rate", "{:.1%}"),
        ("steps", "steps_mean", "{:.1f}"),
        ("true err", "final_true_error_mean", "{:.4f}"),
        ("est err", "final_estimate_error_mean", "{:.4f}"),
        ("effort", "control_effort_mean", "{:.3f}"),
        ("plan p50 ms", "plan_time_ms_p50", "{:.3f}"),
        ("plan p99 ms", "plan_time_ms_p99", "{:.3f}"),
        ("run ms", "run_time_ms_mean", "{:.1f}"),
        ("collided", "runs_with_collision", "{}"),
        ("unconverged plans", "unconverged_plans", "{}"),
    ]
    print("| " + " | ".join(c[0] for c in cols) + " |")
    print("|" + "|".join("---" for _ in cols) + "|")
    for s in summaries:
        print("| " + " | ".join(fmt.format(s[key]) for _, key, fmt in cols) + " |")
    by = {s["policy"]: s for s in summaries}
    if "belief" in by and "baseline" in by and by["baseline"]["final_true_error_mean"] > 0:
        ratio = by["belief"]["final_true_error_mean"] / by["baseline"]["final_true_error_mean"]
        print(f"final true error, belief / baseline: {ratio:.2f}")


def _cmd_scenarios(args) -> int:
    for name in builtin_scenarios():
        sc = load_scenario(name)
        print(f"{name:24s} {sc.description}")
    return 0


def _cmd_plan(args) -> int:
    sc = load_scenario(args.scenario)
    belief = sc.initial_belief(args.particles, seed=args.seed)
    settings = {"verbose": args.verbose}
    planner = Planner(sc, settings)
    res = planner.plan(belief, args.horizon)
    print(f"scenario {sc.name}: {belief.n_particles} particles, horizon {res.horizon}")
    print(res)
    if args.show_trajectory:
        print("   t        x_map                u")
        for t in range(res.horizon + 1):
            x = np.array2string(res.states[t], precision=4, floatmode="fixed")
            u = np.array2string(res.controls[t], precision=4, floatmode="fixed") if t < res.horizon else ""
            print(f"{t:4d}  {x:22s} {u}")
    if args.json:
        out = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(res).items()}
        out.update(scenario=sc.name, particles=belief.n_particles, seed=args.seed)
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
        print(f"wrote {args.json}")
    if args.plot:
        _save_plot(
            args.plot,
            lambda ax: (
                _plots().plot_scenario(sc, ax, extra_points=[res.states]),
                _plots().plot_plan(res, ax, belief=belief, heading=sc.angles[0] if sc.angles else None),
                ax.legend(loc="best", fontsize=7),
            ),
        )
    return 0 if res.success else 1


def _plots():
    from . import plots

    return plots


def _save_plot(path, draw) -> None:
    """Draws on a fresh figure and saves it (PNG, PDF or SVG by the file's extension)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ValueError("--plot needs matplotlib: pip install 'beliefplan[plot]'") from None
    fig, ax = plt.subplots(figsize=(7, 5))
    draw(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def _cmd_figures(args) -> int:
    from .figures import paper_figures

    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ValueError("figures need matplotlib: pip install 'beliefplan[plot]'") from None
    if args.particles < 1:
        raise ValueError(f"--particles must be >= 1, got {args.particles}")
    for p in paper_figures(args.out, particles=args.particles, seed=args.seed):
        print(f"wrote {p}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="beliefplan", description="Feedback motion planning under non-Gaussian uncertainty."
    )
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.set_defaults(func=_cmd_scenarios)
    s = sub.add_parser("plan", help="plan once from a scenario's initial belief and print the plan")
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--particles", type=int, default=None, help="number of particles (default: the scenario's)")
    s.add_argument("--horizon", type=int, default=None, help="planning horizon K (default: the scenario's)")
    s.add_argument("--seed", type=int, default=0, help="seed of the initial particles (default 0)")
    s.add_argument("--json", metavar="FILE", help="also write the result as JSON")
    s.add_argument("--show-trajectory", action="store_true", help="print the MAP trajectory and controls")
    s.add_argument("--verbose", action="store_true", help="print one line per SQP iteration")
    s.add_argument("--plot", metavar="FILE", help="draw the plan over the scenario's map (PNG/PDF/SVG)")
    s.set_defaults(func=_cmd_plan)

    def loop_args(s):
        s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
        s.add_argument("--particles", type=int, default=None, help="number of particles (default: the scenario's)")
        s.add_argument("--horizon", type=int, default=None, help="planning horizon K (default: the scenario's)")
        s.add_argument(
            "--horizon-policy",
            choices=HORIZON_POLICIES,
            default="shrinking",
            help="shrinking (K, K-1, ...; default), receding (K every step) or deviation (replan when "
            "the MAP leaves the plan)",
        )
        s.add_argument("--max-steps", type=int, default=200, help="step limit (default 200)")
        s.add_argument("--seed", type=int, default=0, help="seed (default 0)")
        s.add_argument("--json", metavar="FILE", help="also write the result as JSON")

    s = sub.add_parser(
        "run", help="one closed-loop episode: plan, act, observe, filter, replan until the belief is at the goal"
    )
    loop_args(s)
    s.add_argument("--plot", metavar="FILE", help="draw the true and MAP paths and the plans over the map")
    s.add_argument("--gif", metavar="FILE", help="an animation of the run (GIF, matplotlib's Pillow writer)")
    s.add_argument(
        "--policy",
        choices=POLICIES,
        default="belief",
        help="belief (the paper's cost; default) or baseline (belief term off)",
    )
    s.set_defaults(func=_cmd_run)

    s = sub.add_parser("evaluate", help="Monte Carlo evaluation: many seeded runs, with and without the belief cost")
    loop_args(s)
    s.add_argument("--runs", type=int, default=100, help="runs per policy (default 100)")
    s.add_argument(
        "--policy",
        default=None,
        help="comma-separated policies among belief, baseline, platt (Platt's Problem 1 with its "
        "Algorithm 1; light-dark scenarios); default: belief,baseline",
    )
    s.add_argument("--workers", type=int, default=None, help="worker processes (default: one per CPU)")
    s.add_argument("--plot", metavar="FILE", help="histograms of the final true error, one per policy")
    s.set_defaults(func=_cmd_evaluate)

    s = sub.add_parser("figures", help="the paper's three figures as PNG (light-dark, two walls, house)")
    s.add_argument("--out", default=".", help="directory to write them into (default: the current one)")
    s.add_argument("--particles", type=int, default=1000, help="particles of the initial beliefs (default 1000)")
    s.add_argument("--seed", type=int, default=0, help="seed of the initial particles (default 0)")
    s.set_defaults(func=_cmd_figures)

    from . import table as _table

    s = sub.add_parser(
        "table",
        help="the paper's Table I: our planner against Platt's convex RHC, with peers",
        description=_table.__doc__.split("\n\n")[0],
    )
    _table.add_arguments(s)
    s.set_defaults(func=_table.run_from_args)
    return p


def _check_output(path: str, option: str) -> None:
    """An output file the command will write: checked before any work, so a
    bad path fails at once (not after every run) with one line."""
    import os

    if path == "":
        raise ValueError(f"{option}: the path is empty")
    if os.path.isdir(path):
        raise ValueError(f"{option} {path!r} is a directory; give a file name")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise ValueError(f"{option} {path!r}: the directory {parent!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise ValueError(f"{option} {path!r}: the directory {parent!r} is not writable")


def _check_args(args) -> None:
    """Arguments every command checks before its work: output paths, counts."""
    for attr in ("json", "plot", "gif"):
        path = getattr(args, attr, None)
        if path is not None:
            _check_output(path, f"--{attr}")
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    out = getattr(args, "out", None)
    if args.command == "figures" and out is not None:
        import os

        if os.path.exists(out) and not os.path.isdir(out):
            raise ValueError(f"--out {out!r} is not a directory")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        _check_args(args)
        return args.func(args)
    except BrokenPipeError:
        # Output piped into a reader that stopped (`beliefplan run ... | head`): end quietly.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        print("\nbeliefplan: interrupted", file=sys.stderr)
        return 130
    except (ScenarioError, ValueError, OverflowError) as e:
        # OverflowError: an integer argument too large for the core (--horizon 10**23, --seed 2**64).
        print(f"beliefplan: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
