"""Table I: Platt's QP against our planner, peers, the command."""

import json

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import _core
from beliefplan.cli import main
from beliefplan.table import _belief_problem, markdown, solve_slsqp, table1


def test_platt_counts_match_the_built_qp_and_every_constraint_holds():
    sc = bp.load_scenario("light-dark")
    pp = _core.PlattPlanner()
    for k, n in [(10, 100), (20, 200)]:
        b = sc.initial_belief(n, seed=1)
        d = pp.plan(b._core, k)
        assert d["status"] == "solved", d["solver_status"]
        assert d["max_violation"] <= 1e-6
        v, e, i, c = pp.counts(n, k)
        assert (d["variables"], d["equality_constraints"], d["inequality_constraints"], d["cone_rows"]) == (v, e, i, c)
        assert d["constraint_rows"] == e + i + c
        assert (d["paper_variables"], d["paper_constraints"]) == (2 * k + n, n * (k - 1) + 1)
        assert np.abs(d["states"][-1]).max() < 1e-6, "the hypothesis reaches the goal"
        assert np.linalg.norm(d["controls"], axis=1).max() <= 3.16 + 1e-6


def test_platt_refuses_a_qp_over_its_size_limit_with_a_clear_error():
    sc = bp.load_scenario("light-dark")
    b = sc.initial_belief(1000, seed=0)
    with pytest.raises(ValueError, match="max_variables"):
        _core.PlattPlanner(max_variables=1000).plan(b._core, 20)
    with pytest.raises(ValueError, match="alpha"):
        _core.PlattPlanner(alpha=-1.0)


def test_numpy_problem_is_our_cost_and_slsqp_reaches_our_optimum():
    pytest.importorskip("scipy")
    sc, b, p = _belief_problem(20, 500)
    rng = np.random.default_rng(3)
    u = rng.normal(size=40) * 0.3
    f, g = p.cost_grad(u)
    c, gc = bp.evaluate_cost(sc, b, u.reshape(20, 2))
    assert abs(f - c) <= 1e-12 * abs(c) and np.abs(g - gc.ravel()).max() <= 1e-10
    ours = bp.plan(sc, b)
    s = solve_slsqp(p)
    assert s["success"] and s["violation"] <= 1e-8
    assert abs(s["cost"] - ours.cost) <= 1e-6 * abs(ours.cost), (s["cost"], ours.cost)


def test_table_rows_and_markdown():
    pytest.importorskip("scipy")
    rows = table1([(10, 100)], repeats=2, peers=("slsqp",))
    (r,) = rows
    assert r["ours"]["status"] == "solved" and r["platt"]["status"] == "solved"
    assert r["platt"]["variables"] == 10 * 2 + 10 * 2 + 100 * 10
    assert r["platt"]["time"] > 0 and r["ours"]["time"] > 0
    assert r["slsqp"]["success"]
    text = markdown(rows)
    assert "| 10 | 100 |" in text and "slsqp" in text


def test_table_command_writes_json_markdown_and_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    j, m, png = tmp_path / "t.json", tmp_path / "t.md", tmp_path / "t.png"
    rc = main(
        [
            "table",
            "--grid",
            "10:100,20:100",
            "--repeats",
            "2",
            "--json",
            str(j),
            "--markdown",
            str(m),
            "--plot",
            str(png),
        ]
    )
    assert rc == 0
    rows = json.loads(j.read_text())
    assert [(r["K"], r["N"]) for r in rows] == [(10, 100), (20, 100)]
    assert "| 20 | 100 |" in m.read_text() and png.stat().st_size > 1000
    assert main(["table", "--grid", "10-100"]) == 2
    assert main(["table", "--peers", "fmincon"]) == 2


def test_a_missing_peer_package_fails_before_any_measurement(monkeypatch):
    """Issue 15, item 7: no table of "not installed" cells, one ImportError naming the package."""
    import sys

    import beliefplan.table as table

    monkeypatch.setitem(sys.modules, "casadi", None)  # `import casadi` raises ImportError
    measured = []
    monkeypatch.setattr(table, "measure_ours", lambda *a, **k: measured.append(a))
    with pytest.raises(ImportError, match=r"--peers ipopt needs casadi, which is not installed: pip install casadi"):
        table1([(10, 100)], repeats=1, peers=("ipopt",))
    assert measured == []
