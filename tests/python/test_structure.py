"""The package's structure: no function in python/beliefplan longer than 100 lines."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "python" / "beliefplan"
MAX_LINES = 100


def function_lengths(source: str) -> list[tuple[str, int, int]]:
    """(qualified name, first line, number of lines) of every function and method, nested ones included."""
    out = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                # Decorators are not part of the body's length.
                out.append((prefix + child.name, child.lineno, child.end_lineno - child.lineno + 1))
                visit(child, prefix + child.name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return out


def test_the_measure_counts_whole_definitions():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES))
    src = f"class A:\n    def short(self):\n        return 1\n\n\ndef long():\n{body}\n    def inner():\n        pass\n"
    lengths = {name: n for name, _, n in function_lengths(src)}
    assert lengths == {"A.short": 2, "long": MAX_LINES + 3, "long.inner": 2}


def test_the_package_has_python_files():
    assert len(list(PACKAGE.glob("*.py"))) >= 10


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: p.name)
def test_no_function_over_100_lines(path):
    long = [
        f"{name} (line {line}): {n} lines"
        for name, line, n in function_lengths(path.read_text(encoding="utf-8"))
        if n > MAX_LINES
    ]
    assert not long, f"{path.name}: functions over {MAX_LINES} lines: " + "; ".join(long)
