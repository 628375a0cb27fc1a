"""Figures of the experiments E1–E3: tracking errors, generalized poses, heavy-bottle stiffness and outcomes.

Every figure uses :mod:`vicdmp.report.plot_style` (fonts, colours per stiffness mode
and goal scaling, ``time (s)``, legends outside the data) and returns its
:class:`~matplotlib.figure.Figure` after saving it, so tests read the plotted
data back. Error bars come from the trials through one helper,
:func:`condition_intervals`: it takes the interval columns of the summary
table where they exist (``success_rate_lo/_hi``, ``<metric>_lo/_hi``) and
otherwise computes them from the per-trial rows with :mod:`vicdmp.report.stats`
(Wilson interval of the success rate, seeded percentile bootstrap of a mean).
"""

from __future__ import annotations

import os
import textwrap
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from vicdmp.report.metrics import error_timeseries
from vicdmp.report.plot_style import (
    AXIS_COLOURS, SCALING_NAMES, SCALING_STYLE, TIME_LABEL, legend_below, legend_right, mode_colour, mode_name,
    new_figure, save_figure, shade_phases, styled,
)
from vicdmp.report.stats import bootstrap_ci, wilson_interval
from vicdmp.report.tables import success_criterion  # the report pages need it without matplotlib

__all__ = ["plot_e1", "plot_e2", "plot_e3", "stiffness_label", "condition_intervals", "success_criterion"]

#: The paper's E3 outcome per stiffness mode and cup (Zhang, Zhao and Liao 2021, Fig. 9): successful pours of 3.
PAPER_E3_SUCCESS: dict[str, dict[str, float]] = {
    "learned": {"left": 0.0, "middle": 1.0 / 3.0, "right": 0.0},
    "generalized": {"left": 1.0, "middle": 1.0, "right": 1.0},
}


def stiffness_label(stiffness: Mapping) -> str:
    """Short label of a scenario's stiffness block, e.g. 'trans 200, rot 20' or 'learned'."""
    mode = stiffness["mode"]
    if mode in ("learned", "constant"):
        tr, ro = stiffness["translation"], stiffness["rotation"]
        if tr == "learned" and ro == "learned":
            return "learned"
        f = lambda v: v if isinstance(v, str) else f"{float(v):g}"  # noqa: E731
        return f"trans {f(tr)}, rot {f(ro)}"
    if mode == "generalized":
        return "generalized (start/goal given)"
    return "payload-derived"


def condition_intervals(metrics: pd.DataFrame, keys: Sequence[str], values: Sequence[str] = (),
                        seed: int = 0, summary: pd.DataFrame | None = None,
                        confidence: float = 0.95) -> pd.DataFrame:
    """Success rate and means over the trials of each condition, with their intervals.

    Parameters
    ----------
    metrics : DataFrame
        Per-trial rows (``success`` and the columns ``values``).
    keys : sequence of str
        Columns that define a condition (e.g. ``["mode", "goal_scaling", "cup"]``).
    values : sequence of str
        Metric columns whose mean gets a bootstrap interval.
    seed : int
        Root seed (config ``seed``) of the bootstrap; each condition and metric
        draws from ``[seed, condition index, metric index]``.
    summary : DataFrame, optional
        The summary table; where it has ``success_rate_lo/_hi`` or
        ``<metric>_lo/_hi`` for the same keys, those are used instead.

    Returns
    -------
    DataFrame
        One row per condition: ``keys``, ``trials``, ``successes``,
        ``success_rate``, ``success_rate_lo``, ``success_rate_hi`` and, per
        value, ``<value>``, ``<value>_lo``, ``<value>_hi`` (NaN for one trial).
    """
    rows = []
    for i, (cond, sub) in enumerate(metrics.groupby(list(keys), sort=False)):
        cond = cond if isinstance(cond, tuple) else (cond,)
        n, k = int(len(sub)), int(sub["success"].astype(bool).sum())
        lo, hi = wilson_interval(k, n, confidence)
        row = dict(zip(keys, cond), trials=n, successes=k, success_rate=k / n if n else np.nan,
                   success_rate_lo=lo, success_rate_hi=hi)
        for j, v in enumerate(values):
            x = sub[v].to_numpy(dtype=float)
            row[v] = float(np.nanmean(x)) if np.isfinite(x).any() else np.nan
            row[f"{v}_lo"], row[f"{v}_hi"] = bootstrap_ci(x, seed=int(np.random.SeedSequence([seed, i, j]).generate_state(1)[0]),
                                                           confidence=confidence)
        rows.append(row)
    out = pd.DataFrame(rows)
    if summary is not None and len(out) and all(k in summary.columns for k in keys):
        given = [c for c in out.columns if c.endswith(("_lo", "_hi")) and c in summary.columns]
        if given:
            # Only conditions that are one summary row (one scenario): a condition that pools
            # several scenarios keeps the interval computed over all its trials.
            unique = summary[~summary.duplicated(list(keys), keep=False)]
            merged = out.drop(columns=given).merge(unique[list(keys) + given], on=list(keys), how="left")
            for c in given:  # keep the computed value where the summary has none
                merged[c] = merged[c].fillna(out[c])
            out = merged[out.columns]
    return out


def _mean_band(logs: list[pd.DataFrame], which: int):
    """Common time grid, mean and min/max over trials of error series `which` (1 pos, 2 ori)."""
    series = [error_timeseries(df) for df in logs]
    n = min(len(s[0]) for s in series)
    t = series[0][0][:n]
    E = np.stack([s[which][:n] for s in series])
    return t, E.mean(axis=0), E.min(axis=0), E.max(axis=0)


def _e1_colour(sc: Mapping, sweep: str, bounds: Mapping | None) -> str:
    st = sc["stiffness"]
    value = st[sweep]
    if isinstance(value, str):
        return mode_colour("learned")
    b = (bounds or {}).get(sweep)
    return mode_colour("constant", float(value), (float(b["kmin"]), float(b["kmax"])) if b else None)


def _fmt_ci(mean: float, lo: float, hi: float, digits: int = 1) -> str:
    if not np.isfinite(mean):
        return "–"
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


@styled
def plot_none(experiment: str, path: str | os.PathLike) -> Figure:
    """The figure of an experiment none of whose scenarios is selected (``experiments.selected``): it says so."""
    fig = new_figure((6.0, 1.6))
    ax = fig.add_subplot()
    ax.axis("off")
    ax.text(0.5, 0.5, f"{experiment}: no scenario of this experiment is selected (experiments.selected)",
            ha="center", va="center", fontsize=9)
    save_figure(fig, path)
    return fig


@styled
def plot_e1(scenarios: Mapping[str, Mapping], logs: Mapping[str, list[pd.DataFrame]], path: str | os.PathLike,
            phases: Mapping | None = None, metrics: pd.DataFrame | None = None, seed: int = 0,
            bounds: Mapping | None = None) -> Figure:
    """Mean tracking error over time per stiffness (like the paper's Fig. 6), and the phase means as a table.

    Parameters
    ----------
    scenarios : mapping
        E1 scenario configs by name; ``sweep`` ('translation' or 'rotation') picks the panel.
    logs : mapping
        Scenario name -> list of rollout logs (one per trial).
    phases : mapping, optional
        config ``experiments.phases`` (shaded and named).
    metrics : DataFrame, optional
        Per-trial metric rows; gives the table of phase means with 95 % intervals.
    seed : int
        config ``seed`` (bootstrap intervals).
    bounds : mapping, optional
        config ``stiffness`` (``translation``/``rotation`` kmin, kmax): shades of the constants.
    """
    fig = new_figure((10.0, 8.0 if metrics is not None else 6.5))
    rows = 3 if metrics is not None else 2
    gs = fig.add_gridspec(rows, 1, height_ratios=[1, 1, 0.55][:rows])
    axes = [fig.add_subplot(gs[0])]
    axes.append(fig.add_subplot(gs[1], sharex=axes[0]))
    t_end = max((float(df["t"].iloc[-1]) for runs in logs.values() for df in runs), default=1.0)
    panels = {"translation": (axes[0], 1, 1e3, "position error (mm)"),
              "rotation": (axes[1], 2, np.degrees(1.0), "orientation error (deg)")}
    n_trials = {}
    for name, sc in scenarios.items():
        if name not in logs or not logs[name]:
            continue
        sweep = sc["sweep"]
        ax, which, scale, ylabel = panels[sweep]
        t, mean, lo, hi = _mean_band(logs[name], which)
        colour = _e1_colour(sc, sweep, bounds)
        ax.plot(t, scale * mean, color=colour, label=stiffness_label(sc["stiffness"]))
        ax.fill_between(t, scale * lo, scale * hi, color=colour, alpha=0.18, lw=0)
        n_trials[sweep] = max(n_trials.get(sweep, 0), len(logs[name]))
    titles = {"translation": "translational stiffness varied", "rotation": "rotational stiffness varied"}
    for sweep, (ax, _, _, ylabel) in panels.items():
        ax.set_ylabel(ylabel)
        ax.set_ylim(bottom=0.0)
        shade_phases(ax, phases, t_end)
        ax.set_xlim(0.0, t_end)
        if ax.lines:
            handles, labels = ax.get_legend_handles_labels()
            handles.append(Patch(color="0.6", alpha=0.4, lw=0))
            labels.append(f"band: min–max of {n_trials.get(sweep, 0)} trials")
            ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                      title=titles[sweep])
    axes[1].set_xlabel(TIME_LABEL)
    cups = ", ".join(dict.fromkeys(str(sc["cup"]) for sc in scenarios.values()))
    fig.suptitle(f"E1: tracking error of the true TCP pose, {cups} cup, light bottle (mean of the trials)")
    if metrics is not None:
        ax = fig.add_subplot(gs[2])
        ax.axis("off")
        names = [n for n in scenarios if n in set(metrics["scenario"])]
        vals = ["reach_pos_mean_mm", "pour_pos_mean_mm", "reach_ori_mean_deg", "pour_ori_mean_deg"]
        ci = condition_intervals(metrics[metrics["scenario"].isin(names)], ["scenario"], vals, seed)
        ci = ci.set_index("scenario")
        cells = [[stiffness_label(scenarios[n]["stiffness"]), f"{int(ci.loc[n, 'successes'])}/{int(ci.loc[n, 'trials'])}",
                  *(_fmt_ci(ci.loc[n, v], ci.loc[n, f"{v}_lo"], ci.loc[n, f"{v}_hi"], 1 if "mm" in v else 2) for v in vals)]
                 for n in names]
        if cells:
            tab = ax.table(cellText=cells, colLabels=["stiffness", "pours ok", "reach err (mm)", "pour err (mm)",
                                                      "reach err (deg)", "pour err (deg)"],
                           bbox=[0.0, 0.0, 1.0, 0.88], cellLoc="center")
            tab.auto_set_font_size(False)
            tab.set_fontsize(8)
            ax.set_title("phase means over the trials [95 % bootstrap interval]", fontsize=9, y=0.9)
    save_figure(fig, path)
    return fig


def _landing(df: pd.DataFrame, scene_cfg: Mapping, bottle_cfg: Mapping | None, cup: str) -> np.ndarray:
    if bottle_cfg is None:
        return np.zeros((0, 3))
    from vicdmp.sim.pour import pour_parcels  # the same liquid model as the outcome

    return pour_parcels(df, scene_cfg, bottle_cfg, cup).landing


@styled
def plot_e2(scene_cfg: Mapping, scenarios: Mapping[str, Mapping], logs: Mapping[str, pd.DataFrame],
            path: str | os.PathLike, metrics: pd.DataFrame | None = None) -> Figure:
    """Generalized pose goal, one column per cup (like the paper's Fig. 8).

    Top: top view (x, y) of the reference and actual TCP path, the bottle-mouth
    path, where the liquid landed and the cups; bottom: side view (x, z). One
    line style per goal scaling. Column titles give the successful pours.

    Parameters
    ----------
    scene_cfg : mapping
        config ``scene`` (cups, cup radius, bottles).
    scenarios : mapping
        E2 scenario configs by name (``cup``, ``bottle``, ``goal_scaling``).
    logs : mapping
        Scenario name -> one rollout log (``p_*``, ``p_ref_*``, ``mouth_*``).
    metrics : DataFrame, optional
        Per-trial metric rows (``scenario``, ``success``).
    """
    cups = [c for c in scene_cfg["cups"] if any(s["cup"] == c and n in logs for n, s in scenarios.items())]
    fig = new_figure((3.6 * max(len(cups), 1) + 1.0, 7.2))
    axes = fig.subplots(2, max(len(cups), 1), squeeze=False, height_ratios=[1.3, 1.0])
    r = float(scene_cfg["cup"]["radius"])
    inner = r - float(scene_cfg["cup"]["wall"])
    h_cup = float(scene_cfg["cup"]["height"])
    for col, cup in enumerate(cups):
        top, side = axes[0, col], axes[1, col]
        for name, pos in scene_cfg["cups"].items():
            target = name == cup
            top.add_patch(Circle((pos[0], pos[1]), r, fill=False, lw=1.8 if target else 0.8,
                                 color="0.15" if target else "0.7", zorder=1))
            if target:
                top.add_patch(Circle((pos[0], pos[1]), inner, fill=False, lw=0.6, ls=":", color="0.15"))
            side.plot([pos[0] - r, pos[0] - r, pos[0] + r, pos[0] + r], [pos[2] + h_cup, pos[2], pos[2], pos[2] + h_cup],
                      color="0.15" if target else "0.7", lw=1.8 if target else 0.8)
        outcome = []
        for name, sc in scenarios.items():
            if sc["cup"] != cup or name not in logs:
                continue
            gs_ = sc["goal_scaling"]
            st = SCALING_STYLE[gs_]
            df = logs[name]
            for ax, (a, b) in ((top, ("x", "y")), (side, ("x", "z"))):
                ax.plot(df[f"p_ref_{a}"], df[f"p_ref_{b}"], color="0.45", lw=0.9, ls=st["ls"], zorder=2)
                ax.plot(df[f"p_{a}"], df[f"p_{b}"], color=st["colour"], lw=1.4, ls=st["ls"], zorder=3)
                if f"mouth_{a}" in df:
                    ax.plot(df[f"mouth_{a}"], df[f"mouth_{b}"], color=st["colour"], lw=0.9, ls=":", zorder=3)
            land = _landing(df, scene_cfg, scene_cfg["bottles"][sc["bottle"]], cup)
            if len(land):
                top.scatter(land[:, 0], land[:, 1], s=4, color=st["colour"], marker="x" if gs_ == "none" else ".",
                            lw=0.6, zorder=4)
            if metrics is not None and name in set(metrics["scenario"]):
                m = metrics[metrics["scenario"] == name]
                k, n = int(m["success"].astype(bool).sum()), len(m)
                lo, hi = wilson_interval(k, n)
                label = {"goal": "G (paper)", "none": "no scaling"}.get(gs_, f"{gs_} scaling")
                outcome.append(f"{label}: {k}/{n} ok [{100 * lo:.0f}, {100 * hi:.0f}] %")
        top.set_title(f"{cup} cup" + (f"\n{chr(10).join(outcome)}" if outcome else ""), fontsize=8)
        top.set_aspect("equal", adjustable="datalim")
        side.sharex(top)
        side.set_xlabel("x (m)")
        top.set_ylabel("y (m)")
        side.set_ylabel("z (m)")
    handles = [Line2D([], [], color="0.45", lw=0.9, label="reference TCP path"),
               Line2D([], [], color="0.3", lw=1.4, label="actual TCP path"),
               Line2D([], [], color="0.3", lw=0.9, ls=":", label="bottle mouth"),
               Line2D([], [], color="0.3", marker=".", ls="none", label="liquid landing points"),
               *(Line2D([], [], color=SCALING_STYLE[g]["colour"], ls=SCALING_STYLE[g]["ls"], label=SCALING_NAMES[g])
                 for g in dict.fromkeys(s["goal_scaling"] for s in scenarios.values())),
               Line2D([], [], color="0.15", lw=1.8, label="target cup (dotted: opening)")]
    legend_below(fig, handles, [h.get_label() for h in handles], ncol=4)
    fig.suptitle("E2: pose goal generalized to each cup (light bottle, learned stiffness; trial 0)")
    save_figure(fig, path)
    return fig


@styled
def plot_e3(scenarios: Mapping[str, Mapping], logs: Mapping[str, pd.DataFrame], metrics: pd.DataFrame,
            path: str | os.PathLike, criterion: str = "", seed: int = 0, summary: pd.DataFrame | None = None) -> Figure:
    """Heavy bottle: commanded stiffness per mode and the success rate per cup (like the paper's Fig. 9).

    Top row, one panel per stiffness mode: translational stiffness k_z and
    rotational k_rx over time, one line style per goal scaling. Bottom row, one
    panel per goal scaling: the success rate per cup and mode with 95 % Wilson
    intervals from the trials, the paper's outcome as black diamonds, and the
    success criterion under the figure.

    Parameters
    ----------
    scenarios : mapping
        E3 scenario configs by name (``cup``, ``stiffness.mode``, ``goal_scaling``).
    logs : mapping
        Scenario name -> one rollout log (its ``k_*`` columns; one per mode and scaling is enough).
    metrics : DataFrame
        Per-trial metric rows of E3 (``cup``, ``mode``, ``goal_scaling``, ``success``, ``fraction_in_target``).
    criterion : str
        The success criterion in words (:func:`success_criterion`).
    """
    modes = list(dict.fromkeys([*(s["stiffness"]["mode"] for s in scenarios.values()),
                                *(metrics["mode"] if len(metrics) else [])]))
    scalings = list(dict.fromkeys([*(s["goal_scaling"] for s in scenarios.values()),
                                   *(metrics["goal_scaling"] if "goal_scaling" in metrics and len(metrics) else [])]))
    n_top = max(len(modes), 1)
    fig = new_figure((3.6 * max(n_top, len(scalings), 1) + 2.6, 8.6))
    sub_top, sub_bottom = fig.subfigures(2, 1, height_ratios=[2.0, 1.25])
    grid = sub_top.subplots(2, n_top, squeeze=False, sharex=True, sharey="row")
    top, mid = list(grid[0]), list(grid[1])
    for ax_k, ax_r, mode in zip(top, mid, modes):
        seen = set()
        for name, sc in scenarios.items():
            gs_ = sc["goal_scaling"]
            if sc["stiffness"]["mode"] != mode or name not in logs or gs_ in seen:
                continue
            seen.add(gs_)
            df = logs[name]
            st = SCALING_STYLE[gs_]
            ax_k.plot(df["t"], df["k_z"], color=st["colour"], ls=st["ls"], label=SCALING_NAMES[gs_])
            ax_r.plot(df["t"], df["k_rx"], color=st["colour"], ls=st["ls"], label=SCALING_NAMES[gs_])
        ax_k.set_title(mode_name(mode), color=mode_colour(mode))
        ax_r.set_xlabel(TIME_LABEL)
    top[0].set_ylabel("translational k_z (N/m)")
    mid[0].set_ylabel("rotational k_rx (N·m/rad)")
    handles, labels = [], []
    for ax in top:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        sub_top.legend(handles, labels, loc="outside right upper", title="DMP goal scaling")
    bottom = list(sub_bottom.subplots(1, max(len(scalings), 1), squeeze=False, sharey=True)[0])
    if len(metrics):
        rows = metrics.copy()
        if "goal_scaling" not in rows:
            rows["goal_scaling"] = "goal"
        if "stiffness_scaling" in rows:  # the outcome bars: the paper's stiffness scaling (range mode in the tables)
            rows = rows[rows["stiffness_scaling"].fillna("goal") == "goal"]
        ci = condition_intervals(rows, ["goal_scaling", "mode", "cup"], ["fraction_in_target"], seed, summary)
        cups = list(dict.fromkeys(rows["cup"]))
        w = 0.8 / max(len(modes), 1)
        for ax, gs_ in zip(bottom, scalings):
            sub = ci[ci["goal_scaling"] == gs_]
            for j, mode in enumerate(modes):
                x0 = np.arange(len(cups)) - 0.4 + w * (j + 0.5)
                for x, cup in zip(x0, cups):
                    r = sub[(sub["mode"] == mode) & (sub["cup"] == cup)]
                    if not len(r):
                        continue
                    r = r.iloc[0]
                    h = 100.0 * r["success_rate"]
                    ax.bar(x, h, w * 0.9, color=mode_colour(mode), hatch=SCALING_STYLE[gs_]["hatch"],
                           edgecolor="white", lw=0.0, label=mode_name(mode) if cup == cups[0] else None)
                    # A bar at 0 % still shows its mode: a line on the axis in the mode's colour.
                    ax.plot([x - 0.45 * w, x + 0.45 * w], [0.0, 0.0], color=mode_colour(mode), lw=3.0,
                            solid_capstyle="butt", clip_on=False, zorder=3)
                    ax.errorbar(x, h, yerr=[[h - 100.0 * r["success_rate_lo"]], [100.0 * r["success_rate_hi"] - h]],
                                color="0.2", lw=0.9, capsize=2.5)
                    ax.annotate(f"{int(r['successes'])}/{int(r['trials'])}", (x, 0.0), xytext=(0, -10),
                                textcoords="offset points", ha="center", va="top", fontsize=7, color="0.2",
                                annotation_clip=False)
                    paper = PAPER_E3_SUCCESS.get(mode, {}).get(cup)
                    if paper is not None and gs_ == "goal":
                        ax.plot(x, 100.0 * paper, marker="D", color="k", ms=4, ls="none",
                                label="paper" if (cup == cups[0] and mode == "learned") else None)
            ax.set_xticks(np.arange(len(cups)), [f"\n\n{c} cup" for c in cups])
            ax.tick_params(axis="x", length=0)
            ax.set_ylim(0.0, 105.0)
            ax.set_title(SCALING_NAMES.get(gs_, gs_), color=SCALING_STYLE.get(gs_, {}).get("colour", "k"))
            ax.grid(axis="x", visible=False)
        bottom[0].set_ylabel("successful pours (%)")
        handles, labels = [], []
        for ax in bottom:
            for h, lab in zip(*ax.get_legend_handles_labels()):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        sub_bottom.legend(handles, labels, loc="outside right upper",
                          title="stiffness mode\n(bar: pours ok of the trials,\nwhisker: 95 % Wilson interval)")
    fig.suptitle("E3: heavy, longer glass bottle (0.9 kg) into every cup")
    if criterion:  # under the figure (constrained layout keeps room for a super-label)
        fig.supxlabel("\n".join(textwrap.wrap(criterion, 150)), fontsize=8, color="0.25")
    save_figure(fig, path)
    return fig
