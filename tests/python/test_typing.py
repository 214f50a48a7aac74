"""The public API's types catch the mistakes a user makes (issue 15 item 9):
an unknown SqpSettings keyword, a policy or status name that does not exist."""

import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("mypy")


def _mypy(tmp_path, code: str) -> str:
    f = tmp_path / "user.py"
    f.write_text(textwrap.dedent(code))
    done = subprocess.run(
        [sys.executable, "-m", "mypy", "--no-incremental", "--strict-optional", str(f)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    return done.stdout


def test_mypy_catches_wrong_keywords_and_names(tmp_path):
    out = _mypy(
        tmp_path,
        """
        import beliefplan as bp
        s = bp.SqpSettings(max_iter=3)
        r = bp.run("light-dark", "bogus")
        q = bp.run("light-dark", horizon_policy="rolling")
        """,
    )
    assert 'Unexpected keyword argument "max_iter"' in out
    assert out.count("incompatible type") == 2, out


def test_mypy_accepts_the_right_ones(tmp_path):
    out = _mypy(
        tmp_path,
        """
        import beliefplan as bp
        s = bp.SqpSettings(max_iterations=3)
        r = bp.run("light-dark", "baseline", horizon_policy="receding", settings=s)
        p = bp.plan("light-dark", bp.load_scenario("light-dark").initial_belief(seed=0))
        status: bp.PlanStatus = p.status
        nit: int = p.nit
        """,
    )
    assert "Success" in out, out
