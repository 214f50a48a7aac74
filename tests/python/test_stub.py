"""The type stub python/beliefplan/_core.pyi against the compiled extension.

`make test` runs `python -m mypy.stubtest beliefplan._core` (names, kinds and
signatures of everything in the module). These tests add what stubtest does
not check: the SqpSettings fields (read through __getattr__) and keywords
against the Rust field list, and that the stub makes mypy reject a misspelt
or mistyped settings keyword."""

import ast
import os
import subprocess
import sys
import typing
from pathlib import Path
from typing import Literal, Optional, Union

import pytest

import beliefplan as bp
from beliefplan import _core

STUB_PATH = Path(__file__).resolve().parents[2] / "python" / "beliefplan" / "_core.pyi"
STUB = ast.parse(STUB_PATH.read_text(encoding="utf-8"), filename=str(STUB_PATH))


def _stub_class(name: str) -> ast.ClassDef:
    (cls,) = [n for n in STUB.body if isinstance(n, ast.ClassDef) and n.name == name]
    return cls


def _stub_aliases() -> dict[str, object]:
    """The stub's module-level `_Name = Literal[...]` aliases, evaluated."""
    ns: dict[str, object] = {"Literal": Literal}
    for node in STUB.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Subscript):
            src = ast.unparse(node.value)
            if src.startswith("Literal["):
                ns[node.targets[0].id] = eval(src, ns)
    return ns


SETTINGS = _stub_class("SqpSettings")


def test_sqp_settings_fields_match_the_stub():
    stub_fields = {n.target.id: n for n in SETTINGS.body if isinstance(n, ast.AnnAssign)}
    assert list(stub_fields) == _core.SqpSettings.fields()
    s = _core.SqpSettings()
    ns = {"Optional": Optional, "Union": Union, "int": int, "float": float, "bool": bool, "str": str, **_stub_aliases()}
    for name, node in stub_fields.items():
        expected = eval(ast.unparse(node.annotation), ns)
        value = getattr(s, name)
        if getattr(expected, "__origin__", None) is Literal:
            assert value in expected.__args__, f"SqpSettings.{name} = {value!r} is not {ast.unparse(node.annotation)}"
            continue
        allowed = tuple(getattr(expected, "__args__", (expected,)))
        assert isinstance(value, allowed), f"SqpSettings.{name} = {value!r} is not {ast.unparse(node.annotation)}"


def test_sqp_settings_keywords_are_the_fields():
    (new,) = [n for n in SETTINGS.body if isinstance(n, ast.FunctionDef) and n.name == "__new__"]
    assert [a.arg for a in new.args.kwonlyargs] == _core.SqpSettings.fields()
    assert [a.arg for a in new.args.args] == ["cls"] and new.args.kwarg is None


def test_status_literals_cover_the_runtime_statuses():
    aliases = _stub_aliases()
    # From the Rust enum itself, so a new status missing from the stub fails here.
    assert set(aliases["_SqpStatus"].__args__) == set(_core.SQP_STATUSES)
    assert {"solved", "max_iterations", "numerical_error", "stalled"} <= set(_core.SQP_STATUSES)
    assert set(typing.get_args(bp.planning.PlanStatus)) == set(_core.SQP_STATUSES)
    assert "almost_solved" in aliases["_PlattStatus"].__args__
    assert set(aliases["_QpForm"].__args__) == {"condensed", "sparse"}


def test_mypy_rejects_a_wrong_settings_keyword(tmp_path):
    pytest.importorskip("mypy")
    snippet = tmp_path / "snippet.py"
    snippet.write_text(
        "from beliefplan import _core\n"
        "_core.SqpSettings(max_iterations=3, qp_form='sparse', time_limit=None)\n"
        "_core.SqpSettings(max_iter=3)\n"
        "_core.SqpSettings(qp_form='dense')\n"
        "_core.SqpSettings(verbose='yes')\n"
    )
    out = subprocess.run(
        [sys.executable, "-m", "mypy", "--no-incremental", "--config-file=", str(snippet)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        # The beliefplan these tests import (an installed wheel or the source tree).
        env={**os.environ, "PYTHONPATH": str(Path(_core.__file__).resolve().parents[1])},
    ).stdout
    errors = [line for line in out.splitlines() if ": error:" in line]
    assert [int(line.split(":")[1]) for line in errors] == [3, 4, 5], out
    assert '"max_iter"' in errors[0]
