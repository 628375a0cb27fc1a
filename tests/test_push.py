"""Tests of vicdmp.report.push (push metrics, table) and of the push test through the rule scripts."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import config_copy

from vicdmp.config import scenario as scenario_settings
from vicdmp.report.push import PUSH_METRICS, push_metrics, push_table

CONFIG = config_copy()


def _log(dev_y, force_y, dt=1e-3):
    n = len(dev_y)
    df = pd.DataFrame({"t": np.arange(n) * dt})
    for a in "xyz":
        df[f"p_ref_{a}"] = 0.0
        df[f"p_{a}"] = dev_y if a == "y" else 0.0
        df[f"f_ext_{a}"] = force_y if a == "y" else 0.0
    df["w_ext"] = force_y * np.gradient(dev_y)
    return df


def test_push_metrics_of_a_known_deviation():
    n = 3000
    t = np.arange(n) * 1e-3
    force = np.where((t >= 1.0) & (t < 1.2), 10.0, 0.0)  # 10 N for 0.2 s
    dev = np.where(t < 1.0, 0.0, 0.02 * np.exp(-(t - 1.0) / 0.3))  # 20 mm, decaying with τ = 0.3 s
    base = _log(np.zeros(n), np.zeros(n))
    m = push_metrics(_log(dev, force), base, onset_s=1.0, tolerance_m=0.005)
    assert m["peak_force_n"] == 10.0
    assert m["impulse_ns"] == pytest.approx(2.0, rel=1e-9)
    assert m["peak_deviation_mm"] == pytest.approx(20.0) and m["peak_error_mm"] == pytest.approx(20.0)
    assert m["pre_onset_deviation_mm"] == 0.0
    # below 5 mm from t = 1 + 0.3 ln 4 on; the push ended at its last nonzero sample, 1.199 s
    assert m["recovery_s"] == pytest.approx(1.0 + 0.3 * np.log(4.0) - 1.199, abs=1.5e-3)
    assert m["work_net_j"] == pytest.approx(float(np.sum(force * np.gradient(dev))))
    # never back within the tolerance: NaN; never out of it: 0
    stuck = np.where(t < 1.0, 0.0, 0.02)
    assert np.isnan(push_metrics(_log(stuck, force), base, 1.0, 0.005)["recovery_s"])
    assert push_metrics(_log(0.001 * (t > 1.0), force), base, 1.0, 0.005)["recovery_s"] == 0.0
    # without the unperturbed rollout, what needs it is NaN
    m = push_metrics(_log(dev, force), None, 1.0, 0.005)
    assert np.isnan(m["peak_deviation_mm"]) and np.isnan(m["recovery_s"]) and m["peak_force_n"] == 10.0


def _reference_metrics(log, base_log, onset_s, tolerance_m):
    """push_metrics as computed from the frames' column takes (``log[list(...)].to_numpy()``)."""
    t = log["t"].to_numpy()
    fn = np.linalg.norm(log[["f_ext_x", "f_ext_y", "f_ext_z"]].to_numpy(), axis=1)
    P = ["p_x", "p_y", "p_z"]
    err = np.linalg.norm(log[["p_ref_x", "p_ref_y", "p_ref_z"]].to_numpy() - log[P].to_numpy(), axis=1)
    n = min(len(log), len(base_log))
    dev = np.linalg.norm(log[P].to_numpy()[:n] - base_log[P].to_numpy()[:n], axis=1)
    return {"impulse_ns": float(fn.sum() * float(t[1] - t[0])), "peak_force_n": float(fn.max()),
            "peak_error_mm": float(1e3 * err[t >= onset_s].max()), "peak_deviation_mm": float(1e3 * dev.max())}


def test_push_metrics_bits_equal_the_frames_column_takes(tmp_path):
    """The metrics read each column by itself (the transpose of a (k, n) block, as pandas' take gives it):
    the same bits as from ``log[list(columns)]``, for a log as read_table gives it back (float32 stored)."""
    from vicdmp.fileio import read_table, write_table

    rng = np.random.default_rng(7)
    n = 2501
    t = np.arange(n) * 1e-3
    frames = []
    for k in range(2):
        df = pd.DataFrame({"t": t})
        for a in "xyz":
            df[f"p_ref_{a}"] = np.cumsum(rng.normal(0.0, 1e-3, n)) + 0.3
            df[f"p_{a}"] = df[f"p_ref_{a}"] + rng.normal(0.0, 2e-3, n) * (1 + k)
            df[f"f_ext_{a}"] = np.where((t > 0.8) & (t < 1.1), rng.normal(3.0, 4.0, n), 0.0) * k
        df["w_ext"] = rng.normal(0.0, 1e-3, n) * k
        write_table(df, tmp_path / f"log{k}.parquet", {}, compact=True, keep_float64=("t",))
        frames.append(read_table(tmp_path / f"log{k}.parquet")[0])
    base, pushed = frames
    m = push_metrics(pushed, base, onset_s=0.8, tolerance_m=0.005)
    ref = _reference_metrics(pushed, base, 0.8, 0.005)
    assert m["peak_force_n"] > 0 and m["peak_deviation_mm"] > 0
    for key, value in ref.items():
        assert np.float64(m[key]).view(np.int64) == np.float64(value).view(np.int64), (key, m[key], value)


def test_push_table_means_and_intervals():
    rows = [{"push": "p", "base": b, "tank": False, "mode": "learned", "trial": i, "success": True,
             **{k: float(v + i) for k in PUSH_METRICS}} for b, v in (("a", 1.0), ("b", 10.0)) for i in range(3)]
    table = push_table(rows, seed=1).set_index("base")
    assert table.loc["a", "peak_force_n"] == pytest.approx(2.0) and table.loc["b", "peak_force_n"] == pytest.approx(11.0)
    assert table.loc["a", "peak_force_n_lo"] >= 1.0 and table.loc["a", "peak_force_n_hi"] <= 3.0
    assert table.loc["a", "peak_force_n_lo"] < 2.0 < table.loc["a", "peak_force_n_hi"]
    assert table.loc["a", "trials"] == 3 and table.loc["a", "not_recovered"] == 0
    again = push_table(rows, seed=1).set_index("base")
    assert again.loc["a", "recovery_s_lo"] == table.loc["a", "recovery_s_lo"]  # seeded


def test_pushed_scenario_repeats_its_base_trial_then_the_push_rule(tmp_path):
    from vicdmp.learn.dmp import ExtendedDMP
    from vicdmp.fileio import read_table
    from vicdmp.pipeline.push import run as push_run
    from vicdmp.pipeline.simulate import run
    from vicdmp.quaternion import qexp, qmul

    t = np.arange(0, 2.0 + 1e-9, 0.01)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 2.0)
    P = np.array([0.43, 0.0, 0.78]) + s[:, None] * np.array([0.10, 0.05, -0.10])
    Q = qmul(qexp(np.outer(s, [0.0, 0.0, -0.3])), np.array([0.0, 0.7071067811865476, 0.0, 0.7071067811865476]))
    K = np.column_stack([200 + 350 * s] * 3 + [20 - 5 * s] * 3)
    skill = tmp_path / "skill.npz"
    ExtendedDMP(n_basis=20).fit(t, P, Q, K).save(skill, {"made_by": "test"})
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 1.2
    cfg["experiments"]["scenarios"]["push_reach_learned"]["perturbation"] = {
        **cfg["experiments"]["scenarios"]["push_reach_learned"]["perturbation"], "start": 0.5, "duration": 0.2}
    logs, outcomes = [], []
    for name in ("e2_middle", "push_reach_learned"):
        logs.append(tmp_path / name / "trial0.parquet")
        outcomes.append(tmp_path / name / "trial0.json")
        logs[-1].parent.mkdir()
        run(skill, cfg, name, 0, logs[-1], outcomes[-1])
    base, pushed = (read_table(p)[0] for p in logs)
    # identical up to the onset (same trial variations and noise), different after
    np.testing.assert_array_equal(base[["p_x", "p_y", "p_z"]].to_numpy()[:500], pushed[["p_x", "p_y", "p_z"]].to_numpy()[:500])
    xyz = ["p_x", "p_y", "p_z"]
    assert np.linalg.norm(pushed[xyz].to_numpy()[600] - base[xyz].to_numpy()[600]) > 1e-3
    oc = json.loads(outcomes[1].read_text())
    assert oc["perturbation"]["base"] == "e2_middle" and oc["perturbation"]["onset_s"] == pytest.approx(0.5)
    assert oc["kronander_billard"]["ok"] in (True, False) and len(oc["kronander_billard"]["alpha_lo"]) == 6
    params = {"scenarios": {n: scenario_settings(cfg, n) for n in cfg["experiments"]["scenarios"]}, "seed": cfg["seed"],
              **cfg["experiments"]["push"]}  # as the rule hands them on: resolved by the config boundary
    csv, per_csv, png = tmp_path / "push.csv", tmp_path / "push_rollouts.csv", tmp_path / "push.png"
    push_run(logs, outcomes, params, csv, per_csv, png)
    per = pd.read_csv(per_csv)
    assert len(per) == 1 and per.loc[0, "peak_force_n"] == pytest.approx(30.0)
    assert per.loc[0, "pre_onset_deviation_mm"] == 0.0 and per.loc[0, "peak_deviation_mm"] > 1.0
    assert png.stat().st_size > 0 and pd.read_csv(csv).loc[0, "label"] == "learned"
    with pytest.raises(ValueError, match="push: no perturbed rollout"):
        push_run(logs[:1], outcomes[:1], params, csv, per_csv, png)


def test_pushed_scenario_config_errors():
    from vicdmp.config import check as check_config
    from vicdmp.errors import InputError
    from vicdmp.sim.scenario import resolve_scenario

    cfg = copy.deepcopy(CONFIG)
    sc = cfg["experiments"]["scenarios"]
    r = resolve_scenario(cfg, "push_pour_550", 1)
    base = resolve_scenario(cfg, "e1_trans550", 1)
    assert r.base == "e1_trans550" and r.experiment == "push" and r.stiffness == base.stiffness
    assert r.seed == base.seed and r.bottle == base.bottle  # the base's trial variations
    assert r.perturbation["kind"] == "force" and r.perturbation["direction"].tolist() == [1.0, 0.0, 0.0]
    # the config boundary checks bases and perturbations before any rollout
    sc["push_pour_550"] = {**sc["push_pour_550"], "base": "nope"}
    with pytest.raises(InputError, match=r"experiments\.scenarios\.push_pour_550\.base: no scenario 'nope'"):
        check_config(cfg)
    sc["push_pour_550"] = {**sc["push_pour_550"], "base": "push_pour_200"}
    with pytest.raises(InputError, match="has a base itself"):
        check_config(cfg)
    sc["push_pour_550"] = {"base": "e1_trans550", "perturbation": {"kind": "force", "name": "x"}}
    with pytest.raises(InputError, match=r"push_pour_550\.perturbation: 'at' is a required property"):
        check_config(cfg)


def test_push_figure_plots_the_table_it_is_given(tmp_path):
    """One column per push in the order they happen, one row per metric; each bar is the table's mean and its
    whiskers the table's interval, the x ticks name the profiles."""
    from vicdmp.report.plots_push import PANELS, plot_push

    rows = [{"push": p, "base": b, "tank": False, "mode": "learned", "trial": i, "success": True,
             **{k: float(v + i + (5.0 if p == "late" else 0.0)) for k in PUSH_METRICS}}
            for p in ("late", "early") for b, v in (("a", 1.0), ("b", 10.0)) for i in range(3)]
    table = push_table(rows, seed=1)
    table["label"] = table["base"].map({"a": "stiff", "b": "compliant"})
    table["onset_s"] = table["push"].map({"early": 1.0, "late": 3.0})
    fig = plot_push(table, tmp_path / "push.png")
    assert (tmp_path / "push.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    axes = np.array(fig.axes).reshape(len(PANELS), 2)
    assert [ax.get_title() for ax in axes[0]] == ["early", "late"]  # by onset, not alphabetically
    assert [ax.get_ylabel() for ax in axes[:, 0]] == [label for _, label in PANELS]
    assert [t.get_text() for t in axes[-1, 0].get_xticklabels()] == ["compliant", "stiff"]
    for c, push in enumerate(("early", "late")):
        sub = table[table["push"] == push].set_index("label")
        for r, (metric, _) in enumerate(PANELS):
            ax = axes[r, c]
            assert [b.get_height() for b in ax.patches] == pytest.approx([sub.loc[lab, metric] for lab in ("compliant", "stiff")])
            whiskers = [seg[:, 1] for coll in ax.collections for seg in coll.get_segments()]
            for lab in ("compliant", "stiff"):
                lo, hi = sub.loc[lab, f"{metric}_lo"], sub.loc[lab, f"{metric}_hi"]
                assert any(np.allclose(w, [lo, hi]) for w in whiskers), (push, metric, lab)
