"""The Python examples in examples/python run (small sizes)."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "python"


@pytest.mark.parametrize(
    "script,args,expect",
    [
        ("quickstart.py", ["{tmp}"], "wrote"),
        ("obstacles.py", ["2"], "collision-free: True"),
        ("compare_platt.py", ["200"], "Platt: solved"),
        ("custom_scenario.py", [], "light-dark-wide"),
        ("unicycle_in_python.py", ["1"], "the plans agree"),
        ("sensor_in_python.py", ["1"], "the sensors agree"),
    ],
)
def test_example_runs(script, args, expect, tmp_path):
    args = [a.format(tmp=tmp_path) for a in args]
    out = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert expect in out.stdout, out.stdout
