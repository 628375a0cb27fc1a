"""The report and a recording in a real browser: headless Chromium over the DevTools protocol.

Skipped where Chromium (Debian's ``chromium``, or ``$VICDMP_CHROMIUM``) or the
``websockets`` client is missing. The report test renders the project's own
workflow description (``workflow/report/workflow.rst``, with the default
config's full list of recordings) in Snakemake's report app at a 1000 px high
window; the recording test serves a short recording with rerun's web viewer
and checks that the 3-D scene was drawn.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from conftest import config_copy

from vicdmp.report.browser import _scene_fraction, _time_bar, Browser, check_recording, check_report, find_chromium
from vicdmp.errors import InputError

try:
    import websockets  # noqa: F401
    _HAVE_WS = True
except ImportError:
    _HAVE_WS = False
needs_browser = [pytest.mark.slow,
                 pytest.mark.skipif(find_chromium() is None or not _HAVE_WS,
                                    reason="needs chromium (apt-get install chromium) and websockets")]

REPO = Path(__file__).resolve().parents[1]
CONFIG = config_copy()

_SNAKEFILE = """
configfile: "config.yaml"
report: "report/workflow.rst"

rule all:
    input: "out/figure.svg"

rule figure:
    output: report("out/figure.svg", caption="report/caption.rst", category="1. Learning")
    run:
        open(output[0], "w").write('<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"/>')
"""


@pytest.fixture(scope="module")
def report_html(tmp_path_factory) -> Path:
    """A Snakemake report of a one-rule workflow with the project's description and default config."""
    wd = tmp_path_factory.mktemp("report")
    shutil.copytree(REPO / "workflow" / "report", wd / "report")
    (wd / "report" / "caption.rst").write_text("A figure.\n")
    (wd / "Snakefile").write_text(_SNAKEFILE)
    (wd / "config.yaml").write_text(yaml.safe_dump(CONFIG, sort_keys=False))
    for args in (["--cores", "1"], ["--report", "report.html"]):
        proc = subprocess.run([sys.executable, "-m", "snakemake", "--snakefile", str(wd / "Snakefile"),
                               "--directory", str(wd), *args], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
    return wd / "report.html"


@needs_browser[0]
@needs_browser[1]
def test_report_description_starts_inside_a_1000_px_window(report_html, tmp_path):
    with Browser(width=1400, height=1000) as browser:
        info = check_report(report_html, tmp_path, heights=(1000, 700), browser=browser)
        # The description's own title, not the navigation bar's brand.
        heading = browser.evaluate("(() => { const h = document.querySelector('.prose h1');"
                                   " const r = h.getBoundingClientRect(); return [h.textContent, r.top]; })()")
        items = browser.evaluate("Array.from(document.querySelectorAll('.prose ul > li'))"
                                 ".map(li => li.querySelectorAll('a[href$=\".rrd\"]').length)")
    for h in (1000, 700):
        assert 0 <= info[h]["top"] < h, info[h]
        assert Path(info[h]["screenshot"]).stat().st_size > 10_000
    assert heading[0] == "vicdmp: a variable-impedance pouring skill" and 0 <= heading[1] < 700
    # The recordings are a real list: one item per scenario, one link per recorded trial in each
    # (the first, or every one with experiments.record_all_trials).
    exp = CONFIG["experiments"]
    assert items == [exp["trials"] if exp.get("record_all_trials") else 1] * len(exp["scenarios"])


def _short_log(n: int = 1500) -> pd.DataFrame:
    t = np.arange(n) * 1e-3
    q = np.array(CONFIG["robot"]["q_home"])
    df = pd.DataFrame({"t": t})
    for i in range(7):
        df[f"q{i}"] = q[i] + 0.3 * np.sin(2.0 * t + i)
        df[f"tau{i}"] = np.cos(t * (i + 1))
    for a in ("x", "y", "z", "rx", "ry", "rz"):
        df[f"e_{a}"] = 1e-3
        df[f"k_{a}"] = 400.0 if len(a) == 1 else 15.0
    return df


@needs_browser[0]
@needs_browser[1]
def test_recording_scene_is_drawn_in_the_web_viewer(tmp_path):
    from vicdmp.report.recording import record_rollout
    from vicdmp.sim.scene import build_model

    model = build_model(CONFIG["robot"], CONFIG["scene"], CONFIG["scene"]["bottles"]["plastic"])
    rrd = record_rollout(tmp_path / "short.rrd", _short_log(), model, rate_hz=20.0)
    info = check_recording(rrd, tmp_path, width=1280, height=800, timeout=180.0, min_fraction=0.15)
    # Robot, table and cups cover a good part of the scene view (the welcome screen covers ~3 %).
    assert info["scene_fraction"] > 0.15, info
    assert info["canvas"][0] >= 1000 and info["canvas"][1] >= 600
    assert Path(info["screenshot"]).stat().st_size > 20_000


def test_scene_fraction_counts_pixels_unlike_the_background():
    img = np.full((100, 200, 3), 240, np.uint8)
    assert _scene_fraction(img, (0.0, 0.0, 1.0, 1.0)) == 0.0
    img[10:30, 20:70] = (120, 80, 40)  # 1000 of the 20000 pixels
    assert _scene_fraction(img, (0.0, 0.0, 1.0, 1.0)) == pytest.approx(0.05)
    assert _scene_fraction(img, (0.5, 0.5, 1.0, 1.0)) == 0.0  # outside the box


def test_time_bar_is_the_longest_dark_run_at_the_bottom():
    img = np.full((200, 400, 3), 250, np.uint8)
    img[185, 100:350] = 60
    img[185, 10:30] = 60  # a button, not the bar
    assert _time_bar(img) == (185, 100, 350)
    assert _time_bar(np.full((200, 400, 3), 250, np.uint8)) is None


def test_missing_inputs_are_named(tmp_path, monkeypatch):
    monkeypatch.setenv("VICDMP_CHROMIUM", str(tmp_path / "no-such-chromium"))
    assert find_chromium() is None
    with pytest.raises(InputError, match="chromium: expected Debian's chromium"):
        Browser()
    with pytest.raises(InputError, match="report.html: expected the report"):
        check_report(tmp_path / "report.html", tmp_path)
    with pytest.raises(InputError, match=r"x.rrd: expected a rerun recording \(.rrd\), not found"):
        check_recording(tmp_path / "x.rrd", tmp_path)
