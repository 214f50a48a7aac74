"""The type stub python/beliefplan/_core.pyi against the compiled extension:
every runtime name is in the stub, every stub member exists at runtime (with
the same kind and signature), and the SqpSettings fields match."""

import ast
import inspect
import types
from pathlib import Path
from typing import Any, Optional, Union

import pytest

from beliefplan import _core

STUB_PATH = Path(__file__).resolve().parents[2] / "python" / "beliefplan" / "_core.pyi"
STUB = ast.parse(STUB_PATH.read_text(encoding="utf-8"), filename=str(STUB_PATH))

# What every extension module has without the bindings adding it.
_MODULE_DUNDERS = set(dir(types.ModuleType("m"))) | {"__file__", "__cached__", "__builtins__", "__path__", "__all__"}


def _decorators(fn: ast.FunctionDef) -> set[str]:
    out = set()
    for d in fn.decorator_list:
        if isinstance(d, ast.Name):
            out.add(d.id)
        elif isinstance(d, ast.Attribute):  # @prop.setter
            out.add(d.attr)
    return out


def _top_level() -> dict[str, ast.AST]:
    """Names the stub defines at module level (classes, functions, annotations, assignments)."""
    names: dict[str, ast.AST] = {}
    for node in STUB.body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef)):
            names[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names[node.target.id] = node
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Name):
                    names[t.id] = node
    return names


TOP = _top_level()
STUB_CLASSES = {n: v for n, v in TOP.items() if isinstance(v, ast.ClassDef)}
STUB_FUNCTIONS = {n: v for n, v in TOP.items() if isinstance(v, ast.FunctionDef)}


def _methods(cls: ast.ClassDef) -> dict[str, ast.FunctionDef]:
    """The class's functions by name; a property's setter does not replace its getter."""
    out: dict[str, ast.FunctionDef] = {}
    for node in cls.body:
        if isinstance(node, ast.FunctionDef) and "setter" not in _decorators(node):
            out[node.name] = node
    return out


def _attributes(cls: ast.ClassDef) -> dict[str, ast.AnnAssign]:
    return {n.target.id: n for n in cls.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}


def _members(cls: ast.ClassDef) -> set[str]:
    return set(_methods(cls)) | set(_attributes(cls))


RUNTIME_PUBLIC = sorted(n for n in dir(_core) if not n.startswith("_"))
RUNTIME_CLASSES = sorted(n for n in RUNTIME_PUBLIC if isinstance(getattr(_core, n), type))


# ---------------------------------------------------------------- (a) module names


def test_every_runtime_name_is_in_the_stub():
    missing = [n for n in RUNTIME_PUBLIC if n not in TOP]
    assert not missing, f"beliefplan._core names missing from {STUB_PATH.name}: {missing}"


def test_module_attributes_added_by_the_bindings_are_in_the_stub():
    added = sorted(n for n in dir(_core) if n.startswith("__") and n not in _MODULE_DUNDERS)
    assert "__version__" in added
    missing = [n for n in added if n not in TOP]
    assert not missing, f"module attributes missing from the stub: {missing}"
    assert isinstance(_core.__version__, str)


@pytest.mark.parametrize("name", sorted(STUB_CLASSES) + sorted(STUB_FUNCTIONS))
def test_stub_classes_and_functions_exist_at_runtime(name):
    assert hasattr(_core, name), f"the stub defines {name}, beliefplan._core does not"
    obj = getattr(_core, name)
    if name in STUB_CLASSES:
        assert isinstance(obj, type)
    else:
        assert callable(obj) and not isinstance(obj, type)


# ---------------------------------------------------------------- (b) stub members exist at runtime


@pytest.mark.parametrize("cls_name", sorted(STUB_CLASSES))
def test_stub_members_exist_on_the_runtime_class(cls_name):
    if not hasattr(_core, cls_name):
        pytest.fail(f"{cls_name} is in the stub but not in beliefplan._core")
    rt = getattr(_core, cls_name)
    problems = []
    for name, fn in _methods(STUB_CLASSES[cls_name]).items():
        if name == "__init__":
            continue
        if name.startswith("__"):
            # Every object inherits __repr__, __eq__ ...: the class itself must define it.
            if name not in vars(rt):
                problems.append(f"{name} is not defined by the runtime class")
            continue
        if name.startswith("_"):
            continue
        if not hasattr(rt, name):
            problems.append(f"{name} does not exist")
            continue
        raw = inspect.getattr_static(rt, name)
        deco = _decorators(fn)
        if "property" in deco:
            if not inspect.isdatadescriptor(raw):
                problems.append(f"{name} is a property in the stub but {type(raw).__name__} at runtime")
        elif "staticmethod" in deco:
            if not isinstance(raw, staticmethod):
                problems.append(f"{name} is a staticmethod in the stub but {type(raw).__name__} at runtime")
        elif inspect.isdatadescriptor(raw) or not callable(raw):
            problems.append(f"{name} is a method in the stub but {type(raw).__name__} at runtime")
    assert not problems, f"{cls_name}: " + "; ".join(problems)


# ---------------------------------------------------------------- (c) runtime members are in the stub


@pytest.mark.parametrize("cls_name", RUNTIME_CLASSES)
def test_runtime_members_are_in_the_stub_class(cls_name):
    assert cls_name in STUB_CLASSES, f"{cls_name} is not a class in the stub"
    rt = getattr(_core, cls_name)
    public = sorted(n for n in dir(rt) if not n.startswith("_"))
    missing = [n for n in public if n not in _members(STUB_CLASSES[cls_name])]
    assert not missing, f"{cls_name} members missing from the stub: {missing}"


# ---------------------------------------------------------------- signatures


def _stub_params(fn: ast.FunctionDef, drop_first: bool) -> list[tuple[str, Any]]:
    """(name, default) per parameter; `inspect.Parameter.empty` when none; * / ** prefix the variadics."""
    a = fn.args
    positional = a.posonlyargs + a.args
    defaults = [inspect.Parameter.empty] * (len(positional) - len(a.defaults)) + [
        ast.literal_eval(d) for d in a.defaults
    ]
    out = list(zip((p.arg for p in positional), defaults, strict=True))
    if drop_first:
        out = out[1:]
    if a.vararg:
        out.append(("*" + a.vararg.arg, inspect.Parameter.empty))
    for p, d in zip(a.kwonlyargs, a.kw_defaults, strict=True):
        out.append((p.arg, inspect.Parameter.empty if d is None else ast.literal_eval(d)))
    if a.kwarg:
        out.append(("**" + a.kwarg.arg, inspect.Parameter.empty))
    return out


def _runtime_params(obj: Any) -> list[tuple[str, Any]]:
    out = []
    for p in inspect.signature(obj).parameters.values():
        if p.kind is p.POSITIONAL_ONLY and p.name in ("self", "$self", "cls", "$type"):
            continue
        prefix = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        out.append((prefix + p.name, p.default))
    return out


def _signature_cases():
    cases = []
    for cls_name, cls in sorted(STUB_CLASSES.items()):
        for name, fn in _methods(cls).items():
            if (name == "__init__" or not name.startswith("_")) and "property" not in _decorators(fn):
                cases.append((cls_name, name))
    cases += [(None, name) for name in sorted(STUB_FUNCTIONS)]
    return cases


@pytest.mark.parametrize("cls_name, name", _signature_cases())
def test_stub_signatures_match_the_runtime(cls_name, name):
    if cls_name is None:
        fn, rt, drop = STUB_FUNCTIONS[name], getattr(_core, name, None), False
    else:
        rt_cls = getattr(_core, cls_name, None)
        fn = _methods(STUB_CLASSES[cls_name])[name]
        drop = "staticmethod" not in _decorators(fn)
        rt = rt_cls if name == "__init__" else getattr(rt_cls, name, None)
    if rt is None:
        pytest.fail(f"{name} does not exist at runtime")  # reported by the tests above too
    try:
        runtime = _runtime_params(rt)
    except (TypeError, ValueError):
        pytest.skip(f"no runtime signature for {cls_name}.{name}")
    stub = _stub_params(fn, drop_first=drop)
    assert [n for n, _ in stub] == [n for n, _ in runtime], f"{cls_name}.{name}: parameter names differ"
    for (n, sd), (_, rd) in zip(stub, runtime, strict=True):
        if rd is Ellipsis:  # a default the text signature cannot spell (e.g. a tuple)
            continue
        assert sd == rd and type(sd) is type(rd), (
            f"{cls_name}.{name}: default of {n} is {sd!r} in the stub, {rd!r} at runtime"
        )


# ---------------------------------------------------------------- SqpSettings fields


def test_sqp_settings_fields_match_the_stub():
    stub_fields = _attributes(STUB_CLASSES["SqpSettings"])
    assert list(stub_fields) == _core.SqpSettings.fields()
    s = _core.SqpSettings()
    ns = {"Optional": Optional, "Union": Union, "int": int, "float": float, "bool": bool, "str": str}
    for name, node in stub_fields.items():
        expected = eval(ast.unparse(node.annotation), ns)
        allowed = tuple(type(None) if t is type(None) else t for t in getattr(expected, "__args__", (expected,)))
        value = getattr(s, name)
        assert isinstance(value, allowed), f"SqpSettings.{name} = {value!r} is not {ast.unparse(node.annotation)}"
