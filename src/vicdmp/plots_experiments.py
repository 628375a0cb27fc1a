"""Figures of the experiments E1–E3: tracking errors, generalized poses, heavy-bottle stiffness and outcomes."""

from __future__ import annotations

import os
from collections.abc import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from vicdmp.fileio import atomic_path  # noqa: E402
from vicdmp.metrics import error_timeseries  # noqa: E402

__all__ = ["plot_e1", "plot_e2", "plot_e3", "stiffness_label"]

_PNG_META = {"Software": None}


def _save(fig, path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata=_PNG_META)
    plt.close(fig)


def stiffness_label(stiffness: Mapping) -> str:
    """Short label of a scenario's stiffness block, e.g. 'trans 200, rot 20' or 'learned'."""
    mode = stiffness["mode"]
    if mode in ("learned", "constant"):
        tr = stiffness.get("translation", "learned")
        ro = stiffness.get("rotation", "learned")
        if tr == "learned" and ro == "learned":
            return "learned"
        f = lambda v: v if isinstance(v, str) else f"{float(v):g}"  # noqa: E731
        return f"trans {f(tr)}, rot {f(ro)}"
    if mode == "generalized":
        return "generalized (start/goal given)"
    return "payload-derived"


def _mean_band(logs: list[pd.DataFrame], which: int):
    """Common time grid, mean and min/max over trials of error series `which` (1 pos, 2 ori)."""
    series = [error_timeseries(df) for df in logs]
    n = min(len(s[0]) for s in series)
    t = series[0][0][:n]
    E = np.stack([s[which][:n] for s in series])
    return t, E.mean(axis=0), E.min(axis=0), E.max(axis=0)


def plot_e1(scenarios: Mapping[str, Mapping], logs: Mapping[str, list[pd.DataFrame]], path: str | os.PathLike,
            phases: Mapping | None = None) -> None:
    """Mean tracking error over time per stiffness mode, like the paper's Fig. 6.

    Parameters
    ----------
    scenarios : mapping
        E1 scenario configs by name; ``sweep`` ('translation' or 'rotation') picks the panel.
    logs : mapping
        Scenario name -> list of rollout logs (one per trial).
    """
    fig, axes = plt.subplots(2, 1, figsize=(8.5, 6.5), sharex=True)
    t_end = max((float(df["t"].iloc[-1]) for runs in logs.values() for df in runs), default=1.0)
    panels = {"translation": (axes[0], 1, 1e3, "position error (mm)"),
              "rotation": (axes[1], 2, np.degrees(1.0), "orientation error (deg)")}
    for name, sc in scenarios.items():
        if name not in logs or not logs[name]:
            continue
        sweep = sc.get("sweep", "translation")
        ax, which, scale, ylabel = panels[sweep]
        t, mean, lo, hi = _mean_band(logs[name], which)
        line, = ax.plot(t, scale * mean, lw=1.4, label=f"{stiffness_label(sc['stiffness'])} ({len(logs[name])} trials)")
        ax.fill_between(t, scale * lo, scale * hi, color=line.get_color(), alpha=0.15, lw=0)
        ax.set_ylabel(ylabel)
    for sweep, (ax, _, _, _) in panels.items():
        cup = next(iter(dict.fromkeys(s.get("cup", "") for s in scenarios.values() if s.get("sweep") == sweep)), "")
        ax.set_title(f"E1, {cup} cup, light bottle: {sweep} stiffness varied")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8, loc="upper left")
        for ph, (a, b) in (phases or {}).items():
            b = t_end if b is None else min(b, t_end)
            if a < b:
                ax.axvspan(a, b, alpha=0.05, color="k", lw=0)
                ax.annotate(ph, ((a + b) / 2, 0.97), xycoords=("data", "axes fraction"), ha="center", va="top",
                            fontsize=8, color="0.4")
        ax.set_xlim(0.0, t_end)
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    _save(fig, path)


def plot_e2(scene_cfg: Mapping, logs: Mapping[str, pd.DataFrame], path: str | os.PathLike) -> None:
    """Generalized pose trajectories to each cup (like the paper's Fig. 8).

    ``logs``: scenario label (e.g. the cup name) -> one rollout log.
    """
    fig = plt.figure(figsize=(11, 6.5))
    gs = fig.add_gridspec(3, 2, width_ratios=[1.3, 1])
    axs = [fig.add_subplot(gs[i, 0]) for i in range(3)]
    top = fig.add_subplot(gs[:, 1])
    for label, df in logs.items():
        t = df["t"].to_numpy()
        for i, a in enumerate("xyz"):
            line, = axs[i].plot(t, df[f"p_{a}"], lw=1.3, label=f"{label} actual")
            axs[i].plot(t, df[f"p_ref_{a}"], "--", lw=0.9, color=line.get_color(), label=f"{label} reference")
        top.plot(df["p_x"], df["p_y"], lw=1.3, label=f"{label}: TCP")
        top.plot(df["mouth_x"], df["mouth_y"], ":", lw=1.1, color=top.lines[-1].get_color(), label=f"{label}: mouth")
    for i, a in enumerate("xyz"):
        axs[i].set_ylabel(f"p_{a} (m)")
        axs[i].grid(alpha=0.3)
    axs[0].legend(fontsize=7, ncol=2)
    axs[-1].set_xlabel("time (s)")
    r = float(scene_cfg["cup"]["radius"])
    for name, pos in scene_cfg["cups"].items():
        top.add_patch(Circle((pos[0], pos[1]), r, fill=False, lw=1.5, color="0.3"))
        top.annotate(name, (pos[0], pos[1] - r - 0.02), ha="center", fontsize=8)
    top.set_aspect("equal")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_title("top view: TCP and bottle mouth, cups")
    top.grid(alpha=0.3)
    top.legend(fontsize=7)
    fig.suptitle("E2: pose goal generalized to each cup (light bottle, learned stiffness)")
    fig.tight_layout()
    _save(fig, path)


def plot_e3(logs: Mapping[str, pd.DataFrame], metrics: pd.DataFrame, path: str | os.PathLike) -> None:
    """Heavy bottle: stiffness profiles per mode and the outcome per cup × mode (like Fig. 9).

    ``logs``: stiffness mode -> one rollout log (its k_* columns); ``metrics``: the E3
    rows of the metrics table (cup, mode, success, fraction_in_target).
    """
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6))
    modes = list(dict.fromkeys([*logs, *(metrics["mode"] if len(metrics) else [])]))
    colour = {m: f"C{i}" for i, m in enumerate(modes)}
    for mode, df in logs.items():
        t = df["t"].to_numpy()
        axes[0].plot(t, df["k_z"], lw=1.3, color=colour[mode], label=mode)
        axes[0].plot(t, df["k_x"], ":", lw=1.0, color=colour[mode])
        axes[1].plot(t, df["k_rx"], lw=1.3, color=colour[mode], label=mode)
    axes[0].set_title("translational stiffness (solid z, dotted x)")
    axes[0].set_ylabel("N/m")
    axes[1].set_title("rotational stiffness (x)")
    axes[1].set_ylabel("N·m/rad")
    for ax in axes[:2]:
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax = axes[2]
    if len(metrics):
        cups = list(dict.fromkeys(metrics["cup"]))
        modes = list(dict.fromkeys(metrics["mode"]))
        w = 0.8 / max(len(modes), 1)
        for j, mode in enumerate(modes):
            sub = metrics[metrics["mode"] == mode].groupby("cup")
            frac = sub["fraction_in_target"].mean()
            wins = sub["success"].agg(["sum", "size"])
            x = np.arange(len(cups)) + j * w
            heights = [100.0 * float(frac.get(c, np.nan)) for c in cups]
            ax.bar(x, heights, w, label=mode, color=colour[mode])
            for xi, c, h in zip(x, cups, heights):
                if c in wins.index:
                    ax.annotate(f"{int(wins.loc[c, 'sum'])}/{int(wins.loc[c, 'size'])}", (xi, h), ha="center",
                                va="bottom", fontsize=7)
        ax.set_xticks(np.arange(len(cups)) + w * (len(modes) - 1) / 2, cups)
        lo = np.nanmin(100.0 * metrics["fraction_in_target"].to_numpy())
        ax.set_ylim(max(0.0, min(90.0, lo - 5.0)), 101.0)
    ax.set_ylabel("liquid landed in the target cup (%, mean)")
    ax.set_title("E3 outcomes (labels: successful pours / trials)\npaper: water 1/9, generalized 9/9", fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3, axis="y")
    fig.suptitle("E3: heavy, longer glass bottle")
    fig.tight_layout()
    _save(fig, path)
