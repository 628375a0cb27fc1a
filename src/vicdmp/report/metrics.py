"""Per-rollout metrics and the summary of outcomes, with 95 % intervals, beside the paper's reported ones."""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from vicdmp import columns as col
from vicdmp.report.criterion import pour_success
from vicdmp.quaternion import quat_angle
from vicdmp.report.stats import bootstrap_ci, wilson_interval

__all__ = [
    "passivity",
    "tracking_errors",
    "rollout_metrics",
    "metrics_table",
    "summary_table",
    "sensitivity_table",
    "INTERVAL_METRICS",
    "damping_table",
    "PAPER_OUTCOMES",
    "PAPER_SCENARIOS",
    "paper_outcome",
    "error_timeseries",
]

#: Outcomes the paper reports (METHOD.md §7), keyed by (experiment, stiffness mode).
#: E1 reports tracking errors of successful pours into the cup of its goal (right); E2 pours
#: into the other cups with the generalized pose goal; E3: 1 of 9 pours with the
#: water stiffness succeeded (middle cup only), all with the generalized one.
PAPER_OUTCOMES: dict[tuple[str, str], str] = {
    ("E1", "constant"): "pours succeed (tracking errors compared)",
    ("E1", "learned"): "pours succeed; tracks like 200 N/m for ~4 s, like 550 N/m after",
    ("E2", "learned"): "pours succeed into the left and right cups",
    ("E3", "learned"): "1 of 9 pours succeeded (middle cup only)",
    ("E3", "generalized"): "all pours succeeded",
    ("E3", "payload"): "not in the paper (stiffness goals set by hand there)",
}

#: The scenarios of the default config that are the paper's conditions: name -> (experiment, cup,
#: bottle, stiffness mode). Only these, unchanged and with the paper's goal scaling, get the
#: paper's outcome in the summary; a user's scenario (new name, or a known name with another cup,
#: bottle or mode) never does.
PAPER_SCENARIOS: dict[str, tuple[str, str, str, str]] = {
    **{f"e1_{n}": ("E1", "right", "plastic", m) for n, m in (  # the cup under the authors' E1 goal
        ("trans200", "constant"), ("trans550", "constant"), ("translearn", "learned"),
        ("rot10", "constant"), ("rot20", "constant"), ("rotlearn", "learned"))},
    **{f"e2_{c}": ("E2", c, "plastic", "learned") for c in ("left", "middle", "right")},
    **{f"e3_{c}_{k}": ("E3", c, "glass", m) for c in ("left", "middle", "right")
       for k, m in (("water", "learned"), ("authors", "generalized"), ("payload", "payload"))},
}


def paper_outcome(scenario: str, experiment: str, cup: str, bottle: str, mode: str, goal_scaling: str,
                  stiffness_scaling: str = "goal") -> str:
    """The paper's outcome for one of :data:`PAPER_SCENARIOS` as the paper ran it, else why there is none."""
    if PAPER_SCENARIOS.get(scenario) != (experiment, cup, bottle, mode):
        return "not a scenario of the paper"
    if goal_scaling != "goal":
        return ("not in the paper (DMP forcing terms not rescaled)" if goal_scaling == "none"
                else f"not in the paper (goal scaling {goal_scaling})")
    if stiffness_scaling != "goal":
        return f"not in the paper (stiffness scaling {stiffness_scaling})"
    return PAPER_OUTCOMES.get((experiment, mode), "")


def _columns(log: pd.DataFrame, names) -> np.ndarray:
    """``log[list(names)].to_numpy()`` of a log with one column per array (a stored or read-back log): the
    same (n, k) array in Fortran order, copied column by column (pandas' selection of a list of columns
    costs several times the copies)."""
    arrays = [log[c].to_numpy() for c in names]
    out = np.empty((len(log), len(arrays)), dtype=np.result_type(*arrays), order="F")
    for j, a in enumerate(arrays):
        out[:, j] = a
    return out


def error_timeseries(log: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time (s), position error norm (m) and orientation error angle (rad) of the TRUE pose.

    Computed from the reference and actual pose columns, not from the
    controller's (possibly noisy) error columns.
    """
    t = log["t"].to_numpy()
    dp = _columns(log, col.REF_POSITION) - _columns(log, col.POSITION)
    qr = _columns(log, col.REF_ORIENTATION)
    qa = _columns(log, col.ORIENTATION)
    return t, np.linalg.norm(dp, axis=1), quat_angle(qr, qa)


def tracking_errors(log: pd.DataFrame, phases: Mapping[str, Sequence[float | None]]) -> dict[str, float]:
    """Mean and max position (mm) and orientation (deg) errors in each phase.

    Parameters
    ----------
    log : DataFrame
        A rollout log (:mod:`vicdmp.sim.rollout` columns).
    phases : mapping
        Phase name -> [t_start, t_end] in s (None: open end).

    Returns
    -------
    dict
        ``{phase}_pos_mean_mm``, ``{phase}_pos_max_mm``, ``{phase}_ori_mean_deg``,
        ``{phase}_ori_max_deg``; NaN for a phase the rollout did not reach.
    """
    t, ep, eo = error_timeseries(log)
    out: dict[str, float] = {}
    for name, (a, b) in phases.items():
        sel = (t >= (a if a is not None else -np.inf)) & (t < (b if b is not None else np.inf))
        sel &= np.isfinite(ep) & np.isfinite(eo)
        if not sel.any():
            vals = [np.nan] * 4
        else:
            vals = [1e3 * ep[sel].mean(), 1e3 * ep[sel].max(), np.degrees(eo[sel].mean()), np.degrees(eo[sel].max())]
        for key, v in zip(("pos_mean_mm", "pos_max_mm", "ori_mean_deg", "ori_max_deg"), vals):
            out[f"{name}_{key}"] = float(v)
    return out


def passivity(log: pd.DataFrame, joint_damping: Sequence[float], joint_friction: Mapping | None = None) -> dict[str, float]:
    """Energy a changing stiffness injects, against the energy the joints' friction dissipates.

    With a time-varying stiffness the spring's energy ``V = ½ eᵀ K e`` changes by
    ``½ eᵀ K̇ e`` without any motion: raising K while the error is nonzero injects
    energy (METHOD.md §6). Energy-tank arguments (Ferraguti et al. 2013) keep the
    loop passive while the injected energy stays below what the loop has
    dissipated. Counted as dissipation are the joints' viscous friction
    ``Σ d_j q̇_j²`` and, where the log has it (column ``e_diss``), the controller's
    damping ``ėᵀ D ė``; the initial tank energy the rollout needed is
    ``tank_needed_j = max_t (injected − dissipated)`` (0: passive), and
    ``tank_needed_joint_j`` the same with the joints' friction alone (an upper bound).
    The injected energy is the log's ``e_inj`` (the controller's own ½ eᵀ ΔK e per
    step) where present, else ½ eᵀ K̇ e from the logged e and K.

    Parameters
    ----------
    log : DataFrame
        Rollout log (``t``, ``e_*``, ``k_*``, ``q0..q6``).
    joint_damping : sequence of 7 floats
        config ``robot.damping``, N·m·s/rad.
    joint_friction : mapping, optional
        config ``robot.friction``: its sigmoid ``τ_f(q̇)·q̇`` and dry friction
        ``frictionloss·|q̇|`` are counted as dissipation too (both >= 0).

    Returns
    -------
    dict
        ``energy_injected_j`` (positive part of ∫ ½ eᵀ K̇ e dt), ``energy_dissipated_joint_j``,
        ``energy_dissipated_controller_j`` (NaN without ``e_diss``), ``power_injected_max_w``,
        ``tank_needed_j``, ``tank_needed_joint_j`` (see above), J and W.
    """
    t = log["t"].to_numpy()
    if len(t) < 3:
        return {"energy_injected_j": 0.0, "energy_dissipated_joint_j": 0.0,
                "energy_dissipated_controller_j": 0.0, "power_injected_max_w": 0.0,
                "tank_needed_j": 0.0, "tank_needed_joint_j": 0.0}
    dt = np.diff(t)
    if "e_inj" in log:  # the controller's own bookkeeping: row i+1 holds ½ eᵀ (K_{i+1} − K_i) e
        p_in = np.nan_to_num(log["e_inj"].to_numpy()[1:]) / dt
    else:  # from the logged error and stiffness
        E = _columns(log, col.ERROR)
        K = _columns(log, col.STIFFNESS)
        Em = 0.5 * (E[1:] + E[:-1])
        p_in = 0.5 * np.sum(Em * Em * (np.diff(K, axis=0) / dt[:, None]), axis=1)  # W, per interval
    q = _columns(log, [f"q{i}" for i in range(7)])
    qd = np.diff(q, axis=0) / dt[:, None]
    p_diss = qd**2 @ np.asarray(joint_damping, float)
    if joint_friction:
        from vicdmp.sim.scene import friction_parameters, joint_friction as tau_f

        phi, loss = friction_parameters({"friction": joint_friction})
        p_diss = p_diss + np.sum(tau_f(qd, phi) * qd, axis=1) + np.abs(qd) @ loss
    injected = np.cumsum(np.maximum(p_in, 0.0) * dt)
    dissipated = np.cumsum(p_diss * dt)
    if "e_diss" in log:  # row i: over [t_i, t_i + dt); the interval (i, i+1) of the others
        ctrl = np.cumsum(np.nan_to_num(log["e_diss"].to_numpy()[:-1]))
    else:
        ctrl = np.full_like(dissipated, np.nan)
    return {
        "energy_injected_j": float(injected[-1]),
        "energy_dissipated_joint_j": float(dissipated[-1]),
        "energy_dissipated_controller_j": float(ctrl[-1]),
        "power_injected_max_w": float(np.max(p_in, initial=0.0)),
        "tank_needed_j": float(max(0.0, np.max(injected - dissipated - np.nan_to_num(ctrl)))),
        "tank_needed_joint_j": float(max(0.0, np.max(injected - dissipated))),
    }


def rollout_metrics(log: pd.DataFrame, outcome: Mapping[str, Any], phases: Mapping[str, Sequence],
                    joint_damping: Sequence[float] | None = None, joint_friction: Mapping | None = None) -> dict[str, Any]:
    """One tidy row for a rollout: identity, outcome, tracking errors, torques, contacts, passivity."""
    tau = _columns(log, col.TORQUES)
    row: dict[str, Any] = {
        "scenario": outcome["scenario"],
        "experiment": outcome.get("experiment", ""),
        "cup": outcome["cup"],
        "bottle": outcome["bottle"],
        "mode": outcome["stiffness_mode"],
        "damping": outcome.get("damping_rule", ""),
        "goal_scaling": outcome.get("reference", {}).get("goal_scaling", "goal"),
        "stiffness_scaling": outcome.get("reference", {}).get("stiffness_scaling", "goal"),
        "trial": int(outcome["trial"]),
        "status": outcome["status"],
        "success": bool(outcome["success"]) and outcome["status"] == "ok",
        "reason": outcome["reason"],
        "fraction_in_target": float(outcome.get("fraction_in_target", np.nan)),
        "bottle_mass_kg": float(outcome.get("bottle_mass", np.nan)),
        # Raw numbers of the graded criterion (vicdmp.report.criterion.pour_success), ml, N, s.
        **{key: float(outcome.get(key, np.nan)) for key in
           ("fill_ml", "poured_ml", "landed_ml", "spilled_ml", "peak_contact_force", "contact_duration_s")},
    }
    row.update(tracking_errors(log, phases))
    row.update(
        {
            "peak_torque_nm": float(np.nanmax(np.abs(tau))) if np.isfinite(tau).any() else np.nan,
            "n_saturated": int(outcome.get("n_saturated", 0)),
            "peak_contact_n": float(outcome.get("max_contact_force", 0.0)),
            "k_rate_max_trans": float(max(outcome["reference"]["k_rate_max"][:3])),
            "k_rate_max_rot": float(max(outcome["reference"]["k_rate_max"][3:])),
            "sim_time_s": float(log["t"].iloc[-1]) if len(log) else 0.0,
            "step_cost_us": 1e6 * float(outcome.get("step_cost_s", np.nan)),
        }
    )
    if joint_damping is not None:
        row.update(passivity(log, joint_damping, joint_friction))
    kb = outcome.get("kronander_billard")
    if kb is not None:  # the Kronander–Billard condition along the commanded profile (vicdmp.sim.passivity)
        row.update({"kb_ok": bool(kb["ok"]), "kb_violations": int(kb["n_violations"]),
                    "kb_margin_min": float(kb["margin_min"])})
    tank = outcome.get("tank")
    if tank is not None:
        row.update({"tank_enabled": bool(tank["enabled"]), "tank_refused": int(tank["n_refused"]),
                    "tank_final_j": float(tank["final_j"])})
    return row


def metrics_table(rows: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    """Rows of :func:`rollout_metrics` as a DataFrame sorted by scenario and trial."""
    return pd.DataFrame(list(rows)).sort_values(["experiment", "scenario", "trial"]).reset_index(drop=True)


#: Per-rollout metrics the summary gives a percentile-bootstrap interval of the trials' mean for
#: (columns ``<metric>``, ``<metric>_lo``, ``<metric>_hi``).
INTERVAL_METRICS = ("reach_pos_mean_mm", "pour_pos_mean_mm", "pour_ori_mean_deg", "fraction_in_target", "spilled_ml")


def _bootstrap_seed(seed: int, scenario: str, metric: str) -> int:
    """Seed of one bootstrap, from the config seed, the scenario and the metric (stable across runs)."""
    return int(np.random.SeedSequence([int(seed), zlib.crc32(scenario.encode()), zlib.crc32(metric.encode())])
               .generate_state(1)[0])


def summary_table(metrics: pd.DataFrame, seed: int = 0, confidence: float = 0.95) -> pd.DataFrame:
    """Success rate per experiment × cup × bottle × mode (and damping), beside the paper's outcome.

    ``success_rate_lo`` / ``success_rate_hi``: Wilson score interval of the
    success rate; for each of :data:`INTERVAL_METRICS` the mean over the trials
    and ``<metric>_lo`` / ``<metric>_hi``, its percentile-bootstrap interval
    (2000 resamples of the trials, seeded from ``seed``, the scenario and the
    metric; NaN with fewer than two trials). ``confidence``: of both intervals.
    """
    keys = ["experiment", "cup", "bottle", "mode", "damping", "goal_scaling", "stiffness_scaling", "scenario"]
    g = metrics.groupby(keys, sort=True)
    present = [m for m in INTERVAL_METRICS if m in metrics]
    out = g.agg(
        trials=("success", "size"),
        successes=("success", "sum"),
        statuses_ok=("status", lambda s: int((s == "ok").sum())),
        **{m: (m, "mean") for m in present},
        **({"tank_needed_j": ("tank_needed_j", "max")} if "tank_needed_j" in metrics else {}),
        **({"kb_ok": ("kb_ok", "all")} if "kb_ok" in metrics else {}),
    ).reset_index()
    out["success_rate"] = out["successes"] / out["trials"]
    bounds = [wilson_interval(k, n, confidence) for k, n in zip(out["successes"], out["trials"])]
    out["success_rate_lo"] = [lo for lo, _ in bounds]
    out["success_rate_hi"] = [hi for _, hi in bounds]
    # each scenario's rows (their positions in the table's order: the rows a mask of the scenario selects)
    rows_of = metrics.groupby("scenario", sort=False).indices
    for m in present:
        column = metrics[m].to_numpy()
        cis = [bootstrap_ci(column[rows_of[sc]], _bootstrap_seed(seed, sc, m), confidence) for sc in out["scenario"]]
        out[f"{m}_lo"] = [lo for lo, _ in cis]
        out[f"{m}_hi"] = [hi for _, hi in cis]
    out["paper"] = [paper_outcome(*r) for r in zip(out["scenario"], out["experiment"], out["cup"], out["bottle"],
                                                  out["mode"], out["goal_scaling"], out["stiffness_scaling"])]
    return out


def sensitivity_table(metrics: pd.DataFrame, spill_tolerances: Sequence[float], force_maxima: Sequence[float],
                      confidence: float = 0.95) -> pd.DataFrame:
    """Each scenario's success rate judged again under every pair of thresholds of the criterion.

    Every rollout is re-judged from its raw numbers (``poured_ml``,
    ``spilled_ml``, ``peak_contact_force``) with :func:`vicdmp.report.criterion.pour_success`;
    a rollout whose status is not ``ok`` never succeeds.

    Returns
    -------
    DataFrame
        One row per (scenario, spill_tolerance, contact_force_max): ``experiment``,
        ``scenario``, ``spill_tolerance`` (share), ``contact_force_max`` (N),
        ``trials``, ``successes``, ``success_rate``, ``success_rate_lo``,
        ``success_rate_hi`` (Wilson interval).
    """
    missing = [c for c in ("poured_ml", "spilled_ml", "peak_contact_force", "status") if c not in metrics]
    if missing:
        raise ValueError(f"sensitivity_table: the metrics table lacks columns {missing}")
    ok = (metrics["status"] == "ok").to_numpy()
    poured = metrics["poured_ml"].to_numpy(dtype=float)
    spilled = metrics["spilled_ml"].to_numpy(dtype=float)
    force = metrics["peak_contact_force"].to_numpy(dtype=float)
    # the (experiment, scenario) groups in groupby's order, each as its rows' positions: the same for every pair
    keys = metrics[["experiment", "scenario"]].reset_index(drop=True)
    groups = [(key, grp.index.to_numpy()) for key, grp in keys.groupby(["experiment", "scenario"], sort=True)]
    rows = []
    for tol in spill_tolerances:
        for f_max in force_maxima:
            success = ok & pour_success(poured, spilled, force, float(tol), float(f_max))
            for (exp, sc), at in groups:
                k, n = int(success[at].sum()), len(at)
                lo, hi = wilson_interval(k, n, confidence)
                rows.append({"experiment": exp, "scenario": sc, "spill_tolerance": float(tol),
                             "contact_force_max": float(f_max), "trials": n, "successes": k,
                             "success_rate": k / n, "success_rate_lo": lo, "success_rate_hi": hi})
    return pd.DataFrame(rows).sort_values(["experiment", "scenario", "spill_tolerance", "contact_force_max"],
                                          ignore_index=True)


def damping_table(metrics: pd.DataFrame) -> pd.DataFrame:
    """Stability of each damping rule per bottle: rollouts, how many stayed ok, worst errors and torques."""
    g = metrics.groupby(["damping", "bottle"], sort=True)
    out = g.agg(
        rollouts=("status", "size"),
        status_ok=("status", lambda s: int((s == "ok").sum())),
        diverged=("status", lambda s: int((s != "ok").sum())),
        successes=("success", "sum"),
        reach_pos_max_mm=("reach_pos_max_mm", "max"),
        pour_pos_max_mm=("pour_pos_max_mm", "max"),
        pour_ori_max_deg=("pour_ori_max_deg", "max"),
        peak_torque_nm=("peak_torque_nm", "max"),
        n_saturated=("n_saturated", "sum"),
    ).reset_index()
    out["stable"] = out["diverged"] == 0
    return out
