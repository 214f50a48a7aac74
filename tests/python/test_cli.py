"""The ``beliefplan`` command line, in-process and once as a subprocess."""

import json
import subprocess
import sys

import numpy as np
import pytest

from beliefplan import load_scenario
from beliefplan.cli import main


def test_plan_prints_solved(capsys):
    rc = main(["plan", "light-dark", "--particles", "200", "--horizon", "10"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "solved" in out
    assert "200 particles" in out and "horizon 10" in out


def test_plan_show_trajectory(capsys):
    rc = main(["plan", "light-dark", "--particles", "200", "--horizon", "10", "--show-trajectory"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "x_map" in out
    # One row per time step 0..K after the header, numbered 0..10.
    lines = out.splitlines()
    header = next(i for i, line in enumerate(lines) if "x_map" in line)
    steps = [int(line.split()[0]) for line in lines[header + 1 : header + 12]]
    assert steps == list(range(11))


def test_plan_json(tmp_path, capsys):
    path = tmp_path / "out.json"
    rc = main(["plan", "light-dark", "--particles", "200", "--horizon", "10", "--seed", "3", "--json", str(path)])
    out = capsys.readouterr().out
    assert rc == 0
    assert str(path) in out
    data = json.loads(path.read_text())
    assert {"controls", "states", "status"} <= set(data)
    assert data["status"] == "solved"
    assert data["scenario"] == "light-dark"
    assert data["particles"] == 200 and data["seed"] == 3
    u = np.array(data["controls"])
    x = np.array(data["states"])
    assert u.shape == (10, 2) and x.shape == (11, 2)
    goal = load_scenario("light-dark").goal
    assert np.max(np.abs(x[-1] - goal)) <= 1e-8
    assert np.all(np.linalg.norm(u, axis=1) <= 3.16 + 1e-9)


def test_scenarios_lists_light_dark(capsys):
    rc = main(["scenarios"])
    out = capsys.readouterr().out
    assert rc == 0
    assert any(line.startswith("light-dark") for line in out.splitlines())


def test_bad_scenario_name(capsys):
    rc = main(["plan", "no-such-scenario-xyz"])
    captured = capsys.readouterr()
    assert rc == 2
    assert "error" in captured.err
    assert "no-such-scenario-xyz" in captured.err


def test_horizon_zero(capsys):
    rc = main(["plan", "light-dark", "--particles", "100", "--horizon", "0"])
    captured = capsys.readouterr()
    assert rc == 2
    assert "error" in captured.err and "horizon" in captured.err


def test_particles_zero(capsys):
    rc = main(["plan", "light-dark", "--particles", "0"])
    captured = capsys.readouterr()
    assert rc == 2
    assert "error" in captured.err


def test_plan_scenario_file(tmp_path, capsys):
    p = tmp_path / "short.toml"
    p.write_text('extends = "light-dark"\nname = "short"\n[planner]\nhorizon = 8\n')
    rc = main(["plan", str(p), "--particles", "100"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "scenario short" in out and "horizon 8" in out


def test_missing_command_is_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main([])
    assert e.value.code == 2


def test_module_subprocess():
    proc = subprocess.run(
        [sys.executable, "-m", "beliefplan.cli", "plan", "light-dark", "--particles", "100"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert "solved" in proc.stdout


def test_output_into_a_closed_pipe_ends_quietly():
    import subprocess
    import sys

    p = subprocess.Popen(
        [sys.executable, "-m", "beliefplan.cli", "run", "light-dark", "--particles", "200"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read().decode()
    p.wait(timeout=60)
    assert "Traceback" not in err, err


def test_set_passes_sqp_settings_to_plan_run_and_evaluate(tmp_path, capsys):
    # A max_iterations message suggests a higher max_iterations: the command line can give one.
    rc = main(["plan", "unicycle-landmarks", "--set", "max_iterations=2", "--json", str(tmp_path / "p.json")])
    out = capsys.readouterr().out
    assert rc == 1 and "max_iterations" in out and "hint" not in out  # 2 iterations: no trend to judge
    # A far goal at K = 100 (benches/unicycle_generated.py far/7): still falling at 40, solved by 160.
    far = tmp_path / "far.toml"
    far.write_text(
        'extends = "unicycle-landmarks"\nname = "far-goal"\n[goal]\nstate = [-8.5024, 5.4765]\n[planner]\nhorizon = 100\n'
    )
    at = ["plan", str(far), "--seed", "1510020791", "--particles", "1000"]
    assert main([*at, "--set", "max_iterations=40"]) == 1
    assert "hint: the objective was still falling; try --set max_iterations=160" in capsys.readouterr().out
    assert main([*at, "--set", "max_iterations=160"]) == 0
    capsys.readouterr()
    assert json.loads((tmp_path / "p.json").read_text())["iterations"] == 2
    rc = main(["plan", "unicycle-landmarks", "--set", "max_iterations=400", "--set", "qp_form=condensed"])
    assert rc == 0 and "solved" in capsys.readouterr().out
    # run and evaluate: the settings reach every plan (one iteration is never enough).
    rc = main(
        ["run", "light-dark", "--particles", "200", "--set", "max_iterations=1", "--json", str(tmp_path / "r.json")]
    )
    capsys.readouterr()
    record = json.loads((tmp_path / "r.json").read_text())
    assert record["unconverged_plans"] > 0
    rc = main(["evaluate", "light-dark", "--runs", "2", "--workers", "1", "--quiet", "--set", "damping=0"])
    assert rc == 0


@pytest.mark.parametrize(
    "item, message",
    [
        ("foo=1", 'unknown SqpSettings field "foo"'),
        ("max_iterations", "expected NAME=VALUE"),
        ("max_iterations=many", "max_iterations"),
        ("damping=-1", "damping"),
        ("=3", "expected NAME=VALUE"),
    ],
)
def test_a_bad_set_is_an_error_naming_it(item, message, capsys):
    rc = main(["plan", "light-dark", "--particles", "100", "--set", item])
    err = capsys.readouterr().err
    assert rc == 2 and "--set" in err and message in err, err


def test_settings_lists_every_field_with_its_default(capsys):
    from beliefplan import SqpSettings

    assert main(["settings"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    names = [line for line in lines if line and not line.startswith(" ")]
    assert names == SqpSettings.fields()
    assert "Levenberg-Marquardt" in out and "Default: 0.1." in SqpSettings.doc("damping")
    assert all(SqpSettings.doc(f).endswith(".") and "Default:" in SqpSettings.doc(f) for f in SqpSettings.fields())
    with pytest.raises(ValueError, match="unknown SqpSettings field"):
        SqpSettings.doc("nope")
