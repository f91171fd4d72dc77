"""MovingAI .map/.scen readers: round trip, validation, planning on the read map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from maner_env.planning import (
    GridMap,
    plan,
    read_movingai_map,
    read_movingai_scen,
    validate_paths,
    write_movingai_map,
)

MAP = """type octile
height 4
width 6
map
......
.@@T..
..@...
......
"""

SCEN = """version 1
0\ttiny.map\t6\t4\t0\t0\t5\t3\t8.24264
0\ttiny.map\t6\t4\t5\t0\t0\t3\t6.24264
"""


def test_read_map_and_scen(tmp_path: Path) -> None:
    (tmp_path / "tiny.map").write_text(MAP)
    (tmp_path / "tiny.scen").write_text(SCEN)
    g = read_movingai_map(tmp_path / "tiny.map")
    expect = np.zeros((4, 6), dtype=bool)
    expect[1, 1:4] = True
    expect[2, 2] = True
    np.testing.assert_array_equal(g.blocked, expect)
    assert g.cell_size == 1.0
    pairs = read_movingai_scen(tmp_path / "tiny.scen")
    assert pairs == [((0.5, 0.5), (5.5, 3.5)), ((5.5, 0.5), (0.5, 3.5))]
    starts = [p[0] for p in pairs]
    goals = [[p[1]] for p in pairs]
    res = plan(g, starts, goals, 0.5, 1.0, time_limit=None)
    assert res.success, res.reason
    assert validate_paths(g, res.paths, 0.5, 1.0, starts, goals) == []


def test_map_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    g = GridMap(rng.random((7, 11)) < 0.3, 1.0)
    write_movingai_map(g, tmp_path / "r.map")
    g2 = read_movingai_map(tmp_path / "r.map")
    np.testing.assert_array_equal(g.blocked, g2.blocked)


@pytest.mark.parametrize(
    "text, match",
    [
        (MAP.replace("height 4", "height 5"), "expected 5 map rows"),
        (MAP.replace("......\n.@@T", ".....\n.@@T"), "expected 6 characters"),
        (MAP.replace(".@@T", ".@?T"), "unknown map characters"),
        (MAP.replace("map\n", ""), "header"),
        (MAP.replace("width 6\n", ""), "missing 'width'"),
    ],
)
def test_malformed_map_is_rejected(tmp_path: Path, text: str, match: str) -> None:
    f = tmp_path / "bad.map"
    f.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        read_movingai_map(f)
    assert "bad.map" in str(info.value)


@pytest.mark.parametrize(
    "text, match",
    [
        (SCEN.replace("version 1", "hello"), "version"),
        (SCEN.replace("\t8.24264", ""), "9 fields"),
        (SCEN.replace("\t5\t3\t8", "\t9\t3\t8"), "goal_x=9"),
        (SCEN.replace("\t0\t0\t5", "\tx\t0\t5"), "non-numeric"),
    ],
)
def test_malformed_scen_is_rejected(tmp_path: Path, text: str, match: str) -> None:
    f = tmp_path / "bad.scen"
    f.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        read_movingai_scen(f)
    assert "bad.scen" in str(info.value)


def test_benchmark_runs_a_movingai_scenario(tmp_path: Path, capsys: pytest.CaptureFixture,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    # benchmarks/planner.py --map/--scen/--agents on a map and scenario written here.
    import importlib.util
    import sys

    bench = Path(__file__).resolve().parents[1] / "benchmarks" / "planner.py"
    spec = importlib.util.spec_from_file_location("planner_bench", bench)
    mod = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "planner_bench", mod)  # dataclasses look it up
    spec.loader.exec_module(mod)
    (tmp_path / "tiny.map").write_text(MAP)
    (tmp_path / "tiny.scen").write_text(SCEN)
    mod.main(["--map", str(tmp_path / "tiny.map"), "--scen", str(tmp_path / "tiny.scen"),
              "--agents", "2", "--radius", "0.45"])
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "success True" in line and line.endswith("valid"), line
    flow = float(line.split("flowtime ")[1].split()[0])
    # Each agent needs at least its straight-line distance: 5.83 + 5.83 (any-angle lower bound)
    assert flow >= 2 * math.hypot(5, 3) - 1e-6
    assert "runtime cpu" in line
    with pytest.raises(ValueError, match="--agents"):
        mod.main(["--map", str(tmp_path / "tiny.map"), "--scen", str(tmp_path / "tiny.scen"),
                  "--agents", "3"])
