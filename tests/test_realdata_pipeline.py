"""The learning pipeline on the REAL kinesthetic recordings (../shared/demos/franka-pouring).

Runs the workflow's learning rules through Snakemake with format libfranka at
1 kHz and the paper's stiffness bounds, then checks what METHOD.md §4 and the
issue expect: onsets/offsets found without manual indices, the stiffness shape,
and the DMP reproducing the GMR reference within 1 mm and 0.5°.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from vicdmp.learn.dmp import ExtendedDMP
from vicdmp.fileio import load_npz, read_table
from vicdmp.quaternion import quat_angle

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "demos" / "franka-pouring"

pytestmark = [
    pytest.mark.realdata,
    pytest.mark.slow,
    pytest.mark.skipif(not REAL.is_dir(), reason=f"real recordings not found at {REAL}"),
]


@pytest.fixture(scope="module")
def interim(tmp_path_factory) -> Path:
    wd = tmp_path_factory.mktemp("real")
    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    cfg["demos"].update(dir=str(REAL), format="libfranka", sample_rate=1000.0)
    cfg["stiffness"].update(translation={"kmin": 200.0, "kmax": 550.0}, rotation={"kmin": 10.0, "kmax": 20.0})
    (wd / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--directory", str(wd),
           "--cores", "2", f"{cfg['paths']['interim']}/skill.npz"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=dict(os.environ, MPLBACKEND="Agg"))
    assert proc.returncode == 0, proc.stderr[-5000:]
    return wd / cfg["paths"]["interim"]


def test_onsets_and_offsets_are_detected(interim: Path):
    _, meta = read_table(interim / "aligned.parquet")
    intervals = meta["intervals"]
    assert len(intervals) == 8
    for demo, iv in intervals.items():
        assert iv["t0"] < iv["t1"], demo
        assert 3.0 < iv["t1"] - iv["t0"] <= 10.0, (demo, iv)
    # the glitched first samples (files 0, 1, 5, 6) are dropped, not taken for motion
    dropped = {d for d, iv in intervals.items() if iv["dropped"]}
    assert {"cartesian_pose0", "cartesian_pose5", "cartesian_pose6"} <= dropped


def test_stiffness_has_the_shape_of_method_section_4(interim: Path):
    df, _ = read_table(interim / "stiffness.parquet")
    t = df["t"].to_numpy()
    ktr = df[["k_x", "k_y", "k_z"]].to_numpy()
    early, late = t < 3.0, t > 7.0
    # translational: low while reaching, rising after ~4 s to near the maximum while pouring
    assert np.all(ktr[early].mean(axis=0) < 300.0), ktr[early].mean(axis=0)
    assert np.all(ktr[late].mean(axis=0) > 450.0), ktr[late].mean(axis=0)
    assert np.all(ktr[t > 9.0].max(axis=0) > 0.9 * 550.0)
    rising = t[np.argmax(ktr.mean(axis=1) > 300.0)]
    assert 3.0 < rising < 6.0, rising
    # rotational (x, the pouring axis in the data chart): high at the start, a dip between
    # ~3 s and 7 s, rising again toward the end
    krx = df["k_rx"].to_numpy()
    assert krx[t < 0.5].mean() > 18.0
    dip = krx[(t > 3.0) & (t < 7.0)].min()
    assert dip < 12.0
    assert krx[t > 9.0].mean() > dip + 3.0


def test_dmp_reproduces_the_gmr_reference(interim: Path):
    ref = load_npz(interim / "gmr.npz")
    ro = ExtendedDMP.load(interim / "skill.npz").rollout()
    n = min(len(ro.t), len(ref["t"]))
    np.testing.assert_allclose(ro.t[:n], ref["t"][:n], atol=1e-9)
    pos_err = np.linalg.norm(ro.P[:n] - ref["mu_p"][:n], axis=1).max()
    ori_err = np.degrees(quat_angle(ro.Q[:n], ref["Q"][:n]).max())
    assert pos_err < 1e-3, f"{pos_err * 1e3:.3f} mm"
    assert ori_err < 0.5, f"{ori_err:.3f} deg"
