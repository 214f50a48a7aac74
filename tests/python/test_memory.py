"""No interpreter abort on allocation failure (issue 13 item 4): under an
address-space limit, a belief too large for it is a MemoryError naming the
buffer, and the process goes on planning."""

import subprocess
import sys
import textwrap

import pytest

resource = pytest.importorskip("resource")

SCRIPT = textwrap.dedent(
    """
    import resource
    resource.setrlimit(resource.RLIMIT_AS, (2_500_000_000, 2_500_000_000))
    import numpy as np
    import beliefplan as bp

    sc = bp.load_scenario("light-dark")
    for make in (lambda: sc.initial_belief(10**8), lambda: bp.ParticleBelief(np.zeros((60_000_000, 2)))):
        try:
            make()
            print("no error")
        except MemoryError as e:
            print("MemoryError:", e)
    print(bp.plan(sc, sc.initial_belief(1000, seed=0)).status)
    """
)


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_AS is Linux's")
def test_a_belief_too_large_is_a_memory_error_not_an_abort():
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    assert len(lines) == 3, done.stdout
    for line in lines[:2]:
        assert line.startswith("MemoryError: out of memory: could not allocate"), line
        assert "bytes" in line and " for " in line
    assert lines[2] == "solved"


def test_platt_refuses_a_qp_that_would_not_fit_in_memory():
    import beliefplan as bp
    from beliefplan import _core

    b = bp.load_scenario("light-dark").initial_belief(50, seed=0)
    # K = 100000 with 50 points: 5.4e6 variables, under max_variables, about 9 GB by the estimate.
    with pytest.raises(ValueError, match=r"max_memory_mb = 8192.*|about \d+ MB"):
        _core.PlattPlanner().plan(b._core, 100_000)
    with pytest.raises(ValueError, match="max_memory_mb"):
        _core.PlattPlanner(max_memory_mb=1.0).plan(b._core, 20)
    assert _core.PlattPlanner(max_memory_mb=100.0).plan(b._core, 20).status in ("solved", "almost_solved")
