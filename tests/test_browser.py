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

from vicdmp.browser import Browser, check_recording, check_report, find_chromium

pytest.importorskip("websockets")
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(find_chromium() is None, reason="needs chromium (apt-get install chromium)")]

REPO = Path(__file__).resolve().parents[1]
CONFIG = yaml.safe_load((REPO / "config.yaml").read_text())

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


def test_report_description_starts_inside_a_1000_px_window(report_html, tmp_path):
    with Browser(width=1400, height=1000) as browser:
        info = check_report(report_html, tmp_path, heights=(1000, 700), browser=browser)
        # The description's own title, not the navigation bar's brand.
        heading = browser.evaluate("(() => { const h = document.querySelector('.prose h1');"
                                   " const r = h.getBoundingClientRect(); return [h.textContent, r.top]; })()")
        items = browser.evaluate("document.querySelectorAll('.prose ul li a[href$=\".rrd\"]').length")
    for h in (1000, 700):
        assert 0 <= info[h]["top"] < h, info[h]
        assert Path(info[h]["screenshot"]).stat().st_size > 10_000
    assert heading[0] == "vicdmp: a variable-impedance pouring skill" and 0 <= heading[1] < 700
    # The recordings are a real list: one link per scenario and trial.
    assert items == len(CONFIG["experiments"]["scenarios"]) * CONFIG["experiments"]["trials"]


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


def test_recording_scene_is_drawn_in_the_web_viewer(tmp_path):
    from vicdmp.recording import record_rollout
    from vicdmp.scene import build_model

    model = build_model(CONFIG["robot"], CONFIG["scene"], CONFIG["scene"]["bottles"]["plastic"])
    rrd = record_rollout(tmp_path / "short.rrd", _short_log(), model, rate_hz=20.0)
    info = check_recording(rrd, tmp_path, width=1280, height=800, timeout=180.0, min_fraction=0.15)
    # Robot, table and cups cover a good part of the scene view (the welcome screen covers ~3 %).
    assert info["scene_fraction"] > 0.15, info
    assert info["canvas"][0] >= 1000 and info["canvas"][1] >= 600
    assert Path(info["screenshot"]).stat().st_size > 20_000
