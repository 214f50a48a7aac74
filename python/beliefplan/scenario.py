"""Scenarios as data files: models, goal, weights, bounds and initial belief.

A scenario is a TOML file (the built-in ``light-dark.toml`` documents every key). The
built-in ones live in ``beliefplan/scenarios/``; ``load_scenario`` takes their
name or a path. A file may start from another with ``extends = "name-or-path"``
and override any key (tables merge, other values replace).
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from . import _core
from .belief import ParticleBelief
from .filter_config import FilterConfig
from .geometry import ConvexPolygon, covering_count, covering_ellipses, point_inside, rectangle

__all__ = [
    "DynamicsSpec",
    "LightDarkSpec",
    "Scenario",
    "ScenarioError",
    "SensorSpec",
    "builtin_scenarios",
    "goal_distance",
    "load_scenario",
]


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names file, key and problem."""


# Allowed keys per table: key -> expected type(s) description.
#: The longest horizon K a plan accepts (its buffers grow linearly in K).
MAX_HORIZON = 1_000_000

_SCHEMA: dict[str, dict[str, Any]] = {
    "": {
        "name": str,
        "description": str,
        "extends": str,
        "dynamics": dict,
        "sensor": dict,
        "goal": dict,
        "planner": dict,
        "initial_belief": dict,
        "obstacles": dict,
        "filter": dict,
    },
    "filter": {"ess_threshold": (int, float), "scheme": str, "roughening": (int, float)},
    "obstacles": {
        "margin": (int, float),
        "boundary_value": (int, float),
        "margin_value": (int, float),
        "max_aspect": (int, float),
        "covariance_scale": (int, float),
        "segment_samples": int,
        "rectangles": list,
        "polygons": list,
    },
    "obstacles.rectangles": {"min": list, "max": list},
    "obstacles.polygons": {"vertices": list},
    "dynamics": {"kind": str, "A": list, "B": list, "G": list, "process_noise": (int, float, list), "dt": (int, float)},
    "sensor": {
        "kind": str,
        "axis": int,
        "gain": (int, float),
        "offset": (int, float),
        "dark_extension": str,
        "landmarks": list,
        "sigma0": (int, float, list),
        "sigma1": (int, float, list),
        "weight": (int, float),
        "power": int,
        "position": list,
        "heading": int,
        "range_weight": (int, float),
        "bearing_weight": (int, float),
    },
    "goal": {"state": list, "radius": (int, float), "threshold": (int, float), "indices": list},
    "planner": {
        "horizon": int,
        "control_weight": (int, float, list),
        "u_max": (int, float),
        "control_lower": list,
        "control_upper": list,
        "information_scale": (int, float),
        "initial_path": list,
    },
    "initial_belief": {"kind": str, "particles": int, "components": list},
    "initial_belief.components": {"weight": (int, float), "mean": list, "covariance": (int, float, list)},
}

_REQUIRED = {
    "": ["name", "dynamics", "sensor", "goal", "planner", "initial_belief"],
    "dynamics": ["kind"],
    "sensor": ["kind"],
    "goal": ["state", "radius", "threshold"],
    "planner": ["horizon", "control_weight"],
    "initial_belief": ["kind", "components"],
    "initial_belief.components": ["mean", "covariance"],
}


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    root = resources.files("beliefplan") / "scenarios"
    return sorted(p.name[: -len(".toml")] for p in root.iterdir() if p.name.endswith(".toml"))


GENERATED_NAMES = ("random-map-SEED", "random-unicycle-map-SEED")
"""The generated maps a name loads (``beliefplan.scenarios.random_map(SEED)``,
with ``robot="unicycle"`` for the second), SEED a non-negative integer."""

_GENERATED = re.compile(r"random-(unicycle-)?map-([0-9]+)")


def _generated(name: str) -> Path | None:
    """The file of a generated map's name (written as ``random_map`` does), else None."""
    m = _GENERATED.fullmatch(name)
    if m is None:
        return None
    from .random_map import map_file, random_map_toml

    return map_file(random_map_toml(int(m.group(2)), robot="unicycle" if m.group(1) else "point"))


def _resolve(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    if str(name_or_path).strip() == "":
        raise ScenarioError("the scenario name is empty: give a built-in name (beliefplan scenarios) or a TOML file")
    if isinstance(name_or_path, str) and (generated := _generated(name_or_path)) is not None:
        return generated
    # A bare name (no directory, no .toml) is a built-in scenario, whatever the working directory holds.
    if isinstance(name_or_path, str) and "/" not in name_or_path and not name_or_path.endswith(".toml"):
        root = resources.files("beliefplan") / "scenarios" / f"{name_or_path}.toml"
        if root.is_file():
            return Path(str(root))
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or (relative_to and (relative_to / p).exists()):
        if not p.is_absolute() and relative_to is not None and (relative_to / p).exists():
            p = relative_to / p
        if not p.exists():
            if p.is_symlink():
                try:
                    p.resolve(strict=True)
                except RuntimeError:
                    raise ScenarioError(f"scenario file {str(p)!r} is a symbolic link loop") from None
                except OSError:
                    pass
                raise ScenarioError(f"scenario file {str(p)!r} is a broken symbolic link (its target does not exist)")
            raise ScenarioError(f"scenario file {str(p)!r} does not exist")
        return p
    root = resources.files("beliefplan") / "scenarios" / f"{name_or_path}.toml"
    if not root.is_file():
        raise ScenarioError(
            f"unknown scenario {str(name_or_path)!r}: not a file, and the built-in scenarios are "
            + ", ".join(builtin_scenarios())
            + " (and the generated maps "
            + ", ".join(GENERATED_NAMES)
            + ")"
        )
    return Path(str(root))


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _merge(base: dict, over: dict, replace: frozenset[str] = frozenset(), prefix: str = "") -> dict:
    """``over`` on top of ``base`` (an extending file on its base): tables merge
    key by key and ``over``'s values win; arrays of tables
    (``[[obstacles.rectangles]]``, ``[[initial_belief.components]]``) are
    appended to the base's, unless their dotted name is in ``replace`` (the
    file's ``extends_replace``), which replaces them. A table that names
    another ``kind`` (a range sensor over light-dark's) replaces the base's
    (the other kind's keys would not apply)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        name = f"{prefix}{k}"
        base_t = out.get(k)
        same_kind = not (
            isinstance(v, dict)
            and isinstance(base_t, dict)
            and "kind" in v
            and v["kind"] != base_t.get("kind", v["kind"])
        )
        if isinstance(v, dict) and isinstance(base_t, dict) and same_kind and name not in replace:
            out[k] = _merge(base_t, v, replace, f"{name}.")
        elif _is_table_array(v) and _is_table_array(base_t) and name not in replace:
            out[k] = base_t + copy.deepcopy(v)
        else:
            out[k] = copy.deepcopy(v)
    for k in [k for k in out if k not in over]:
        name = f"{prefix}{k}"
        if name in replace:
            del out[k]  # replaced by nothing: this file drops the base's
        elif isinstance(out[k], dict) and any(r.startswith(f"{name}.") for r in replace):
            out[k] = _merge(out[k], {}, replace, f"{name}.")  # a replaced key inside a table this file leaves out
    return out


def _extends_replace(path: Path, data: dict) -> frozenset[str]:
    """The file's ``extends_replace``: dotted names of the base's tables or
    arrays of tables this file replaces instead of merging or appending."""
    names = data.pop("extends_replace", [])
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ScenarioError(f"{path}: key 'extends_replace' must be a list of dotted key names")
    if names and "extends" not in data:
        raise ScenarioError(f"{path}: key 'extends_replace' needs 'extends' (it names keys of the base scenario)")
    return frozenset(names)


#: The largest scenario file read (bytes): a scenario is a few kilobytes; a
#: device or a runaway file must not be read until memory runs out.
MAX_SCENARIO_BYTES = 4 * 1024 * 1024

#: The most covering ellipses a scenario's obstacles may need in all (the
#: house needs 146): a sliver at a small ``max_aspect`` would need millions.
MAX_COVERING_ELLIPSES = 5000


def _read_text(path: Path) -> str:
    """The file's text, read with a size limit; a clear error for what is not
    a readable regular UTF-8 file of at most :data:`MAX_SCENARIO_BYTES`."""
    try:
        resolved = path.resolve(strict=True)
    except RuntimeError:
        raise ScenarioError(f"{path}: the path is a symbolic-link loop") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot be read ({e.strerror or e})") from None
    if resolved.is_dir():
        raise ScenarioError(f"{path}: is a directory, not a scenario file")
    if not resolved.is_file():
        raise ScenarioError(f"{path}: is not a regular file (a device or a pipe), not a scenario file")
    try:
        with open(resolved, "rb") as f:
            raw = f.read(MAX_SCENARIO_BYTES + 1)
    except OSError as e:
        raise ScenarioError(f"{path}: cannot be read ({e.strerror or e})") from None
    if len(raw) > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"{path}: larger than {MAX_SCENARIO_BYTES} bytes; a scenario file is a few kilobytes")
    try:
        # utf-8-sig: a byte-order mark (as some editors write) is not an error.
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {e.start}); TOML files are UTF-8") from None


def _read(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    if path.resolve() in seen:
        raise ScenarioError(f"{path}: 'extends' forms a cycle")
    text = _read_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: not valid TOML here: nested too deeply") from None
    replace = _extends_replace(path, data)
    base = data.pop("extends", None)
    if base is not None:
        if not isinstance(base, str):
            raise ScenarioError(f"{path}: key 'extends' must be a string, got {type(base).__name__}")
        try:
            parent_path = _resolve(base, path.parent)
        except ScenarioError as e:
            raise ScenarioError(f"{path}: key 'extends': {e}") from None
        parent = _read(parent_path, (*seen, path.resolve()))
        unknown = sorted(n for n in replace if not _has_key(parent, n))
        if unknown:
            raise ScenarioError(
                f"{path}: 'extends_replace' names {', '.join(map(repr, unknown))}, which the base scenario {base!r} "
                "does not have"
            )
        data = _merge(parent, data, replace)
    return data


def _has_key(data: dict, dotted: str) -> bool:
    for part in dotted.split("."):
        if not isinstance(data, dict) or part not in data:
            return False
        data = data[part]
    return True


def _check_table(path: Path, table: str, data: dict) -> None:
    schema = _SCHEMA[table]
    where = f"[{table}]" if table else "top level"
    for key, value in data.items():
        if key not in schema:
            raise ScenarioError(f"{path}: unknown key {key!r} in {where}; allowed: {', '.join(sorted(schema))}")
        expected = schema[key]
        ok = isinstance(value, expected) and not (
            isinstance(value, bool) and bool not in (expected if isinstance(expected, tuple) else (expected,))
        )
        if not ok:
            names = expected.__name__ if isinstance(expected, type) else " or ".join(t.__name__ for t in expected)
            raise ScenarioError(
                f"{path}: key {key!r} in {where} must be {names}, got {type(value).__name__} ({value!r})"
            )
    for key in _REQUIRED.get(table, []):
        if key not in data:
            raise ScenarioError(f"{path}: missing required key {key!r} in {where}")


def _has_bool(value: Any) -> bool:
    """A bool anywhere in a (nested) list: TOML's true / false are not numbers here."""
    if isinstance(value, bool):
        return True
    return isinstance(value, list) and any(_has_bool(v) for v in value)


def _matrix(path: Path, key: str, value: Any, n: int | None = None, m: int | None = None) -> np.ndarray:
    if _has_bool(value):
        raise ScenarioError(f"{path}: key {key!r} must hold numbers, not true / false")
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{path}: key {key!r} must be a numeric matrix (list of rows)") from None
    if a.ndim != 2:
        raise ScenarioError(f"{path}: key {key!r} must be a matrix (list of rows), got shape {a.shape}")
    if (n is not None and a.shape[0] != n) or (m is not None and a.shape[1] != m):
        raise ScenarioError(
            f"{path}: key {key!r} must have shape ({n if n is not None else 'n'}, "
            f"{m if m is not None else 'm'}), got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ScenarioError(f"{path}: key {key!r} contains a non-finite value")
    return a


def _vector(path: Path, key: str, value: Any, n: int) -> np.ndarray:
    if _has_bool(value):
        raise ScenarioError(f"{path}: key {key!r} must hold numbers, not true / false")
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{path}: key {key!r} must be a list of numbers") from None
    if a.shape != (n,):
        raise ScenarioError(f"{path}: key {key!r} must have {n} entries, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ScenarioError(f"{path}: key {key!r} contains a non-finite value")
    return a


def _numbers(path: Path, key: str, value: Any) -> np.ndarray:
    """``value`` as a float array: numbers, in rows of equal length (no bool,
    no string, nothing ragged), else an error naming the key."""
    if _has_bool(value):
        raise ScenarioError(f"{path}: key {key!r} must hold numbers, not true / false")
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(
            f"{path}: key {key!r} must hold numbers (a number, a list, or a matrix whose rows have equal "
            f"lengths), got {value!r}"[:400]
        ) from None


def _square(path: Path, key: str, value: Any, n: int) -> np.ndarray:
    """A scalar (times the identity), a list (diagonal) or a matrix."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value) * np.eye(n)
    a = _numbers(path, key, value)
    if a.ndim == 1:
        if a.shape != (n,):
            raise ScenarioError(f"{path}: key {key!r} as a diagonal must have {n} entries, got {a.shape[0]}")
        return np.diag(a)
    return _matrix(path, key, value, n, n)


def _per_landmark(path: Path, key: str, value: Any, k: int) -> np.ndarray:
    a = np.full(k, float(value)) if isinstance(value, (int, float)) else _numbers(path, key, value)
    if a.shape != (k,) or not np.all(np.isfinite(a)):
        raise ScenarioError(f"{path}: key {key!r} must be a number or {k} numbers (one per landmark)")
    return a


# ---------------------------------------------------------------- typed parts, one per table

#: The core observation models a scenario's ``[sensor]`` builds.
Sensor = _core.LightDarkSensor | _core.RangeSensor | _core.BearingSensor | _core.RangeBearingSensor


@dataclass(frozen=True)
class DynamicsSpec:
    """``[dynamics]``: its kind and the core model built from it. Linear:
    x' = A x + B u + G w, w ~ N(0, Q) (``a``, ``b``, ``g``, ``q``). Unicycle:
    (x, y, theta) with controls (v, omega) and step ``dt``, ``q`` on the state
    (``a`` and ``b`` are None: its Jacobians depend on the state)."""

    a: np.ndarray | None
    b: np.ndarray | None
    g: np.ndarray
    q: np.ndarray
    model: Any
    kind: str = "linear"
    dt: float | None = None

    @property
    def state_dim(self) -> int:
        return int(self.model.state_dim)

    @property
    def control_dim(self) -> int:
        return int(self.model.control_dim)

    @property
    def angles(self) -> tuple[int, ...]:
        """The state components that are angles (the unicycle's heading)."""
        return tuple(self.model.angles)


@dataclass(frozen=True)
class LightDarkSpec:
    """A light-dark sensor's parameters: precision 1 + gain max(x[axis] - offset, 0)."""

    axis: int
    gain: float
    offset: float
    dark_extension: str


@dataclass(frozen=True)
class SensorSpec:
    """``[sensor]``: its kind, the core model, and the parameters of that kind
    (``light_dark`` for a light-dark sensor, ``landmarks`` (K, 2) for range and bearing)."""

    kind: str
    model: Sensor
    light_dark: LightDarkSpec | None = None
    landmarks: np.ndarray | None = None


@dataclass(frozen=True)
class GoalSpec:
    """``[goal]``: the goal state and the stopping rule P(b, radius, state) >= threshold."""

    state: np.ndarray
    radius: float
    threshold: float
    #: The components the goal constrains (``goal.indices``; all by default).
    indices: tuple[int, ...] = ()


@dataclass(frozen=True)
class ObstacleSpec:
    """``[obstacles]``: the true geometry and the penalty covering it (None without obstacles)."""

    shapes: list[ConvexPolygon]
    penalty: _core.ObstaclePenalty | None
    max_aspect: float
    #: The clearance the global routes keep from the true shapes (``obstacles.margin``).
    margin: float = 0.1
    #: Penalty samples per segment between MAP states (``obstacles.segment_samples``; None: automatic).
    segment_samples: int | None = None


@dataclass(frozen=True)
class PlannerSpec:
    """``[planner]``: the core problem with its horizon, control weight and bounds."""

    problem: _core.Problem
    horizon: int
    control_weight: np.ndarray
    u_max: float | None
    control_lower: np.ndarray | None = None
    control_upper: np.ndarray | None = None


@dataclass(frozen=True)
class InitialBeliefSpec:
    """``[initial_belief]``: a Gaussian mixture (weights normalised) and the default particle count."""

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    particles: int


# ---------------------------------------------------------------- builders


def _check_schema(path: Path, data: dict) -> None:
    """Every table's keys and value types, before anything is built."""
    _check_table(path, "", data)
    # An unsupported kind first: its table's other keys are another kind's.
    kinds = {"dynamics": tuple(_DYNAMICS_KEYS), "sensor": tuple(_SENSOR_KEYS), "initial_belief": ("gaussian-mixture",)}
    for t, allowed in kinds.items():
        kind = data[t].get("kind") if isinstance(data[t], dict) else None
        if isinstance(kind, str) and kind not in allowed:
            use = " or ".join(repr(k) for k in allowed)
            raise ScenarioError(f"{path}: {t} kind {kind!r} is not supported; use {use}")
    for t in ("dynamics", "sensor", "goal", "planner", "initial_belief"):
        _check_table(path, t, data[t])
    for c in data["initial_belief"]["components"]:
        if not isinstance(c, dict):
            raise ScenarioError(f"{path}: [[initial_belief.components]] entries must be tables")
        _check_table(path, "initial_belief.components", c)
    _check_table(path, "filter", data.get("filter", {}))
    obstacles_t = data.get("obstacles", {})
    _check_table(path, "obstacles", obstacles_t)
    for kind in ("rectangles", "polygons"):
        for o in obstacles_t.get(kind, []):
            if not isinstance(o, dict):
                raise ScenarioError(f"{path}: [[obstacles.{kind}]] entries must be tables")
            _check_table(path, f"obstacles.{kind}", o)


#: The keys each dynamics kind reads (another kind's key is an error, not ignored).
_DYNAMICS_KEYS = {
    "linear": {"kind", "A", "B", "G", "process_noise"},
    "unicycle": {"kind", "dt", "process_noise"},
}


def _build_dynamics(path: Path, dyn: dict) -> DynamicsSpec:
    kind = dyn["kind"]
    if kind not in _DYNAMICS_KEYS:
        raise ScenarioError(f"{path}: dynamics kind {kind!r} is not supported; use 'linear' or 'unicycle'")
    unused = sorted(set(dyn) - _DYNAMICS_KEYS[kind])
    if unused:
        raise ScenarioError(
            f"{path}: key 'dynamics.{unused[0]}' is not used by {kind} dynamics "
            f"(its keys: {', '.join(sorted(_DYNAMICS_KEYS[kind]))})"
        )
    if kind == "unicycle":
        return _unicycle_dynamics(path, dyn)
    for key in ("A", "B"):
        if key not in dyn:
            raise ScenarioError(f"{path}: [dynamics] is missing required key {key!r}")
    a = _matrix(path, "dynamics.A", dyn["A"])
    n = a.shape[0]
    if a.shape != (n, n):
        raise ScenarioError(f"{path}: key 'dynamics.A' must be square, got {a.shape}")
    b = _matrix(path, "dynamics.B", dyn["B"], n)
    g = _matrix(path, "dynamics.G", dyn.get("G", np.eye(n).tolist()), n)
    q = _square(path, "dynamics.process_noise", dyn.get("process_noise", 0.0), g.shape[1])
    try:
        model = _core.LinearDynamics(a, b, g, q)
    except ValueError as e:
        raise ScenarioError(f"{path}: [dynamics]: {e}") from None
    return DynamicsSpec(a, b, g, q, model)


def _unicycle_dynamics(path: Path, dyn: dict) -> DynamicsSpec:
    """A unicycle (x, y, theta) with controls (v, omega) and step ``dt``."""
    if "dt" not in dyn:
        raise ScenarioError(f"{path}: unicycle dynamics need key 'dynamics.dt' (the time step, > 0)")
    dt = float(dyn["dt"])
    if not (dt > 0 and np.isfinite(dt)):
        raise ScenarioError(f"{path}: key 'dynamics.dt' must be a finite number > 0, got {dyn['dt']!r}")
    q = _square(path, "dynamics.process_noise", dyn.get("process_noise", 0.0), 3)
    try:
        model = _core.UnicycleDynamics(dt, q)
    except ValueError as e:
        raise ScenarioError(f"{path}: [dynamics]: {e}") from None
    return DynamicsSpec(None, None, np.eye(3), q, model, kind="unicycle", dt=dt)


def _light_dark_sensor(sen: dict, n: int) -> SensorSpec:
    ld = LightDarkSpec(
        axis=sen.get("axis", 0),
        gain=float(sen.get("gain", 2.0)),
        offset=float(sen.get("offset", 0.0)),
        dark_extension=sen.get("dark_extension", "clamp"),
    )
    model = _core.LightDarkSensor(n, ld.axis, ld.gain, ld.offset, ld.dark_extension)
    return SensorSpec("light-dark", model, light_dark=ld)


def _landmark_sensor(path: Path, kind: str, sen: dict, n: int) -> SensorSpec:
    """A range, bearing or range-bearing sensor over ``sensor.landmarks``."""
    if "landmarks" not in sen:
        raise ScenarioError(f"{path}: a {kind} sensor needs key 'sensor.landmarks'")
    lm = _matrix(path, "sensor.landmarks", sen["landmarks"], None, 2)
    k = lm.shape[0]
    s0 = _per_landmark(path, "sensor.sigma0", sen.get("sigma0", 0.05), k)
    s1 = _per_landmark(path, "sensor.sigma1", sen.get("sigma1", 0.1), k)
    pos = sen.get("position", [0, 1])
    if not (isinstance(pos, list) and len(pos) == 2 and all(isinstance(i, int) and i >= 0 for i in pos)):
        raise ScenarioError(f"{path}: key 'sensor.position' must be two state indices, got {pos!r}")
    w = float(sen.get("weight", 1.0))
    position = (pos[0], pos[1])
    model: Sensor
    if kind == "range":
        model = _core.RangeSensor(lm, s0, s1, n, position, w)
    elif kind == "range-bearing":
        rb_heading: int = sen.get("heading", 2)
        if rb_heading < 0:
            raise ScenarioError(f"{path}: key 'sensor.heading' must be >= 0")
        rw, bw = float(sen.get("range_weight", 1.0)), float(sen.get("bearing_weight", 1.0))
        model = _core.RangeBearingSensor(lm, s0, s1, n, position, rb_heading, rw, bw, int(sen.get("power", 4)))
    else:
        heading: int | None = sen.get("heading")
        if heading is not None and heading < 0:
            raise ScenarioError(f"{path}: key 'sensor.heading' must be >= 0")
        model = _core.BearingSensor(lm, s0, s1, n, position, heading, w, int(sen.get("power", 4)))
    return SensorSpec(kind, model, landmarks=lm)


#: The keys each sensor kind reads (another kind's key is an error, not ignored).
_SENSOR_KEYS = {
    "light-dark": {"kind", "axis", "gain", "offset", "dark_extension"},
    "range": {"kind", "landmarks", "sigma0", "sigma1", "weight", "position"},
    "bearing": {"kind", "landmarks", "sigma0", "sigma1", "weight", "position", "power", "heading"},
    "range-bearing": {
        "kind",
        "landmarks",
        "sigma0",
        "sigma1",
        "range_weight",
        "bearing_weight",
        "position",
        "power",
        "heading",
    },
}


def _build_sensor(path: Path, sen: dict, n: int) -> SensorSpec:
    kind = sen["kind"]
    unused = sorted(set(sen) - _SENSOR_KEYS.get(kind, set(sen)))
    if unused:
        raise ScenarioError(
            f"{path}: key 'sensor.{unused[0]}' is not used by a {kind} sensor "
            f"(its keys: {', '.join(sorted(_SENSOR_KEYS[kind]))})"
        )
    if "power" in sen and sen["power"] not in (2, 4):
        raise ScenarioError(f"{path}: key 'sensor.power' must be 2 or 4, got {sen['power']}")
    for key in ("axis", "heading"):
        if key in sen and not 0 <= sen[key] < n:
            raise ScenarioError(f"{path}: key 'sensor.{key}' must be a state index in 0..{n - 1}, got {sen[key]}")
    if kind not in _SENSOR_KEYS:
        raise ScenarioError(
            f"{path}: sensor kind {kind!r} is not supported; use 'light-dark', 'range', 'bearing' or 'range-bearing'"
        )
    try:
        return _light_dark_sensor(sen, n) if kind == "light-dark" else _landmark_sensor(path, kind, sen, n)
    except ValueError as e:
        if isinstance(e, ScenarioError):
            raise
        raise ScenarioError(f"{path}: [sensor]: {e}") from None


def _build_goal(path: Path, goal_t: dict, n: int) -> GoalSpec:
    indices = goal_t.get("indices")
    if indices is None:
        ix: tuple[int, ...] = tuple(range(n))
    else:
        ok = (
            isinstance(indices, list)
            and indices
            and all(isinstance(i, int) and not isinstance(i, bool) for i in indices)
        )
        if not ok or len(set(indices)) != len(indices) or not all(0 <= i < n for i in indices):
            raise ScenarioError(
                f"{path}: key 'goal.indices' must be distinct state indices in 0..{n - 1}, at least one, got {indices!r}"
            )
        ix = tuple(indices)
    values = _vector(path, "goal.state", goal_t["state"], len(ix))
    goal = np.zeros(n)
    goal[list(ix)] = values
    radius = float(goal_t["radius"])
    if not (radius > 0 and np.isfinite(radius)):
        raise ScenarioError(f"{path}: key 'goal.radius' must be > 0, got {radius}")
    threshold = float(goal_t["threshold"])
    if not (0 < threshold < 1):
        raise ScenarioError(f"{path}: key 'goal.threshold' must be in (0, 1), got {threshold}")
    return GoalSpec(goal, radius, threshold, ix)


def _obstacle_shapes(path: Path, obstacles_t: dict) -> list[ConvexPolygon]:
    shapes = []
    for i, o in enumerate(obstacles_t.get("rectangles", [])):
        for key in ("min", "max"):
            if key not in o:
                raise ScenarioError(f"{path}: [[obstacles.rectangles]] {i} is missing key {key!r}")
        try:
            shapes.append(rectangle(o["min"], o["max"]))
        except (ValueError, TypeError) as e:
            raise ScenarioError(f"{path}: obstacles.rectangles[{i}]: {e}") from None
    for i, o in enumerate(obstacles_t.get("polygons", [])):
        if "vertices" not in o:
            raise ScenarioError(f"{path}: [[obstacles.polygons]] {i} is missing key 'vertices'")
        try:
            shapes.append(ConvexPolygon(_numbers(path, f"obstacles.polygons[{i}].vertices", o["vertices"])))
        except (ValueError, TypeError) as e:
            raise ScenarioError(f"{path}: obstacles.polygons[{i}]: {e}") from None
    return shapes


def _penalty_levels(path: Path, obstacles_t: dict) -> tuple[float, float, float]:
    """(margin, boundary value, margin value) of the penalty's ellipses."""
    margin = float(obstacles_t.get("margin", 0.1))
    pb = float(obstacles_t.get("boundary_value", 100.0))
    eps = float(obstacles_t.get("margin_value", 1e-6))
    for key, v in (("margin", margin), ("boundary_value", pb), ("margin_value", eps)):
        if not math.isfinite(v):
            raise ScenarioError(f"{path}: key 'obstacles.{key}' must be finite, got {v}")
    if not margin > 0:
        raise ScenarioError(f"{path}: key 'obstacles.margin' must be > 0, got {margin}")
    if not (0 < eps < pb):
        raise ScenarioError(f"{path}: need 0 < obstacles.margin_value < obstacles.boundary_value")
    return margin, pb, eps


def _covering_penalty(
    path: Path,
    shapes: list[ConvexPolygon],
    n: int,
    levels: tuple[float, float, float],
    spread: float,
    max_aspect: float,
) -> _core.ObstaclePenalty:
    """Each shape covered by ellipses in the plane of the first two coordinates
    (at most :data:`MAX_COVERING_ELLIPSES` in all)."""
    margin, pb, eps = levels
    counts = [covering_count(shape, max_aspect) for shape in shapes]
    if sum(counts) > MAX_COVERING_ELLIPSES:
        i = int(np.argmax(counts))
        raise ScenarioError(
            f"{path}: the obstacles need {sum(counts)} covering ellipses at obstacles.max_aspect = {max_aspect:g} "
            f"(limit {MAX_COVERING_ELLIPSES}); obstacle {i} alone needs {counts[i]}: it is a sliver. "
            "Raise obstacles.max_aspect or give the obstacle some thickness"
        )
    penalty = _core.ObstaclePenalty(n)
    penalty.covariance_scale = spread
    for shape in shapes:
        for center, semi, axes in covering_ellipses(shape, max_aspect):
            c = np.zeros(n)
            c[:2] = center
            if n == 2:
                penalty.add_from_geometry(c, semi, margin, axes, pb, eps)
            else:
                # Other coordinates (a heading, say) do not matter: unbounded along them.
                full_axes = np.eye(n)
                full_axes[:2, :2] = axes
                full_semi = np.concatenate([semi, np.full(n - 2, np.inf)])
                penalty.add_from_geometry(c, full_semi, margin, full_axes, pb, eps)
    return penalty


def _build_obstacles(path: Path, obstacles_t: dict, n: int, goal: GoalSpec) -> ObstacleSpec:
    shapes = _obstacle_shapes(path, obstacles_t)
    max_aspect = obstacles_t.get("max_aspect", 2.0)
    if isinstance(max_aspect, bool) or not isinstance(max_aspect, (int, float)) or not (1 <= max_aspect < float("inf")):
        raise ScenarioError(f"{path}: key 'obstacles.max_aspect' must be a finite number >= 1, got {max_aspect!r}")
    max_aspect = float(max_aspect)
    levels = _penalty_levels(path, obstacles_t)  # checked with or without shapes
    if not shapes:
        return ObstacleSpec(shapes, None, max_aspect)
    if n < 2:
        raise ScenarioError(f"{path}: obstacles need a state with a planar position (n_x >= 2)")
    i = point_inside(goal.state[:2], shapes) if {0, 1} <= set(goal.indices) else None
    if i is not None:
        raise ScenarioError(f"{path}: the goal {goal.state[list(goal.indices)].tolist()} is inside obstacle {i}")
    spread = obstacles_t.get("covariance_scale", 0.0)
    if isinstance(spread, bool) or not isinstance(spread, (int, float)) or not (0 <= spread < float("inf")):
        raise ScenarioError(f"{path}: key 'obstacles.covariance_scale' must be a number >= 0, got {spread!r}")
    penalty = _covering_penalty(path, shapes, n, levels, float(spread), max_aspect)
    samples = obstacles_t.get("segment_samples")
    if samples is not None and not 1 <= samples <= 1024:
        raise ScenarioError(f"{path}: key 'obstacles.segment_samples' must be in 1..1024, got {samples}")
    return ObstacleSpec(shapes, penalty, max_aspect, levels[0], samples)


def _control_bound(path: Path, key: str, value: Any, nu: int) -> np.ndarray:
    """A per-coordinate control bound: infinite sides allowed (TOML inf), NaN not."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{path}: key {key!r} must be a list of numbers") from None
    if a.shape != (nu,) or np.any(np.isnan(a)):
        raise ScenarioError(f"{path}: key {key!r} must be {nu} numbers (inf allowed, NaN not), got {value!r}")
    return a


def _build_planner(
    path: Path, pl: dict, dynamics: DynamicsSpec, sensor: SensorSpec, goal: GoalSpec, obstacles: ObstacleSpec
) -> PlannerSpec:
    horizon = pl["horizon"]
    if not 1 <= horizon <= MAX_HORIZON:
        raise ScenarioError(f"{path}: key 'planner.horizon' must be in 1..{MAX_HORIZON}, got {horizon}")
    nu = dynamics.control_dim
    v = _square(path, "planner.control_weight", pl["control_weight"], nu)
    u_max = pl.get("u_max")
    if u_max is not None and not (u_max > 0):
        raise ScenarioError(f"{path}: key 'planner.u_max' must be > 0, got {u_max}")
    lo = pl.get("control_lower")
    hi = pl.get("control_upper")
    if (lo is None) != (hi is None):
        raise ScenarioError(f"{path}: give both 'planner.control_lower' and 'planner.control_upper', or neither")
    lo_a = None if lo is None else _control_bound(path, "planner.control_lower", lo, nu)
    hi_a = None if hi is None else _control_bound(path, "planner.control_upper", hi, nu)
    u_max_f = None if u_max is None else float(u_max)
    try:
        problem = _core.Problem(
            dynamics.model,
            sensor.model,
            goal.state,
            v,
            u_max_f,
            lo_a,
            hi_a,
            float(pl.get("information_scale", 1.0)),
            obstacles.penalty,
            1.0,
            obstacles=[shape._rust for shape in obstacles.shapes] if obstacles.shapes else None,
            obstacle_margin=obstacles.margin,
            segment_samples=obstacles.segment_samples,
            goal_indices=list(goal.indices) if goal.indices else None,
        )
    except ValueError as e:
        raise ScenarioError(f"{path}: [planner]: {e}") from None
    return PlannerSpec(problem, horizon, v, u_max_f, lo_a, hi_a)


def _check_outside(path: Path, points: np.ndarray, shapes: list[ConvexPolygon], what) -> None:
    """Raises naming ``what(i)`` when point i lies inside an obstacle."""
    for i, p in enumerate(points):
        j = point_inside(p[:2], shapes) if shapes else None
        if j is not None:
            raise ScenarioError(f"{path}: {what(i, p)} is inside obstacle {j}")


def _build_initial_belief(path: Path, ib: dict, n: int, shapes: list[ConvexPolygon]) -> InitialBeliefSpec:
    if ib["kind"] != "gaussian-mixture":
        raise ScenarioError(f"{path}: initial_belief kind {ib['kind']!r} is not supported; use 'gaussian-mixture'")
    comps = ib["components"]
    if not comps:
        raise ScenarioError(f"{path}: [initial_belief] needs at least one component")
    weights = np.array([float(c.get("weight", 1.0)) for c in comps])
    if not np.all(np.isfinite(weights)) or np.any(weights < 0) or not np.any(weights > 0):
        raise ScenarioError(f"{path}: initial_belief component weights must be >= 0 and not all zero")
    means = np.stack([_vector(path, f"initial_belief.components[{i}].mean", c["mean"], n) for i, c in enumerate(comps)])
    covs = np.stack(
        [_square(path, f"initial_belief.components[{i}].covariance", c["covariance"], n) for i, c in enumerate(comps)]
    )
    for i, c in enumerate(covs):
        if not np.allclose(c, c.T) or np.linalg.eigvalsh(c).min() < -1e-12:
            raise ScenarioError(
                f"{path}: key 'initial_belief.components[{i}].covariance' must be symmetric positive semi-definite"
            )
    _check_outside(path, means, shapes, lambda i, m: f"the start (initial_belief.components[{i}].mean = {m.tolist()})")
    particles = ib.get("particles", 1000)
    if particles < 1:
        raise ScenarioError(f"{path}: key 'initial_belief.particles' must be >= 1, got {particles}")
    return InitialBeliefSpec(weights / weights.sum(), means, covs, particles)


def _build_initial_path(path: Path, pl: dict, dynamics: DynamicsSpec, shapes: list[ConvexPolygon]) -> np.ndarray | None:
    """``planner.initial_path``: waypoints for holonomic dynamics (B = I), outside the obstacles."""
    if "initial_path" not in pl:
        return None
    n, b = dynamics.state_dim, dynamics.b
    initial_path = _matrix(path, "planner.initial_path", pl["initial_path"], None, n)
    if b is None or not (b.shape == (n, n) and np.allclose(b, np.eye(n))):
        raise ScenarioError(f"{path}: key 'planner.initial_path' needs holonomic dynamics (B = I)")
    _check_outside(path, initial_path, shapes, lambda i, _: f"waypoint {i} of 'planner.initial_path'")
    return initial_path


def goal_distance(states, goal, indices, angles) -> np.ndarray:
    """|x - goal| over the components ``indices`` (all when empty), the
    differences of ``angles`` on the circle, per row of ``states``."""
    x = np.atleast_2d(np.asarray(states, dtype=float))
    ix = list(indices) or list(range(x.shape[1]))
    d = x[:, ix] - np.asarray(goal, dtype=float)[ix]
    for k, i in enumerate(ix):
        if i in angles:
            d[:, k] = (d[:, k] + np.pi) % (2 * np.pi) - np.pi
    return np.linalg.norm(d, axis=1)


@dataclass(frozen=True, eq=False)
class Scenario:
    """A planning scenario: the core problem plus what the loop and the
    initial belief need. Build it with :func:`load_scenario`.

    Attributes
    ----------
    name, description : str
    path : Path
        The TOML file it was loaded from (a scenario made by :meth:`replace`
        keeps its origin's: ``extends`` and error messages are relative to it).
    problem : _core.Problem
        Dynamics, sensor, goal, weights, bounds and the obstacle penalty, as the planner sees them.
    dynamics, sensor, penalty
        The core models (``penalty`` is None without obstacles).
    dynamics_spec : DynamicsSpec
        The ``[dynamics]`` matrices A, B, G, Q the core model was built from.
    sensor_spec : SensorSpec
        The ``[sensor]`` kind and parameters (light-dark's axis, gain and
        offset; the landmarks of a range or bearing sensor).
    obstacle_max_aspect : float
        The side ratio bound of the ellipses covering each obstacle.
    goal : ndarray, shape (n_x,)
        The goal state (zero on the components ``goal_indices`` leaves free).
    goal_indices : tuple of int
        The components the goal constrains (``[goal] indices``; all by default).
    goal_radius, goal_threshold : float
        r and w_th of the stopping rule P(b, r, goal) >= w_th.
    horizon : int
    u_max : float or None
    obstacles : list of ConvexPolygon
        The true geometry (collision tests); the penalty covers it by ellipses.
    initial_path : ndarray or None
        Waypoints the first plan starts from (``path_controls``).
    filter : FilterConfig
        The particle filter's settings (``[filter]``), the closed loop's default.
    data : dict
        The merged TOML (after ``extends``): a copy; the scenario is this data.

    A scenario is immutable (its arrays are read-only): :meth:`replace`
    returns a changed, validated copy.
    """

    name: str
    description: str
    path: Path
    problem: _core.Problem
    dynamics: _core.LinearDynamics | _core.UnicycleDynamics
    sensor: Sensor
    goal: np.ndarray
    goal_radius: float
    goal_threshold: float
    horizon: int
    control_weight: np.ndarray
    u_max: float | None
    mixture_weights: np.ndarray
    mixture_means: np.ndarray
    mixture_covariances: np.ndarray
    default_particles: int
    dynamics_spec: DynamicsSpec = field(repr=False)
    sensor_spec: SensorSpec = field(repr=False)
    _data: dict = field(repr=False)
    obstacles: tuple[ConvexPolygon, ...] = field(default=(), repr=False)
    penalty: _core.ObstaclePenalty | None = field(default=None, repr=False)
    obstacle_max_aspect: float = field(default=2.0, repr=False)
    initial_path: np.ndarray | None = field(default=None, repr=False)
    goal_indices: tuple[int, ...] = field(default=(), repr=False)
    control_lower: np.ndarray | None = field(default=None, repr=False)
    control_upper: np.ndarray | None = field(default=None, repr=False)
    filter: FilterConfig = field(default_factory=FilterConfig, repr=False)

    def __post_init__(self):
        # Read-only copies: a value changed in place would not reach the core
        # problem built from it (the scenario would lie); replace() rebuilds.
        for f in (
            "goal",
            "control_weight",
            "mixture_weights",
            "mixture_means",
            "mixture_covariances",
            "initial_path",
            "control_lower",
            "control_upper",
        ):
            object.__setattr__(self, f, _read_only(getattr(self, f)))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))

    @property
    def data(self) -> dict:
        """The merged TOML (after ``extends``), a copy."""
        return copy.deepcopy(self._data)

    def __reduce__(self):
        # Pickled and copied as its merged TOML, rebuilt (and validated) on
        # loading: the core objects it holds do not pickle.
        return (_scenario_from_data, (str(self.path), self._data))

    def path_controls(self, start, horizon: int) -> np.ndarray | None:
        """Controls that follow ``initial_path`` (waypoints between the start and
        the goal) in ``horizon`` equal steps, for holonomic models x' = x + u;
        None when the scenario has no initial path."""
        if self.initial_path is None:
            return None
        pts = np.vstack([np.asarray(start, float)[None, :], self.initial_path, self.goal[None, :]])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        if s[-1] <= 0:
            return np.zeros((horizon, self.control_dim))
        targets = np.linspace(0.0, s[-1], horizon + 1)
        xs = np.column_stack([np.interp(targets, s, pts[:, j]) for j in range(pts.shape[1])])
        return np.diff(xs, axis=0)

    @property
    def state_dim(self) -> int:
        return self.problem.state_dim

    @property
    def angles(self) -> tuple[int, ...]:
        """The state components that are angles (a unicycle's heading), in (-pi, pi]."""
        return self.dynamics_spec.angles

    @property
    def dt(self) -> float | None:
        """The time step of time-discretised dynamics (the unicycle's), None for linear ones."""
        return self.dynamics_spec.dt

    @property
    def process_noise(self) -> np.ndarray:
        """The process noise covariance Q."""
        return self.dynamics_spec.q.copy()

    def distance_to_goal(self, states) -> np.ndarray:
        """|x - goal| over the goal's components (angles on the circle), per row of ``states``."""
        return goal_distance(states, self.goal, self.goal_indices, self.angles)

    def goal_probability(self, belief, radius: float | None = None) -> float:
        """P(b, r, goal) over the goal's components (``goal_radius`` when ``radius`` is None)."""
        r = self.goal_radius if radius is None else radius
        return belief.goal_probability(self.goal, r, indices=self.goal_indices, angles=self.angles)

    def map_estimate(self, belief) -> np.ndarray:
        """The belief's MAP with the scenario's angles on the circle."""
        return belief.map_estimate(angles=self.angles)

    @property
    def control_dim(self) -> int:
        return self.problem.control_dim

    @property
    def initial_mixture(self) -> _core.GaussianMixture:
        """The initial belief's distribution (the true initial state is drawn from it too)."""
        k, d = self.mixture_means.shape
        return _core.GaussianMixture(
            self.mixture_weights, self.mixture_means, self.mixture_covariances.reshape(k * d, d)
        )

    def initial_belief(self, n_particles: int | None = None, seed: int = 0) -> ParticleBelief:
        """N particles from the scenario's initial mixture (same seed, same particles)."""
        n = self.default_particles if n_particles is None else n_particles
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n_particles must be a positive integer, got {n!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
            raise ValueError(f"seed must be an integer in 0..2**64 - 1, got {seed!r}")
        return ParticleBelief._wrap(self.initial_mixture.sample(int(n), int(seed)))

    def __repr__(self) -> str:
        return (
            f"Scenario(name={self.name!r}, state_dim={self.state_dim}, control_dim={self.control_dim}, "
            f"horizon={self.horizon}, goal={self.goal.tolist()}, radius={self.goal_radius}, "
            f"threshold={self.goal_threshold}, u_max={self.u_max})"
        )

    def replace(self, dynamics=None, sensor=None, *, toml: dict | None = None, **changes) -> Scenario:
        """A new, validated scenario with some values changed; this one is unchanged.

        Parameters
        ----------
        dynamics, sensor : optional
            Other models: a :class:`beliefplan.PythonDynamics` /
            :class:`beliefplan.PythonSensor`, or a core model; None keeps the
            scenario's (models set by an earlier ``replace`` are kept too).
            Their state and control dimensions must match the scenario's.
        toml : dict, optional
            Keys of the scenario file to change, as an extending file would
            (``{"planner": {"information_scale": 0.0}}``; arrays of tables are
            appended unless named in an ``"extends_replace"`` list, see
            docs/scenarios.md).
        **changes
            Attributes to change, each a key of the scenario file: ``name``,
            ``description``, ``goal`` (the components ``goal_indices`` names,
            or a full state), ``goal_radius``, ``goal_threshold``,
            ``goal_indices``, ``horizon``, ``control_weight``, ``u_max``,
            ``control_lower``, ``control_upper``, ``information_scale``,
            ``initial_path``, ``default_particles``, ``filter`` (a
            :class:`FilterConfig`). None removes an optional key (``u_max=None``:
            no bound).

        Returns
        -------
        Scenario
            Rebuilt from the changed TOML and checked as a file would be
            (``ScenarioError``, a ``ValueError``, naming the problem). With
            models set from Python it is a
            :class:`beliefplan.models.ReplacedScenario`, which holds objects
            its TOML does not describe: it does not pickle or deep-copy
            (``TypeError``), and :func:`beliefplan.evaluate` refuses it (loop
            over :func:`beliefplan.run` instead).
        """
        base = self if toml is None and not changes else self._rebuilt(toml, changes)
        carried = getattr(self, "replaced_models", (None, None))
        dyn = carried[0] if dynamics is None else dynamics
        sen = carried[1] if sensor is None else sensor
        if dyn is None and sen is None:
            return base
        from .models import replace_models  # models builds on this module

        return replace_models(base, dyn, sen)

    def _rebuilt(self, toml: dict | None, changes: dict) -> Scenario:
        """:meth:`replace`'s TOML changes applied and the scenario rebuilt from them."""
        data = self._data
        if toml is not None:
            if not isinstance(toml, dict):
                raise TypeError(f"replace: toml must be a dict of scenario keys, got {type(toml).__name__}")
            over = {"extends": "", **copy.deepcopy(toml)}
            replace = _extends_replace(self.path, over)
            del over["extends"]
            data = _merge(data, over, replace)
        data = copy.deepcopy(data)
        for key, value in changes.items():
            if key not in _REPLACE_KEYS:
                raise TypeError(
                    f"replace() got an unknown attribute {key!r}; it changes {', '.join(_REPLACE_KEYS)} "
                    "(and dynamics=, sensor=, toml=)"
                )
            *tables, leaf = _REPLACE_KEYS[key]
            table = data
            for t in tables:
                table = table.setdefault(t, {})
            if value is None:
                table.pop(leaf, None)
            else:
                table[leaf] = _toml_value(self, key, value, changes)
        try:
            return _build_scenario(self.path, data)
        except ScenarioError as e:
            shown = ", ".join(f"{k}={v!r}" for k, v in changes.items())
            raise ScenarioError(f"{self.name}.replace({shown}): {e}") from None


#: The attributes :meth:`Scenario.replace` changes and their keys in the scenario file.
_REPLACE_KEYS: dict[str, tuple[str, ...]] = {
    "name": ("name",),
    "description": ("description",),
    "goal": ("goal", "state"),
    "goal_radius": ("goal", "radius"),
    "goal_threshold": ("goal", "threshold"),
    "goal_indices": ("goal", "indices"),
    "horizon": ("planner", "horizon"),
    "control_weight": ("planner", "control_weight"),
    "u_max": ("planner", "u_max"),
    "control_lower": ("planner", "control_lower"),
    "control_upper": ("planner", "control_upper"),
    "information_scale": ("planner", "information_scale"),
    "initial_path": ("planner", "initial_path"),
    "default_particles": ("initial_belief", "particles"),
    "filter": ("filter",),
}


def _toml_value(sc: Scenario, key: str, value: Any, changes: dict) -> Any:
    """A Python value of :meth:`Scenario.replace` as the scenario file would hold it."""
    if isinstance(value, FilterConfig):
        return {"ess_threshold": value.ess_threshold, "scheme": value.scheme, "roughening": value.roughening}
    if isinstance(value, np.ndarray | np.generic):
        value = value.tolist()
    elif isinstance(value, tuple):
        value = list(value)
    if key == "goal" and isinstance(value, list) and len(value) == sc.state_dim:
        # A full state: the goal's components (goal_indices, new or kept).
        indices = changes.get("goal_indices", sc.goal_indices) or range(sc.state_dim)
        if all(isinstance(i, int | np.integer) for i in indices) and len(indices) < sc.state_dim:
            value = [value[int(i)] for i in indices]
    return value


def load_scenario(name_or_path: str | Path | Scenario) -> Scenario:
    """Loads a built-in scenario by name or a TOML file by path.

    Parameters
    ----------
    name_or_path : str, Path or Scenario
        A built-in name (``beliefplan scenarios`` lists them, e.g.
        ``"light-dark"``), a path to a TOML file (docs/scenarios.md documents
        every key), or an already loaded :class:`Scenario` (returned as is).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        A ``ValueError`` naming the file, the key and the problem: an unknown
        key, a wrong type, a bad shape or value, an obstacle with a
        non-positive axis, a start or goal inside an obstacle.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    path = _resolve(name_or_path)
    return _build_scenario(path, _read(path))


def _check_no_overflow(path: Path, dynamics: DynamicsSpec, means: np.ndarray, horizon: int) -> None:
    """The initial belief's means rolled out with zero controls over the
    horizon stay finite (A = 1e308 would give NaN plans, not an error)."""
    if dynamics.a is None:
        return  # a unicycle stands still under zero controls
    with np.errstate(over="ignore", invalid="ignore"):
        x_k = np.linalg.matrix_power(dynamics.a, int(horizon)) @ np.asarray(means, dtype=float).T
    if not np.all(np.isfinite(x_k)):
        raise ScenarioError(
            f"{path}: key 'dynamics.A': the state overflows within the horizon of {horizon} steps "
            "(the initial belief's means rolled out with zero controls are not finite)"
        )


def _scenario_from_data(path: str, data: dict) -> Scenario:
    """A scenario rebuilt from its merged TOML (``Scenario.__reduce__``)."""
    return _build_scenario(Path(path), data)


def _build_scenario(path: Path, data: dict) -> Scenario:
    """The scenario of the merged TOML ``data`` read from ``path`` (named in errors)."""
    _check_schema(path, data)
    dynamics = _build_dynamics(path, data["dynamics"])
    n = dynamics.state_dim
    sensor = _build_sensor(path, data["sensor"], n)
    goal = _build_goal(path, data["goal"], n)
    obstacles = _build_obstacles(path, data.get("obstacles", {}), n, goal)
    planner = _build_planner(path, data["planner"], dynamics, sensor, goal, obstacles)
    belief = _build_initial_belief(path, data["initial_belief"], n, obstacles.shapes)
    _check_no_overflow(path, dynamics, belief.means, planner.horizon)
    initial_path = _build_initial_path(path, data["planner"], dynamics, obstacles.shapes)
    return Scenario(
        name=data["name"],
        description=data.get("description", ""),
        path=path,
        problem=planner.problem,
        dynamics=dynamics.model,
        sensor=sensor.model,
        goal=goal.state,
        goal_radius=goal.radius,
        goal_threshold=goal.threshold,
        horizon=planner.horizon,
        control_weight=planner.control_weight,
        u_max=planner.u_max,
        mixture_weights=belief.weights,
        mixture_means=belief.means,
        mixture_covariances=belief.covariances,
        default_particles=belief.particles,
        dynamics_spec=dynamics,
        sensor_spec=sensor,
        _data=data,
        obstacles=tuple(obstacles.shapes),
        penalty=obstacles.penalty,
        obstacle_max_aspect=obstacles.max_aspect,
        initial_path=initial_path,
        goal_indices=goal.indices,
        control_lower=planner.control_lower,
        control_upper=planner.control_upper,
        filter=_build_filter(path, data.get("filter", {})),
    )


def _build_filter(path: Path, filter_t: dict) -> FilterConfig:
    try:
        return FilterConfig(**filter_t)
    except ValueError as e:
        key = next((k for k in filter_t if k in str(e)), "")
        raise ScenarioError(f"{path}: key 'filter.{key}': {e}") from None


def _read_only(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
