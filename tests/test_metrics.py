"""Tests of vicdmp.report.metrics: tracking errors per phase, tidy rows, summaries."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vicdmp.report.metrics import (
    INTERVAL_METRICS,
    damping_table,
    error_timeseries,
    metrics_table,
    rollout_metrics,
    sensitivity_table,
    summary_table,
    tracking_errors,
)
from vicdmp.report.stats import wilson_interval
from vicdmp.quaternion import qmul, quat_from_rotvec


def _log(n=1000, dt=1e-3, offset=0.002, angle=0.01):
    t = np.arange(n) * dt
    df = pd.DataFrame({"t": t})
    for i, a in enumerate("xyz"):
        df[f"p_ref_{a}"] = 0.5 + 0.1 * i + 0.0 * t
        df[f"p_{a}"] = df[f"p_ref_{a}"] + (offset if a == "z" else 0.0) * (t >= 0.5)
    q_ref = np.tile([0.0, 1.0, 0.0, 0.0], (n, 1))
    rot = quat_from_rotvec(np.outer(np.where(t >= 0.5, angle, 0.0), [0, 0, 1.0]))
    q_act = qmul(rot, q_ref)
    for j, a in enumerate("wxyz"):
        df[f"q_ref_{a}"] = q_ref[:, j]
        df[f"q_{a}"] = -q_act[:, j]  # sign flip: the double cover must not matter
    for i in range(7):
        df[f"tau{i}"] = np.sin(t + i) * (i + 1)
    return df


def test_errors_from_true_pose_per_phase():
    df = _log()
    t, ep, eo = error_timeseries(df)
    assert ep[:500].max() == 0.0 and ep[500:].min() == pytest.approx(0.002)
    np.testing.assert_allclose(eo[500:], 0.01, atol=1e-7)
    m = tracking_errors(df, {"reach": [0.0, 0.5], "pour": [0.5, None], "later": [5.0, 6.0]})
    assert m["reach_pos_max_mm"] == 0.0
    assert m["pour_pos_mean_mm"] == pytest.approx(2.0)
    assert m["pour_ori_max_deg"] == pytest.approx(np.degrees(0.01), rel=1e-5)
    assert np.isnan(m["later_pos_mean_mm"])


def _outcome(scenario, trial, success=True, status="ok", mode="learned", damping="inertia", experiment="E1",
             spilled=0.0, force=0.5):
    return {"scenario": scenario, "experiment": experiment, "cup": "middle", "bottle": "plastic",
            "stiffness_mode": mode, "damping_rule": damping, "trial": trial, "status": status, "success": success,
            "reason": "r", "fraction_in_target": 1.0 - spilled / 100.0, "bottle_mass": 0.25, "n_saturated": 3,
            "max_contact_force": force, "step_cost_s": 3e-5, "fill_ml": 200.0, "poured_ml": 100.0,
            "landed_ml": 100.0 - spilled, "spilled_ml": spilled, "peak_contact_force": force, "contact_duration_s": 0.0,
            "reference": {"k_rate_max": [100, 120, 90, 3, 4, 5]}}


def test_rows_and_summary():
    df = _log()
    rows = [rollout_metrics(df, _outcome("e1_translearn", i, success=i != 1) | {"cup": "right"},  # the E1 cup
                            {"reach": [0, 0.5], "pour": [0.5, None]})
            for i in range(3)]
    rows.append(rollout_metrics(df, _outcome("x_diverged", 0, status="joint_limit", damping="sqrt2k"),
                                {"reach": [0, 0.5], "pour": [0.5, None]}))
    table = metrics_table(rows)
    assert list(table["trial"][:3]) == [0, 1, 2]
    assert table["peak_torque_nm"].iloc[0] == pytest.approx(np.abs(df[[f"tau{i}" for i in range(7)]]).to_numpy().max())
    assert not table.loc[table.scenario == "x_diverged", "success"].item()  # a diverged rollout is never a success
    s = summary_table(table).set_index("scenario")
    assert s.loc["e1_translearn", "successes"] == 2 and s.loc["e1_translearn", "trials"] == 3
    assert s.loc["e1_translearn", "success_rate"] == pytest.approx(2 / 3)
    assert "tracks like 200 N/m" in s.loc["e1_translearn", "paper"]
    d = damping_table(table).set_index("damping")
    assert d.loc["inertia", "stable"] and not d.loc["sqrt2k", "stable"]


def _still_log(K_of_t, e=0.01, n=1001, dt=1e-3, qdot=0.0):
    t = np.arange(n) * dt
    df = pd.DataFrame({"t": t})
    for a in ("x", "y", "z", "rx", "ry", "rz"):
        df[f"e_{a}"] = e if a == "z" else 0.0
        df[f"k_{a}"] = K_of_t(t)
    for i in range(7):
        df[f"q{i}"] = qdot * t
    return df


def test_passivity_energy_of_a_stiffness_change():
    from vicdmp.report.metrics import passivity

    damping = [1.0] * 7
    # constant stiffness, no motion: nothing injected, nothing needed
    p = passivity(_still_log(lambda t: 500.0 + 0 * t), damping)
    assert p["energy_injected_j"] == 0.0 and p["tank_needed_j"] == 0.0
    # stiffness raised 200 -> 550 N/m at a 1 cm error, arm still: ½ e² ΔK enters, nothing dissipates
    p = passivity(_still_log(lambda t: 200.0 + 350.0 * t), damping)
    assert p["energy_injected_j"] == pytest.approx(0.5 * 0.01**2 * 350.0, rel=1e-9)
    assert p["tank_needed_j"] == pytest.approx(p["energy_injected_j"], rel=1e-9)
    # lowering the stiffness injects nothing (the spring gives energy back)
    assert passivity(_still_log(lambda t: 550.0 - 350.0 * t), damping)["energy_injected_j"] == 0.0
    # joint friction at 0.1 rad/s on 7 joints dissipates 7 * 1 * 0.01 W * 1 s and covers it
    p = passivity(_still_log(lambda t: 200.0 + 350.0 * t, qdot=0.1), damping)
    assert p["energy_dissipated_joint_j"] == pytest.approx(0.07, rel=1e-6)
    assert p["tank_needed_j"] == 0.0


PHASES = {"reach": [0, 0.5], "pour": [0.5, None]}


def _table(spills, forces, statuses=None, scenario="a"):
    df = _log()
    statuses = statuses or ["ok"] * len(spills)
    return metrics_table([rollout_metrics(df, _outcome(scenario, i, status=st, spilled=sp, force=f), PHASES)
                          for i, (sp, f, st) in enumerate(zip(spills, forces, statuses))])


def test_summary_intervals_bracket_the_estimates_and_are_seeded():
    rng = np.random.default_rng(3)
    spills = list(rng.uniform(0.0, 10.0, 20))
    table = _table(spills, [0.0] * 20)
    table["success"] = [i % 2 == 0 for i in range(20)]  # 10 of 20
    s = summary_table(table, seed=7).iloc[0]
    assert (s["success_rate_lo"], s["success_rate_hi"]) == pytest.approx(wilson_interval(10, 20))
    for m in INTERVAL_METRICS:
        assert f"{m}_lo" in s and f"{m}_hi" in s
    assert s["spilled_ml"] == pytest.approx(np.mean(spills))
    assert s["spilled_ml_lo"] < s["spilled_ml"] < s["spilled_ml_hi"]
    assert s["fraction_in_target_lo"] < s["fraction_in_target"] < s["fraction_in_target_hi"]
    again = summary_table(table, seed=7).iloc[0]
    other = summary_table(table, seed=8).iloc[0]
    assert again["spilled_ml_lo"] == s["spilled_ml_lo"] and other["spilled_ml_lo"] != s["spilled_ml_lo"]
    # identical trials have no spread: the interval collapses onto the mean
    assert s["pour_pos_mean_mm_lo"] == pytest.approx(s["pour_pos_mean_mm"])
    assert s["pour_pos_mean_mm_hi"] == pytest.approx(s["pour_pos_mean_mm"])


def test_sensitivity_rejudges_every_rollout_from_its_raw_numbers():
    # spilled ml of 100 poured, peak force N; the last rollout diverged
    table = _table([0.5, 1.5, 4.0, 8.0, 0.0], [0.0, 0.5, 1.0, 0.0, 0.0], ["ok"] * 4 + ["joint_limit"])
    sens = sensitivity_table(table, [0.01, 0.02, 0.05, 0.10], [0.0, 0.75, 5.0]).set_index(
        ["spill_tolerance", "contact_force_max"])
    assert len(sens) == 12 and (sens["trials"] == 5).all()
    expected = {(0.01, 0.0): 1, (0.01, 0.75): 1, (0.02, 0.75): 2, (0.05, 0.75): 2, (0.05, 5.0): 3,
                (0.10, 0.0): 2, (0.10, 0.75): 3, (0.10, 5.0): 4}
    for key, k in expected.items():
        assert sens.loc[key, "successes"] == k, key
        assert (sens.loc[key, "success_rate_lo"], sens.loc[key, "success_rate_hi"]) == pytest.approx(
            wilson_interval(k, 5))
    with pytest.raises(ValueError, match="lacks columns"):
        sensitivity_table(table.drop(columns=["poured_ml"]), [0.05], [0.75])


def test_paper_outcome_only_for_the_papers_scenarios():
    """A user's scenario never gets the paper's outcome text, even with a paper scenario's experiment and mode."""
    df = _log()
    phases = {"reach": [0, 0.5], "pour": [0.5, None]}
    rows = [rollout_metrics(df, _outcome(name, 0, mode=mode, experiment="E3") | {"cup": cup, "bottle": "glass"}, phases)
            for name, cup, mode in (("e3_middle_water", "middle", "learned"), ("my_heavy_middle", "middle", "learned"),
                                    ("e3_left_water", "right", "learned"))]
    s = summary_table(metrics_table(rows)).set_index("scenario")
    assert s.loc["e3_middle_water", "paper"] == "1 of 9 pours succeeded (middle cup only)"
    assert s.loc["my_heavy_middle", "paper"] == "not a scenario of the paper"
    assert s.loc["e3_left_water", "paper"] == "not a scenario of the paper"  # known name, another cup
