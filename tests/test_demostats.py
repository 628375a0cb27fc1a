"""The project's demonstrations (data/demos) against the real recordings (../shared/demos/franka-pouring).

The generator's defaults (config ``generate:``) are set so that data/demos has the
real recordings' statistics (vicdmp.demos.stats); this compares them, each with the
tolerance stated beside it. Skipped where the real recordings are absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import config_copy

from vicdmp.demos.stats import demo_statistics, monotonicity, spread_profile, summarize
from vicdmp.demos.io import read_demos
from vicdmp.pipeline.align import align_kwargs

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / ".." / "shared" / "demos" / "franka-pouring"
CONFIG = config_copy()
KW = align_kwargs(CONFIG["align"])


def _stats(path: Path, fmt: str):
    d = CONFIG["demos"]
    df, _ = read_demos(path, fmt, 1000.0, d["min_samples"], d["quat_norm_tol"], d["rot_orth_tol"])
    st = demo_statistics(df, KW)
    return st, summarize(st, spread_profile(df, KW))


@pytest.fixture(scope="module")
def both():
    if not REAL.is_dir():
        pytest.skip("../shared/demos/franka-pouring is absent")
    if not sorted((ROOT / "data" / "demos").glob("*.parquet")):
        pytest.skip("data/demos not generated")
    return _stats(ROOT / "data" / "demos", "parquet"), _stats(REAL, "libfranka")


def test_monotonicity():
    assert monotonicity(np.linspace(0, 1, 50)) == pytest.approx(1.0)
    assert monotonicity(np.r_[np.linspace(0, 1, 50), np.linspace(1, 0.5, 50)]) == pytest.approx(0.5 / 1.5, rel=1e-3)
    assert monotonicity(np.zeros(5)) == 1.0


def test_start_and_end_pose_descent_and_rotation(both):
    (own, s), (real, r) = both
    for c in "xyz":
        assert s[f"p0_{c}"] == pytest.approx(r[f"p0_{c}"], abs=0.03)  # m, mean start
        # m, mean end; y within 1.5 cm: both put the liquid's mean on the middle cup, but three of the real
        # recordings stop while their teacher still tips and pours (mean stream 37 mm long against the
        # generated teachers' 48 mm, who hold the final tilt), so the generated hand stands further back
        assert s[f"p1_{c}"] == pytest.approx(r[f"p1_{c}"], abs=0.015 if c == "y" else 0.01)
    assert s["descent"] == pytest.approx(r["descent"], abs=0.03)  # m (real 0.20: z 0.78 -> 0.58)
    assert s["rotation_deg"] == pytest.approx(r["rotation_deg"], abs=5.0)  # deg (real ~99)
    assert own["rotation_deg"].between(85.0, 105.0).all()  # the real range is 88-104°


def test_x_and_y_paths_go_the_net_way(both):
    """x and y go the net way as in the recordings (share of the travel that does: real 0.99 / 0.81,
    the least monotone real y 0.56): tolerance 0.1 on the means."""
    (own, s), (real, r) = both
    assert s["mono_x"] == pytest.approx(r["mono_x"], abs=0.1)
    assert s["mono_y"] == pytest.approx(r["mono_y"], abs=0.1)
    assert own["mono_y"].min() > real["mono_y"].min() - 0.1


def test_speed_durations_and_idle_periods(both):
    (own, s), (real, r) = both
    assert s["peak_speed"] == pytest.approx(r["peak_speed"], rel=0.2)  # m/s (real mean 0.20, 0.2 s smoothing)
    assert r["peak_speed_min"] - 0.03 < s["peak_speed_min"] and s["peak_speed_max"] < r["peak_speed_max"] + 0.03
    assert s["duration"] == pytest.approx(r["duration"], abs=1.0)  # s, detected motion (real 5.7-9.5)
    assert s["duration_max"] - s["duration_min"] > 2.0
    assert s["idle_start"] == pytest.approx(r["idle_start"], abs=0.4)  # s
    assert s["idle_end"] == pytest.approx(r["idle_end"], abs=0.5)  # s


def test_spread_large_while_reaching_small_at_the_cup(both):
    (_, s), (_, r) = both
    assert s["spread_reach"] == pytest.approx(r["spread_reach"], rel=0.4)  # m (real 5.0 cm)
    assert s["spread_goal"] == pytest.approx(r["spread_goal"], rel=0.4)  # m (real 1.35 cm)
    assert s["spread_reach"] > 2.5 * s["spread_goal"] and r["spread_reach"] > 2.5 * r["spread_goal"]
