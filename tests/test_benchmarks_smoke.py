"""Smoke test of benchmarks/: the stages run at a tiny size and vicdmp agrees with the peer libraries.

Skipped unless the peers of the ``bench`` extra are installed (CI does not
install them). Timings are never asserted; only the agreement of results.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("gmr")
pytest.importorskip("movement_primitives")
pytest.importorskip("pytransform3d")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import common, learning  # noqa: E402
from vicdmp.quaternion import qmul, quat_from_rotvec  # noqa: E402


def tiny_aligned(n_demos: int = 3, T: float = 2.0, rate: float = 50.0) -> pd.DataFrame:
    """Aligned-looking demonstrations: smooth reach and a turn about z, ~180° from the base frame."""
    rng = np.random.default_rng(0)
    t = np.arange(int(round(T * rate)) + 1) / rate
    s = 0.5 - 0.5 * np.cos(np.pi * t / T)
    q0 = np.array([0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)])
    frames = []
    for k in range(n_demos):
        P = np.array([0.43, 0.0, 0.78]) + np.outer(s, [0.3, 0.1, -0.2]) + 0.003 * rng.normal(size=3) * s[:, None]
        rv = np.outer(s, [0.0, 0.0, 1.2 + 0.05 * k])
        Q = qmul(quat_from_rotvec(rv), q0)
        frames.append(pd.DataFrame({"demo": f"d{k}", "t": t, "px": P[:, 0], "py": P[:, 1], "pz": P[:, 2],
                                    "qw": Q[:, 0], "qx": Q[:, 1], "qy": Q[:, 2], "qz": Q[:, 3]}))
    return pd.concat(frames, ignore_index=True)


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    cfg = copy.deepcopy(common.load_config())
    cfg["gmr"]["n_components"] = 3
    cfg["dmp"]["n_basis"] = 15
    return common.make_context(1, True, tmp_path_factory.mktemp("bench"), aligned=tiny_aligned(),
                               source="synthetic", cfg=cfg, gmr_rate=50.0, n_init=1, max_iter=30,
                               min_time=0.0, budget_s=1.0)


def test_quaternion_stage_matches_pytransform3d(ctx):
    rows = learning.stage_quaternion(ctx)
    assert [r["section"] for r in rows] == ["quaternion"] * 3
    for r in rows:
        assert r["repeats"] == 1 and r["vicdmp_s"] > 0 and r["peer_s"] > 0
    assert rows[0]["max_diff_rad"] < 1e-12 and rows[1]["max_diff_rad"] < 1e-12 and rows[2]["max_diff"] < 1e-12


def test_gmr_stage_same_as_gmr_library(ctx):
    (row,) = learning.stage_gmr(ctx)
    assert row["max_abs_dmu_m"] < 1e-9
    assert row["rel_dSigma"] < 1e-9
    # the verdict printed follows the measured ratio and the target (>= 100x, same to 1e-9); never a timed assertion
    assert row["met"] == ("yes" if 1.0 / row["ratio"] >= 100.0 else "NO")


def test_dmp_stage_and_output(ctx, tmp_path, capsys):
    rows = learning.stage_dmp(ctx)
    assert rows[0]["err_mm_vicdmp"] < 5.0 and np.isfinite(rows[0]["err_mm_peer"])
    assert rows[1]["err_deg_vicdmp"] < 5.0 and np.isfinite(rows[1]["err_deg_peer"])
    common.print_section("dmp", rows)
    assert "position DMP" in capsys.readouterr().out
    common.write_csv(tmp_path / "dmp.csv", rows)
    back = pd.read_csv(tmp_path / "dmp.csv")
    assert list(back["stage"]) == [r["stage"] for r in rows]
