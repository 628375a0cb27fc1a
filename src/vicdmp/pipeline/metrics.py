"""Rule `metrics`: one tidy table of every rollout and the success summary beside the paper."""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Mapping, Sequence
from typing import Any

from vicdmp.errors import InputError
from vicdmp.fileio import atomic_path, file_sha256, load_npz, read_json, read_table, write_table
from vicdmp.report.metrics import damping_table, metrics_table, rollout_metrics, sensitivity_table, summary_table

log = logging.getLogger(__name__)

#: printf format of the summary, damping and sensitivity CSVs' floats (the E3 figure's job rounds its
#: summary rows the same way, vicdmp.pipeline.figures_experiments.run_experiment).
TABLE_FLOAT_FORMAT = "%.4g"
_LOG_NAME = re.compile(r"(?P<scenario>[^/\\]+)[/\\]trial(?P<trial>\d+)\.(parquet|json)$")
#: Keys every outcome JSON must hold for the metrics.
_OUTCOME_KEYS = ("scenario", "trial", "status", "success", "reason", "cup", "bottle", "stiffness_mode", "reference")


def _expect(path, field: str, expected: Any, found: Any) -> None:
    if expected != found:
        raise InputError(f"{path}: {field} is {found!r}, expected {expected!r}; the file does not belong here "
                         "(copied, stale or cut short); delete it and rerun its simulate job")


def check_rollout(log_path, log_meta: Mapping, n_rows: int, t_end: float, outcome_path, outcome: Mapping,
                  expected: Mapping[str, Any]) -> None:
    """Check one rollout's log and outcome against what the metrics expect of them.

    The scenario and trial come from the file names (``<scenario>/trial<N>``),
    the config hash of each scenario (``expected['scenario_sha256']``) from the
    workflow, the skill hash from the skill file, and the duration from the
    skill's T, ``experiments.hold`` and ``max_sim_time``. Raises
    :class:`InputError` naming the file, the field, expected and found.
    """
    for path, found_sc, found_tr in ((log_path, log_meta.get("scenario"), log_meta.get("trial")),
                                     (outcome_path, outcome.get("scenario"), outcome.get("trial"))):
        m = _LOG_NAME.search(os.fspath(path))
        if m is not None:
            _expect(path, "scenario", m["scenario"], found_sc)
            _expect(path, "trial", int(m["trial"]), found_tr)
    _expect(outcome_path, "scenario (of its log)", log_meta.get("scenario"), outcome["scenario"])
    _expect(outcome_path, "trial (of its log)", log_meta.get("trial"), outcome["trial"])
    _expect(log_path, "status (of its outcome)", outcome["status"], log_meta.get("status"))
    sha = (expected.get("scenario_sha256") or {}).get(outcome["scenario"])
    for path, meta in ((log_path, log_meta), (outcome_path, outcome)):
        if sha is not None:
            _expect(path, "config_sha256 (of its scenario's config)", sha, meta.get("config_sha256"))
        if expected.get("skill_sha256") is not None:
            _expect(path, "skill_sha256", expected["skill_sha256"], meta.get("skill_sha256"))
    if "n_rows" in log_meta:
        _expect(log_path, "row count (metadata n_rows)", int(log_meta["n_rows"]), n_rows)
    t_expected = expected.get("t_end")
    if t_expected is not None and outcome["status"] == "ok" and abs(t_end - t_expected) > 2.0 * expected["timestep"]:
        raise InputError(f"{log_path}: a rollout with status ok ends at t = {t_end:.4g} s, expected {t_expected:.4g} s "
                         "(skill T + experiments.hold, or max_sim_time); the log is truncated or stale")


def _rollout_row(lp, op, expected: Mapping[str, Any], params: Mapping) -> dict:
    """Check one rollout (:func:`check_rollout`) and compute its row of the metrics table."""
    outcome = read_json(op, keys=_OUTCOME_KEYS)
    df, meta = read_table(lp, columns=("t",))
    t_end = float(df["t"].iloc[-1]) if len(df) else float("nan")
    check_rollout(lp, meta, len(df), t_end, op, outcome, expected)
    return rollout_metrics(df, outcome, params["phases"], params["joint_damping"], params["joint_friction"])


def rollout_rows(log_paths: Sequence, outcome_paths: Sequence, expected: Mapping[str, Any],
                 params: Mapping) -> list[dict]:
    """The metrics rows of every rollout computed from its log read back, in order (the reference the
    simulate jobs' rows are tested against); the first error is an :class:`InputError` naming the file."""
    return [_rollout_row(lp, op, expected, params) for lp, op in zip(log_paths, outcome_paths)]


def rows_from_jobs(rows_paths: Sequence, outcome_paths: Sequence, expected: Mapping[str, Any]) -> list[dict]:
    """The metrics rows the simulate jobs computed (:func:`vicdmp.pipeline.simulate.metrics_row`), one per
    outcome, in order; each checked against its outcome as :func:`_rollout_row` checks a log
    (:func:`check_rollout`, with the job's record of the log: its metadata, row count and last time)."""
    found: dict[tuple[str, int], tuple] = {}
    for rp in rows_paths:
        job = read_json(rp, keys=("scenario", "rollouts"))
        for i, r in enumerate(job["rollouts"]):
            try:
                found[(r["log"]["meta"]["scenario"], int(r["log"]["meta"]["trial"]))] = (rp, r)
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"{rp}: rollout {i} has no log record with scenario and trial ({exc!r}); "
                                 "delete the file and rerun its simulate job") from exc
    rows = []
    for op in outcome_paths:
        outcome = read_json(op, keys=_OUTCOME_KEYS)
        m = _LOG_NAME.search(os.fspath(op))
        key = (m["scenario"], int(m["trial"])) if m is not None else (outcome["scenario"], outcome["trial"])
        if key not in found:
            raise InputError(f"{op}: no metrics row of {key[0]} trial {key[1]} among the simulate jobs' rows "
                             f"({len(rows_paths)} files); rerun its simulate job")
        rp, r = found[key]
        t_end = float("nan") if r["log"]["t_end"] is None else float(r["log"]["t_end"])
        check_rollout(rp, r["log"]["meta"], int(r["log"]["n_rows"]), t_end, op, outcome, expected)
        rows.append(r["row"])
    return rows


def expected_of(params: Mapping, skill_path: str | os.PathLike | None = None) -> dict[str, Any]:
    """What :func:`check_rollout` expects of every rollout: the config hash of each scenario
    (``params['scenario_sha256']``) and the ``timestep``; with ``skill_path`` the skill's hash and the
    duration (the skill's T and ``hold``, or ``max_sim_time``)."""
    expected: dict[str, Any] = {"scenario_sha256": params["scenario_sha256"], "timestep": params["timestep"]}
    if skill_path is not None:
        expected["skill_sha256"] = file_sha256(skill_path)
        T = float(load_npz(skill_path, keys=("T",))["T"])
        max_t = params["max_sim_time"]
        expected["t_end"] = min(T, float(max_t)) if max_t is not None else T + float(params["hold"])
    return expected


def run(
    log_paths: Sequence[str | os.PathLike],
    outcome_paths: Sequence[str | os.PathLike],
    out_parquet: str | os.PathLike,
    out_csv: str | os.PathLike,
    out_summary: str | os.PathLike,
    out_damping: str | os.PathLike,
    params: Mapping,
    skill_path: str | os.PathLike | None = None,
    out_sensitivity: str | os.PathLike | None = None,
    rows_paths: Sequence[str | os.PathLike] | None = None,
) -> None:
    """Read every rollout's log and outcome; write the metrics (Parquet, CSV), the summary and the
    damping-rule table (CSV; every rollout grouped by damping rule and bottle).

    ``params``: config ``experiments`` (its ``phases`` {name: [t0, t1 or null]} s) and
    ``joint_damping`` (config ``robot.damping``) and ``joint_friction`` (``robot.friction``) for the
    passivity check, ``scenario_sha256`` ({scenario: config hash}) and ``timestep`` (s) for
    :func:`check_rollout`, ``seed`` (config ``seed``) for the bootstrap intervals of the summary and
    ``success.sensitivity`` (lists of ``spill_tolerance`` and ``contact_force_max``) for
    ``out_sensitivity``, the success rate of every scenario under every pair of thresholds (CSV).
    With ``skill_path`` every log must come from that skill and last its full duration.
    ``rows_paths``: the simulate jobs' metrics rows (:func:`rows_from_jobs`), read instead of the logs
    (``log_paths`` is then not read; the same table).
    """
    if rows_paths is None and len(log_paths) != len(outcome_paths):
        raise ValueError(f"metrics: {len(log_paths)} logs but {len(outcome_paths)} outcomes")
    phases = params["phases"]
    expected = expected_of(params, skill_path)
    if rows_paths is not None:
        rows = rows_from_jobs(rows_paths, outcome_paths, expected)
    else:
        rows = rollout_rows(log_paths, outcome_paths, expected, params)
    table = metrics_table(rows)
    summary = summary_table(table, seed=int(params["seed"]))
    write_table(table, out_parquet, {"phases": dict(phases), "rows": "one per rollout"})
    with atomic_path(out_csv) as tmp:
        table.to_csv(tmp, index=False, float_format="%.6g")
    with atomic_path(out_summary) as tmp:
        summary.to_csv(tmp, index=False, float_format=TABLE_FLOAT_FORMAT)
    with atomic_path(out_damping) as tmp:
        damping_table(table).to_csv(tmp, index=False, float_format=TABLE_FLOAT_FORMAT)
    if out_sensitivity is not None:
        grid = params["success"]["sensitivity"]
        sens = sensitivity_table(table, grid["spill_tolerance"], grid["contact_force_max"])
        with atomic_path(out_sensitivity) as tmp:
            sens.to_csv(tmp, index=False, float_format=TABLE_FLOAT_FORMAT)
    n_ok = int((table["status"] == "ok").sum())
    log.info("metrics: %d rollouts, %d with status ok, %d successful pours", len(table), n_ok, int(table["success"].sum()))
