"""Issue 13, item 8 (part): the CLI checks output paths and counts before any
work and reports a bad argument in one line with exit code 2."""

from __future__ import annotations

import time

import pytest

from beliefplan.cli import main


def _fails_fast(argv, capsys, needle):
    t = time.perf_counter()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("beliefplan: error:") and err.count("\n") == 1, err
    assert needle in err
    assert time.perf_counter() - t < 2.0


@pytest.mark.parametrize("option", ["--json", "--plot"])
def test_outputs_in_a_missing_directory_or_a_directory_fail_before_the_runs(tmp_path, capsys, option):
    missing = str(tmp_path / "nope" / "x.out")
    _fails_fast(["evaluate", "light-dark", "--runs", "50", option, missing], capsys, "does not exist")
    _fails_fast(["evaluate", "light-dark", "--runs", "50", option, str(tmp_path)], capsys, "is a directory")
    _fails_fast(["run", "light-dark", option, missing], capsys, "does not exist")


def test_workers_figures_out_and_huge_integers(tmp_path, capsys):
    _fails_fast(["evaluate", "light-dark", "--runs", "2", "--workers", "0"], capsys, "--workers")
    f = tmp_path / "file"
    f.write_text("x")
    _fails_fast(["figures", "--out", str(f)], capsys, "not a directory")
    assert main(["plan", "light-dark", "--horizon", "99999999999999999999999"]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["plan", "light-dark", "--seed", "18446744073709551616"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_an_empty_or_repeated_policy_is_an_error_not_the_default(capsys):
    _fails_fast(["evaluate", "light-dark", "--runs", "2", "--policy", ""], capsys, "unknown ''")
    _fails_fast(["evaluate", "light-dark", "--runs", "2", "--policy", "belief,"], capsys, "unknown ''")
    _fails_fast(["evaluate", "light-dark", "--runs", "2", "--policy", "belief,belief"], capsys, "twice")


def test_an_empty_name_a_huge_seed_and_a_huge_power_are_named(tmp_path, capsys):
    _fails_fast(["plan", ""], capsys, "scenario name is empty")
    _fails_fast(["plan", "light-dark", "--seed", str(2**64)], capsys, "seed must be an integer in 0..2**64 - 1")
    f = tmp_path / "pow.toml"
    f.write_text(
        'extends = "two-walls"\nname = "x"\n[sensor]\nkind = "bearing"\nlandmarks = [[2.0, 1.5]]\n'
        "power = 99999999999999999999\n"
    )
    _fails_fast(["plan", str(f)], capsys, "key 'sensor.power' must be 2 or 4")
