"""Rule `metrics`: one tidy table of every rollout and the success summary beside the paper."""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence

from vicdmp.fileio import atomic_path, read_table, write_table
from vicdmp.metrics import damping_table, metrics_table, rollout_metrics, sensitivity_table, summary_table

log = logging.getLogger(__name__)


def run(
    log_paths: Sequence[str | os.PathLike],
    outcome_paths: Sequence[str | os.PathLike],
    out_parquet: str | os.PathLike,
    out_csv: str | os.PathLike,
    out_summary: str | os.PathLike,
    out_damping: str | os.PathLike,
    params: Mapping,
    out_sensitivity: str | os.PathLike | None = None,
) -> None:
    """Read every rollout's log and outcome; write the metrics (Parquet, CSV), the summary and the
    damping-rule table (CSV; every rollout grouped by damping rule and bottle).

    ``params``: config ``experiments`` (its ``phases`` {name: [t0, t1 or null]} s) and
    ``joint_damping`` (config ``robot.damping``) for the passivity check, ``seed`` (config
    ``seed``) for the bootstrap intervals of the summary and ``success.sensitivity`` (lists of
    ``spill_tolerance`` and ``contact_force_max``) for ``out_sensitivity``, the success rate of
    every scenario under every pair of thresholds (CSV).
    """
    if len(log_paths) != len(outcome_paths):
        raise ValueError(f"metrics: {len(log_paths)} logs but {len(outcome_paths)} outcomes")
    phases = params["phases"]
    rows = []
    for lp, op in zip(log_paths, outcome_paths):
        with open(op) as fh:
            outcome = json.load(fh)
        df, _ = read_table(lp)
        rows.append(rollout_metrics(df, outcome, phases, params.get("joint_damping")))
    table = metrics_table(rows)
    summary = summary_table(table, seed=int(params["seed"]))
    write_table(table, out_parquet, {"phases": dict(phases), "rows": "one per rollout"})
    with atomic_path(out_csv) as tmp:
        table.to_csv(tmp, index=False, float_format="%.6g")
    with atomic_path(out_summary) as tmp:
        summary.to_csv(tmp, index=False, float_format="%.4g")
    with atomic_path(out_damping) as tmp:
        damping_table(table).to_csv(tmp, index=False, float_format="%.4g")
    if out_sensitivity is not None:
        grid = params["success"]["sensitivity"]
        sens = sensitivity_table(table, grid["spill_tolerance"], grid["contact_force_max"])
        with atomic_path(out_sensitivity) as tmp:
            sens.to_csv(tmp, index=False, float_format="%.4g")
    n_ok = int((table["status"] == "ok").sum())
    log.info("metrics: %d rollouts, %d with status ok, %d successful pours", len(table), n_ok, int(table["success"].sum()))
