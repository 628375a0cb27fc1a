"""Figure of the push test: each push metric per stiffness profile, mean and interval over the trials."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from vicdmp.fileio import atomic_path  # noqa: E402

__all__ = ["plot_push", "PANELS"]

#: (metric column, axis label) of the panels, one row of small multiples each.
PANELS = (
    ("peak_force_n", "peak force (N)"),
    ("impulse_ns", "impulse (N·s)"),
    ("peak_deviation_mm", "peak deviation (mm)"),
    ("recovery_s", "recovery (s)"),
    ("work_net_j", "work on robot (J)"),
    ("spill_due_to_push", "spilled by push (fraction)"),
)


def plot_push(table: pd.DataFrame, path: str | os.PathLike) -> matplotlib.figure.Figure:
    """Small multiples: one row per metric, one column per push, a bar per profile with its interval.

    ``table`` is :func:`vicdmp.report.push.push_table`'s (columns ``push``, ``label``,
    each metric and its ``_lo`` / ``_hi``; ``onset_s``, if present, orders the columns).
    Returns the (closed) figure, so its artists can be inspected.
    """
    pushes = list(dict.fromkeys(table.sort_values(["onset_s", "push"])["push"])) if "onset_s" in table else sorted(
        table["push"].unique())  # in the order they happen
    labels = list(dict.fromkeys(table.sort_values("label")["label"]))
    colors = plt.get_cmap("tab10")(np.arange(len(labels)) % 10)
    fig, axes = plt.subplots(len(PANELS), len(pushes), figsize=(3.2 * len(pushes) + 1.5, 1.9 * len(PANELS)),
                             squeeze=False, sharex=True)
    for c, push in enumerate(pushes):
        sub = table[table["push"] == push].set_index("label")
        for r, (metric, ylabel) in enumerate(PANELS):
            ax = axes[r, c]
            for j, lab in enumerate(labels):
                if lab not in sub.index:
                    continue
                m, lo, hi = (float(sub.loc[lab, k]) for k in (metric, f"{metric}_lo", f"{metric}_hi"))
                ax.bar(j, m, color=colors[j], width=0.7)
                if np.isfinite(lo) and np.isfinite(hi):
                    ax.errorbar(j, m, yerr=[[max(m - lo, 0.0)], [max(hi - m, 0.0)]], color="k", capsize=3, lw=1)
            ax.axhline(0.0, color="0.5", lw=0.5)
            if c == 0:
                ax.set_ylabel(ylabel, fontsize=8)
            if r == 0:
                ax.set_title(push, fontsize=9)
            ax.tick_params(labelsize=7)
        axes[-1, c].set_xticks(range(len(labels)))
        axes[-1, c].set_xticklabels(labels, rotation=45, ha="right", fontsize=7)
    fig.suptitle("Push test: mean over trials, 95 % bootstrap interval", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return fig
