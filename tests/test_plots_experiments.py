"""Tests of vicdmp.report.plots_experiments: the E1-E3 figures are written, deterministic, and read at a glance.

The figures are checked by value from the returned matplotlib objects: axis
labels, legend entries, what is plotted where, the intervals of the error bars.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import config_copy

from vicdmp import config as vconfig
from vicdmp.report.plot_style import MODE_COLOURS, SCALING_STYLE, TIME_LABEL
from vicdmp.report.plots_experiments import (
    condition_intervals, plot_e1, plot_e2, plot_e3, stiffness_label, success_criterion,
)
from vicdmp.report.stats import bootstrap_ci, wilson_interval

CONFIG = config_copy()


def _log(n=300, seed=0, k=500.0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    df = pd.DataFrame({"t": t})
    for a in "xyz":
        df[f"p_ref_{a}"] = 0.5 + 0.1 * np.sin(t)
        df[f"p_{a}"] = df[f"p_ref_{a}"] + 1e-3 * rng.standard_normal(n)
        df[f"mouth_{a}"] = df[f"p_{a}"] + 0.1
        df[f"k_{a}"] = k
        df[f"k_r{a}"] = k / 30
    for j, a in enumerate("wxyz"):
        df[f"q_ref_{a}"] = float(j == 1)
        df[f"q_{a}"] = float(j == 1)
    return df


def _resolved(scenarios: dict) -> dict:
    """Scenario entries as the figures get them: resolved by the config boundary (vicdmp.config.scenario)."""
    cfg = {"experiments": {"scenarios": scenarios}}
    return {name: vconfig.scenario(cfg, name) for name in scenarios}


E1 = _resolved({
    "a": {"cup": "right", "bottle": "plastic", "sweep": "translation",
          "stiffness": {"mode": "constant", "translation": 200.0, "rotation": 20.0}},
    "b": {"cup": "right", "bottle": "plastic", "sweep": "rotation", "stiffness": {"mode": "learned", "translation": 550.0}},
})
E3 = _resolved({f"e3_{cup}_{m}{'_shape' if g == 'none' else ''}": {"cup": cup, "bottle": "glass", "goal_scaling": g,
                                                                   "stiffness": {"mode": m}}
                for cup in ("left", "middle") for m in ("learned", "payload") for g in ("goal", "none")})


def _e3_metrics():
    rows = []
    for name, sc in E3.items():
        for trial in range(3):
            ok = sc["stiffness"]["mode"] == "payload" and (sc["cup"] == "middle" or trial > 0)
            rows.append({"scenario": name, "experiment": "E3", "cup": sc["cup"], "mode": sc["stiffness"]["mode"],
                         "goal_scaling": sc["goal_scaling"], "trial": trial, "success": ok,
                         "fraction_in_target": 1.0 if ok else 0.9 + 0.01 * trial})
    return pd.DataFrame(rows)


def _e1_metrics():
    rows = [{"scenario": n, "trial": i, "success": True, "reach_pos_mean_mm": 5.0 + i, "pour_pos_mean_mm": 3.0,
             "reach_ori_mean_deg": 1.0, "pour_ori_mean_deg": 2.0 + 0.1 * i} for n in E1 for i in range(3)]
    return pd.DataFrame(rows)


def test_stiffness_labels():
    learned = {"translation": "learned", "rotation": "learned"}  # the groups' default (vicdmp.config.scenario)
    assert stiffness_label({"mode": "learned", **learned}) == "learned"
    assert stiffness_label({"mode": "constant", "translation": 200.0, "rotation": 20}) == "trans 200, rot 20"
    assert stiffness_label({"mode": "learned", **learned, "translation": 550.0}) == "trans 550, rot learned"
    assert stiffness_label({"mode": "payload", **learned}) == "payload-derived"


def test_figures_are_written_and_deterministic(tmp_path):
    logs = {"a": [_log(seed=1), _log(seed=2)], "b": [_log(seed=3)]}
    e2 = _resolved({"l": {"cup": "left", "bottle": "plastic", "stiffness": {"mode": "learned"}},
                    "r": {"cup": "right", "bottle": "plastic", "goal_scaling": "none", "stiffness": {"mode": "learned"}}})
    for run in (1, 2):
        plot_e1(E1, logs, tmp_path / f"e1_{run}.png", {"reach": [0.0, 1.0], "pour": [2.0, None]}, _e1_metrics())
        plot_e2(CONFIG["scene"], e2, {"l": _log(seed=4), "r": _log(seed=5)}, tmp_path / f"e2_{run}.png")
        plot_e3(E3, {n: _log(k=400.0) for n in E3}, _e3_metrics(), tmp_path / f"e3_{run}.png", "criterion")
    for name in ("e1", "e2", "e3"):
        first = (tmp_path / f"{name}_1.png").read_bytes()
        assert first[:8] == b"\x89PNG\r\n\x1a\n" and len(first) > 10_000
        assert first == (tmp_path / f"{name}_2.png").read_bytes(), name


def _outside(fig, legend, ax) -> bool:
    """The legend's box does not overlap the axes' data area (rendered extents)."""
    fig.canvas.draw()
    lb, ab = legend.get_window_extent(), ax.get_window_extent()
    return lb.x0 >= ab.x1 - 1 or lb.y1 <= ab.y0 + 1 or lb.x1 <= ab.x0 + 1 or lb.y0 >= ab.y1 - 1


def test_e1_labels_time_names_the_band_and_keeps_legends_off_the_data(tmp_path):
    fig = plot_e1(E1, {"a": [_log(seed=1), _log(seed=2)], "b": [_log(seed=3)]}, tmp_path / "e1.png",
                  {"reach": [0.0, 1.0], "pour": [2.0, None]}, _e1_metrics(), seed=7)
    ax_t, ax_r = fig.axes[0], fig.axes[1]
    assert ax_r.get_xlabel() == TIME_LABEL
    labels = [t.get_text() for t in ax_t.get_legend().get_texts()]
    assert labels == ["trans 200, rot 20", "band: min–max of 2 trials"]
    assert _outside(fig, ax_t.get_legend(), ax_t) and _outside(fig, ax_r.get_legend(), ax_r)
    # Phases are named above the data with their spans.
    notes = [t.get_text() for t in ax_t.texts]
    assert "reach phase (0–1 s)" in notes and "pour phase (2–2.99 s)" in notes
    # The plotted mean is the mean of the trials' position errors, in mm.
    from vicdmp.report.metrics import error_timeseries
    expect = 1e3 * np.mean([error_timeseries(_log(seed=s))[1] for s in (1, 2)], axis=0)
    np.testing.assert_allclose(ax_t.lines[0].get_ydata(), expect)
    # The table row of scenario "a" holds the bootstrap interval of the reach error.
    table = fig.axes[2].tables[0]
    lo, hi = bootstrap_ci(np.array([5.0, 6.0, 7.0]), seed=int(np.random.SeedSequence([7, 0, 0]).generate_state(1)[0]))
    assert table[1, 2].get_text().get_text() == f"6.0 [{lo:.1f}, {hi:.1f}]"


def test_e3_one_panel_per_mode_wilson_bars_and_the_criterion(tmp_path):
    crit = success_criterion(CONFIG)
    fig = plot_e3(E3, {n: _log(k=400.0 if "learned" in n else 900.0) for n in E3}, _e3_metrics(), tmp_path / "e3.png",
                  crit)
    titles = [ax.get_title() for ax in fig.axes]
    assert "learned (water demos)" in titles and "payload-derived" in titles
    assert "goal scaling G = g − y₀ (paper)" in titles and "no goal scaling (learned shape)" in titles
    # Stiffness panels: one per mode, time on x, one line per goal scaling in its style.
    k_panel = fig.axes[titles.index("payload-derived")]
    assert {ln.get_linestyle() for ln in k_panel.lines} == {"-", "--"}
    np.testing.assert_allclose(k_panel.lines[0].get_ydata(), 900.0)
    assert all(ax.get_xlabel() == TIME_LABEL for ax in fig.axes if ax.get_ylabel().startswith("rotational"))
    # Outcome panel (paper scaling): bar heights are success rates, whiskers the Wilson interval.
    out = fig.axes[titles.index("goal scaling G = g − y₀ (paper)")]
    heights = sorted(round(p.get_height(), 6) for p in out.patches if p.get_height() > 0)
    assert heights == sorted([round(100 * 2 / 3, 6), 100.0])  # payload: left 2/3, middle 3/3
    payload = [p for p in out.patches if p.get_facecolor()[:3] == pytest.approx(_rgb(MODE_COLOURS["payload"]))]
    assert len(payload) == 2
    lo, hi = wilson_interval(2, 3)
    segs = [seg for coll in out.collections for seg in coll.get_segments()]
    assert any(np.allclose(seg[:, 1], [100 * lo, 100 * hi]) for seg in segs)
    assert {t.get_text() for t in out.texts} >= {"0/3", "2/3", "3/3"}
    # Legend outside the data; the criterion is stated from the config.
    assert "radius 37 mm" in crit and "at most 5 % of the poured volume" in crit and "exceeded 0.75 N" in crit
    assert fig._supxlabel.get_text().replace("\n", " ") == crit
    assert SCALING_STYLE["none"]["hatch"] in {p.get_hatch() for ax in fig.axes for p in ax.patches}


def _rgb(colour):
    from matplotlib.colors import to_rgb
    return to_rgb(colour)


def test_success_criterion_follows_a_graded_config():
    cfg = {**CONFIG, "experiments": {**CONFIG["experiments"],
                                     "success": {**CONFIG["experiments"]["success"], "spill_tolerance": 0.02}}}
    assert "at most 2 % of the poured volume" in success_criterion(cfg)


def test_e2_one_top_view_per_cup_with_the_landing_points(tmp_path):
    e2 = _resolved({"l": {"cup": "left", "bottle": "plastic", "stiffness": {"mode": "learned"}},
                    "r": {"cup": "right", "bottle": "plastic", "stiffness": {"mode": "learned"}}})
    metrics = pd.DataFrame({"scenario": ["l", "l", "r"], "success": [True, False, True]})
    fig = plot_e2(CONFIG["scene"], e2, {"l": _log(seed=4), "r": _log(seed=5)}, tmp_path / "e2.png", metrics)
    tops = [ax for ax in fig.axes if ax.get_ylabel() == "y (m)"]
    assert [ax.get_title().split("\n")[0] for ax in tops] == ["left cup", "right cup"]
    # The count with its Wilson 95 % interval (1/2: 9.5-90.5 %), named by the goal scaling.
    assert tops[0].get_title().split("\n")[1] == "G (paper): 1/2 ok [9, 91] %"
    # Each top view draws only its own scenario's paths: reference, actual, mouth.
    np.testing.assert_allclose(tops[1].lines[1].get_xdata(), _log(seed=5)["p_x"])
    assert all(len(ax.lines) == 3 for ax in tops)
    legend = fig.legends[0]
    assert "liquid landing points" in [t.get_text() for t in legend.get_texts()]


def test_condition_intervals_prefer_the_summary_columns():
    m = _e3_metrics()
    ci = condition_intervals(m, ["goal_scaling", "mode", "cup"], ["fraction_in_target"], seed=1)
    row = ci[(ci["mode"] == "payload") & (ci["cup"] == "left") & (ci["goal_scaling"] == "goal")].iloc[0]
    assert (row["successes"], row["trials"]) == (2, 3)
    assert (row["success_rate_lo"], row["success_rate_hi"]) == pytest.approx(wilson_interval(2, 3))
    summary = ci[["goal_scaling", "mode", "cup"]].assign(success_rate_lo=0.123, success_rate_hi=0.9)
    given = condition_intervals(m, ["goal_scaling", "mode", "cup"], ["fraction_in_target"], seed=1, summary=summary)
    assert (given["success_rate_lo"] == 0.123).all()
    np.testing.assert_allclose(given["fraction_in_target_lo"], ci["fraction_in_target_lo"])


def test_condition_intervals_pooling_scenarios_keep_their_own_interval():
    """A condition made of several scenarios (one summary row each) gets the interval of its pooled trials,
    never one scenario's: the interval always contains the pooled rate."""
    import pandas as pd

    from vicdmp.report.plots_experiments import condition_intervals

    metrics = pd.DataFrame({"scenario": ["a"] * 10 + ["b"] * 10, "mode": "m", "cup": "c",
                            "success": [True] * 10 + [False] * 10})
    summary = pd.DataFrame({"scenario": ["a", "b"], "mode": "m", "cup": "c",
                            "success_rate_lo": [0.72, 0.0], "success_rate_hi": [1.0, 0.28]})
    ci = condition_intervals(metrics, ["mode", "cup"], summary=summary)
    r = ci.iloc[0]
    assert r["success_rate"] == 0.5
    assert r["success_rate_lo"] < 0.5 < r["success_rate_hi"]
    one = condition_intervals(metrics[metrics["scenario"] == "a"], ["mode", "cup"], summary=summary.iloc[:1])
    assert one.iloc[0]["success_rate_lo"] == 0.72  # a condition that is one summary row takes its interval


def test_figures_rule_picks_scenarios_by_experiment_and_the_reference_cups_log(tmp_path, monkeypatch):
    """Rule `figures_experiments` on a small fixture: each figure gets the scenarios of its experiment that have
    logs (E1 every trial in trial order, E2 the first trial, E3 one log per mode and scaling, the reference cup's),
    the metric rows of its experiment, and a metrics table without `goal_scaling` reads as the paper's scaling."""
    from vicdmp.errors import InputError
    from vicdmp.fileio import write_table
    from vicdmp.pipeline import figures_experiments as rule

    scen = {**{n: {**s, "experiment": "E1"} for n, s in E1.items()},
            **_resolved({"e2_l": {"experiment": "E2", "cup": "left", "bottle": "plastic", "stiffness": {"mode": "learned"}},
                         # no logs: left out
                         "e2_gone": {"experiment": "E2", "cup": "right", "bottle": "plastic", "stiffness": {"mode": "learned"}}}),
            **{n: {**s, "experiment": "E3"} for n, s in E3.items()}}
    seeds = {}
    paths = []
    for i, n in enumerate(n for n in scen if n != "e2_gone"):
        for trial in ((2, 0) if n == "a" else (1, 0)):  # written out of order
            seeds[n, trial] = 10 * i + trial
            p = tmp_path / "logs" / n / f"trial{trial}.parquet"
            p.parent.mkdir(parents=True, exist_ok=True)
            write_table(_log(seed=seeds[n, trial]), p)
            paths.append(p)
    m3 = _e3_metrics().drop(columns="goal_scaling")
    e1 = _e1_metrics().assign(experiment="E1", cup="middle", mode="learned", fraction_in_target=1.0)
    e2 = pd.DataFrame({"scenario": ["e2_l"] * 2, "experiment": "E2", "cup": "left", "mode": "learned",
                       "trial": [0, 1], "success": [True, False], "fraction_in_target": [1.0, 0.5]})
    metrics = pd.concat([e1, e2, m3], ignore_index=True)
    for c in ("reach_pos_mean_mm", "pour_pos_mean_mm", "reach_ori_mean_deg", "pour_ori_mean_deg"):
        metrics[c] = metrics[c].fillna(1.0)
    write_table(metrics, tmp_path / "metrics.parquet")

    seen = {}

    def spy(name, real):
        def call(*args, **kwargs):
            seen[name] = (args, kwargs)
            return real(*args, **kwargs)
        return call

    for name in ("plot_e1", "plot_e2", "plot_e3"):
        monkeypatch.setattr(rule, name, spy(name, getattr(rule, name)))
    cfg = {**CONFIG, "seed": 3, "experiments": {**CONFIG["experiments"], "scenarios": scen, "reference_cup": "middle"}}
    outs = [tmp_path / "fig" / f"e{i}.png" for i in (1, 2, 3)]
    rule.run(tmp_path / "metrics.parquet", paths, cfg, *outs)
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in outs)

    (sc1, logs1, _, _), k1 = seen["plot_e1"]
    assert set(sc1) == set(E1) and len(logs1["a"]) == 2
    np.testing.assert_allclose(logs1["a"][0]["p_x"], _log(seed=seeds["a", 0])["p_x"], rtol=1e-6)  # trial order
    np.testing.assert_allclose(logs1["a"][1]["p_x"], _log(seed=seeds["a", 2])["p_x"], rtol=1e-6)
    assert set(k1["metrics"]["scenario"]) == set(E1) and k1["seed"] == 3
    (_, sc2, logs2, _), k2 = seen["plot_e2"]
    assert set(sc2) == {"e2_l"} and list(k2["metrics"]["trial"]) == [0, 1]
    np.testing.assert_allclose(logs2["e2_l"]["p_y"], _log(seed=seeds["e2_l", 0])["p_y"], rtol=1e-6)
    (sc3, logs3, m, _), k3 = seen["plot_e3"]
    assert set(sc3) == set(E3) and set(m["experiment"]) == {"E3"} and set(m["goal_scaling"]) == {"goal"}
    assert sorted(logs3) == sorted(n for n in E3 if n.startswith("e3_middle"))  # one per (mode, scaling)
    assert "radius" in k3["criterion"]

    with pytest.raises(InputError, match="trial<N>.parquet"):
        rule.run(tmp_path / "metrics.parquet", [*paths, tmp_path / "logs" / "a" / "first.parquet"], cfg, *outs)


@pytest.mark.parametrize("experiment", ["E1", "E2", "E3"])
def test_a_figure_job_of_an_experiment_without_selected_scenarios_says_so(tmp_path, experiment):
    """`experiments.selected` without any scenario of an experiment: that experiment's figure job gets no rows,
    outcomes or logs and draws a figure that says so (the report pages need every figure), no error."""
    from vicdmp.pipeline import figures_experiments as rule

    cfg = {**CONFIG, "experiments": {**CONFIG["experiments"], "scenarios": {}}, "conditions": [["goal", "learned", "left"]]}
    checks = {"scenario_sha256": {}, "timestep": 0.001, "hold": 1.0, "max_sim_time": None, "seed": 0}
    out = tmp_path / f"{experiment}.png"
    rule.run_experiment(experiment, [], [], [], cfg, checks, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = tmp_path / "again.png"
    rule.run_experiment(experiment, [], [], [], cfg, checks, again)
    assert again.read_bytes() == out.read_bytes()
    with pytest.raises(ValueError, match="experiment must be one of"):
        rule.run_experiment("E4", [], [], [], cfg, checks, tmp_path / "e4.png")
