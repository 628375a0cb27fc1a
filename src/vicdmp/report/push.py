"""Metrics of the push test: what a push does to a rollout, against the same trial unperturbed.

A perturbed scenario repeats the trials of its ``base`` (same variations and
noise, :mod:`vicdmp.sim.scenario`), so the two rollouts of trial N are identical up
to the push's onset and every difference after it is the push's doing.

Per rollout (:func:`push_metrics`):

- ``peak_force_n``, ``impulse_ns``: largest ‖F_ext‖ and ∫ ‖F_ext‖ dt of the
  external force on the robot (the pulse, or the capsule's contact force);
- ``work_net_j``, ``work_abs_j``: energy exchanged with the environment,
  ∫ F_ext · v dt (positive: the environment did work on the robot) and ∫ |F_ext · v| dt;
- ``peak_error_mm``: largest ‖p_ref − p‖ of the TCP from the onset on;
- ``peak_deviation_mm``: largest ‖p − p_base‖ from the unperturbed rollout;
- ``recovery_s``: time from the end of the push (the last step with a nonzero
  external force) until ‖p − p_base‖ falls below ``tolerance`` and stays below it
  to the end of the rollout; 0 if it never exceeded it, NaN if it never recovered;
- ``spill_due_to_push``: the base rollout's fraction of liquid in the target
  cup minus this one's (> 0: liquid the push spilled).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from vicdmp import columns as col
# a log's columns as one (n, k) block, copied column by column (pandas' take of a list of columns costs
# several times the copies): the metrics rows' helper
from vicdmp.report.metrics import _columns
from vicdmp.report.stats import bootstrap_ci

__all__ = ["PUSH_METRICS", "push_metrics", "push_table"]

PUSH_METRICS = ("peak_force_n", "impulse_ns", "work_net_j", "work_abs_j", "peak_error_mm", "peak_deviation_mm",
                "recovery_s", "spill_due_to_push")
_P = list(col.POSITION)


def push_metrics(log: pd.DataFrame, base_log: pd.DataFrame | None, onset_s: float, tolerance_m: float) -> dict:
    """The push metrics of one perturbed rollout (module docstring); NaN where the base is missing."""
    t = log["t"].to_numpy()
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    F = _columns(log, col.EXTERNAL_FORCE)
    fn = np.linalg.norm(F, axis=1)
    w = log[col.EXTERNAL_WORK].to_numpy()
    after = t >= onset_s
    p = _columns(log, _P)
    err = np.linalg.norm(_columns(log, col.REF_POSITION) - p, axis=1)
    out = {
        "peak_force_n": float(fn.max(initial=0.0)),
        "impulse_ns": float(fn.sum() * dt),
        "work_net_j": float(w.sum()),
        "work_abs_j": float(np.abs(w).sum()),
        "peak_error_mm": float(1e3 * err[after].max(initial=0.0)),
        "peak_deviation_mm": np.nan,
        "recovery_s": np.nan,
        "pre_onset_deviation_mm": np.nan,
    }
    if base_log is None:
        return out
    n = min(len(log), len(base_log))
    dev = np.linalg.norm(p[:n] - _columns(base_log, _P)[:n], axis=1)
    out["peak_deviation_mm"] = float(1e3 * dev.max(initial=0.0))
    out["pre_onset_deviation_mm"] = float(1e3 * dev[~after[:n]].max(initial=0.0))
    pushed = np.flatnonzero(fn[:n] > 0.0)
    end = int(pushed[-1]) if pushed.size else int(np.searchsorted(t[:n], onset_s))
    above = np.flatnonzero(dev[end:] > tolerance_m)
    if above.size == 0:
        out["recovery_s"] = 0.0
    elif end + int(above[-1]) < n - 1:
        out["recovery_s"] = float(t[end + int(above[-1]) + 1] - t[end])
    return out


def push_table(rows: Sequence[Mapping[str, Any]], seed: int, confidence: float = 0.95) -> pd.DataFrame:
    """One row per (push, base, tank): trials, successes, and each metric's mean with a bootstrap interval.

    ``rows`` are per-rollout dicts with ``push``, ``base``, ``tank``, ``trial``,
    ``success`` and the :data:`PUSH_METRICS`; the interval of ``<m>`` is
    ``<m>_lo``, ``<m>_hi`` (percentile bootstrap of the mean over trials, seeded).
    """
    df = pd.DataFrame(list(rows))
    out = []
    for (push, base, tank), g in df.groupby(["push", "base", "tank"], sort=True):
        row: dict[str, Any] = {"push": push, "base": base, "tank": bool(tank), "mode": g["mode"].iloc[0],
                               "trials": int(len(g)), "successes": int(g["success"].sum()),
                               "not_recovered": int(g["recovery_s"].isna().sum())}
        for m in PUSH_METRICS:
            v = g[m].to_numpy(float)
            row[m] = float(np.nanmean(v)) if np.isfinite(v).any() else np.nan
            row[f"{m}_lo"], row[f"{m}_hi"] = bootstrap_ci(v, seed=seed, confidence=confidence)
        row["tank_refused"] = int(g["tank_refused"].sum()) if "tank_refused" in g else 0
        out.append(row)
    return pd.DataFrame(out)
