"""Map orientations to tangent vectors of a chart about a reference orientation and back.

.. math:: u = \\log(q * \\bar q_{ref}), \\qquad q = \\exp(u) * q_{ref}

(METHOD.md section 2). The chart about the data ('mean' or 'first') keeps the
tangent vectors small; the paper's chart about the identity ('identity') is
kept to show pitfall 1: Franka end-effector orientations are ~180° from the
base frame, where ``w ≈ 0`` and ``q``/``-q`` give tangent vectors at opposite
ends of the ball of radius pi/2.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from vicdmp.config import enum
from vicdmp.errors import InputError
from vicdmp.quaternion import align_sign, make_continuous, qconj, qexp, qlog, qmul, quat_mean

__all__ = ["CHARTS", "reference_orientation", "to_tangent", "from_tangent", "continuous_per_demo", "tangent_table"]

#: Choices of the chart's reference orientation (config logmap.chart).
CHARTS = enum("chart")

_Q = ["qw", "qx", "qy", "qz"]


def reference_orientation(Q: np.ndarray, chart: str, first: np.ndarray | None = None) -> np.ndarray:
    """Reference orientation ``q_ref`` of the chart.

    Parameters
    ----------
    Q : ndarray, shape (n, 4)
        All aligned orientations, unit quaternions (w, x, y, z); signs irrelevant.
    chart : {'mean', 'first', 'identity'}
        'mean': :func:`vicdmp.quaternion.quat_mean` of ``Q``; 'first': mean of
        ``first`` (the demonstrations' first aligned orientations; ``Q[:1]`` if
        not given); 'identity': (1, 0, 0, 0), the paper's chart.
    first : ndarray, shape (n_demos, 4), optional

    Returns
    -------
    ndarray, shape (4,)
        Unit quaternion, w >= 0.
    """
    Q = np.asarray(Q, dtype=float).reshape(-1, 4)
    if chart == "mean":
        return quat_mean(Q)
    if chart == "first":
        return quat_mean(Q[:1] if first is None else np.asarray(first, dtype=float).reshape(-1, 4))
    if chart == "identity":
        return np.array([1.0, 0.0, 0.0, 0.0])
    raise InputError(f"logmap.chart: expected one of {list(CHARTS)}, got {chart!r}")


def to_tangent(Q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Tangent vectors ``u = log(q * q̄_ref)``.

    Parameters
    ----------
    Q : ndarray, shape (..., 4)
        Unit quaternions (w, x, y, z), already sign-aligned with ``q_ref``
        (see :func:`continuous_per_demo`); the sign is NOT changed here, so
        ``|u|`` may exceed pi/2 when ``q · q_ref < 0``.
    q_ref : ndarray, shape (4,)

    Returns
    -------
    ndarray, shape (..., 3)
        Half rotation vectors, ``|u|`` in [0, pi].
    """
    return qlog(qmul(np.asarray(Q, dtype=float), qconj(q_ref)))


def from_tangent(U: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Orientations ``q = exp(u) * q_ref``; shape (..., 3) -> (..., 4)."""
    return qmul(qexp(np.asarray(U, dtype=float)), np.asarray(q_ref, dtype=float))


def continuous_per_demo(demo: np.ndarray, Q: np.ndarray, q_ref: np.ndarray | None = None) -> np.ndarray:
    """Make each demonstration sign-continuous, then agree with ``q_ref`` (pitfall 2).

    Parameters
    ----------
    demo : ndarray, shape (n,)
        Demonstration id of every sample (samples of a demo contiguous, in time order).
    Q : ndarray, shape (n, 4)
    q_ref : ndarray, shape (4,), optional
        Then every sample is flipped so that ``q · q_ref >= 0``. A sequence
        that stays within 180° of rotation from q_ref stays continuous; one
        that crosses that cut locus (the identity chart on Franka data) cannot
        be both continuous and aligned, and alignment wins: that is pitfall 1.

    Returns
    -------
    ndarray, shape (n, 4)
    """
    Q = np.array(Q, dtype=float, copy=True)
    demo = np.asarray(demo)
    for d in dict.fromkeys(demo.tolist()):
        m = demo == d
        Qd = make_continuous(Q[m])
        if q_ref is not None:
            Qd = align_sign(Qd, q_ref)
        Q[m] = Qd
    return Q


def tangent_table(aligned: pd.DataFrame, chart: str) -> tuple[pd.DataFrame, np.ndarray]:
    """Add tangent coordinates ux, uy, uz to an aligned table.

    Parameters
    ----------
    aligned : DataFrame
        Aligned table (demo, t, px, py, pz, qw, qx, qy, qz), every demo on the
        same time grid.
    chart : {'mean', 'first', 'identity'}

    Returns
    -------
    tangent : DataFrame
        ``aligned`` with sign-continuous quaternions aligned to q_ref, plus ux, uy, uz.
    q_ref : ndarray, shape (4,)
    """
    missing = [c for c in ("demo", "t", *_Q) if c not in aligned.columns]
    if missing:
        raise InputError(f"aligned table: missing columns {missing}")
    if chart not in CHARTS:
        raise InputError(f"logmap.chart: expected one of {list(CHARTS)}, got {chart!r}")
    demo = aligned["demo"].astype(str).to_numpy()
    Q = continuous_per_demo(demo, aligned[_Q].to_numpy(float))
    firsts = np.array([Q[np.flatnonzero(demo == d)[0]] for d in dict.fromkeys(demo.tolist())])
    q_ref = reference_orientation(Q, chart, first=firsts)
    Q = continuous_per_demo(demo, Q, q_ref)
    U = to_tangent(Q, q_ref)
    out = aligned.copy()
    out[_Q] = Q
    out["ux"], out["uy"], out["uz"] = U[:, 0], U[:, 1], U[:, 2]
    return out, q_ref
