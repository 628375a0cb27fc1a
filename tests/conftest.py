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

    return PandaKinematics.from_config(CONFIG["robot"])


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
