"""Issue 13, item 1 and parts of 8-9: the loader bounds what it reads and
what the obstacles' covering may cost, and says which key or file is wrong."""

from __future__ import annotations

import os
import re
import textwrap
import time
from pathlib import Path

import pytest

from beliefplan import ScenarioError, load_scenario
from beliefplan.geometry import ConvexPolygon, covering_count, covering_ellipses
from beliefplan.scenario import MAX_COVERING_ELLIPSES, MAX_SCENARIO_BYTES


def write_override(tmp_path: Path, body: str, name: str = "bad.toml") -> Path:
    p = tmp_path / name
    p.write_text('extends = "light-dark-obstacle"\nname = "override"\n' + textwrap.dedent(body))
    return p


@pytest.mark.parametrize("value", ["0", "0.5", "-1", "nan", "inf", "true", '"2"'])
def test_max_aspect_is_checked_and_named(tmp_path, value):
    p = write_override(tmp_path, f"[obstacles]\nmax_aspect = {value}\n")
    t = time.perf_counter()
    with pytest.raises(ScenarioError, match="max_aspect"):
        load_scenario(p)
    assert time.perf_counter() - t < 2.0


def test_max_aspect_of_one_and_more_loads(tmp_path):
    for value in ("1", "1.0", "3.5"):
        sc = load_scenario(write_override(tmp_path, f"[obstacles]\nmax_aspect = {value}\n"))
        assert sc.obstacle_max_aspect == float(value)


def test_a_sliver_that_needs_millions_of_ellipses_is_refused_quickly(tmp_path):
    body = """
    [[obstacles.polygons]]
    vertices = [[3.0, 0.0], [30.0, 0.0], [30.0, 1e-5]]
    """
    t = time.perf_counter()
    with pytest.raises(ScenarioError, match=r"covering ellipses.*obstacle \d+ alone.*sliver"):
        load_scenario(write_override(tmp_path, body))
    assert time.perf_counter() - t < 2.0


def test_covering_count_matches_the_covering():
    shapes = [
        ConvexPolygon([[0, 0], [4, 0], [4, 1], [0, 1]]),
        ConvexPolygon([[0, 0], [9, 0], [9, 0.5]]),
        ConvexPolygon([[0, 0], [1, 0], [1, 1], [0, 1]]),
    ]
    for shape in shapes:
        for aspect in (1.0, 2.0, 3.7):
            assert covering_count(shape, aspect) == len(covering_ellipses(shape, aspect))
    with pytest.raises(ValueError, match="max_aspect"):
        covering_count(shapes[0], 0.5)
    assert covering_count(ConvexPolygon([[3, 0], [30, 0], [30, 1e-5]]), 1.0) > MAX_COVERING_ELLIPSES


def test_a_device_a_directory_and_a_huge_file_are_refused(tmp_path):
    if os.path.exists("/dev/zero"):
        with pytest.raises(ScenarioError, match="not a regular file"):
            load_scenario("/dev/zero")
    d = tmp_path / "dir.toml"
    d.mkdir()
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(d)
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.write(b"# " + b"x" * (MAX_SCENARIO_BYTES + 10) + b"\n")
    with pytest.raises(ScenarioError, match="larger than"):
        load_scenario(big)


def test_bom_latin1_deep_nesting_and_link_loops(tmp_path):
    ok = tmp_path / "bom.toml"
    ok.write_bytes(b"\xef\xbb\xbf" + b'extends = "light-dark"\nname = "bom"\n')
    assert load_scenario(ok).name == "bom"
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'extends = "light-dark"\nname = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match="not UTF-8"):
        load_scenario(latin)
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 3000 + "]" * 3000 + "\n")
    with pytest.raises(ScenarioError, match=str(deep.name)):
        load_scenario(deep)
    loop = tmp_path / "loop.toml"
    os.symlink(loop, loop)
    with pytest.raises(ScenarioError, match="loop"):
        load_scenario(loop)


# ------------------------------------------------- item 9: accepted that should not be

_LIGHT_DARK = (Path(__file__).parents[2] / "python/beliefplan/scenarios/light-dark.toml").read_text()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            ("A = [[1.0, 0.0], [0.0, 1.0]]", "A = [[true, false], [false, true]]"),
            "'dynamics.A' must hold numbers, not true",
        ),
        (("[sensor]", "[sensor]\nweight = 0.5"), "'sensor.weight' is not used by a light-dark sensor"),
        (("[sensor]", "[sensor]\nlandmarks = [[0.0, 0.0]]"), "'sensor.landmarks' is not used by a light-dark sensor"),
        (("A = [[1.0, 0.0], [0.0, 1.0]]", "A = [[1e308, 0.0], [0.0, 1.0]]"), "'dynamics.A': the state overflows"),
    ],
)
def test_keys_accepted_before_are_errors_naming_them(tmp_path, edit, message):
    old, new = edit
    assert old in _LIGHT_DARK
    path = tmp_path / "s.toml"
    path.write_text(_LIGHT_DARK.replace(old, new, 1))
    with pytest.raises(ScenarioError, match=message) as e:
        load_scenario(path)
    assert str(path) in str(e.value)


def test_a_negative_margin_without_shapes_and_a_huge_horizon_are_errors(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(_LIGHT_DARK + "\n[obstacles]\nmargin = -5\n")
    with pytest.raises(ScenarioError, match=r"'obstacles.margin' must be > 0"):
        load_scenario(path)
    path.write_text(re.sub(r"horizon = \d+", "horizon = 9223372036854775807", _LIGHT_DARK))
    with pytest.raises(ScenarioError, match=r"'planner.horizon' must be in 1\.\.1000000"):
        load_scenario(path)
