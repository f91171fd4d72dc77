"""report.html of a real (tiny) ``maner bench`` run: self-contained, and checked in headless
Chromium (skipped, with a message, where no Chromium is installed)."""

from __future__ import annotations

import base64
import io
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from maner_agents.cli import main

RUN = ["bench", "--policies", "oracle", "wait", "--agents", "1", "--objects", "2",
       "--episodes", "1", "--workers", "1", "--no-progress", "--no-lower-bound",
       "--env", "n_obstacles=[0,3]", "arena_size=5.5", "image_size=96", "max_cycles=4"]

#: Appended to a copy of the page: after the load event, write what the browser sees into the
#: DOM (every image's natural size, every table's body rows), for --dump-dom to print.
CHECK_SCRIPT = """<script>
window.addEventListener('load', function () {
  var images = Array.prototype.map.call(document.images, function (im) {
    return {alt: im.alt, complete: im.complete, width: im.naturalWidth};
  });
  var tables = Array.prototype.map.call(document.querySelectorAll('table'), function (t) {
    return t.querySelectorAll('tbody tr').length;
  });
  var pre = document.createElement('pre');
  pre.id = 'maner-check';
  pre.textContent = JSON.stringify({images: images, tables: tables});
  document.body.appendChild(pre);
});
</script>"""

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]


def chromium() -> str | None:
    """Path of a Chromium binary (Debian's ``chromium`` package), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("html") / "res"
    assert main([*RUN, "--out", str(out)]) == 0
    shutil.copy(out / "report.html", out / "bench_report.html")  # as maner bench wrote it
    return out


def test_bench_writes_a_self_contained_report(run_dir: Path) -> None:
    page = (run_dir / "bench_report.html").read_text()
    srcs = re.findall(r'<img[^>]* src="([^"]*)"', page)
    assert len(srcs) == 6  # four plots (moves.png included) + one GIF per policy
    assert all(s.startswith(("data:image/png;base64,", "data:image/gif;base64,")) for s in srcs)
    assert not re.search(r'(src|href)="(https?:|file:|/)', page)
    gifs = [base64.b64decode(s.split(",", 1)[1]) for s in srcs if s.startswith("data:image/gif")]
    from PIL import Image

    for data in gifs:
        with Image.open(io.BytesIO(data)) as im:
            assert im.format == "GIF" and im.size[1] == 128 and 1 <= im.n_frames <= 40
    # tables with the paper rows' structure, breakdowns, verdict
    assert "Table I" in page and "Table II" in page and "Can this run tell" in page
    assert "How the episodes ended" in page and "unsolved (max_cycles)" in page
    assert "Moves per episode" in page and "macro-steps / episode" in page
    assert "env move accounting" in page and "% to target" in page  # the moves table
    assert "INDICATIVE ONLY" in page
    # the replay of the recorded seed reproduces the recorded outcome
    records = [json.loads(line) for line in (run_dir / "episodes.jsonl").read_text().splitlines()]
    oracle = next(r for r in records if r["policy"] == "oracle")
    assert f"replay: placed {oracle['placed']}/{oracle['n_targets']}" in page
    assert "differs from the recorded" not in page


def test_report_html_flag_and_no_gifs(run_dir: Path, capsys) -> None:
    (run_dir / "report.html").unlink()
    assert main(["report", str(run_dir), "--no-plots"]) == 0
    assert not (run_dir / "report.html").exists()
    assert main(["report", str(run_dir), "--html", "--no-gifs", "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "HTML report:" in out and "INDICATIVE ONLY" in out
    page = (run_dir / "report.html").read_text()
    assert "data:image/gif" not in page and page.count("data:image/png") == 4
    assert main(["report", str(run_dir), "--no-gifs"]) == 2


def test_report_renders_in_headless_chromium(run_dir: Path, tmp_path: Path) -> None:
    browser = chromium()
    if browser is None:
        pytest.skip("no Chromium installed (Debian: apt-get install chromium); the browser "
                    "check of report.html is skipped")
    page = (run_dir / "bench_report.html").read_text()
    checked = tmp_path / "checked.html"
    checked.write_text(page.replace("</body>", CHECK_SCRIPT + "</body>"))
    proc = subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
         "--virtual-time-budget=10000", "--dump-dom", checked.as_uri()],
        capture_output=True, text=True, timeout=120)
    match = re.search(r'<pre id="maner-check">(.*?)</pre>', proc.stdout, re.S)
    assert match, f"no check output from {browser}: rc {proc.returncode}, {proc.stderr[-2000:]}"
    result = json.loads(match.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert len(result["images"]) == 6
    for image in result["images"]:
        assert image["complete"] and image["width"] > 0, image
    assert len(result["tables"]) >= 7 and all(n >= 1 for n in result["tables"]), result
