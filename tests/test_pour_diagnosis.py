"""benchmarks/pour_diagnosis.py on short rollouts: its contact numbers are those of the rollout log."""

from __future__ import annotations

import copy
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from conftest import config_copy

from vicdmp.fileio import read_json, read_table
from vicdmp.pipeline.simulate import run
from vicdmp.quaternion import matrix_from_quat
from vicdmp.sim.clearance import BottleClearance

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("pour_diagnosis", ROOT / "benchmarks" / "pour_diagnosis.py")
pour_diagnosis = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pour_diagnosis)

SCENARIO = "e3_middle_water"  # the glass bottle


def _config() -> dict:
    cfg = config_copy()
    cfg["experiments"]["max_sim_time"] = 1.0
    cfg["experiments"]["variation"]["cup_shift"] = 0.0  # the cups stand where the config puts them
    cfg["experiments"]["scenarios"][SCENARIO]["goal"] = "learned"  # the short skill's own goal: no cup goal
    cfg["scene"]["cup"]["free"] = False  # static cups: the one moved into the bottle's way stays there
    return cfg


@pytest.fixture(scope="module")
def rollouts(skill_path, tmp_path_factory):
    """One 1 s rollout of the short skill with the glass bottle, then the same with cup 'right' moved
    under the bottle's base end as it was at 0.6 s (its rim 5 mm above the bottle's lowest point)."""
    tmp = tmp_path_factory.mktemp("diagnosis")
    cfg = _config()
    free = tmp / "free" / "trial0"
    free.parent.mkdir()
    run(skill_path, cfg, SCENARIO, 0, free.with_suffix(".parquet"), free.with_suffix(".json"))
    log, _ = read_table(free.with_suffix(".parquet"))
    i = int(np.searchsorted(log["t"].to_numpy(), 0.6))
    glass = cfg["scene"]["bottles"]["glass"]
    R = matrix_from_quat(log[["q_w", "q_x", "q_y", "q_z"]].to_numpy(float)[i])
    base = log[["p_x", "p_y", "p_z"]].to_numpy(float)[i] + R @ (np.asarray(glass["mouth"]) - [glass["length"], 0, 0])
    lowest = base[2] - glass["radius"] * np.sqrt(1 - R[2, 0] ** 2)  # the base disk's lowest point
    hit_cfg = copy.deepcopy(cfg)
    hit_cfg["scene"]["cups"]["right"] = [float(base[0]), float(base[1]), float(lowest + 0.005 - cfg["scene"]["cup"]["height"])]
    hit = tmp / "hit" / "trial0"
    hit.parent.mkdir()
    run(skill_path, hit_cfg, SCENARIO, 0, hit.with_suffix(".parquet"), hit.with_suffix(".json"))
    return {"free": (cfg, free), "hit": (hit_cfg, hit)}


def test_diagnosis_without_contact(rollouts, capsys):
    cfg, path = rollouts["free"]
    summary = pour_diagnosis.diagnose(cfg, path)
    c = summary["contacts"]
    log, _ = read_table(path.with_suffix(".parquet"))
    assert not (log["f_cup"] > 0).any()
    assert c["first_contact_t"] is None and c["peak_cup_force"] == 0.0
    assert min(v for v, _ in c["min_path"].values()) > 0.0
    assert "no bottle-cup contact" in capsys.readouterr().out


def test_diagnosis_of_a_contact_matches_the_log(rollouts, capsys):
    cfg, path = rollouts["hit"]
    summary = pour_diagnosis.diagnose(cfg, path)
    out = capsys.readouterr().out
    c = summary["contacts"]
    log, _ = read_table(path.with_suffix(".parquet"))
    outcome = read_json(path.with_suffix(".json"))
    t, f_cup = log["t"].to_numpy(), log["f_cup"].to_numpy(float)
    rows = np.flatnonzero(f_cup > 0)
    assert rows.size > 0, "the moved cup was not touched"
    assert c["first_contact_t"] == pytest.approx(t[rows[0]]) and c["last_contact_t"] == pytest.approx(t[rows[-1]])
    assert c["peak_cup_force"] == pytest.approx(f_cup.max()) == pytest.approx(outcome["peak_contact_force"], rel=1e-5)
    assert c["contact_s"] == pytest.approx(rows.size * 1e-3)
    first = c["at_first"]
    assert first["cup"] == "right"  # the moved cup, under the base end
    assert -0.010 < 1e-3 * first["clearance_mm"] < 0.001  # touching: the geometry agrees with the contact force
    assert first["along_mm"] > 0.8e3 * cfg["scene"]["bottles"]["glass"]["length"]  # at the base end
    R = matrix_from_quat(log[["q_w", "q_x", "q_y", "q_z"]].to_numpy(float)[rows[0]])
    assert first["tilt_deg"] == pytest.approx(np.degrees(np.arccos(R[2, 0])), abs=1e-6)
    # the goal pose's clearances are those of the reference's last pose
    ref = log.iloc[-1]
    goal = BottleClearance(cfg["scene"]["bottles"]["glass"], {**cfg["scene"], "cups": outcome["cups"]})(
        ref[["p_ref_x", "p_ref_y", "p_ref_z"]].to_numpy(float), ref[["q_ref_w", "q_ref_x", "q_ref_y", "q_ref_z"]].to_numpy(float))
    for k, v in goal.items():
        assert c["goal"][k] == pytest.approx(1e3 * v)
    assert f"cup right, {first['clearance_mm']:.1f} mm" in out
    assert f"bottle-cup contact from {c['first_contact_t']:.3f}" in out
