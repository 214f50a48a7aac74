"""A generated corpus of malformed scenario files (issue 13): every key of
every table, set to a value of the wrong type, NaN, infinities, huge,
negative, zero, empty, ragged, non-ASCII or a bool. Each file either loads
(the value was legal) or raises ``ScenarioError`` naming the file and the
key, quickly; never another exception, a hang or a silent NaN plan."""

import math
import time

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import ScenarioError
from beliefplan.scenario import _SCHEMA

BAD_VALUES = {
    "text": "text",
    "nan": math.nan,
    "inf": math.inf,
    "-inf": -math.inf,
    "huge": 1e308,
    "huge-int": 10**30,
    "negative": -1,
    "zero": 0,
    "empty": [],
    "ragged": [[1.0, 2.0], [3.0]],
    "unicode": "été ∞",
    "bool": True,
    "nested": {"a": 1},
}


def _base() -> dict:
    """Every table present: light-dark with a box and a [filter] table."""
    data = bp.load_scenario("light-dark-obstacle").data
    data["filter"] = {"ess_threshold": 0.5, "scheme": "systematic", "roughening": 0.0}
    return data


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def _is_table_array(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def to_toml(data: dict, prefix: str = "") -> str:
    """A minimal TOML writer for scenario data (tables, arrays of tables, values)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict) and not _is_table_array(v)]
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            lines += ["", f"[{name}]", to_toml(v, f"{name}.")]
        elif _is_table_array(v):
            for item in v:
                lines += ["", f"[[{name}]]", to_toml(item, f"{name}.")]
    return "\n".join(lines)


def _cases():
    base = _base()
    for table, keys in _SCHEMA.items():
        for key in keys:
            for label in BAD_VALUES:
                yield table, key, label
    del base


def _set(data: dict, table: str, key: str, value) -> None:
    node = data
    for part in [p for p in table.split(".") if p]:
        node = node.setdefault(part, {})
        if isinstance(node, list):  # an array of tables: its first entry
            node = node[0]
    node[key] = value


def test_the_writer_round_trips_the_base(tmp_path):
    f = tmp_path / "base.toml"
    f.write_text(to_toml(_base()))
    sc = bp.load_scenario(f)
    assert sc.name == "light-dark-obstacle" and len(sc.obstacles) == 1


@pytest.mark.parametrize("table, key, label", list(_cases()))
def test_a_bad_value_is_an_error_naming_file_and_key(tmp_path, table, key, label):
    data = _base()
    if table == "" and key in ("dynamics", "sensor", "goal", "planner", "initial_belief", "obstacles", "filter"):
        data[key] = BAD_VALUES[label] if label != "nested" else {"a": 1}
    elif table == "" and key == "extends":
        data[key] = BAD_VALUES[label]
    else:
        _set(data, table, key, BAD_VALUES[label])
    f = tmp_path / f"bad-{table or 'top'}-{key}-{label}.toml"
    try:
        text = to_toml(data)
    except TypeError:
        pytest.skip("not writable as TOML")
    f.write_text(text, encoding="utf-8")
    t0 = time.perf_counter()
    try:
        sc = bp.load_scenario(f)
    except ScenarioError as e:
        msg = str(e)
        assert str(f) in msg or f.name in msg, msg
        leaf = key if key != "extends" else "extends"
        assert leaf in msg or (table and table.split(".")[-1] in msg), f"{table}.{key}={label!r}: {msg}"
    else:
        # a legal value: the scenario is usable, and a plan says what happened
        b = sc.initial_belief(200, seed=0)
        try:
            r = bp.plan(sc, b, min(sc.horizon, 10))
        except ValueError:
            pass  # e.g. an unreachable goal, named
        else:
            assert np.all(np.isfinite(r.controls)), f"{table}.{key}={label!r}: non-finite plan, status {r.status}"
    assert time.perf_counter() - t0 < 10.0, f"{table}.{key}={label!r} took too long"
