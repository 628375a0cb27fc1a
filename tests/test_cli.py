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
