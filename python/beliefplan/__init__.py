"""beliefplan: feedback motion planning under non-Gaussian uncertainty.

Implements Rafieisakhaei, Tamjidi, Chakravorty and Kumar, "Feedback Motion
Planning Under Non-Gaussian Uncertainty and Non-Convex State Constraints"
(ICRA 2016) with a Rust core: particle beliefs, the belief-space cost through
the particles' scatter matrix, and an SQP planner whose QPs Clarabel solves.

>>> import beliefplan as bp
>>> sc = bp.load_scenario("light-dark")
>>> belief = sc.initial_belief(1000, seed=0)
>>> result = bp.plan(sc, belief, horizon=20)
>>> result.success
True
"""

from . import _core
from . import scenarios as scenarios  # beliefplan.scenarios.random_map
from .belief import ParticleBelief
from .closed_loop import FilterConfig, HorizonPolicyName, PolicyName, RunResult, RunStatus, run
from .evaluation import Evaluation, evaluate, run_seed
from .executors import ray_executor
from .filter import ParticleFilter, TrueSystem
from .models import PythonDynamics, PythonSensor
from .planning import Planner, PlanResult, PlanStatus, SqpSettings, evaluate_cost, plan
from .scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario

__version__ = _core.__version__

__all__ = [
    "Evaluation",
    "FilterConfig",
    "HorizonPolicyName",
    "ParticleBelief",
    "ParticleFilter",
    "PlanResult",
    "PlanStatus",
    "Planner",
    "PolicyName",
    "PythonDynamics",
    "PythonSensor",
    "RunResult",
    "RunStatus",
    "Scenario",
    "ScenarioError",
    "SqpSettings",
    "TrueSystem",
    "__version__",
    "builtin_scenarios",
    "evaluate",
    "evaluate_cost",
    "load_scenario",
    "plan",
    "ray_executor",
    "run",
    "run_seed",
]
