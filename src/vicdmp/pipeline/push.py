"""Rule `push`: the push test's table and figure from the perturbed rollouts and their unperturbed bases."""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Mapping, Sequence

import pandas as pd

from vicdmp import columns as col
from vicdmp.errors import InputError
from vicdmp.fileio import atomic_path, read_table
from vicdmp.report.plots_experiments import stiffness_label
from vicdmp.report.plots_push import plot_push
from vicdmp.report.push import push_metrics, push_table

log = logging.getLogger(__name__)

#: The log columns push_metrics reads of a perturbed rollout and of its base (read_table's ``select``:
#: a fraction of the whole log's decoding).
_PUSHED = ("t", *col.EXTERNAL_FORCE, col.EXTERNAL_WORK, *col.REF_POSITION, *col.POSITION)
_BASE = col.POSITION

_NAME = re.compile(r"(?P<scenario>[^/\\]+)[/\\]trial(?P<trial>\d+)\.(json|parquet)$")


def _key(path) -> tuple[str, int]:
    m = _NAME.search(os.fspath(path))
    if m is None:
        raise InputError(f"{path}: expected a rollout file named <scenario>/trial<N>.json or .parquet")
    return m["scenario"], int(m["trial"])


def run(log_paths: Sequence, outcome_paths: Sequence, params: Mapping, out_csv, out_rollouts_csv, out_figure) -> None:
    """Push metrics per perturbed rollout (against trial N of its base), the table with intervals, the figure.

    ``params``: ``scenarios`` (config experiments.scenarios), ``seed``,
    ``tolerance`` (m, recovery band) and ``confidence`` of the intervals.
    """
    logs = {_key(p): p for p in log_paths}
    outcomes = {}
    for p in outcome_paths:
        with open(p) as fh:
            outcomes[_key(p)] = json.load(fh)
    rows = []
    bases: dict[tuple[str, int], pd.DataFrame] = {}  # a base's log serves each of its perturbed scenarios
    for (name, trial), oc in sorted(outcomes.items()):
        pert = oc.get("perturbation")
        if not pert:
            continue
        base = pert["base"]
        df, _ = read_table(logs[(name, trial)], select=_PUSHED)
        base_oc = outcomes.get((base, trial))
        if (base, trial) in logs and (base, trial) not in bases:
            bases[(base, trial)] = read_table(logs[(base, trial)], select=_BASE)[0]
        base_df = bases.get((base, trial))
        if base_df is None:
            log.warning("push: no unperturbed rollout %s trial %d for %s: deviation and spill are NaN", base, trial, name)
        m = push_metrics(df, base_df, float(pert["onset_s"]), float(params["tolerance"]))
        spill = (base_oc["fraction_in_target"] - oc["fraction_in_target"]) if base_oc else float("nan")
        tank = bool(oc.get("tank", {}).get("enabled", False))
        label = stiffness_label(params["scenarios"][base]["stiffness"]) + (" + tank" if tank else "")
        rows.append({"push": pert["name"], "onset_s": float(pert["onset_s"]), "scenario": name, "base": base, "label": label, "tank": tank,
                     "mode": oc["stiffness_mode"], "trial": trial, "status": oc["status"],
                     "success": bool(oc["success"]) and oc["status"] == "ok",
                     "base_success": bool(base_oc["success"]) if base_oc else None,
                     "spill_due_to_push": spill, "tank_refused": int(oc.get("tank", {}).get("n_refused", 0)), **m})
    if not rows:
        raise InputError("push: no perturbed rollout among the inputs (expected scenarios with a `perturbation`)")
    per = pd.DataFrame(rows)
    table = push_table(rows, seed=int(params["seed"]), confidence=float(params["confidence"]))
    first = per.groupby(["push", "base", "tank"])[["label", "onset_s"]].first().reset_index()
    table = table.merge(first, on=["push", "base", "tank"]).sort_values(["onset_s", "push", "label"])
    with atomic_path(out_rollouts_csv) as tmp:
        per.to_csv(tmp, index=False, float_format="%.6g")
    with atomic_path(out_csv) as tmp:
        table.to_csv(tmp, index=False, float_format="%.4g")
    plot_push(table, out_figure)
    log.info("push: %d perturbed rollouts in %d conditions", len(per), len(table))
