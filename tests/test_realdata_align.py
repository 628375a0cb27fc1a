"""Ingest + align on the eight recorded Franka demonstrations (skipped when the data is absent)."""

from pathlib import Path

import numpy as np
import pytest

from conftest import config_copy

from vicdmp.fileio import read_table
from vicdmp.pipeline import align as align_rule
from vicdmp.pipeline import ingest

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared/demos/franka-pouring"
CFG = config_copy()

pytestmark = [
    pytest.mark.realdata,
    pytest.mark.skipif(not DATA.is_dir(), reason=f"recorded demonstrations not found at {DATA}"),
]

#: Files whose first sample is a stale pose 17-120 mm from the rest (measured).
GLITCHED = {"cartesian_pose0", "cartesian_pose1", "cartesian_pose5", "cartesian_pose6"}


@pytest.fixture(scope="module")
def aligned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("realdata")
    demos_cfg = dict(CFG["demos"], format="libfranka", sample_rate=1000.0)
    ingest.run(DATA, tmp / "demos.parquet", demos_cfg)
    align_rule.run(tmp / "demos.parquet", tmp / "aligned.parquet", CFG["align"])
    demos, demos_meta = read_table(tmp / "demos.parquet")
    df, meta = read_table(tmp / "aligned.parquet")
    return demos, df, meta


def test_ingest_reads_all_files(aligned):
    demos, _, _ = aligned
    assert sorted(set(demos["demo"])) == [f"cartesian_pose{i}" for i in range(8)]
    assert (demos.groupby("demo").size() == 10001).all()


def test_every_onset_and_offset_is_plausible(aligned):
    demos, _, meta = aligned
    iv = meta["intervals"]
    assert len(iv) == 8
    for demo, d in iv.items():
        t0, t1 = d["t0"], d["t1"]
        assert d["source_t0"] == d["source_t1"] == "detected"
        assert 0.0 < t0 < t1 <= 10.0, demo
        assert 3.0 <= t1 - t0 <= 10.0, (demo, t0, t1)
        if demo in GLITCHED:
            glitch_t = d["dropped_t"]
            assert d["dropped"] == [0] and glitch_t == [0.0], demo
            assert t0 > max(glitch_t), demo
        else:
            assert d["dropped"] == [], demo
        # Onset: the arm is still close to its start pose; offset: close to its end pose.
        g = demos[demos["demo"] == demo]
        P = g[["px", "py", "pz"]].to_numpy()[1:]
        t = g["t"].to_numpy()[1:]
        p0, p1 = P[np.searchsorted(t, t0)], P[np.searchsorted(t, t1)]
        travel = np.linalg.norm(P[-1] - P[0])
        assert np.linalg.norm(p0 - P[0]) < 0.05 * travel + 2e-3, demo
        assert np.linalg.norm(p1 - P[-1]) < 0.1 * travel, demo


def test_aligned_grid_and_hold(aligned):
    _, df, meta = aligned
    T, hold, rate = CFG["align"]["T"], CFG["align"]["hold"], CFG["align"]["rate"]
    n = round(T * rate) + 1
    assert (df.groupby("demo").size() == n).all()
    for _, g in df.groupby("demo"):
        held = g[g["t"] >= T - hold - 1e-9][["px", "py", "pz", "qw", "qx", "qy", "qz"]].to_numpy()
        np.testing.assert_allclose(held - held[0], 0.0, atol=1e-15)
        Q = g[["qw", "qx", "qy", "qz"]].to_numpy()
        assert np.all(np.sum(Q[1:] * Q[:-1], axis=1) > 0.99)
    # The motion starts near (0.43, 0.00, 0.78) and ends near (0.77, 0.13, 0.57) (README);
    # cartesian_pose5 is already 0.12 m on its way at its first valid sample.
    first = df[df["t"] == 0.0][["px", "py", "pz"]].to_numpy()
    last = df[np.isclose(df["t"], T)][["px", "py", "pz"]].to_numpy()
    assert np.linalg.norm(first - [0.43, 0.0, 0.78], axis=1).max() < 0.13
    assert np.linalg.norm(last - [0.77, 0.13, 0.57], axis=1).max() < 0.04
