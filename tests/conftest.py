"""Fixtures shared by several test modules."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from vicdmp.config import load as load_config
from vicdmp.learn.dmp import ExtendedDMP
from vicdmp.quaternion import qexp, qmul


#: config.yaml as committed, through the config boundary (the tests' default configuration).
CONFIG = load_config(Path(__file__).resolve().parents[1] / "config.yaml")


def config_copy() -> dict:
    """A copy of :data:`CONFIG` a test module may change freely."""
    return copy.deepcopy(CONFIG)


@pytest.fixture(scope="session")
def kin():
    """The controller's Panda model (pinocchio) from config.yaml's ``robot`` section."""
    from vicdmp.sim.kinematics import PandaKinematics

    return PandaKinematics.from_config(CONFIG["robot"], CONFIG["scene"]["gravity"])


def fit_short_skill(T: float = 2.0) -> ExtendedDMP:
    """A pouring-like skill: ``T`` s from the start pose toward the cup, tilting, stiffening."""
    t = np.arange(0, T + 1e-9, 0.01)
    s = 0.5 - 0.5 * np.cos(np.pi * t / T)
    p0 = np.array([0.43, 0.0, 0.78])
    P = p0 + s[:, None] * np.array([0.10, 0.05, -0.10])
    q0 = np.array([0.0, 0.7071067811865476, 0.0, 0.7071067811865476])
    Q = qmul(qexp(np.outer(s, [0.0, 0.0, -0.3])), q0)
    K = np.column_stack([200 + 350 * s] * 3 + [20 - 5 * s] * 3)
    return ExtendedDMP(n_basis=20).fit(t, P, Q, K)


@pytest.fixture(scope="session")
def skill_path(tmp_path_factory) -> Path:
    """A 2 s skill file made in the test (no learning provenance)."""
    path = tmp_path_factory.mktemp("skill") / "skill.npz"
    fit_short_skill().save(path, {"made_by": "test"})
    return path


def sweep_into_cup(kin, cup_xy):
    """(reference, start configuration) of a minimum-jerk slide of the TCP, 22 cm along +y in 1 s (then
    0.5 s at rest), the bottle held level 7.3 cm above the table, through a cup standing at ``cup_xy``."""
    q_flat = np.array([0.0, 1.0, 0.0, 0.0])  # TCP z down, the bottle axis (x_ee) along +x
    pa = np.array([cup_xy[0] - 0.04, cup_xy[1] - 0.12, CONFIG["scene"]["table"]["height"] + 0.073])
    n, T = 1500, 1.0
    t = np.arange(n) * CONFIG["robot"]["timestep"]
    s = np.clip(t / T, 0.0, 1.0)
    ds = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    delta = np.array([0.0, 0.22, 0.0])
    ref = {"t": t, "P": pa + s[:, None] * delta, "V": ds[:, None] * delta, "Q": np.tile(q_flat, (n, 1)),
           "Omega": np.zeros((n, 3)), "K": np.tile([550.0, 550, 550, 20, 20, 20], (n, 1))}
    q_up = kin.ik([0.43, 0.0, 0.78], [0.0, 0.7071067811865476, 0.0, 0.7071067811865476],
                  np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]))  # the ready pose
    return ref, kin.ik(pa, q_flat, q_up)
