"""The simulated Panda against a real execution of the same reference (rule ``sim_vs_real``).

A real execution folder (``../shared/demos/franka-executions``, README there)
holds the commanded reference (7 rows: x y z qx qy qz qw at 1 kHz), the
measured ``O_T_EE`` at 1 kHz (libfranka text log, longer than the reference:
the last reference pose is held) and the controller's logged error. The
simulation replays the reference with the same constant stiffness and bottle;
both are reduced to the mean position error norm ‖p − p_ref‖ and the mean
rotation angle between q and q_ref over time windows.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from vicdmp.errors import InputError
from vicdmp.quaternion import align_sign, quat_angle

__all__ = ["read_execution", "window_errors", "error_series", "compare_table", "plot_sim_vs_real"]

log = logging.getLogger(__name__)


def read_execution(directory, reference: str, executed: str, dt: float, stiffness) -> dict:
    """Reference and measured pose of a real execution.

    Returns
    -------
    dict
        ``reference`` (the replay's arrays, :func:`vicdmp.sim.replay.read_reference`),
        ``t`` (m,), ``P`` (m, 3), ``Q`` (m, 4) measured pose, ``P_ref``, ``Q_ref``
        the reference held after its end (m rows), ``hold`` s.
    """
    from vicdmp.demos.io import read_demo
    from vicdmp.sim.replay import read_reference

    directory = Path(directory)
    ref = read_reference(directory / reference, dt, stiffness)
    df, _ = read_demo(directory / executed, "libfranka", 1.0 / dt, 2, 1e-2, 1e-4)
    m = len(df)
    n = len(ref["t"])
    if m < n:
        raise InputError(f"{directory / executed}: {m} lines, expected at least the reference's {n} samples")
    idx = np.minimum(np.arange(m), n - 1)
    Q = df[["qw", "qx", "qy", "qz"]].to_numpy()
    Q_ref = ref["Q"][idx]
    return {
        "reference": ref,
        "t": np.arange(m) * dt,
        "P": df[["px", "py", "pz"]].to_numpy(),
        "Q": align_sign(Q, Q_ref),
        "P_ref": ref["P"][idx],
        "Q_ref": Q_ref,
        "hold": (m - n) * dt,
    }


def error_series(P, Q, P_ref, Q_ref) -> tuple[np.ndarray, np.ndarray]:
    """‖p − p_ref‖ (m) and the rotation angle between q and q_ref (rad) per sample."""
    return np.linalg.norm(np.asarray(P) - np.asarray(P_ref), axis=1), quat_angle(np.asarray(Q), np.asarray(Q_ref))


def window_errors(t, e_p, e_r, windows: Sequence[Sequence[float]]) -> list[dict]:
    """Mean position error (mm) and rotation angle (deg) over each window [a, b) of t (s)."""
    t = np.asarray(t)
    out = []
    for a, b in windows:
        sel = (t >= a) & (t < b)
        if not sel.any():
            raise InputError(f"sim_vs_real.windows: [{a}, {b}) s holds no sample (the run spans {t[0]}-{t[-1]} s)")
        out.append({"window": f"{a:g}-{b:g} s", "t0": float(a), "t1": float(b),
                    "pos_mm": 1e3 * float(np.mean(e_p[sel])), "rot_deg": float(np.rad2deg(np.mean(e_r[sel])))})
    return out


def compare_table(real: Sequence[Mapping], sim: Sequence[Mapping]) -> pd.DataFrame:
    """Real and simulated window errors side by side, with the simulated/real ratio."""
    rows = []
    for r, s in zip(real, sim):
        rows.append({
            "window": r["window"],
            "real_pos_mm": r["pos_mm"],
            "sim_pos_mm": s["pos_mm"],
            "pos_ratio": s["pos_mm"] / r["pos_mm"],
            "real_rot_deg": r["rot_deg"],
            "sim_rot_deg": s["rot_deg"],
            "rot_ratio": s["rot_deg"] / r["rot_deg"],
        })
    return pd.DataFrame(rows)


def plot_sim_vs_real(t_real, e_real, t_sim, e_sim, table: pd.DataFrame, path, title: str = "") -> None:
    """Real and simulated error time series overlaid (position norm, rotation angle), windows marked.

    ``e_real``, ``e_sim``: tuples (position error m, rotation angle rad) per sample.
    """
    from vicdmp.report.plot_style import styled  # the project's figure style; matplotlib only when drawing

    styled(_draw_sim_vs_real)(t_real, e_real, t_sim, e_sim, table, path, title)


def _draw_sim_vs_real(t_real, e_real, t_sim, e_sim, table, path, title) -> None:
    from vicdmp.report.plot_style import TIME_LABEL, legend_right, new_figure, save_figure

    fig = new_figure((9.0, 5.6))
    axes = fig.subplots(2, 1, sharex=True)
    scales = (1e3, np.rad2deg(1.0))
    labels = ("‖p − p_ref‖ (mm)", "rotation angle (°)")
    cols = (("real_pos_mm", "sim_pos_mm"), ("real_rot_deg", "sim_rot_deg"))
    for k, ax in enumerate(axes):
        ax.plot(t_real, scales[k] * e_real[k], color="k", lw=1.0, label="real Panda")
        ax.plot(t_sim, scales[k] * e_sim[k], color="tab:orange", lw=1.0, label="simulation")
        for _, row in table.iterrows():
            a, b = (float(x) for x in row["window"].removesuffix(" s").split("-"))
            ax.axvline(a, color="0.8", lw=0.8)
            ax.hlines([row[cols[k][0]], row[cols[k][1]]], a, b, colors=["k", "tab:orange"], linestyles=":", lw=1.2)
        ax.set_ylabel(labels[k])
        ax.grid(alpha=0.3)
    legend_right(axes[0])
    axes[1].set_xlabel(TIME_LABEL)
    if title:
        axes[0].set_title(title, fontsize=9)
    save_figure(fig, path)
