"""vicdmp.report.metrics by value: every field of a row, the passivity terms, the summary's columns."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vicdmp.report.metrics import (
    damping_table,
    metrics_table,
    paper_outcome,
    passivity,
    rollout_metrics,
    sensitivity_table,
    summary_table,
    tracking_errors,
)
from vicdmp.report.stats import bootstrap_ci, wilson_interval
from vicdmp.sim.scene import friction_parameters, joint_friction

PHASES = {"reach": [0.0, 0.5], "pour": [0.5, None]}
FRICTION = {"phi1": [0.5, 0.9, 0.6, 1.3, 0.8, 0.3, 0.6], "phi2": [5.0, 9.0, 10.0, 5.6, 8.3, 17.0, 10.0],
            "phi3": [0.04, 0.03, -0.05, 0.04, 0.03, -0.02, 0.004], "frictionloss": [1.6, 1.6, 1.6, 1.6, 0.6, 0.6, 0.6]}


def _log(n=11, dt=0.1):
    """A log with distinct values in every column the metrics read."""
    rng = np.random.default_rng(0)
    t = np.arange(n) * dt
    df = pd.DataFrame({"t": t})
    for i, a in enumerate("xyz"):
        df[f"p_ref_{a}"] = 0.5 + 0.1 * i + 0.01 * t
        df[f"p_{a}"] = df[f"p_ref_{a}"] + 0.001 * (i + 1) * t
    for j, a in enumerate("wxyz"):
        df[f"q_ref_{a}"] = 1.0 if a == "w" else 0.0
    half = 0.5 * 0.02 * t  # rotation about z by 0.02 t rad
    df["q_w"], df["q_x"], df["q_y"], df["q_z"] = np.cos(half), 0.0, 0.0, np.sin(half)
    for i in range(7):
        df[f"tau{i}"] = np.sin(t + i) * (i + 1)
        df[f"q{i}"] = np.cumsum(rng.uniform(-0.05, 0.05, n))
    for a in ("x", "y", "z", "rx", "ry", "rz"):
        df[f"e_{a}"] = rng.uniform(-0.01, 0.01, n)
        df[f"k_{a}"] = 300.0 + rng.uniform(-50.0, 50.0, n)
    return df


def _outcome(**extra):
    return {"scenario": "s", "experiment": "E2", "cup": "left", "bottle": "glass", "stiffness_mode": "generalized",
            "damping_rule": "sqrt2k", "trial": 4, "status": "ok", "success": True, "reason": "poured",
            "fraction_in_target": 0.93, "bottle_mass": 0.41, "fill_ml": 210.0, "poured_ml": 120.0,
            "landed_ml": 111.0, "spilled_ml": 9.0, "peak_contact_force": 2.5, "contact_duration_s": 0.3,
            "n_saturated": 17, "max_contact_force": 3.25, "step_cost_s": 2.5e-5,
            "reference": {"k_rate_max": [1.0, 2.0, 3.0, 9.0, 5.0, 4.0], "goal_scaling": "none",
                          "stiffness_scaling": "off"},
            "kronander_billard": {"ok": True, "n_violations": 6, "margin_min": -0.75},
            "tank": {"enabled": True, "n_refused": 11, "final_j": 0.125}} | extra


def test_a_row_holds_every_field_of_the_outcome_and_log():
    log = _log()
    row = rollout_metrics(log, _outcome(), PHASES, [0.1] * 7, FRICTION)
    expected = {"scenario": "s", "experiment": "E2", "cup": "left", "bottle": "glass", "mode": "generalized",
                "damping": "sqrt2k", "goal_scaling": "none", "stiffness_scaling": "off", "trial": 4, "status": "ok",
                "success": True, "reason": "poured", "fraction_in_target": 0.93, "bottle_mass_kg": 0.41,
                "fill_ml": 210.0, "poured_ml": 120.0, "landed_ml": 111.0, "spilled_ml": 9.0,
                "peak_contact_force": 2.5, "contact_duration_s": 0.3, "n_saturated": 17, "peak_contact_n": 3.25,
                "k_rate_max_trans": 3.0, "k_rate_max_rot": 9.0, "sim_time_s": pytest.approx(1.0),
                "step_cost_us": pytest.approx(25.0),
                "peak_torque_nm": np.abs(log[[f"tau{i}" for i in range(7)]].to_numpy()).max(),
                "kb_ok": True, "kb_violations": 6, "kb_margin_min": -0.75,
                "tank_enabled": True, "tank_refused": 11, "tank_final_j": 0.125,
                **tracking_errors(log, PHASES), **passivity(log, [0.1] * 7, FRICTION)}
    assert row.keys() == expected.keys()
    for key, value in expected.items():
        assert row[key] == value or (np.isnan(value) and np.isnan(row[key])), key
    assert passivity(log, [0.1] * 7, FRICTION) != passivity(log, [0.1] * 7)  # the friction reached passivity


def test_a_row_of_a_minimal_outcome_takes_the_documented_defaults():
    minimal = {k: _outcome()[k] for k in ("scenario", "cup", "bottle", "stiffness_mode", "trial", "status",
                                          "success", "reason")} | {"reference": {"k_rate_max": [1.0] * 6}}
    log = _log()
    log[[f"tau{i}" for i in range(7)]] = np.nan
    row = rollout_metrics(log, minimal, PHASES)
    assert (row["experiment"], row["damping"], row["goal_scaling"], row["stiffness_scaling"]) == ("", "", "goal", "goal")
    for key in ("fraction_in_target", "bottle_mass_kg", "fill_ml", "poured_ml", "landed_ml", "spilled_ml",
                "peak_contact_force", "contact_duration_s", "step_cost_us", "peak_torque_nm"):
        assert np.isnan(row[key]), key
    assert row["n_saturated"] == 0 and row["peak_contact_n"] == 0.0
    assert not any(k.startswith(("kb_", "tank_", "energy_")) for k in row)
    assert rollout_metrics(log.iloc[:0], minimal, {})["sim_time_s"] == 0.0
    assert not rollout_metrics(log, minimal | {"status": "diverged"}, PHASES)["success"]


def test_tracking_error_windows_are_half_open_and_skip_nonfinite_rows():
    log = _log()
    t = log["t"].to_numpy()
    ep = np.linalg.norm(log[["p_x", "p_y", "p_z"]].to_numpy() - log[["p_ref_x", "p_ref_y", "p_ref_z"]].to_numpy(), axis=1)
    m = tracking_errors(log, {"a": [0.2, 0.5], "open": [None, 0.3]})
    sel = (t >= 0.2 - 1e-12) & (t < 0.5 - 1e-12)
    assert m["a_pos_mean_mm"] == pytest.approx(1e3 * ep[sel].mean())
    assert m["a_pos_max_mm"] == pytest.approx(1e3 * ep[sel].max())
    assert m["open_pos_mean_mm"] == pytest.approx(1e3 * ep[t < 0.3 - 1e-12].mean())
    assert set(m) == {f"{p}_{k}" for p in ("a", "open") for k in ("pos_mean_mm", "pos_max_mm", "ori_mean_deg", "ori_max_deg")}
    # a row whose orientation is NaN is dropped for the position too
    bad = log.copy()
    bad.loc[bad.index[-1], "q_w"] = np.nan
    assert tracking_errors(bad, {"all": [None, None]})["all_pos_max_mm"] == pytest.approx(1e3 * ep[:-1].max())
    # the window's start is inclusive
    exact = pd.DataFrame({c: log[c].to_numpy()[[3]] for c in log})
    exact["t"] = 0.5
    assert np.isfinite(tracking_errors(exact, {"p": [0.5, 1.0]})["p_pos_mean_mm"])


def _ref_passivity(log, damping, friction=None):
    """½ eᵀ K̇ e at the interval midpoints, joint power Σ d q̇² (+ friction), tank = max(injected − dissipated)."""
    t = log["t"].to_numpy()
    dt = np.diff(t)
    E = log[[f"e_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")]].to_numpy()
    K = log[[f"k_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")]].to_numpy()
    p_in = np.array([0.5 * np.sum(((E[i] + E[i + 1]) / 2) ** 2 * (K[i + 1] - K[i]) / dt[i]) for i in range(len(dt))])
    qd = np.diff(log[[f"q{i}" for i in range(7)]].to_numpy(), axis=0) / dt[:, None]
    p_diss = (qd**2 * np.asarray(damping)).sum(axis=1)
    if friction:
        phi, loss = friction_parameters({"friction": friction})
        p_diss += (joint_friction(qd, phi) * qd).sum(axis=1) + (np.abs(qd) * loss).sum(axis=1)
    inj, diss = np.cumsum(np.maximum(p_in, 0) * dt), np.cumsum(p_diss * dt)
    return p_in, inj, diss


def test_passivity_terms_by_value_with_friction_and_the_controller_columns():
    log = _log()
    p_in, inj, diss = _ref_passivity(log, [0.1] * 7, FRICTION)
    p = passivity(log, [0.1] * 7, FRICTION)
    assert p["energy_injected_j"] == pytest.approx(inj[-1], rel=1e-12)
    assert p["energy_dissipated_joint_j"] == pytest.approx(diss[-1], rel=1e-12)
    assert p["power_injected_max_w"] == pytest.approx(p_in.max(), rel=1e-12)
    assert p["tank_needed_joint_j"] == pytest.approx(max(0.0, np.max(inj - diss)), rel=1e-12)
    assert np.isnan(p["energy_dissipated_controller_j"])
    _, _, diss0 = _ref_passivity(log, [0.1] * 7)
    assert passivity(log, [0.1] * 7)["energy_dissipated_joint_j"] == pytest.approx(diss0[-1], rel=1e-12)
    assert diss[-1] > diss0[-1]  # friction dissipates on top of the viscous term
    # the controller's own columns: row i+1 of e_inj holds the step's injected energy, e_diss row i its dissipation
    rng = np.random.default_rng(1)
    with_ctrl = log.assign(e_inj=rng.uniform(-0.01, 0.02, len(log)), e_diss=rng.uniform(0.0, 0.002, len(log)))
    q = passivity(with_ctrl, [0.0] * 7)
    dt = np.diff(log["t"].to_numpy())
    p_in = with_ctrl["e_inj"].to_numpy()[1:] / dt
    inj = np.cumsum(np.maximum(p_in, 0) * dt)
    ctrl = np.cumsum(with_ctrl["e_diss"].to_numpy()[:-1])
    assert q["energy_injected_j"] == pytest.approx(inj[-1], rel=1e-12)
    assert q["power_injected_max_w"] == pytest.approx(p_in.max(), rel=1e-12)
    assert q["energy_dissipated_controller_j"] == pytest.approx(ctrl[-1], rel=1e-12)
    assert q["tank_needed_j"] == pytest.approx(max(0.0, np.max(inj - ctrl)), rel=1e-12)
    assert q["tank_needed_j"] > 0.0


def test_passivity_of_a_log_too_short_is_zero_and_three_rows_are_enough():
    keys = {"energy_injected_j", "energy_dissipated_joint_j", "energy_dissipated_controller_j",
            "power_injected_max_w", "tank_needed_j", "tank_needed_joint_j"}
    short = passivity(_log().iloc[:2], [1.0] * 7)
    assert short == dict.fromkeys(keys, 0.0)
    three = _log().iloc[:3].copy()
    three["k_z"] = [100.0, 200.0, 300.0]
    three["e_z"] = 0.01
    assert passivity(three, [0.0] * 7)["energy_injected_j"] > 0.0
    # lowering the stiffness everywhere: nothing injected, no tank, max power 0 (not the negative power)
    down = three.copy()
    for a in ("x", "y", "z", "rx", "ry", "rz"):
        down[f"k_{a}"] = [300.0, 200.0, 100.0]
    p = passivity(down, [0.0] * 7)
    assert set(p) == keys and p["power_injected_max_w"] == 0.0 and p["tank_needed_joint_j"] == 0.0


def _metrics(rows):
    base = {"experiment": "E1", "cup": "right", "bottle": "plastic", "mode": "learned", "damping": "inertia",
            "goal_scaling": "goal", "stiffness_scaling": "goal", "trial": 0, "status": "ok", "success": True,
            "reach_pos_max_mm": 1.0, "pour_pos_max_mm": 2.0, "pour_ori_max_deg": 3.0, "peak_torque_nm": 4.0,
            "n_saturated": 1, "spilled_ml": 0.0, "poured_ml": 100.0, "peak_contact_force": 0.0}
    return pd.DataFrame([base | r for r in rows])


def test_summary_columns_by_value():
    m = _metrics([{"scenario": "b", "status": "ok", "tank_needed_j": 0.5, "kb_ok": True, "spilled_ml": 1.0},
                  {"scenario": "b", "status": "diverged", "success": False, "tank_needed_j": 2.0, "kb_ok": False,
                   "spilled_ml": 5.0, "trial": 1},
                  {"scenario": "b", "status": "ok", "success": False, "tank_needed_j": 0.0, "kb_ok": True,
                   "spilled_ml": 3.0, "trial": 2},
                  {"scenario": "a", "cup": "left", "status": "ok", "tank_needed_j": 0.0, "kb_ok": True}])
    s = summary_table(m, seed=3, confidence=0.8)
    assert list(s["scenario"]) == ["a", "b"]  # sorted by the group keys (cup left before right)
    b = s.set_index("scenario").loc["b"]
    assert (b["trials"], b["successes"], b["statuses_ok"]) == (3, 1, 2)
    assert (b["tank_needed_j"], bool(b["kb_ok"])) == (2.0, False)
    assert (b["success_rate_lo"], b["success_rate_hi"]) == pytest.approx(wilson_interval(1, 3, 0.8))
    from vicdmp.report.metrics import _bootstrap_seed

    seed = _bootstrap_seed(3, "b", "spilled_ml")
    assert (b["spilled_ml_lo"], b["spilled_ml_hi"]) == pytest.approx(bootstrap_ci(np.array([1.0, 5.0, 3.0]), seed, 0.8))
    assert seed == int(np.random.SeedSequence([3, __import__("zlib").crc32(b"b"),
                                               __import__("zlib").crc32(b"spilled_ml")]).generate_state(1)[0])
    many = _metrics([{"scenario": "c", "trial": i, "spilled_ml": float(i * i)} for i in range(8)])
    assert summary_table(many)["spilled_ml_lo"].item() == summary_table(many, seed=0)["spilled_ml_lo"].item()
    assert summary_table(many)["spilled_ml_lo"].item() != summary_table(many, seed=1)["spilled_ml_lo"].item()
    assert summary_table(many)["spilled_ml_hi"].item() == summary_table(many, confidence=0.95)["spilled_ml_hi"].item()
    assert summary_table(many)["spilled_ml_hi"].item() != summary_table(many, confidence=0.8)["spilled_ml_hi"].item()
    assert summary_table(many)["success_rate_lo"].item() == pytest.approx(wilson_interval(8, 8, 0.95)[0])
    assert not {"tank_needed_j", "kb_ok"} & set(summary_table(m.drop(columns=["tank_needed_j", "kb_ok"])))
    # the paper's column sees the goal and the stiffness scaling
    m2 = _metrics([{"scenario": "e1_translearn", "goal_scaling": "none"},
                   {"scenario": "e1_trans200", "mode": "constant", "stiffness_scaling": "off"}])
    paper = summary_table(m2).set_index("scenario")["paper"]
    assert paper["e1_translearn"] == "not in the paper (DMP forcing terms not rescaled)"
    assert paper["e1_trans200"] == "not in the paper (stiffness scaling off)"


def test_paper_outcome_texts():
    args = ("e1_translearn", "E1", "right", "plastic", "learned")
    assert paper_outcome(*args, "goal") == paper_outcome(*args, "goal", "goal")
    assert "tracks like 200 N/m" in paper_outcome(*args, "goal")
    assert paper_outcome(*args, "none") == "not in the paper (DMP forcing terms not rescaled)"
    assert paper_outcome(*args, "start") == "not in the paper (goal scaling start)"
    assert paper_outcome(*args, "goal", "off") == "not in the paper (stiffness scaling off)"
    assert paper_outcome("e2_middle", "E2", "middle", "plastic", "learned", "goal") == \
        "pours succeed into the left and right cups"
    from vicdmp.report import metrics

    saved = metrics.PAPER_OUTCOMES.pop(("E2", "learned"))
    try:
        assert paper_outcome("e2_middle", "E2", "middle", "plastic", "learned", "goal") == ""
    finally:
        metrics.PAPER_OUTCOMES[("E2", "learned")] = saved


def test_damping_table_by_value():
    m = _metrics([{"scenario": "a", "damping": "sqrt2k", "reach_pos_max_mm": 7.0, "peak_torque_nm": 9.0},
                  {"scenario": "a", "damping": "sqrt2k", "trial": 1, "status": "diverged", "success": False,
                   "n_saturated": 5, "pour_pos_max_mm": 8.0, "pour_ori_max_deg": 6.0},
                  {"scenario": "a", "damping": "sqrt2k", "trial": 2, "success": False, "n_saturated": 0},
                  {"scenario": "b", "damping": "inertia"}])
    d = damping_table(m)
    assert list(d["damping"]) == ["inertia", "sqrt2k"]
    r = d.set_index("damping").loc["sqrt2k"]
    assert (r["rollouts"], r["status_ok"], r["diverged"], r["successes"], r["n_saturated"]) == (3, 2, 1, 1, 6)
    assert (r["reach_pos_max_mm"], r["pour_pos_max_mm"], r["pour_ori_max_deg"], r["peak_torque_nm"]) == (7.0, 8.0, 6.0, 9.0)
    assert not r["stable"] and d.set_index("damping").loc["inertia", "stable"]


def test_sensitivity_table_columns_order_and_confidence():
    m = _metrics([{"scenario": "z", "spilled_ml": 3.0}, {"scenario": "z", "trial": 1},
                  {"scenario": "y", "experiment": "E2"}, {"scenario": "c", "experiment": "E2", "spilled_ml": 50.0}])
    s = sensitivity_table(m, [0.05, 0.01], [1.0], confidence=0.8)
    assert list(s.index) == list(range(len(s)))
    assert list(zip(s["experiment"], s["scenario"], s["spill_tolerance"])) == [
        ("E1", "z", 0.01), ("E1", "z", 0.05), ("E2", "c", 0.01), ("E2", "c", 0.05), ("E2", "y", 0.01), ("E2", "y", 0.05)]
    z = s[(s["scenario"] == "z") & (s["spill_tolerance"] == 0.01)].iloc[0]
    assert (z["successes"], z["trials"], z["success_rate"]) == (1, 2, 0.5)
    assert (z["success_rate_lo"], z["success_rate_hi"]) == pytest.approx(wilson_interval(1, 2, 0.8))
    # the thresholds are applied in float even to integer columns
    ints = m.astype({"poured_ml": int, "spilled_ml": int, "peak_contact_force": int})
    assert sensitivity_table(ints, [0.05], [1.0])["successes"].tolist() == \
        sensitivity_table(m, [0.05], [1.0])["successes"].tolist()


def test_summary_and_sensitivity_group_the_rows_a_scenario_mask_and_a_groupby_select():
    """The intervals of each scenario from its rows (positions found once per table) and the sensitivity's
    counts from groups found once for every threshold pair: bit for bit the mask of each scenario and a
    groupby per pair, for interleaved scenarios of two experiments, NaN values and a shuffled index."""
    from vicdmp.report.metrics import INTERVAL_METRICS, _bootstrap_seed
    from vicdmp.report.criterion import pour_success

    rng = np.random.default_rng(7)
    rows = []
    for i in range(60):
        sc = ["a", "b", "c", "d"][i % 4]
        rows.append({"scenario": sc, "experiment": "E2" if sc in "bd" else "E1", "trial": i // 4,
                     "status": "ok" if i % 7 else "diverged", "success": bool(i % 3),
                     **{m: (float("nan") if i % 11 == 0 else float(rng.normal())) for m in INTERVAL_METRICS},
                     "spilled_ml": float(rng.uniform(0, 5)), "poured_ml": float(rng.uniform(50, 150)),
                     "peak_contact_force": float(rng.uniform(0, 3))})
    m = _metrics(rows)
    m.index = rng.permutation(len(m)) + 100
    s = summary_table(m, seed=5)
    for m_name in [c for c in INTERVAL_METRICS if c in m]:
        ref = [bootstrap_ci(m.loc[m["scenario"] == sc, m_name].to_numpy(), _bootstrap_seed(5, sc, m_name), 0.95)
               for sc in s["scenario"]]
        assert np.array_equal(s[f"{m_name}_lo"].to_numpy(), np.array([lo for lo, _ in ref]), equal_nan=True)
        assert np.array_equal(s[f"{m_name}_hi"].to_numpy(), np.array([hi for _, hi in ref]), equal_nan=True)
    tols, forces = [0.0, 0.02, 0.1], [0.0, 1.0, 2.5]
    got = sensitivity_table(m, tols, forces, confidence=0.9)
    ok = (m["status"] == "ok").to_numpy()
    ref = []
    for tol in tols:
        for f_max in forces:
            judged = m[["experiment", "scenario"]].copy()
            judged["success"] = ok & pour_success(m["poured_ml"].to_numpy(float), m["spilled_ml"].to_numpy(float),
                                                  m["peak_contact_force"].to_numpy(float), tol, f_max)
            for (exp, sc), grp in judged.groupby(["experiment", "scenario"], sort=True):
                k, n = int(grp["success"].sum()), len(grp)
                lo, hi = wilson_interval(k, n, 0.9)
                ref.append({"experiment": exp, "scenario": sc, "spill_tolerance": tol, "contact_force_max": f_max,
                            "trials": n, "successes": k, "success_rate": k / n, "success_rate_lo": lo,
                            "success_rate_hi": hi})
    expected = pd.DataFrame(ref).sort_values(["experiment", "scenario", "spill_tolerance", "contact_force_max"],
                                             ignore_index=True)
    pd.testing.assert_frame_equal(got, expected, check_exact=True)
    assert 0 < got["successes"].sum() < got["trials"].sum()


def test_metrics_table_index_is_reset():
    rows = [{"experiment": "E2", "scenario": "a", "trial": 1}, {"experiment": "E1", "scenario": "b", "trial": 0}]
    t = metrics_table(rows)
    assert list(t.columns) == ["experiment", "scenario", "trial"] and list(t.index) == [0, 1]
    assert list(t["experiment"]) == ["E1", "E2"]


def test_log_columns_are_pandas_selection_in_fortran_order():
    """The row's column blocks are what ``log[list(names)].to_numpy()`` gives a stored or read-back log: the
    same values and dtype (a mixed int / float selection promoted as pandas promotes it), in Fortran order, so
    the row's reductions and products see the same arrays."""
    from vicdmp.fileio import stored_frame
    from vicdmp.report.metrics import _columns

    rng = np.random.default_rng(5)
    log = pd.DataFrame(rng.normal(size=(50, 4)), columns=["a", "b", "c", "d"])
    log["i"] = np.arange(50)
    for frame in (log, stored_frame(log, True)):
        for names in (["a", "c"], ("d", "a", "b"), ["i"], ["a", "i"]):
            want = frame[list(names)].to_numpy()
            got = _columns(frame, names)
            assert got.dtype == want.dtype and got.shape == want.shape and got.flags.f_contiguous
            assert np.array_equal(got, want)
