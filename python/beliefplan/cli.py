"""The ``beliefplan`` command-line tool."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .planning import Planner
from .scenario import ScenarioError, builtin_scenarios, load_scenario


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
    return 0 if res.success else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="beliefplan",
                                description="Feedback motion planning under non-Gaussian uncertainty.")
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
    s.set_defaults(func=_cmd_plan)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ScenarioError, ValueError) as e:
        print(f"beliefplan: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
