"""Issue 15, items 4 and 7: the command line's output for pipes and programs
(``--json -``, ``--json /dev/stdout``), ``--version``, ``python -m beliefplan``,
the policy help and headers, the order of --verbose's lines, a missing peer
package, and the iteration counts of a two-phase plan."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import beliefplan as bp
from beliefplan.cli import _iterations_line, main
from beliefplan.closed_loop import POLICIES

BIN = str(Path(sys.executable).with_name("beliefplan"))


def _run(*argv: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([BIN, *argv], capture_output=True, text=True, timeout=300, **kwargs)


@pytest.fixture(scope="module")
def evaluate_json_dash():
    """`beliefplan evaluate light-dark --runs 3 --json -` with stdout and stderr pipes."""
    return _run("evaluate", "light-dark", "--runs", "3", "--max-steps", "25", "--workers", "2", "--json", "-")


def test_evaluate_json_dash_writes_the_json_alone_on_stdout(evaluate_json_dash):
    p = evaluate_json_dash
    assert p.returncode == 0, p.stderr
    entries = json.loads(p.stdout)  # nothing but the JSON on stdout
    assert [e["policy"] for e in entries] == ["belief", "baseline"]
    # The table went to stderr, and no file named "-" was written.
    assert "| belief |" in p.stderr and "| baseline |" in p.stderr
    assert "wrote" not in p.stdout + p.stderr
    assert not Path("-").exists()


def test_evaluate_json_holds_the_runs_and_what_reruns_them(evaluate_json_dash, tmp_path):
    entries = json.loads(evaluate_json_dash.stdout)
    for e in entries:
        assert e["runs"] == e["finished_runs"] == len(e["records"]) == 3 and e["failed"] == []
        assert e["beliefplan_version"] == importlib.metadata.version("beliefplan")
        assert e["command"].startswith("beliefplan evaluate light-dark --runs 3")
        opts = e["options"]
        assert (opts["n_particles"], opts["horizon"], opts["horizon_policy"], opts["max_steps"]) == (
            1000,
            20,
            "shrinking",
            25,
        )
        for r in e["records"]:
            true_path, map_path = np.array(r["true_path"]), np.array(r["map_path"])
            assert true_path.shape == map_path.shape == (r["steps"] + 1, 2)
            assert len(r["plan_statuses"]) == len(r["plan_steps"]) == r["plans"]
            assert set(r["plan_statuses"]) <= {"solved", "max_iterations", "time_limit"}
    # Rerun one run from the JSON alone: its scenario TOML, seed and options.
    e = entries[0]
    toml = tmp_path / "again.toml"
    toml.write_text(e["scenario_toml"])
    opts = dict(e["options"])
    opts["filter"] = bp.FilterConfig(**opts["filter"])
    rec = e["records"][1]
    again = bp.run(bp.load_scenario(toml), e["policy"], seed=rec["seed"], **opts)
    assert again.final_true_error == rec["final_true_error"] and again.steps == rec["steps"]
    assert np.array_equal(again.true_states, np.array(rec["true_path"]))
    assert again.plan_statuses == rec["plan_statuses"]


def test_evaluate_json_goes_through_json_tool_in_a_pipe():
    ev = subprocess.Popen(
        [BIN, "evaluate", "light-dark", "--runs", "2", "--max-steps", "5", "--policy", "belief", "--json", "-"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    tool = subprocess.run(
        [sys.executable, "-m", "json.tool"], stdin=ev.stdout, capture_output=True, text=True, timeout=300
    )
    assert ev.wait(timeout=300) == 0
    assert tool.returncode == 0, tool.stderr
    (entry,) = json.loads(tool.stdout)
    assert len(entry["records"]) == 2 and "true_path" in entry["records"][0]


def test_json_to_dev_stdout_is_the_json_alone():
    p = _run("run", "two-walls", "--particles", "200", "--max-steps", "3", "--json", "/dev/stdout")
    assert p.returncode in (0, 1), p.stderr
    out = json.loads(p.stdout)
    assert out["steps"] == 3 and len(out["true_states"]) == 4
    # Obstacles as their polygons (they were objects JSON could not hold).
    assert len(out["obstacles"]) == 2 and np.array(out["obstacles"][0]).shape == (4, 2)
    assert out["options"]["max_steps"] == 3 and out["scenario_toml"].startswith('name = "two-walls"')
    assert "scenario two-walls: policy belief" in p.stderr


def test_plan_json_dash_and_strict_json():
    p = _run("plan", "light-dark", "--particles", "200", "--horizon", "10", "--json", "-")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout, parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    assert out["status"] == "solved" and out["horizon"] == 10 and len(out["states"]) == 11
    assert out["beliefplan_version"] == importlib.metadata.version("beliefplan")
    assert "PlanResult(" in p.stderr and "PlanResult(" not in p.stdout


def test_json_to_a_file_still_says_where(tmp_path, capsys):
    path = tmp_path / "r.json"
    assert main(["run", "light-dark", "--particles", "100", "--max-steps", "2", "--json", str(path)]) == 1
    assert f"wrote {path}" in capsys.readouterr().out
    assert json.loads(path.read_text())["steps"] == 2


def test_version_is_the_package_metadata_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"beliefplan {importlib.metadata.version('beliefplan')}"
    assert bp.__version__ == importlib.metadata.version("beliefplan")


def test_python_dash_m_beliefplan():
    p = subprocess.run([sys.executable, "-m", "beliefplan", "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "usage: beliefplan" in p.stdout and "evaluate" in p.stdout
    p = subprocess.run([sys.executable, "-m", "beliefplan", "--version"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.strip() == f"beliefplan {importlib.metadata.version('beliefplan')}"


def test_run_policy_help_lists_every_policy(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    policy_help = help_text[help_text.index("--policy {") :]
    for policy in POLICIES:
        assert f"{policy}:" in policy_help, policy


def test_a_platt_run_says_its_rule_not_a_horizon_policy(capsys):
    assert main(["run", "light-dark", "--policy", "platt", "--particles", "200", "--max-steps", "3"]) in (0, 1)
    header = capsys.readouterr().out.splitlines()[0]
    assert "policy platt" in header and "no horizon policy" in header
    assert "shrinking" not in header
    assert main(["run", "light-dark", "--particles", "200", "--max-steps", "2", "--horizon-policy", "receding"]) == 1
    assert "policy belief, horizon policy receding" in capsys.readouterr().out.splitlines()[0]


def test_verbose_lines_come_after_the_header_when_piped():
    p = subprocess.run(
        [BIN, "plan", "light-dark", "--particles", "200", "--verbose"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0
    lines = p.stdout.splitlines()
    assert lines[0] == "scenario light-dark: 200 particles, horizon 20"
    sqp = [i for i, line in enumerate(lines) if line.startswith("sqp ")]
    result = lines.index("PlanResult(")
    assert sqp and min(sqp) > 0 and max(sqp) < result


def test_a_missing_peer_package_is_one_clear_error_and_exit_2(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "casadi", None)  # `import casadi` raises ImportError
    assert main(["table", "--grid", "10:100", "--repeats", "1", "--peers", "ipopt"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # no table of "not installed" cells
    assert captured.err.count("\n") == 1
    assert "--peers ipopt needs casadi, which is not installed" in captured.err
    assert "pip install casadi" in captured.err


def test_the_iterations_of_a_two_phase_plan_add_up():
    sc = bp.load_scenario("two-walls")
    res = bp.Planner(sc, {"max_iterations": 3}).plan(sc.initial_belief(200, seed=0))
    assert res.status == "max_iterations" and len(res.candidates) > 1
    # The status message counts the kept plan's last solve; `iterations` every solve.
    n_message = int(res.message.split()[0])
    kept = res.candidates[res.chosen]
    assert res.stage_iterations[-1] == n_message
    line = _iterations_line(res)
    assert f"{res.iterations} in all" in line
    label = "convex" if kept["route"] is None else f"route {kept['route']}"
    assert f"the plan kept ({label}): {kept['iterations']}" in line
    counts = [c["iterations"] for c in res.candidates]
    phase1 = res.iterations - sum(counts)
    assert f"phase 1 (convex) {phase1}" in line
    assert res.iterations == phase1 + sum(counts)
    # A plan of one solve has nothing to relate.
    ld = bp.load_scenario("light-dark")
    assert _iterations_line(bp.plan(ld, ld.initial_belief(100, seed=0))) == ""
