"""The ``beliefplan`` command-line tool."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import sys
from collections.abc import Iterator
from typing import cast

import numpy as np

from ._core import SqpSettings
from .closed_loop import HORIZON_POLICIES, POLICIES, PolicyName, run
from .evaluation import EvaluationInterrupted, _version, evaluate, terminate_workers, to_jsonable, toml_text
from .filter_config import RESAMPLING_SCHEMES, FilterConfig
from .planning import MAX_HORIZON, Planner
from .scenario import ScenarioError, builtin_scenarios, load_scenario

#: What each policy is, for ``run --policy`` and the headers.
POLICY_HELP = {
    "belief": "the paper's cost (default)",
    "baseline": "the belief term off: a minimum-energy path to the believed goal",
    "platt": "Platt's Problem 1 with its Algorithm 1 (light-dark scenarios; replans by its information "
    "rule, --horizon-policy does not apply)",
}


def _json_to_stdout(path: str) -> bool:
    """``--json -``, or a path that is this process's standard output
    (``/dev/stdout``, or the file stdout is redirected to)."""
    if path == "-":
        return True
    try:
        return os.path.samestat(os.stat(path), os.fstat(sys.stdout.fileno()))
    except (OSError, ValueError, AttributeError):  # no such file yet, or stdout without a descriptor
        return os.path.realpath(path) in ("/dev/stdout", "/proc/self/fd/1")


@contextlib.contextmanager
def human_output(args) -> Iterator[None]:
    """While a command runs: when its JSON goes to stdout (``--json -``), the
    human-readable text goes to stderr, so stdout holds the JSON alone."""
    path = getattr(args, "json", None)
    args.json_stream = None
    if path is None or not _json_to_stdout(path):
        yield
        return
    args.json_stream = sys.stdout
    sys.stdout.flush()
    with contextlib.redirect_stdout(sys.stderr):
        yield


def write_json(args, obj, indent: int | None = None) -> None:
    """``obj`` as strict JSON (NaN and infinities as null) to ``--json``'s
    file, or to stdout for ``--json -`` (see :func:`human_output`)."""
    text = json.dumps(to_jsonable(obj, strict=True), indent=indent, allow_nan=False) + "\n"
    stream = getattr(args, "json_stream", None)
    if stream is not None:
        stream.write(text)
        stream.flush()
        return
    with open(args.json, "w") as f:
        f.write(text)
    print(f"wrote {args.json}")


def _scenario_about(sc) -> dict:
    """What reruns a command: the version, the scenario's file and its merged TOML."""
    try:
        text = toml_text(sc.data)
    except TypeError:
        text = ""
    return {"beliefplan_version": _version(), "scenario_path": str(sc.path), "scenario_toml": text}


def _command(args) -> str:
    return shlex.join(["beliefplan", *getattr(args, "argv", [])])


def _policy_header(policy: str, horizon_policy: str | None) -> str:
    """The replanning rule a run used: the horizon policy, or Platt's rule (which ignores it)."""
    if policy == "platt":
        import inspect

        ratio = inspect.signature(run).parameters["platt_replan_ratio"].default
        return (
            f"policy platt (Platt's Algorithm 1: replans when the plan's information per step falls below "
            f"{ratio:g} of its value when planned; no horizon policy)"
        )
    return f"policy {policy}, horizon policy {horizon_policy}"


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
        terminal_phase=args.terminal_phase,
        # a GIF shows the belief at every step; a still plot a few clouds
        record_particles=range(args.max_steps + 1)
        if args.gif
        else range(0, args.max_steps + 1, every)
        if args.plot
        else (),
        filter=_filter_config(sc, args),
        settings=_settings(args) or None,
    )
    print(f"scenario {sc.name}: {_policy_header(r.policy, r.horizon_policy)}, seed {r.seed}")
    print(f"  status               {r.status}" + (f" ({r.message})" if r.message else ""))
    print(f"  steps                {r.steps}  (plans {len(r.plans)})")
    if r.terminal_step is not None:
        print(
            f"  terminal phase       from step {r.terminal_step}  (plans with the belief term off; --no-terminal-phase)"
        )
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
        write_json(args, _run_json(args, sc, r))
    if args.plot:
        _save_plot(
            args.plot,
            lambda ax: (
                _plots().plot_scenario(sc, ax, extra_points=[r.true_states, r.map_estimates]),
                _plots().plot_run(r, ax, plans=True),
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


def _run_json(args, sc, r) -> dict:
    out = dict(vars(r))
    out["obstacles"] = [o.vertices for o in r.obstacles]  # each obstacle's polygon
    if r.policy == "platt":
        out["horizon_policy"] = None  # Platt's rule replans; no horizon policy applies
    out.update(
        steps=r.steps,
        success=r.success,
        reached=r.reached,
        collisions=r.collisions,
        unconverged_plans=r.unconverged_plans,
        final_true_error=r.final_true_error,
        final_estimate_error=r.final_estimate_error,
        control_effort=r.control_effort,
        command=_command(args),
        options={
            "n_particles": sc.default_particles if args.particles is None else args.particles,
            "horizon": sc.horizon if args.horizon is None else args.horizon,
            "horizon_policy": args.horizon_policy,
            "max_steps": args.max_steps,
        },
        **_scenario_about(sc),
    )
    return out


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
                cast("PolicyName", pol),  # checked against POLICIES above
                runs=args.runs,
                seed=args.seed,
                executor=ex,
                progress=not args.quiet,
                n_particles=args.particles,
                horizon=args.horizon,
                horizon_policy=args.horizon_policy,
                max_steps=args.max_steps,
                terminal_phase=args.terminal_phase,
                filter=_filter_config(sc, args),
                settings=_settings(args) or None,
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
    if summaries:
        _print_evaluation_table(sc, args, summaries)
    if args.json:
        # One entry per policy: its summary, what reruns it (version, scenario
        # TOML, options), its finished runs' records and its failed runs.
        write_json(args, [{**ev.to_dict(), "command": _command(args)} for ev in evaluations], indent=1)
    if args.plot and evaluations:
        _save_plot(args.plot, lambda ax: _plots().plot_evaluation(evaluations, ax, goal_radius=sc.goal_radius))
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
    policies = [s["policy"] for s in summaries]
    rule = f"horizon policy {args.horizon_policy}"
    if policies == ["platt"]:
        rule = "platt's replanning rule"
    elif "platt" in policies:
        rule += " (platt: its own replanning rule)"
    print(f"scenario {sc.name}: {args.runs} runs per policy, seed {args.seed}, {rule}")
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
    print(
        f"{'random-map-SEED':24s} a generated 10 x 10 map for a point robot (SEED = 0, 1, ...; beliefplan.scenarios.random_map)"
    )
    print(f'{"random-unicycle-map-SEED":24s} the same map for a unicycle (random_map(SEED, robot="unicycle"))')
    return 0


def _cmd_settings(args) -> int:
    import textwrap

    for name in SqpSettings.fields():
        print(name)
        print(textwrap.fill(SqpSettings.doc(name), width=88, initial_indent="    ", subsequent_indent="    "))
    return 0


def _cmd_plan(args) -> int:
    sc = load_scenario(args.scenario)
    belief = sc.initial_belief(args.particles, seed=args.seed)
    settings = {"verbose": args.verbose, **_settings(args)}
    planner = Planner(sc, settings)
    k = sc.horizon if args.horizon is None else args.horizon
    if isinstance(k, int) and 1 <= k <= MAX_HORIZON:
        # Before the solve, flushed: --verbose's lines (stderr) come after it, piped too.
        print(f"scenario {sc.name}: {belief.n_particles} particles, horizon {k}", flush=True)
    res = planner.plan(belief, args.horizon)
    print(res)
    line = _iterations_line(res)
    if line:
        print(line)
    if res.status == "max_iterations" and "a higher max_iterations may meet them" in res.message:
        limit = SqpSettings(**settings).max_iterations
        print(f"hint: the objective was still falling; try --set max_iterations={4 * limit}")
    if args.show_trajectory:
        print("   t        x_map                u")
        for t in range(res.horizon + 1):
            x = np.array2string(res.states[t], precision=4, floatmode="fixed")
            u = np.array2string(res.controls[t], precision=4, floatmode="fixed") if t < res.horizon else ""
            print(f"{t:4d}  {x:22s} {u}")
    if args.json:
        out = dict(vars(res))
        out.update(scenario=sc.name, particles=belief.n_particles, seed=args.seed, horizon=res.horizon)
        out.update(command=_command(args), **_scenario_about(sc))
        write_json(args, out, indent=2)
    if args.plot:
        _save_plot(
            args.plot,
            lambda ax: (
                _plots().plot_scenario(sc, ax, extra_points=[res.states]),
                _plots().plot_plan(res, ax, belief=belief, heading=sc.angles[0] if sc.angles else None, scenario=sc),
            ),
        )
    return 0 if res.success else 1


def _start_name(c: dict) -> str:
    return f"route {c['route']}" if c.get("route") is not None else str(c["start"])


def _iterations_line(res) -> str:
    """Where a two-phase plan's iterations went: ``iterations`` counts every
    solve (phase 1 and phase 2 from each start), the status message the plan
    kept's last solve; this line relates the two."""
    if not res.candidates:
        return ""
    kept = res.candidates[res.chosen]
    if res.iterations == kept["iterations"]:
        return ""
    parts = [f"{_start_name(c)} {c['iterations']}" for c in res.candidates]
    phase1 = res.iterations - sum(c["iterations"] for c in res.candidates)
    stages = " + ".join(str(i) for i in res.stage_iterations)
    return (
        f"  iterations by solve: {res.iterations} in all = "
        + (f"phase 1 (convex) {phase1}, " if phase1 > 0 else "")
        + f"phase 2 from {', '.join(parts)}; the plan kept ({_start_name(kept)}): {kept['iterations']}"
        + (f" ({stages} over its penalty stages)" if len(res.stage_iterations) > 1 else "")
    )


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
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.set_defaults(func=_cmd_scenarios)
    s = sub.add_parser(
        "settings", help="list the SQP settings (--set NAME=VALUE) with their defaults and documentation"
    )
    s.set_defaults(func=_cmd_settings)
    _add_plan(sub)
    _add_run(sub)
    _add_evaluate(sub)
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


_JSON_HELP = "also write the result as JSON; '-' (or /dev/stdout): the JSON alone on stdout, the text on stderr"


_SET_HELP = (
    "an SQP setting, NAME=VALUE (repeatable; VALUE as JSON, or a word): e.g. --set max_iterations=400 "
    "--set damping=0; `beliefplan settings` lists the names"
)


def _settings(args) -> dict:
    """The SqpSettings fields of the command line's --set NAME=VALUE, checked
    (ValueError naming the flag and the field)."""
    out: dict = {}
    for item in getattr(args, "set", None) or []:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise ValueError(f"--set {item!r}: expected NAME=VALUE, e.g. --set max_iterations=400")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text.strip()
        out[name] = value
    try:
        SqpSettings(**out)
    except (ValueError, TypeError) as e:
        raise ValueError(f"--set: {e}") from None
    return out


def _add_plan(sub) -> None:
    s = sub.add_parser("plan", help="plan once from a scenario's initial belief and print the plan")
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--particles", type=int, default=None, help="number of particles (default: the scenario's)")
    s.add_argument("--horizon", type=int, default=None, help="planning horizon K (default: the scenario's)")
    s.add_argument("--seed", type=int, default=0, help="seed of the initial particles (default 0)")
    s.add_argument("--json", metavar="FILE", help=_JSON_HELP)
    s.add_argument("--show-trajectory", action="store_true", help="print the MAP trajectory and controls")
    s.add_argument("--verbose", action="store_true", help="print one line per SQP iteration (on stderr)")
    s.add_argument("--plot", metavar="FILE", help="draw the plan over the scenario's map (PNG/PDF/SVG)")
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help=_SET_HELP)
    s.set_defaults(func=_cmd_plan)


def _loop_args(s) -> None:
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--particles", type=int, default=None, help="number of particles (default: the scenario's)")
    s.add_argument("--horizon", type=int, default=None, help="planning horizon K (default: the scenario's)")
    s.add_argument(
        "--horizon-policy",
        choices=HORIZON_POLICIES,
        default="shrinking",
        help="shrinking (K, K-1, ...; default), receding (K every step) or deviation (replan when "
        "the MAP leaves the plan); the platt policy has its own rule",
    )
    s.add_argument("--max-steps", type=int, default=200, help="step limit (default 200)")
    s.add_argument(
        "--no-terminal-phase",
        dest="terminal_phase",
        action="store_false",
        help="the paper's loop: the belief policy keeps its belief term to the end (by default, once a "
        "plan ends at the goal without the stopping rule firing, it plans with the belief term off)",
    )
    s.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    s.add_argument("--json", metavar="FILE", help=_JSON_HELP)
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help=_SET_HELP)
    f = s.add_argument_group("particle filter (default: the scenario's [filter] table)")
    f.add_argument("--ess-threshold", type=float, default=None, help="resample when ESS / N falls below it, in (0, 1]")
    f.add_argument("--resampling", choices=RESAMPLING_SCHEMES, default=None, help="the resampling scheme")
    f.add_argument("--roughening", type=float, default=None, help="jitter of resampled particles, >= 0")


def _filter_config(sc, args) -> FilterConfig:
    """The scenario's filter settings with the command line's on top (checked: ValueError naming the flag)."""
    base = sc.filter
    try:
        return FilterConfig(
            ess_threshold=base.ess_threshold if args.ess_threshold is None else args.ess_threshold,
            scheme=base.scheme if args.resampling is None else args.resampling,
            roughening=base.roughening if args.roughening is None else args.roughening,
        )
    except ValueError as e:
        flag = {"ess_threshold": "--ess-threshold", "scheme": "--resampling"}.get(str(e).split()[1], "--roughening")
        raise ValueError(f"{flag}: {e}") from None


def _add_run(sub) -> None:
    s = sub.add_parser(
        "run", help="one closed-loop episode: plan, act, observe, filter, replan until the belief is at the goal"
    )
    _loop_args(s)
    s.add_argument("--plot", metavar="FILE", help="draw the true and MAP paths and the plans over the map")
    s.add_argument("--gif", metavar="FILE", help="an animation of the run (GIF, matplotlib's Pillow writer)")
    s.add_argument(
        "--policy",
        choices=POLICIES,
        default="belief",
        help="; ".join(f"{name}: {POLICY_HELP[name]}" for name in POLICIES),
    )
    s.set_defaults(func=_cmd_run)


def _add_evaluate(sub) -> None:
    s = sub.add_parser("evaluate", help="Monte Carlo evaluation: many seeded runs, with and without the belief cost")
    _loop_args(s)
    s.add_argument("--runs", type=int, default=100, help="runs per policy (default 100)")
    s.add_argument(
        "--policy",
        default=None,
        help="comma-separated policies among belief, baseline, platt (Platt's Problem 1 with its "
        "Algorithm 1; light-dark scenarios); default: belief,baseline",
    )
    s.add_argument("--workers", type=int, default=None, help="worker processes (default: one per CPU)")
    s.add_argument("--plot", metavar="FILE", help="histograms of the final true error, one per policy")
    s.add_argument(
        "--quiet",
        action="store_true",
        help="no progress (by default a bar with the ETA on a terminal, else a line every 10 s and every tenth)",
    )
    s.set_defaults(func=_cmd_evaluate)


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
        if path is not None and not (attr == "json" and _json_to_stdout(path)):
            _check_output(path, f"--{attr}")
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    out = getattr(args, "out", None)
    if args.command == "figures" and out is not None:
        import os

        if os.path.exists(out) and not os.path.isdir(out):
            raise ValueError(f"--out {out!r} is not a directory")


def _line_buffered() -> None:
    """Stdout written line by line (also into a pipe or a file), so that its
    lines and stderr's (progress, --verbose's, errors) keep their order when
    both go to one place (``2>&1``)."""
    with contextlib.suppress(AttributeError, ValueError, OSError):
        sys.stdout.reconfigure(line_buffering=True)  # type: ignore[union-attr]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    _line_buffered()
    try:
        _check_args(args)
        with human_output(args):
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
