"""scripts/setup.sh's PyTorch step, with pip stubbed: a fake ``.venv/bin/python`` records every
``python -m pip`` call, reports torch as missing and runs everything else (the index probe)
with the real interpreter. The CPU index is a local HTTP server (reachable) or a closed port
(unreachable)."""

from __future__ import annotations

import http.server
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FAKE_PYTHON = """#!/usr/bin/env bash
if [ "$1" = "-m" ] && [ "$2" = "pip" ]; then
  shift 2
  printf '%s\\n' "$*" >> "$FAKE_PIP_LOG"
  exit 0
fi
if [ "$1" = "-c" ] && [ "$2" = "import torch" ]; then
  exit 1
fi
exec "$REAL_PYTHON" "$@"
"""


def _fake_checkout(tmp_path: Path) -> Path:
    repo = tmp_path / "repo"
    (repo / "scripts").mkdir(parents=True)
    shutil.copy(ROOT / "scripts" / "setup.sh", repo / "scripts" / "setup.sh")
    bin_dir = repo / ".venv" / "bin"
    bin_dir.mkdir(parents=True)
    python = bin_dir / "python"
    python.write_text(FAKE_PYTHON)
    python.chmod(0o755)
    (bin_dir / "activate").write_text(f'export PATH="{bin_dir}:$PATH"\n')
    return repo


def _run_setup(repo: Path, tmp_path: Path, **env: str) -> tuple[list[str], str]:
    log = tmp_path / "pip.log"
    full_env = {k: v for k, v in os.environ.items()
                if k not in ("MANER_TORCH_SPEC", "MANER_TORCH_INDEX", "VIRTUAL_ENV")}
    full_env.update(FAKE_PIP_LOG=str(log), REAL_PYTHON=sys.executable, **env)
    t0 = time.perf_counter()
    proc = subprocess.run(["bash", str(repo / "scripts" / "setup.sh")], env=full_env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert time.perf_counter() - t0 < 30
    return log.read_text().splitlines(), proc.stdout + proc.stderr


def _torch_calls(calls: list[str]) -> list[str]:
    return [c for c in calls if "torch" in c]


@pytest.fixture()
def cpu_index(tmp_path: Path):
    root = tmp_path / "index"
    page = root / "whl" / "cpu" / "torch"
    page.mkdir(parents=True)
    (page / "index.html").write_text("<a href='torch-2.13.0+cpu.whl'>torch</a>")

    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, directory=str(root), **kwargs)

        def log_message(self, *args) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/whl/cpu"
    server.shutdown()
    server.server_close()


def _closed_port_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/whl/cpu"


def test_reachable_cpu_index_installs_the_cpu_build(tmp_path, cpu_index) -> None:
    repo = _fake_checkout(tmp_path)
    calls, _ = _run_setup(repo, tmp_path, MANER_TORCH_INDEX=cpu_index)
    assert _torch_calls(calls) == [f"install -q --index-url {cpu_index} torch==2.13.0"]
    assert calls[-1] == "install -q -e .[dev,ray,video]"


def test_unreachable_cpu_index_falls_back_to_the_plain_spec(tmp_path) -> None:
    repo = _fake_checkout(tmp_path)
    url = _closed_port_url()
    calls, output = _run_setup(repo, tmp_path, MANER_TORCH_INDEX=url)
    assert _torch_calls(calls) == ["install -q torch==2.13.0"]
    assert "unreachable" in output
    assert calls[-1] == "install -q -e .[dev,ray,video]"


def test_maner_torch_spec_overrides_without_probing(tmp_path) -> None:
    repo = _fake_checkout(tmp_path)
    # a probe of this address would fail loudly; the override must not probe at all
    calls, output = _run_setup(repo, tmp_path, MANER_TORCH_SPEC="torch==2.13.0",
                               MANER_TORCH_INDEX=_closed_port_url())
    assert _torch_calls(calls) == ["install -q torch==2.13.0"]
    assert "unreachable" not in output


def test_default_index_is_pytorchs_cpu_index() -> None:
    text = (ROOT / "scripts" / "setup.sh").read_text()
    assert "TORCH_INDEX=${MANER_TORCH_INDEX:-https://download.pytorch.org/whl/cpu}" in text
    ci = (ROOT / ".ci" / "run").read_text()
    assert "MANER_TORCH_SPEC=${MANER_TORCH_SPEC:-torch==2.13.0}" in ci
