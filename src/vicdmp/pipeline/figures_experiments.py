"""Rule `figures_experiments` and its per-experiment jobs: the E1, E2 and E3 figures from the rollout logs and
the metrics.

:func:`run` draws all three from the metrics rule's tables (``rollouts.parquet``, ``summary.csv``); the workflow
runs :func:`run_experiment` instead, one job per figure, from the simulate jobs' metrics rows of that
experiment's scenarios alone, so that each figure is drawn as soon as its own rollouts are done rather than
after the last rollout and the metrics table (the same figures: ``tests/test_workflow.py``).
"""

from __future__ import annotations

import io
import logging
import os
import re
from collections import defaultdict
from collections.abc import Mapping, Sequence

import pandas as pd

from vicdmp import columns as col
from vicdmp.errors import InputError
from vicdmp.fileio import read_table
from vicdmp.report.plots_experiments import plot_e1, plot_e2, plot_e3, plot_none, success_criterion

log = logging.getLogger(__name__)

_LOG_NAME = re.compile(r"(?P<scenario>[^/\\]+)[/\\]trial(?P<trial>\d+)\.parquet$")
#: The metrics columns the figures read.
METRICS_COLUMNS = ("scenario", "experiment", "cup", "mode", "trial", "success", "fraction_in_target",
                   "reach_pos_mean_mm", "pour_pos_mean_mm", "reach_ori_mean_deg", "pour_ori_mean_deg")
#: The summary's keys of a condition of the E3 figure (vicdmp.report.plots_experiments.condition_intervals).
E3_CONDITION = ("goal_scaling", "mode", "cup")
EXPERIMENTS = ("E1", "E2", "E3")


def _by_scenario(log_paths: Sequence[str | os.PathLike]) -> dict[str, dict[int, str]]:
    out: dict[str, dict[int, str]] = defaultdict(dict)
    for p in log_paths:
        m = _LOG_NAME.search(os.fspath(p))
        if m is None:
            raise InputError(f"{p}: expected a rollout log named <scenario>/trial<N>.parquet")
        out[m["scenario"]][int(m["trial"])] = os.fspath(p)
    return out


def _draw(experiment: str, metrics: pd.DataFrame, summary: pd.DataFrame | None, paths: Mapping[str, Mapping[int, str]],
          config: Mapping, out) -> int:
    """Draw the figure of ``experiment`` (E1, E2 or E3) into ``out``; the number of its scenarios drawn."""
    scenarios = config["experiments"]["scenarios"]
    seed = int(config["seed"])
    if "goal_scaling" not in metrics:
        metrics["goal_scaling"] = "goal"
    chosen = {n: s for n, s in scenarios.items() if s["experiment"] == experiment and n in paths}
    first = lambda n: read_table(paths[n][min(paths[n])])[0]  # noqa: E731
    if experiment not in EXPERIMENTS:
        raise ValueError(f"figures: experiment must be one of {EXPERIMENTS}, got {experiment!r}")
    if not chosen:
        plot_none(experiment, out)
    elif experiment == "E1":  # every trial's log: only the pose columns its errors come from (metrics.error_timeseries)
        pose = ("t", *col.REF_POSITION, *col.POSITION, *col.REF_ORIENTATION, *col.ORIENTATION)
        plot_e1(chosen, {n: [read_table(p, select=pose)[0] for _, p in sorted(paths[n].items())] for n in chosen},
                out, config["experiments"]["phases"], metrics=metrics[metrics["scenario"].isin(chosen)], seed=seed,
                bounds=config["stiffness"])
    elif experiment == "E2":
        plot_e2(config["scene"], chosen, {n: first(n) for n in chosen}, out,
                metrics=metrics[metrics["scenario"].isin(chosen)])
    elif experiment == "E3":
        ref_cup = config["experiments"]["reference_cup"]
        drawn: dict[tuple[str, str], str] = {}  # one log per mode and scaling, the reference cup's if there
        for n, s in chosen.items():
            key = (s["stiffness"]["mode"], s["goal_scaling"])
            if key not in drawn or s["cup"] == ref_cup:
                drawn[key] = n
        plot_e3(chosen, {n: first(n) for n in drawn.values()}, metrics[metrics["experiment"] == "E3"], out,
                criterion=success_criterion(config), seed=seed, summary=summary)
    return len(chosen)


def run(metrics_path, log_paths, config: Mapping, out_e1, out_e2, out_e3, summary_path=None) -> None:
    """Draw the three experiment figures from the metrics tables; scenarios are picked by their ``experiment`` key.

    ``config`` is the rule's narrow view (common.smk's ``figure_params``): ``seed``,
    ``scene``, ``experiments`` with the E1-E3 scenarios resolved
    (:func:`vicdmp.config.scenario`) and, for the shades of E1's constants,
    ``stiffness``; ``summary_path`` (summary.csv) supplies interval columns
    where it has them.
    """
    paths = _by_scenario(log_paths)
    metrics, _ = read_table(metrics_path, columns=METRICS_COLUMNS)
    summary = pd.read_csv(summary_path) if summary_path is not None else None
    n = [_draw(e, metrics, summary, paths, config, out) for e, out in zip(EXPERIMENTS, (out_e1, out_e2, out_e3))]
    log.info("figures: E1 %d, E2 %d, E3 %d scenarios", *n)


def run_experiment(experiment: str, rows_paths: Sequence[str | os.PathLike], outcome_paths: Sequence[str | os.PathLike],
                   log_paths: Sequence[str | os.PathLike], config: Mapping, checks: Mapping, out,
                   skill_path: str | os.PathLike | None = None) -> None:
    """Draw the figure of one experiment from the simulate jobs' metrics rows of its scenarios.

    ``rows_paths`` and ``outcome_paths``: the metrics rows (``metrics.json``) and outcomes of the experiment's
    scenarios, checked as the metrics rule checks them (:func:`vicdmp.pipeline.metrics.rows_from_jobs`;
    ``checks``: the metrics rule's ``scenario_sha256``, ``timestep``, ``hold``, ``max_sim_time``, ``seed``,
    with ``skill_path`` the skill every rollout must come from). ``log_paths``: the logs the figure reads
    (E1 every trial's, E2 and E3 each scenario's first). The figure equals :func:`run`'s from the metrics
    rule's tables: the rows as ``rollouts.parquet`` holds them and, for E3, its scenarios' summary rows as
    ``summary.csv`` reads back, beside ``config['conditions']``, the E3 condition keys
    (:data:`E3_CONDITION`) of every other selected scenario: a condition that another experiment's scenario
    shares is one summary row no more, and keeps the interval of its trials, as with the whole summary.
    """
    import pyarrow as pa

    from vicdmp.pipeline.metrics import TABLE_FLOAT_FORMAT, expected_of, rows_from_jobs
    from vicdmp.report.metrics import metrics_table, summary_table

    rows = rows_from_jobs(rows_paths, outcome_paths, expected_of(checks, skill_path))
    if not rows:  # no scenario of this experiment is selected: its figure says so (as run's, from the whole table)
        table = pd.DataFrame({c: [] for c in METRICS_COLUMNS})
    else:
        table = metrics_table(rows)
    # the table as the metrics rule's rollouts.parquet reads back (vicdmp.fileio.write_table)
    metrics = pa.Table.from_pandas(table, preserve_index=False).to_pandas()
    missing = [c for c in METRICS_COLUMNS if c not in metrics]
    if missing:
        raise InputError(f"{rows_paths[0] if rows_paths else 'metrics rows'}: the rows lack columns {missing}")
    summary = None
    if experiment == "E3":
        others = pd.DataFrame([list(c) for c in config.get("conditions", [])], columns=list(E3_CONDITION))
        if rows:
            csv = summary_table(table, seed=int(checks["seed"])).to_csv(index=False, float_format=TABLE_FLOAT_FORMAT)
            own = pd.read_csv(io.StringIO(csv))
            summary = pd.concat([own, others], ignore_index=True) if len(others) else own
        else:
            summary = others
    n = _draw(experiment, metrics, summary, _by_scenario(log_paths), config, out)
    log.info("figure %s: %d scenarios, %d rollouts", experiment, n, len(table))
