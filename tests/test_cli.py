"""The ``maner`` command line: usage errors exit 2 without a traceback; bench end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from maner_agents.cli import main

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--policies", "oracle", "wait", "--agents", "2", "--objects", "3", "--episodes", "1",
        "--workers", "1", "--no-progress", "--no-plots",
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
    (["bench", "--policies", "wait", "--env", "n_agents=3"], "use --agents"),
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
    assert {s["name"] for s in data["suites"]} == {"quick", "table1-2", "table3", "ablation"}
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
