"""Rule `figures_experiments`: the E1, E2 and E3 figures from the rollout logs and the metrics."""

from __future__ import annotations

import logging
import os
import re
from collections import defaultdict
from collections.abc import Mapping, Sequence

from vicdmp.errors import InputError
from vicdmp.fileio import read_table
from vicdmp.plots_experiments import plot_e1, plot_e2, plot_e3

log = logging.getLogger(__name__)

_LOG_NAME = re.compile(r"(?P<scenario>[^/\\]+)[/\\]trial(?P<trial>\d+)\.parquet$")


def _by_scenario(log_paths: Sequence[str | os.PathLike]) -> dict[str, dict[int, str]]:
    out: dict[str, dict[int, str]] = defaultdict(dict)
    for p in log_paths:
        m = _LOG_NAME.search(os.fspath(p))
        if m is None:
            raise InputError(f"{p}: expected a rollout log named <scenario>/trial<N>.parquet")
        out[m["scenario"]][int(m["trial"])] = os.fspath(p)
    return out


def _e3_label(mode: str, goal_scaling: str) -> str:
    """Legend label of an E3 condition: the stiffness mode, and the DMP goal scaling if not the paper's."""
    return mode if goal_scaling == "goal" else f"{mode}, no goal scaling"


def run(metrics_path, log_paths, config: Mapping, out_e1, out_e2, out_e3) -> None:
    """Draw the three experiment figures; scenarios are picked by their ``experiment`` key."""
    scenarios = config["experiments"]["scenarios"]
    paths = _by_scenario(log_paths)
    metrics, _ = read_table(metrics_path, columns=("scenario", "experiment", "cup", "mode", "trial", "success", "fraction_in_target"))
    of = lambda exp: {n: s for n, s in scenarios.items() if s.get("experiment") == exp and n in paths}  # noqa: E731

    e1 = of("E1")
    plot_e1(e1, {n: [read_table(p)[0] for _, p in sorted(paths[n].items())] for n in e1}, out_e1,
            config["experiments"].get("phases"))

    e2 = of("E2")
    plot_e2(config["scene"], {f"{s['cup']} ({n})": read_table(paths[n][min(paths[n])])[0] for n, s in e2.items()}, out_e2)

    e3 = of("E3")
    ref_cup = config["experiments"].get("reference_cup", "middle")
    profiles = {}
    for n, s in e3.items():
        label = _e3_label(s["stiffness"]["mode"], s.get("goal_scaling", "goal"))
        if label not in profiles or s["cup"] == ref_cup:
            profiles[label] = read_table(paths[n][min(paths[n])])[0]
    rows = metrics[metrics["experiment"] == "E3"].copy()
    if len(rows):
        rows["mode"] = [_e3_label(m, g) for m, g in zip(rows["mode"], rows.get("goal_scaling", ["goal"] * len(rows)))]
    plot_e3(profiles, rows, out_e3)
    log.info("figures: E1 %d, E2 %d, E3 %d scenarios", len(e1), len(e2), len(e3))
