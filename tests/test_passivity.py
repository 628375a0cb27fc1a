"""Tests of the energy tank of the controller and of vicdmp.sim.passivity (Kronander–Billard condition)."""

from pathlib import Path

import numpy as np
import pytest

from conftest import config_copy

from vicdmp.config import controller

from vicdmp.sim.passivity import damping_profile, kronander_billard
from vicdmp.quaternion import qmul, quat_from_matrix, quat_from_rotvec
from vicdmp.sim.rollout import run_episode
from vicdmp.sim.scene import build_model

CONFIG = config_copy()
ROBOT, SCENE, CTRL = CONFIG["robot"], CONFIG["scene"], controller(CONFIG).as_dict()
Q_START = quat_from_matrix(np.column_stack([[0, 0, 1], [0, -1, 0], [1, 0, 0]]))
P_START = np.array([0.43, 0.0, 0.78])
DT = ROBOT["timestep"]
K_COLS = ["k_x", "k_y", "k_z", "k_rx", "k_ry", "k_rz"]
E_COLS = ["e_x", "e_y", "e_z", "e_rx", "e_ry", "e_rz"]


@pytest.fixture(scope="module")
def q_start(kin):
    return kin.ik(P_START, Q_START, np.array(ROBOT["q_home"]))


def _moving_varying_k(n):
    """A 7 cm, 0.3 rad minimum-jerk move while the stiffness swings ±50 % at ~1 Hz."""
    t = np.arange(n) * DT
    s = 10 * (t / t[-1]) ** 3 - 15 * (t / t[-1]) ** 4 + 6 * (t / t[-1]) ** 5
    ds = 30 * t**2 / t[-1] ** 3 - 60 * t**3 / t[-1] ** 4 + 30 * t**4 / t[-1] ** 5
    delta, axis = np.array([0.05, 0.04, -0.03]), np.array([1.0, 0.0, 0.0])
    k = np.array([400.0, 400, 400, 30, 30, 30]) * (1.0 + 0.5 * np.sin(6.0 * t))[:, None]
    return {"t": t, "P": P_START + s[:, None] * delta, "V": ds[:, None] * delta,
            "Q": qmul(quat_from_rotvec((0.3 * s)[:, None] * axis), Q_START), "Omega": (0.3 * ds)[:, None] * axis,
            "K": k}


@pytest.mark.parametrize("rule", ["inertia", "2sqrtk"])
def test_tank_energy_balance(kin, q_start, rule):
    model = build_model(ROBOT, SCENE, SCENE["bottles"]["plastic"])
    tank = {"enabled": True, "initial": 0.05, "max": 1e6, "min": 0.0}  # max never reached: σ = 1 throughout
    ref = _moving_varying_k(1500)
    log, status, info = run_episode(model, kin, ref, {**CTRL, "damping": rule, "tank": tank}, q_start)
    assert status == "ok"
    # the injected energy the tank paid, recomputed from the logged error and stiffness used
    e, k = log[E_COLS].to_numpy(), log[K_COLS].to_numpy()
    inj = 0.5 * np.sum(e[1:] ** 2 * np.diff(k, axis=0), axis=1)
    np.testing.assert_allclose(log["e_inj"].to_numpy()[1:], inj, rtol=1e-9, atol=1e-15)
    assert log["e_inj"].iloc[0] == 0.0
    injected = np.maximum(log["e_inj"].to_numpy(), 0.0).sum()
    dissipated = log["e_diss"].to_numpy().sum()
    assert injected > 1e-3 and dissipated > 1e-3  # both sides of the balance are really there
    change = log["tank"].iloc[-1] - tank["initial"]
    assert change == pytest.approx(dissipated - injected, rel=1e-9)
    assert info["tank_final_j"] == log["tank"].iloc[-1]
    assert np.all(log["e_diss"] >= 0.0)  # D positive definite: the damping only dissipates


def test_tank_refuses_the_stiffness_increases_it_cannot_pay(kin, q_start):
    model = build_model(ROBOT, SCENE, SCENE["bottles"]["plastic"])
    ref = _moving_varying_k(1500)
    # An empty tank that stores nothing (max 0): every increase is refused, decreases go through.
    empty = {"enabled": True, "initial": 0.0, "max": 0.0, "min": 0.0}
    log, status, info = run_episode(model, kin, ref, {**CTRL, "tank": empty}, q_start)
    assert status == "ok"
    k = log[K_COLS].to_numpy()
    assert np.all(np.diff(k, axis=0) <= 0.0)  # the stiffness used never rises
    assert k[-1, 0] == pytest.approx(ref["K"][:, 0].min(), rel=1e-3)  # it follows the reference down
    assert info["n_tank_refused"] > 100 and np.all(log["tank"] == 0.0)
    # A tank with a floor: the level never goes below it, and fewer increases are refused.
    small = {"enabled": True, "initial": 0.002, "max": 0.01, "min": 0.001}
    log2, status2, info2 = run_episode(model, kin, ref, {**CTRL, "tank": small}, q_start)
    assert status2 == "ok" and log2["tank"].min() >= small["min"] - 1e-15
    assert log2["tank"].max() < small["max"] + 1e-3  # stores nothing above max (one step's overshoot)
    assert info2["n_tank_refused"] < info["n_tank_refused"]
    # without the tank nothing is refused and the stiffness is the reference's
    log3, _, info3 = run_episode(model, kin, ref, CTRL, q_start)
    assert info3["n_tank_refused"] == 0 and log3["tank"].isna().all()
    np.testing.assert_array_equal(log3[K_COLS].to_numpy(), ref["K"])


def test_tank_config_errors(kin, q_start):
    model = build_model(ROBOT, SCENE, None)
    ref = _moving_varying_k(10)
    with pytest.raises(ValueError, match=r"controller\.tank: missing \['min'\]"):
        run_episode(model, kin, ref, {**CTRL, "tank": {"enabled": True, "initial": 1.0, "max": 2.0}}, q_start)
    with pytest.raises(ValueError, match=r"controller\.tank: expected 0 <= min <= initial <= max"):
        run_episode(model, kin, ref, {**CTRL, "tank": {"enabled": True, "initial": 3.0, "max": 2.0, "min": 0.0}},
                    q_start)


def test_kronander_billard_constant_and_slow_profiles_pass():
    t = np.arange(0.0, 4.0, 1e-3)
    m = np.array([3.0, 3.0, 3.0, 0.1, 0.1, 0.1])
    K = np.tile([300.0, 300, 300, 20, 20, 20], (len(t), 1))
    r = kronander_billard(t, K, damping_profile(K, "inertia", 1.0, m), m)
    assert r["ok"] and np.all(r["n_violations"] == 0)
    d = damping_profile(K, "inertia", 1.0, m)[0] / m
    np.testing.assert_allclose(r["alpha_hi"], d)  # constant K: any α in (0, d') works
    np.testing.assert_allclose(r["alpha_lo"], 0.0, atol=1e-12)
    # the learned profile's pace, 200 -> 550 N/m over 3 s, passes
    K[:, 0] = 200.0 + 350.0 * np.clip((t - 0.5) / 3.0, 0.0, 1.0)
    assert kronander_billard(t, K, damping_profile(K, "inertia", 1.0, m), m)["ok"]


def test_kronander_billard_flags_a_violating_profile():
    t = np.arange(0.0, 2.0, 1e-3)
    m = np.array([3.0, 3.0])
    # 200 -> 2000 N/m in 20 ms at t = 1 s, damping √(2k) as in the paper
    K = np.column_stack([200.0 + 1800.0 * np.clip((t - 1.0) / 0.02, 0.0, 1.0), np.full(len(t), 200.0)])
    r = kronander_billard(t, K, damping_profile(K, "sqrt2k", 1.0, m), m)
    assert not r["ok"]
    assert r["n_violations"][0] > 0 and r["n_violations"][1] == 0
    assert 1.0 <= r["worst_t"][0] <= 1.02 and np.isnan(r["worst_t"][1])
    assert r["alpha_lo"][0] >= r["alpha_hi"][0] and r["margin"][0] <= 0 < r["margin"][1]
    # V̇ at the sample the check flags is indeed positive for every α in (0, min d'): the
    # condition's derivation, evaluated directly
    k, d = K[:, 0] / m[0], np.sqrt(2.0 * K[:, 0]) / m[0]
    i = int(np.argmin(np.abs(t - r["worst_t"][0])))
    kdot, ddot = np.gradient(k, t)[i], np.gradient(d, t)[i]
    alphas = np.linspace(1e-6, d.min(), 200, endpoint=False)
    assert np.all(kdot + alphas * ddot - 2.0 * alphas * k[i] >= 0.0)
    with pytest.raises(ValueError, match="kronander_billard: expected t"):
        kronander_billard(t, K, K[:, :1], m)


def _kronander_billard_by_columns(t, K, D, mass):
    """The condition as first written, on (n, m) columns: the reference of the row-wise layout."""
    k, d = K / mass, D / mass
    kdot = np.gradient(k, t, axis=0)
    ddot = np.gradient(d, t, axis=0)
    c = ddot - 2.0 * k
    dmin = np.min(d, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = -kdot / c
        lo_i = np.where(c < 0, np.maximum(bound, 0.0), 0.0)
        hi_i = np.where(c > 0, np.minimum(bound, dmin), dmin)
    hi_i = np.where(((c == 0) & (kdot >= 0)) | ~(k > 0), -np.inf, hi_i)
    lo, hi = lo_i.max(axis=0), hi_i.min(axis=0)
    viol = ~(lo_i < hi_i)
    gap = np.where(viol, lo_i - hi_i, -np.inf)
    worst = np.where(viol.any(axis=0), t[np.argmax(gap, axis=0)], np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        margin = np.where(np.isfinite(hi) & (hi > 0), (hi - lo) / hi, -np.inf)
    return {"ok": bool(np.all(lo < hi)), "alpha_lo": lo, "alpha_hi": hi, "n_violations": viol.sum(axis=0),
            "worst_t": worst, "margin": margin}


def test_kronander_billard_equals_the_column_reference_bit_for_bit():
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 3000))  # a non-uniform grid
    m = np.array([3.0, 2.5, 4.0, 0.1, 0.2, 0.15])
    K = 300.0 + np.cumsum(rng.standard_normal((len(t), 6)), axis=0) * [5, 5, 5, 0.5, 0.5, 0.5]
    K[1000:1020, 0] += np.linspace(0.0, 3000.0, 20)  # a violating ramp
    K[200:260, 3] = 20.0  # a constant stretch (c = 0 where its damping is constant too)
    K[500, 4], K[700, 5] = np.nan, -1.0  # a NaN and a negative stiffness
    for rule in ("inertia", "sqrt2k", "2sqrtk"):
        with np.errstate(invalid="ignore"):
            D = damping_profile(K, rule, 0.9, m)
        got, want = kronander_billard(t, K, D, m), _kronander_billard_by_columns(t, K, D, m)
        assert got.keys() == want.keys() and got["ok"] == want["ok"]
        for key in want:
            if key != "ok":
                assert got[key].dtype == want[key].dtype and got[key].shape == want[key].shape
                assert np.array_equal(got[key], want[key], equal_nan=got[key].dtype.kind == "f"), (rule, key)


def test_passivity_metric_counts_the_controller_damping():
    import pandas as pd

    from vicdmp.report.metrics import passivity

    n, dt = 1001, 1e-3
    t = np.arange(n) * dt
    log = pd.DataFrame({"t": t})
    for a in ("x", "y", "z", "rx", "ry", "rz"):
        log[f"e_{a}"] = 0.01 if a == "z" else 0.0
        log[f"k_{a}"] = 200.0 + 350.0 * t
    for i in range(7):
        log[f"q{i}"] = 0.0  # joints still: their friction dissipates nothing
    injected = 0.5 * 0.01**2 * 350.0 * dt  # per step
    log["e_inj"] = np.r_[0.0, np.full(n - 1, injected)]
    log["e_diss"] = 0.5 * injected  # the damping pays half of it
    p = passivity(log, [1.0] * 7)
    assert p["energy_injected_j"] == pytest.approx(0.5 * 0.01**2 * 350.0, rel=1e-9)
    assert p["energy_dissipated_controller_j"] == pytest.approx(0.5 * p["energy_injected_j"], rel=1e-9)
    assert p["tank_needed_joint_j"] == pytest.approx(p["energy_injected_j"], rel=1e-9)
    assert p["tank_needed_j"] == pytest.approx(0.5 * p["energy_injected_j"], rel=1e-6)
    log["e_diss"] = 2.0 * injected
    assert passivity(log, [1.0] * 7)["tank_needed_j"] == 0.0
