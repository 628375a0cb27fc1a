"""The vicdmp command line: a user's mistake is one line on stderr and exit status 2, never a traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: What the installed ``vicdmp`` console script runs.
_CONSOLE_SCRIPT = "import sys; from vicdmp.cli import main; sys.exit(main())"


def _vicdmp(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-c", _CONSOLE_SCRIPT, *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=120)


@pytest.mark.parametrize("case", ["config_is_readme", "missing_skill", "truncated_skill", "empty_skill"])
def test_bad_input_exits_2_with_one_line(case, skill_path, tmp_path):
    config, skill = REPO / "config.yaml", skill_path
    if case == "config_is_readme":
        config = REPO / "README.md"
    elif case == "missing_skill":
        skill = tmp_path / "no_such_skill.npz"
    else:
        skill = tmp_path / "skill.npz"
        raw = skill_path.read_bytes()
        skill.write_bytes(raw[: len(raw) // 3] if case == "truncated_skill" else b"")
    proc = _vicdmp("simulate", "--config", str(config), "--skill", str(skill), "--scenario", "e2_left",
                   "--out", str(tmp_path / "out"), "--no-recording", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    named = config if case == "config_is_readme" else skill
    assert str(named) in lines[0] and "ERROR" in lines[0]
    assert "allow_pickle" not in proc.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_export_refuses_a_skill_learned_with_another_config(tmp_path, capsys):
    from conftest import fit_short_skill

    from vicdmp import cli

    skill = tmp_path / "skill.npz"
    fit_short_skill().save(skill, {"depends": {"align.T": 6.0}})
    out = tmp_path / "reference.csv"
    code = cli.main(["export", "--config", str(REPO / "config.yaml"), "--skill", str(skill), "--scenario", "e2_left",
                     "--out", str(out)])
    assert code == 2
    assert "learned with align.T = 6.0, the config has align.T = 11.0" in capsys.readouterr().err
    assert not out.exists()


def _short_config(tmp_path: Path, max_sim_time: float = 0.2) -> Path:
    import yaml

    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    cfg["experiments"]["max_sim_time"] = max_sim_time
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def test_simulate_writes_log_outcome_and_recording_and_exits_0_when_ok(skill_path, tmp_path):
    import json

    import pandas as pd

    from vicdmp import cli
    from vicdmp.report.recording import read_back

    out = tmp_path / "out"
    code = cli.main(["simulate", "--config", str(_short_config(tmp_path)), "--skill", str(skill_path),
                     "--scenario", "e2_left", "--trial", "1", "--out", str(out)])
    stem = out / "e2_left_trial1"
    outcome = json.loads(stem.with_suffix(".json").read_text())
    assert outcome["status"] == "ok" and code == 0
    log = pd.read_parquet(stem.with_suffix(".parquet"))
    assert log["t"].iloc[-1] == pytest.approx(0.2, abs=0.01)
    rec = read_back(stem.with_suffix(".rrd"))
    times = [v["sim_time"] for k, v in rec.items() if not k.startswith("_") and v.get("sim_time") is not None]
    assert times and max(float(t.max()) for t in times) <= log["t"].iloc[-1] + 1e-9


def test_simulate_exits_1_when_the_rollout_status_is_not_ok(skill_path, tmp_path, monkeypatch):
    from vicdmp import cli
    from vicdmp.pipeline import simulate

    calls = []

    def diverged(*args, **kwargs):
        calls.append(args)
        return {"status": "diverged", "success": False, "reason": "joint velocity not finite"}

    monkeypatch.setattr(simulate, "run", diverged)
    code = cli.main(["simulate", "--config", str(REPO / "config.yaml"), "--skill", str(skill_path),
                     "--scenario", "e2_left", "--out", str(tmp_path), "--no-recording"])
    assert code == 1 and len(calls) == 1
    assert calls[0][-1] is None  # --no-recording: no .rrd path handed on


@pytest.mark.parametrize("command", ["generate-demos", "simulate", "replay", "export"])
def test_every_command_refuses_a_misspelt_config_key_naming_it(command, skill_path, tmp_path, capsys):
    """Each command goes through vicdmp.config: a typo is exit 2 naming the key and its nearest valid one."""
    import yaml

    from vicdmp import cli

    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    cfg["stiffness"]["variante"] = cfg["stiffness"].pop("variant")
    config = tmp_path / "typo.yaml"
    config.write_text(yaml.safe_dump(cfg, sort_keys=False))
    out = tmp_path / "out"
    args = {
        "generate-demos": ["--out", str(out)],
        "simulate": ["--skill", str(skill_path), "--scenario", "e2_left", "--out", str(out)],
        "replay": ["--reference", str(tmp_path / "ref.csv"), "--bottle", "plastic", "--out", str(out)],
        "export": ["--skill", str(skill_path), "--scenario", "e2_left", "--out", str(out / "ref.csv")],
    }[command]
    assert cli.main([command, "--config", str(config), *args]) == 2
    err = capsys.readouterr().err
    assert f"--config: {config}: invalid config" in err
    assert "stiffness.variante: unknown key; did you mean stiffness.variant?" in err
    assert not out.exists()
