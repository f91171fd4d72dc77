"""The ``maner`` command line: usage errors exit 2 without a traceback; bench end to end."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from maner_agents.cli import main

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--policies", "oracle", "wait", "--agents", "2", "--objects", "3", "--episodes", "1",
        "--workers", "1", "--no-progress", "--no-plots", "--no-html",
        "--env", "n_obstacles=[0,3]", "arena_size=5.5", "image_size=96", "max_cycles=6"]


@pytest.mark.parametrize("argv, message", [
    ([], "required"),
    (["nosuchcommand"], "invalid choice"),
    (["bench"], "--suite NAME or --policies"),
    (["bench", "--suite", "nosuch"], "invalid choice"),
    (["bench", "--policies", "nosuchpolicy"], "unknown policy 'nosuchpolicy'"),
    (["bench", "--policies", "ghost=no_such_pkg.mod:Thing"], "no_such_pkg.mod:Thing"),
    (["bench", "--policies", "wait", "--episodes", "0"], "--episodes: must be >= 1"),
    (["bench", "--policies", "wait", "--episodes", "two"], "--episodes"),
    (["bench", "--policies", "wait", "--workers", "0"], "--workers: must be >= 1"),
    (["bench", "--policies", "wait", "--agents", "-1"], "--agents"),
    (["bench", "--policies", "wait", "--env", "novalue"], "KEY=VALUE"),
    (["bench", "--policies", "wait", "--agents", "2", "--env", "n_agents=3"],
     "either --agents or --env n_agents"),
    (["bench", "--policies", "wait", "--env", "n_objects=0"], "--env n_objects= must be"),
    (["bench", "--policies", "wait", "--env", "arena_size=-1"], "arena_size"),
    (["bench", "--policies", "wait", "--env", "bogus_key=1"], "bogus_key"),
    (["bench", "--policies", "wait", "--agents", "9"], "n_agents"),
    (["bench", "--policies", "wait", "--reference", "oracle"], "--reference 'oracle'"),
    (["bench", "--policies", "wait", "wait"], "distinct"),
    (["bench", "--policies", "wait", "--time-limit", "0"], "--time-limit"),
    (["bench", "--policies", "wait", "--ray-address", "auto"], "--backend ray"),
    (["list", "--bogus"], "unrecognized arguments"),
])
def test_usage_errors_exit_2_with_message(argv: list[str], message: str, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err and "usage:" in err


class FailingInit:
    def __init__(self) -> None:
        raise FileNotFoundError("weights folder not found")


def test_policy_that_cannot_be_built_is_a_usage_error(tmp_path, capsys) -> None:
    argv = ["bench", "--policies", f"bad={__name__}:FailingInit", "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "policy 'bad'" in err and "weights folder not found" in err
    assert not (tmp_path / "episodes.jsonl").exists()


def test_no_traceback_from_the_real_entry_point() -> None:
    proc = subprocess.run([sys.executable, "-m", "maner_agents.cli", "bench", "--policies",
                           "nosuchpolicy"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert "unknown policy" in proc.stderr and "Traceback" not in proc.stderr


def test_unavailable_subcommand_is_a_clear_error(capsys, monkeypatch) -> None:
    import maner_agents.cli as cli

    monkeypatch.setitem(cli.SUBCOMMANDS, "frobnicate", ("no_such_mod_xyz:configure", "x"))
    assert main(["frobnicate"]) == 2
    assert "maner frobnicate is not available" in capsys.readouterr().err


def test_pluggable_subcommand(capsys, monkeypatch) -> None:
    import maner_agents.cli as cli

    monkeypatch.setitem(cli.SUBCOMMANDS, "hello", (f"{__name__}:configure_hello", "say hi"))
    assert main(["hello", "--name", "lead"]) == 7
    assert capsys.readouterr().out == "hi lead\n"


def configure_hello(parser) -> None:
    parser.add_argument("--name", required=True)
    parser.set_defaults(run=lambda args: print(f"hi {args.name}") or 7)


def test_list_text_and_json(capsys) -> None:
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("maner", "greedy", "random", "oracle", "quick", "table1-2", "ablation"):
        assert name in out
    assert main(["list", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {s["name"] for s in data["suites"]} == {"quick", "standard", "table1-2", "table3",
                                                   "ablation"}
    assert any(p["name"] == "oracle" and "PRIVILEGED" in p["description"]
               for p in data["policies"])


def test_bench_end_to_end_resume_and_spec_change(tmp_path, capsys) -> None:
    out = tmp_path / "res"
    assert main(["bench", *TINY, "--out", str(out), "--reference", "oracle"]) == 0
    stdout = capsys.readouterr().out
    assert "All results" in stdout and "2 episode(s) run" in stdout
    for name in ("episodes.jsonl", "summary.json", "run.json", "tables.md", "results.csv",
                 "table1.csv", "table2.csv", "table3.csv"):
        assert (out / name).exists(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reference"] == "oracle" and summary["policies"] == ["oracle", "wait"]
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert {r["policy"] for r in records} == {"oracle", "wait"}
    assert all(r["config"]["arena_size"] == 5.5 for r in records)
    # same command again: resumes, nothing to run
    assert main(["bench", *TINY, "--out", str(out), "--reference", "oracle"]) == 0
    assert "0 episode(s) run, 2 already recorded" in capsys.readouterr().out
    # changed spec in the same directory: a clear error, exit 2
    assert main(["bench", *TINY, "--out", str(out), "--seed", "5"]) == 2
    err = capsys.readouterr().err
    assert "different run specification" in err and "--extend" in err
    # report recomputes the same summary from episodes.jsonl
    before = (out / "summary.json").read_text()
    assert main(["report", str(out), "--no-plots"]) == 0
    assert json.loads((out / "summary.json").read_text()) == json.loads(before)
    assert main(["report", str(tmp_path / "missing")]) == 2


def test_progress_bar_counts_the_run_and_names_unsolved_episodes(tmp_path, capsys) -> None:
    out = tmp_path / "res"
    argv = [a for a in TINY if a != "--no-progress"]
    assert main(["bench", *argv, "--out", str(out), "--no-html"]) == 0
    captured = capsys.readouterr()
    assert "2/2" in captured.err and "custom" in captured.err
    assert "unsolved (max_cycles) 1" in captured.err and "solved 1" in captured.err
    assert "done)" not in captured.err and "last failure" not in captured.err
    wall = re.search(r"Wall time: ([0-9.]+) s for 2 episode\(s\) on 1 worker\(s\)", captured.out)
    assert wall and float(wall.group(1)) > 0
    assert "INDICATIVE ONLY" in captured.out  # one episode per policy separates nothing
    assert (out / "separation.csv").exists()
    assert (out / "tables.md").read_text().startswith("> INDICATIVE ONLY")


def test_outcome_labels() -> None:
    from maner_agents.bench.backends import outcome_label

    assert outcome_label({"success": True}) == "solved"
    assert outcome_label({"failure_reason": "max_cycles"}) == "unsolved (max_cycles)"
    assert outcome_label({"failure_reason": "time_limit"}) == "unsolved (time_limit)"
    assert outcome_label({"failure_reason": "policy_error: boom"}) == "error (policy_error)"


@pytest.mark.parametrize("command", ["bench", "render"])
def test_env_takes_the_same_forms_in_bench_and_render(command: str) -> None:
    from maner_agents.cli import build_parser

    forms = (["--env", "task=sort", "arena_size=6.0"],
             ["--env", "task=sort", "--env", "arena_size=6.0"])
    parsed = []
    for form in forms:
        argv = [command, "--agents", "2", *form]
        parsed.append(build_parser(argv).parse_args(argv))
    assert parsed[0].env == parsed[1].env == ["task=sort", "arena_size=6.0"]
    assert parsed[0].agents in (2, [2])


def test_bench_takes_counts_from_env_as_from_flags(tmp_path) -> None:
    from maner_agents.bench.suites import Suite
    from maner_agents.cli import _build_suite, build_parser

    argv = ["bench", "--policies", "wait", "--env", "n_agents=[2,3]", "n_objects=4", "task=sort"]
    parser = build_parser(argv)
    suite: Suite = _build_suite(parser.parse_args(argv), parser)
    assert suite.agents == (2, 3) and suite.objects == (4,) and suite.env_dict["task"] == "sort"


def test_render_prints_the_outcome_and_the_frame_count_of_the_file(tmp_path, capsys) -> None:
    from PIL import Image

    gif = tmp_path / "ep.gif"
    argv = ["render", "--policy", "oracle", "--agents", "1", "--objects", "2", "--seed", "1",
            "--env", "image_size=96", "arena_size=5.5", "n_obstacles=[0,3]", "--env",
            "max_cycles=4", "--interval", "4", "--out", str(gif), "--no-panel"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    outcome = re.search(r"oracle, seed 1: placed (\d)/2, (success|unsolved), DT [0-9.]+ m, "
                        r"CT [0-9.]+ s, \d+ steps", out)
    assert outcome, out
    with Image.open(gif) as im:
        n_frames = im.n_frames
        assert im.size == (2 * 96 + 4, 96)
    assert f"wrote {n_frames} frames to {gif}" in out
    assert main([*argv[:-1], "--agents", "2", "--env", "n_agents=1"]) == 2
    assert "disagree" in capsys.readouterr().err


def test_label_panels_marks_each_panel() -> None:
    import numpy as np

    from maner_agents.maner.visualize import label_panels

    frame = np.full((96, 2 * 96 + 4, 3), 128, dtype=np.uint8)
    out = label_panels(frame, ["current", "target"])
    changed = np.any(out != frame, axis=2)
    assert changed[80:, :60].any() and changed[80:, 100:160].any()
    assert not changed[:60, :].any()  # only the bottom-left corner labels are drawn
    with pytest.raises(ValueError, match="does not hold 3 panels"):
        label_panels(frame, ["a", "b", "c"])


def test_report_keeps_the_suite_order_of_policies() -> None:
    from maner_agents.bench.api import _stored_order

    stored = {"policies": {"greedy": {}, "maner": {}, "mine": {}, "random": {}},
              "suite": {"policies": ["maner", "mine=maner[weights=x]", "greedy", "random"]}}
    assert _stored_order(stored) == ["maner", "mine", "greedy", "random"]
