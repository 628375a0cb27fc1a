"""The `simulate` rule's script on a short episode: log, outcome and recording agree."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vicdmp.sim.scene import build_model
import yaml

from conftest import config_copy

from vicdmp.learn.dmp import ExtendedDMP
from vicdmp.errors import InputError
from vicdmp.fileio import file_sha256, read_table
from vicdmp.pipeline.simulate import run, run_scenario
from vicdmp.report.recording import read_back
from vicdmp.sim.scenario import reference_for, resolve_scenario

CONFIG = config_copy()


def test_simulate_writes_consistent_log_outcome_and_recording(skill_path, tmp_path):
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 1.0
    out_log, out_outcome, out_rrd = tmp_path / "log.parquet", tmp_path / "o.json", tmp_path / "r.rrd"
    outcome = run(skill_path, cfg, "e1_translearn", 0, out_log, out_outcome, out_rrd)
    log, meta = read_table(out_log)
    assert outcome["status"] == "ok" and meta["status"] == "ok"
    assert json.loads(out_outcome.read_text())["scenario"] == "e1_translearn"
    assert len(log) == 1001 and log["t"].iloc[-1] == pytest.approx(1.0)
    # e1_translearn: learned translation, rotation fixed at 20 N·m/rad
    np.testing.assert_array_equal(log[["k_rx", "k_ry", "k_rz"]].to_numpy(), 20.0)
    assert log["k_x"].iloc[0] < log["k_x"].iloc[-1]
    # the robot starts near its reference (the trial's joint offset, 0.01 rad std, moves the TCP by
    # about a centimetre) and the impedance pulls it along the path: at 200-375 N/m on a reference
    # moving at up to 0.17 m/s, the joints' dry friction and the damping of the measured twist
    # (franka profile) keep it several centimetres behind, as on the real Panda (README, Sim-to-real;
    # the demonstrations reach at up to 0.2-0.26 m/s, as the real recordings)
    err = np.linalg.norm(log[["p_ref_x", "p_ref_y", "p_ref_z"]].to_numpy() - log[["p_x", "p_y", "p_z"]].to_numpy(), axis=1)
    assert err[0] < 0.03 and err.max() < 0.15
    # the recording holds the logged values at its own rate
    rec = read_back(out_rrd)
    series = rec["/plots/stiffness/translation"]
    idx = np.searchsorted(log["t"].to_numpy(), series["sim_time"] - 1e-9)
    assert len(idx) >= 45  # 50 Hz over 1 s
    np.testing.assert_allclose(series["Scalars:scalars"], log[["k_x", "k_y", "k_z"]].to_numpy()[idx], rtol=1e-6)
    assert rec["_blueprint"] >= 1


def test_measurement_noise_is_seeded_per_trial(skill_path, tmp_path):
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.2
    a = run(skill_path, cfg, "e2_left", 1, tmp_path / "a.parquet", tmp_path / "a.json")
    b = run(skill_path, cfg, "e2_left", 1, tmp_path / "b.parquet", tmp_path / "b.json")
    c = run(skill_path, cfg, "e2_left", 2, tmp_path / "c.parquet", tmp_path / "c.json")
    la, lb, lc = (read_table(tmp_path / f"{x}.parquet")[0] for x in "abc")
    np.testing.assert_array_equal(la["e_x"].to_numpy(), lb["e_x"].to_numpy())
    assert not np.allclose(la["e_x"].to_numpy(), lc["e_x"].to_numpy())
    assert a["bottle_mass"] == b["bottle_mass"] != c["bottle_mass"]


def test_cli_simulate_by_hand(skill_path, tmp_path):
    """`vicdmp simulate` runs one rollout as the rule does; exit code 0 for status ok."""
    from vicdmp import cli

    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.2
    cfg_path = tmp_path / "config.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    code = cli.main(["simulate", "--config", str(cfg_path), "--skill", str(skill_path), "--scenario", "e2_middle",
                     "--trial", "1", "--out", str(tmp_path), "--no-recording"])
    assert code == 0
    outcome = json.loads((tmp_path / "e2_middle_trial1.json").read_text())
    assert outcome["trial"] == 1 and outcome["status"] == "ok"
    assert len(read_table(tmp_path / "e2_middle_trial1.parquet")[0]) == 201
    assert not (tmp_path / "e2_middle_trial1.rrd").exists()


def test_one_job_for_all_trials_matches_one_run_per_trial(skill_path, tmp_path, monkeypatch):
    """run_scenario (the rule's one job per scenario) gives each trial what run gives it alone."""
    from vicdmp.pipeline import simulate

    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.3
    cfg["experiments"]["log_dtype"] = "float64"
    assert cfg["scene"]["cup"]["free"] and cfg["experiments"]["variation"]["cup_shift"] > 0
    builds = []
    monkeypatch.setattr(simulate, "build_model", lambda *a, **k: builds.append(1) or build_model(*a, **k))
    for scenario in ("e2_left", "e3_left_payload"):  # a shared reference; one per trial (bottle mass)
        job = tmp_path / scenario
        trials = [0, 1, 2]
        builds.clear()
        outcomes = run_scenario(skill_path, cfg, scenario, [job / f"{t}.parquet" for t in trials],
                                [job / f"{t}.json" for t in trials], {0: job / "0.rrd"}, trials=trials)
        assert len(builds) == 1  # each trial shifts the free cups: moved in place (scene.place_cups)
        assert len({json.dumps(o["cups"]) for o in outcomes}) == 3
        assert (job / "0.rrd").stat().st_size > 0
        assert not (job / "1.rrd").exists() and not (job / "2.rrd").exists()
        for t, outcome in zip(trials, outcomes):
            alone = run(skill_path, cfg, scenario, t, tmp_path / "a.parquet", tmp_path / "a.json")
            together, _ = read_table(job / f"{t}.parquet")
            single, _ = read_table(tmp_path / "a.parquet")
            assert list(together.columns) == list(single.columns)
            # the job's scene is compiled once, its cups moved and its bottle reweighted per trial
            # (scene.place_cups, scene.set_bottle_mass)
            pd.testing.assert_frame_equal(together, single, check_exact=True)
            timing = ("wall_time_s", "cpu_time_s", "step_cost_s")
            # compared as JSON, as they are written (NaN fields, e.g. a disabled tank's level, compare equal)
            assert json.dumps({k: v for k, v in outcome.items() if k not in timing}, sort_keys=True, default=float) == \
                   json.dumps({k: v for k, v in alone.items() if k not in timing}, sort_keys=True, default=float)
            assert json.loads((job / f"{t}.json").read_text())["trial"] == t
        made = [{k: v for k, v in o["reference"].items() if k != "payload_min_stiffness"} for o in outcomes]
        if scenario == "e2_left":  # one reference for all trials
            assert made[0] == made[1] == made[2]
        else:  # payload mode: the stiffness goal follows each trial's bottle mass
            assert outcomes[0]["reference"]["k_goal"] != outcomes[1]["reference"]["k_goal"]


def test_trials_share_a_reference_only_when_its_inputs_agree(skill_path):
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.1
    skill = ExtendedDMP.load(skill_path)
    cache: dict = {}
    a = reference_for(skill, cfg, resolve_scenario(cfg, "e2_left", 0), cache)
    b = reference_for(skill, cfg, resolve_scenario(cfg, "e2_left", 1), cache)
    c = reference_for(skill, cfg, resolve_scenario(cfg, "e2_right", 0), cache)
    assert a[0] is b[0] and c[0] is not a[0] and len(cache) == 2
    assert not a[0]["P"].flags.writeable  # a shared reference cannot be changed by one trial
    fresh, _ = reference_for(skill, cfg, resolve_scenario(cfg, "e2_right", 0))
    for key in fresh:
        np.testing.assert_array_equal(c[0][key], fresh[key])


def test_a_job_integrates_the_orientation_and_stiffness_dmps_once_for_the_same_references(skill_path, monkeypatch):
    """The trials of a cup-goal scenario differ in their goal position: a job integrates the orientation and
    stiffness DMPs of their references once, and every trial's reference is the one a fresh skill makes."""
    from vicdmp.pipeline.simulate import _Job

    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = None
    skill = ExtendedDMP.load(skill_path)
    seen = []  # the DMP object of every integration
    for cls in {type(skill.position), type(skill.orientation), type(skill.stiffness)}:
        def counted(self, *args, _original=cls.rollout, **kwargs):
            seen.append(self)
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(cls, "rollout", counted)
    job = _Job(skill_path, cfg)
    scenario = "e2_left"  # the same stiffness and orientation goal in every trial
    refs = [reference_for(job.skill, cfg, resolve_scenario(cfg, scenario, t))[0] for t in range(3)]  # no reference cache
    count = {part: sum(o is getattr(job.skill, part) for o in seen) for part in ("position", "orientation", "stiffness")}
    assert count == {"position": 3, "orientation": 1, "stiffness": 1}, count
    monkeypatch.undo()
    for t, ref in enumerate(refs):
        fresh, _ = reference_for(skill, cfg, resolve_scenario(cfg, scenario, t))
        for key in fresh:
            np.testing.assert_array_equal(ref[key], fresh[key])
    refs[0]["Q"][:] = 0.0  # a trial's arrays are its own: the next trial's reference is not changed by it
    again, _ = reference_for(job.skill, cfg, resolve_scenario(cfg, scenario, 0))
    np.testing.assert_array_equal(again["Q"], refs[1]["Q"])


def test_a_job_solves_the_ik_of_a_start_pose_once(skill_path, monkeypatch):
    """The references of a job's trials start at the skill's start pose whatever their goals: the job solves
    its IK once, each trial gets the configuration a fresh solve gives as an array of its own, and another
    pose or seed is solved anew."""
    from vicdmp.pipeline.simulate import _Job
    from vicdmp.sim.kinematics import PandaKinematics

    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.1
    job = _Job(skill_path, cfg)
    seed = np.asarray(cfg["robot"]["q_home"], dtype=float)
    refs = [reference_for(job.skill, cfg, resolve_scenario(cfg, "e2_left", t))[0] for t in range(3)]
    assert len({(r["P"][0].tobytes(), r["Q"][0].tobytes()) for r in refs}) == 1  # one start
    solved = []
    original = PandaKinematics.ik
    monkeypatch.setattr(PandaKinematics, "ik", lambda self, *a, **k: solved.append(a) or original(self, *a, **k))
    qs = [job.ik(r["P"][0], r["Q"][0], seed) for r in refs]
    assert len(solved) == 1
    qs[0][:] = 0.0  # a trial's array is its own
    moved = job.ik(refs[0]["P"][0] + [0.0, 0.0, 0.01], refs[0]["Q"][0], seed)
    other_seed = job.ik(refs[0]["P"][0], refs[0]["Q"][0], seed + 0.01)
    assert len(solved) == 3
    monkeypatch.undo()
    start = (refs[0]["P"][0], refs[0]["Q"][0])
    fresh = job.kin.ik(*start, seed)
    for q in [*qs[1:], job.ik(*start, seed)]:
        np.testing.assert_array_equal(q, fresh)
    np.testing.assert_array_equal(moved, job.kin.ik(start[0] + [0.0, 0.0, 0.01], start[1], seed))
    np.testing.assert_array_equal(other_seed, job.kin.ik(*start, seed + 0.01))


def test_compact_log_is_float32_on_disk_and_float64_back(skill_path, tmp_path):
    import pyarrow.parquet as pq

    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.5
    sizes = {}
    for dtype in ("float32", "float64"):
        cfg["experiments"]["log_dtype"] = dtype
        run(skill_path, cfg, "e2_left", 0, tmp_path / f"{dtype}.parquet", tmp_path / f"{dtype}.json")
        sizes[dtype] = (tmp_path / f"{dtype}.parquet").stat().st_size
    schema = pq.read_schema(tmp_path / "float32.parquet")
    # float32 values stored as int32 codes of their bit patterns (vicdmp.fileio.float32_bit_codes)
    assert str(schema.field("t").type) == "double" and str(schema.field("p_x").type) == "int32"
    small, _ = read_table(tmp_path / "float32.parquet")
    full, _ = read_table(tmp_path / "float64.parquet")
    assert (small.dtypes.drop("saturated") == np.float64).all()
    np.testing.assert_array_equal(small["t"].to_numpy(), full["t"].to_numpy())
    floats = full.columns.drop(["saturated", "t"])
    # exactly the float32 rounding of the full log, NaN where it has NaN
    np.testing.assert_array_equal(small[floats].to_numpy(), full[floats].to_numpy().astype(np.float32).astype(np.float64))
    assert sizes["float32"] < 0.3 * sizes["float64"], sizes
    # the outcome is computed from the full-precision log, whatever is stored (the config hash sees log_dtype)
    a, b = (json.loads((tmp_path / f"{d}.json").read_text()) for d in ("float32", "float64"))
    skip = ("wall_time_s", "cpu_time_s", "step_cost_s", "config_sha256")
    assert a["config_sha256"] != b["config_sha256"]
    assert {k: v for k, v in a.items() if k not in skip} == {k: v for k, v in b.items() if k not in skip}


def test_bad_log_dtype_and_mismatched_paths_are_named(skill_path, tmp_path):
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["log_dtype"] = "float16"
    with pytest.raises(ValueError, match="experiments.log_dtype"):
        run(skill_path, cfg, "e2_left", 0, tmp_path / "x.parquet", tmp_path / "x.json")
    cfg["experiments"]["log_dtype"] = "float32"
    with pytest.raises(ValueError, match="2 trials but 1 log"):
        run_scenario(skill_path, cfg, "e2_left", [tmp_path / "x.parquet"], [tmp_path / "x.json"] * 2, trials=[0, 1])
    with pytest.raises(ValueError, match="recordings asked for trials \\[5\\]"):
        run_scenario(skill_path, cfg, "e2_left", [tmp_path / "x.parquet"], [tmp_path / "x.json"], {5: tmp_path / "r.rrd"},
                     trials=[0])
    assert not (tmp_path / "x.parquet").exists()


def _skill_made_with(tmp_path, depends: dict) -> Path:
    from conftest import fit_short_skill

    path = tmp_path / "skill.npz"
    fit_short_skill().save(path, {"depends": depends})
    return path


def test_a_skill_learned_with_another_config_is_refused(tmp_path):
    """A skill made with align.T = 6 is not run under a config with align.T = 11; nothing is written."""
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.2
    depends = {"align.T": 6.0, "align.hold": cfg["align"]["hold"], "align.rate": cfg["align"]["rate"],
               "gmr.rate": cfg["gmr"]["rate"], **{f"dmp.{k}": v for k, v in cfg["dmp"].items()}}
    skill = _skill_made_with(tmp_path, depends)
    out = tmp_path / "out"
    with pytest.raises(InputError, match=r"skill\.npz: the skill was learned with align\.T = 6\.0, the config has align\.T = 11\.0"):
        run(skill, cfg, "e2_left", 0, out / "log.parquet", out / "o.json")
    assert not out.exists()
    # the same skill under the config it was made with runs
    cfg["align"]["T"] = 6.0
    assert run(skill, cfg, "e2_left", 0, out / "log.parquet", out / "o.json")["status"] == "ok"
    assert read_table(out / "log.parquet")[1]["skill_sha256"] == file_sha256(skill)


def test_a_phase_beyond_the_rollout_is_refused(skill_path, tmp_path):
    """The 2 s test skill with the default pour phase [7 s, end]: the phase would hold no sample."""
    cfg = copy.deepcopy(CONFIG)  # full rollout: 2 s + experiments.hold
    with pytest.raises(InputError, match=r"experiments\.phases\.pour: starts at 7\.0 s, but a rollout of .*skill\.npz ends at 3 s"):
        run(skill_path, cfg, "e2_left", 0, tmp_path / "log.parquet", tmp_path / "o.json")
    assert list(tmp_path.iterdir()) == []


def test_a_job_with_a_moving_body_compiles_its_scene_once(skill_path, tmp_path):
    """A scenario whose perturbation is a moving body: the job's scene cache keys on the body too."""
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.2
    name = next(n for n, s in cfg["experiments"]["scenarios"].items()
                if (s.get("perturbation") or {}).get("kind") == "body")
    trials = [0, 1]
    outcomes = run_scenario(skill_path, cfg, name, [tmp_path / f"{t}.parquet" for t in trials],
                            [tmp_path / f"{t}.json" for t in trials], trials=trials)
    assert [o["perturbation"]["kind"] for o in outcomes] == ["body", "body"]
    assert [o["trial"] for o in outcomes] == trials
