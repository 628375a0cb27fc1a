"""Tests of vicdmp.plots_experiments: the E1-E3 figures are written, deterministic, and labelled."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from vicdmp.plots_experiments import plot_e1, plot_e2, plot_e3, stiffness_label

CONFIG = yaml.safe_load((Path(__file__).resolve().parents[1] / "config.yaml").read_text())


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


def test_stiffness_labels():
    assert stiffness_label({"mode": "learned"}) == "learned"
    assert stiffness_label({"mode": "constant", "translation": 200.0, "rotation": 20}) == "trans 200, rot 20"
    assert stiffness_label({"mode": "learned", "translation": 550.0}) == "trans 550, rot learned"
    assert stiffness_label({"mode": "payload"}) == "payload-derived"


def test_figures_are_written_and_deterministic(tmp_path):
    e1 = {"a": {"sweep": "translation", "stiffness": {"mode": "constant", "translation": 200.0, "rotation": 20.0}},
          "b": {"sweep": "rotation", "stiffness": {"mode": "learned", "translation": 550.0}}}
    logs = {"a": [_log(seed=1), _log(seed=2)], "b": [_log(seed=3)]}
    metrics = pd.DataFrame({"cup": ["left", "left", "right"], "mode": ["learned", "payload", "learned"],
                            "success": [True, False, False], "fraction_in_target": [1.0, 0.97, 0.5]})
    for run in (1, 2):
        plot_e1(e1, logs, tmp_path / f"e1_{run}.png", {"reach": [0.0, 1.0], "pour": [2.0, None]})
        plot_e2(CONFIG["scene"], {"left": _log(seed=4), "right": _log(seed=5)}, tmp_path / f"e2_{run}.png")
        plot_e3({"learned": _log(k=400.0), "payload": _log(k=900.0)}, metrics, tmp_path / f"e3_{run}.png")
    for name in ("e1", "e2", "e3"):
        first = (tmp_path / f"{name}_1.png").read_bytes()
        assert first[:8] == b"\x89PNG\r\n\x1a\n" and len(first) > 10_000
        assert first == (tmp_path / f"{name}_2.png").read_bytes(), name
