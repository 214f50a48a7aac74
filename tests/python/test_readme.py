"""Every ```python block of the README and of docs/*.md runs as a script of
its own, in a fresh interpreter (a user saves a snippet to a file and runs
it: a process pool re-imports ``__main__``, so a snippet that would crash as
a script fails here). The Rust blocks run as doc tests of the crate."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: Sizes a snippet shows that a test run makes smaller (the snippet is run as
#: written otherwise): a 1000-run evaluation becomes 4 runs.
SMALLER = {"runs=1000": "runs=4"}


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


BLOCKS = [(p, i, b) for p in DOCS for i, b in enumerate(python_blocks(p))]


def test_the_readme_has_python_examples():
    assert len(python_blocks(ROOT / "README.md")) >= 5


@pytest.mark.parametrize("path, index, block", BLOCKS, ids=[f"{p.name}-{i}" for p, i, _ in BLOCKS])
def test_each_python_block_runs_as_a_script(tmp_path, path, index, block):
    for big, small in SMALLER.items():
        block = block.replace(big, small)
    script = tmp_path / f"{path.stem}_{index}.py"
    script.write_text(block)
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{path.name} block {index} failed as a script:\n{done.stderr[-3000:]}"


def test_the_first_examples_print_what_the_readme_says(tmp_path):
    blocks = python_blocks(ROOT / "README.md")
    script = tmp_path / "first.py"
    script.write_text(blocks[0])
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert "status: solved" in out.stdout
    assert "non-negative" in out.stdout
