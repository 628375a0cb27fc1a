"""Rule `figures_experiments`: the E1, E2 and E3 figures from the rollout logs and the metrics."""

from __future__ import annotations

import logging
import os
import re
from collections import defaultdict
from collections.abc import Mapping, Sequence

import pandas as pd

from vicdmp import columns as col
from vicdmp.errors import InputError
from vicdmp.fileio import read_table
from vicdmp.report.plots_experiments import plot_e1, plot_e2, plot_e3, success_criterion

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


def run(metrics_path, log_paths, config: Mapping, out_e1, out_e2, out_e3, summary_path=None) -> None:
    """Draw the three experiment figures; scenarios are picked by their ``experiment`` key.

    ``config`` is the rule's narrow view (common.smk's ``figure_params``): ``seed``,
    ``scene``, ``experiments`` with the E1-E3 scenarios resolved
    (:func:`vicdmp.config.scenario`) and, for the shades of E1's constants,
    ``stiffness``; ``summary_path`` (summary.csv) supplies interval columns
    where it has them.
    """
    scenarios = config["experiments"]["scenarios"]
    seed = int(config["seed"])
    paths = _by_scenario(log_paths)
    metrics, _ = read_table(metrics_path, columns=("scenario", "experiment", "cup", "mode", "trial", "success",
                                                   "fraction_in_target", "reach_pos_mean_mm", "pour_pos_mean_mm",
                                                   "reach_ori_mean_deg", "pour_ori_mean_deg"))
    if "goal_scaling" not in metrics:
        metrics["goal_scaling"] = "goal"
    of = lambda exp: {n: s for n, s in scenarios.items() if s["experiment"] == exp and n in paths}  # noqa: E731
    first = lambda n: read_table(paths[n][min(paths[n])])[0]  # noqa: E731

    e1 = of("E1")  # every trial's log: only the pose columns its errors come from (metrics.error_timeseries)
    pose = ("t", *col.REF_POSITION, *col.POSITION, *col.REF_ORIENTATION, *col.ORIENTATION)
    plot_e1(e1, {n: [read_table(p, select=pose)[0] for _, p in sorted(paths[n].items())] for n in e1}, out_e1,
            config["experiments"]["phases"], metrics=metrics[metrics["scenario"].isin(e1)], seed=seed,
            bounds=config["stiffness"])

    e2 = of("E2")
    plot_e2(config["scene"], e2, {n: first(n) for n in e2}, out_e2, metrics=metrics[metrics["scenario"].isin(e2)])

    e3 = of("E3")
    ref_cup = config["experiments"]["reference_cup"]
    chosen: dict[tuple[str, str], str] = {}  # one log per mode and scaling, the reference cup's if there
    for n, s in e3.items():
        key = (s["stiffness"]["mode"], s["goal_scaling"])
        if key not in chosen or s["cup"] == ref_cup:
            chosen[key] = n
    plot_e3(e3, {n: first(n) for n in chosen.values()}, metrics[metrics["experiment"] == "E3"], out_e3,
            criterion=success_criterion(config), seed=seed,
            summary=pd.read_csv(summary_path) if summary_path is not None else None)
    log.info("figures: E1 %d, E2 %d, E3 %d scenarios", len(e1), len(e2), len(e3))
