"""The metrics rule checks every rollout it reads: a copied, cut, stale or corrupt file is an error naming it,
and no table is written."""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import pandas as pd
import pytest

from vicdmp.errors import InputError
from vicdmp.fileio import config_sha256, read_table, write_table
from vicdmp.pipeline.metrics import run as metrics_run
from vicdmp.pipeline.simulate import run_scenario
from vicdmp.pipeline.simulate import scenario_view

from conftest import fit_short_skill, config_copy

CONFIG = config_copy()
SCENARIOS = ("e2_left", "e2_middle")


def _config() -> dict:
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.2
    return cfg


@pytest.fixture(scope="module")
def rollouts(skill_path, tmp_path_factory) -> Path:
    """Two short rollouts laid out as the workflow does: rollouts/<scenario>/trial0.{parquet,json}."""
    root = tmp_path_factory.mktemp("rollouts")
    for sc in SCENARIOS:  # the job also writes its trials' metrics rows (rollouts/<scenario>/metrics.json)
        run_scenario(skill_path, _config(), sc, [root / sc / "trial0.parquet"], [root / sc / "trial0.json"],
                     trials=[0], out_rows=root / sc / "metrics.json")
    return root


def _params(cfg: dict) -> dict:
    return {**cfg["experiments"], "joint_damping": cfg["robot"]["damping"], "joint_friction": cfg["robot"]["friction"],
            "timestep": cfg["robot"]["timestep"],
            "scenario_sha256": {s: config_sha256(scenario_view(cfg, s)) for s in SCENARIOS}, "seed": cfg["seed"]}


def _metrics(root: Path, skill: Path, out: Path, cfg: dict | None = None, rows: bool = False) -> None:
    """The metrics rule's tables from the logs read back, or (``rows``) from the jobs' rows as the rule does."""
    logs = [root / s / "trial0.parquet" for s in SCENARIOS]
    outcomes = [root / s / "trial0.json" for s in SCENARIOS]
    metrics_run(logs, outcomes, out / "rollouts.parquet", out / "rollouts.csv", out / "summary.csv",
                out / "damping.csv", _params(cfg or _config()), skill_path=skill, out_sensitivity=out / "sensitivity.csv",
                rows_paths=[root / s / "metrics.json" for s in SCENARIOS] if rows else None)


def _copy(rollouts: Path, tmp_path: Path) -> Path:
    root = tmp_path / "rollouts"
    shutil.copytree(rollouts, root)
    return root


def _nothing_written(out: Path) -> bool:
    return not out.exists() or not any(out.iterdir())


def test_valid_rollouts_give_the_tables(rollouts, skill_path, tmp_path):
    _metrics(rollouts, skill_path, tmp_path / "tables")
    assert sorted(p.name for p in (tmp_path / "tables").iterdir()) == [
        "damping.csv", "rollouts.csv", "rollouts.parquet", "sensitivity.csv", "summary.csv"]


def test_a_log_copied_over_another_scenarios_is_refused(rollouts, skill_path, tmp_path):
    root = _copy(rollouts, tmp_path)
    shutil.copy(root / "e2_middle" / "trial0.parquet", root / "e2_left" / "trial0.parquet")
    with pytest.raises(InputError, match=r"e2_left/trial0\.parquet: scenario is 'e2_middle', expected 'e2_left'"):
        _metrics(root, skill_path, tmp_path / "tables")
    assert _nothing_written(tmp_path / "tables")


def test_a_cut_log_is_refused_by_its_row_count_and_by_its_duration(rollouts, skill_path, tmp_path):
    root = _copy(rollouts, tmp_path)
    path = root / "e2_left" / "trial0.parquet"
    df, meta = read_table(path)
    write_table(df.iloc[:50], path, meta)  # cut, metadata kept
    with pytest.raises(InputError, match=r"trial0\.parquet: row count \(metadata n_rows\) is 50, expected 201"):
        _metrics(root, skill_path, tmp_path / "tables")
    write_table(df.iloc[:50], path, {**meta, "n_rows": 50})  # cut, metadata made to agree
    with pytest.raises(InputError, match=r"trial0\.parquet: a rollout with status ok ends at t = 0\.049 s, expected 0\.2 s"):
        _metrics(root, skill_path, tmp_path / "tables")
    assert _nothing_written(tmp_path / "tables")


def test_a_log_of_another_skill_or_config_is_refused(rollouts, skill_path, tmp_path):
    other = tmp_path / "other_skill.npz"
    fit_short_skill(T=2.5).save(other, {"made_by": "test"})
    with pytest.raises(InputError, match=r"e2_left/trial0\.parquet: skill_sha256 is '[0-9a-f]{64}', expected '[0-9a-f]{64}'"):
        _metrics(rollouts, other, tmp_path / "tables")
    cfg = _config()
    cfg["scene"]["cup"]["radius"] = 0.05  # the rollouts were made with 0.04
    with pytest.raises(InputError, match=r"e2_left/trial0\.parquet: config_sha256 \(of its scenario's config\) is"):
        _metrics(rollouts, skill_path, tmp_path / "tables", cfg)
    assert _nothing_written(tmp_path / "tables")


def test_a_corrupt_or_foreign_outcome_is_refused(rollouts, skill_path, tmp_path):
    root = _copy(rollouts, tmp_path)
    outcome = root / "e2_left" / "trial0.json"
    text = outcome.read_text()
    outcome.write_text(text[: len(text) // 2])
    with pytest.raises(InputError, match=r"e2_left/trial0\.json: not a readable JSON file"):
        _metrics(root, skill_path, tmp_path / "tables")
    shutil.copy(root / "e2_middle" / "trial0.json", outcome)
    with pytest.raises(InputError, match=r"e2_left/trial0\.json: scenario is 'e2_middle', expected 'e2_left'"):
        _metrics(root, skill_path, tmp_path / "tables")
    assert _nothing_written(tmp_path / "tables")


def test_the_jobs_rows_give_the_tables_of_the_logs_read_back(rollouts, skill_path, tmp_path):
    """The rows each simulate job computed with the log in memory are the rows of the logs read back."""
    _metrics(rollouts, skill_path, tmp_path / "logs")
    _metrics(rollouts, skill_path, tmp_path / "rows", rows=True)
    a, b = (read_table(tmp_path / d / "rollouts.parquet")[0] for d in ("logs", "rows"))
    assert len(a) == len(SCENARIOS) and a.shape[1] > 40
    pd.testing.assert_frame_equal(a, b, check_exact=False, rtol=1e-12, atol=0.0)
    for name in ("rollouts.csv", "summary.csv", "damping.csv", "sensitivity.csv"):
        assert (tmp_path / "logs" / name).read_bytes() == (tmp_path / "rows" / name).read_bytes(), name


def test_rows_of_another_skill_config_or_scenario_are_refused(rollouts, skill_path, tmp_path):
    other = tmp_path / "other_skill.npz"
    fit_short_skill(T=2.5).save(other, {"made_by": "test"})
    with pytest.raises(InputError, match=r"e2_left/metrics\.json: skill_sha256 is '[0-9a-f]{64}', expected"):
        _metrics(rollouts, other, tmp_path / "tables", rows=True)
    cfg = _config()
    cfg["scene"]["cup"]["radius"] = 0.05  # the rollouts were made with 0.04
    with pytest.raises(InputError, match=r"e2_left/metrics\.json: config_sha256 \(of its scenario's config\) is"):
        _metrics(rollouts, skill_path, tmp_path / "tables", cfg, rows=True)
    root = _copy(rollouts, tmp_path)
    shutil.copy(root / "e2_middle" / "metrics.json", root / "e2_left" / "metrics.json")  # e2_left's rows are gone
    with pytest.raises(InputError, match=r"e2_left/trial0\.json: no metrics row of e2_left trial 0 among"):
        _metrics(root, skill_path, tmp_path / "tables", rows=True)
    assert _nothing_written(tmp_path / "tables")
