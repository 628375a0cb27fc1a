r"""The success criterion of a pour: where the liquid landed and what the bottle touched.

A pour succeeds (:func:`pour_success`) when (1) liquid left at all, (2) at
most ``spill_tolerance`` of the poured volume landed outside the target cup's
opening, and (3) no bottle–cup or bottle–table contact force in the log exceeds
``contact_force_max`` N (config ``experiments.success``). The outcome also
keeps the raw numbers (spilled and landed ml, peak contact force, contact
duration) so that the metrics can judge the rollouts again under other
thresholds. Nothing here is tuned: the opening radius, rim height, pour angle,
lever and mouth come from the config geometry.

The liquid itself (the stream, its parcels and volumes) is :mod:`vicdmp.sim.pour`;
a rollout computes its parcels once and hands them to :func:`pour_outcome` (and to
the recording).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import pandas as pd

from vicdmp.errors import InputError
from vicdmp.sim.pour import Parcels, cup_geometry

__all__ = ["pour_success", "pour_outcome", "contact_columns"]


def pour_success(poured, spilled, peak_force, spill_tolerance: float, contact_force_max: float):
    """The graded success criterion: liquid left, at most ``spill_tolerance`` of it outside the
    target cup, and no bottle–cup or bottle–table contact force above ``contact_force_max``.

    Parameters
    ----------
    poured, spilled : float or ndarray
        Poured volume and the part of it that landed outside the target cup (any one unit).
    peak_force : float or ndarray
        Largest bottle–cup or bottle–table contact force of the rollout, N.
    spill_tolerance : float
        Largest spilled share of the poured volume that still counts as a success, in [0, 1).
    contact_force_max : float
        Largest contact force that still counts as a success, N (0: any touch fails).

    Returns
    -------
    bool or ndarray of bool
    """
    if not 0.0 <= float(spill_tolerance) < 1.0:
        raise InputError(f"config experiments.success.spill_tolerance: expected in [0, 1), got {spill_tolerance!r}")
    if not float(contact_force_max) >= 0.0:
        raise InputError(f"config experiments.success.contact_force_max: expected >= 0 N, got {contact_force_max!r}")
    poured = np.asarray(poured, dtype=float)
    spilled = np.asarray(spilled, dtype=float)
    ok = (poured > 0.0) & (spilled <= spill_tolerance * poured) & (np.asarray(peak_force, float) <= contact_force_max)
    return bool(ok) if ok.ndim == 0 else ok


def contact_columns(columns) -> dict[str, list[str]]:
    """Find the contact-force columns of a rollout log by name.

    A column is a contact column when its name contains ``force`` or
    ``contact`` or starts with ``f_``; it belongs to ``cup`` or ``table`` when its name contains that
    word, and to ``total`` otherwise. The rollout log (:mod:`vicdmp.sim.rollout`)
    has ``f_contact`` (total), ``f_cup`` and ``f_table``.

    Returns
    -------
    dict with keys ``"cup"``, ``"table"``, ``"total"``, each a list of column names.
    """
    out: dict[str, list[str]] = {"cup": [], "table": [], "total": []}
    for c in columns:
        name = str(c).lower()
        if not ("force" in name or "contact" in name or name.startswith("f_")):
            continue
        if "cup" in name:
            out["cup"].append(c)
        elif "table" in name:
            out["table"].append(c)
        else:
            out["total"].append(c)
    return out


def _shares(frac: Mapping[str, float]) -> str:
    """Where the parcels landed, largest share first: "fell 77 % into no cup, 23 % into cup 'middle'"."""
    parts = [(f, f"cup {name!r}") for name, f in frac.items() if f > 0.0]
    rest = 1.0 - sum(frac.values())
    if rest > 1e-12:
        parts.append((rest, "no cup"))
    parts.sort(key=lambda p: -p[0])
    text = [f"{100 * f:.3g} % into {where}" for f, where in parts]
    return "fell " + ", ".join(text) if text else "no liquid landed"


def pour_outcome(log_df: pd.DataFrame, parcels: Parcels, scene_cfg: Mapping[str, Any], bottle_cfg: Mapping[str, Any],
                 *, spill_tolerance: float, contact_force_max: float) -> dict[str, Any]:
    """Judge a pour: did at most ``spill_tolerance`` of the liquid miss the target cup, and the bottle
    touch nothing harder than ``contact_force_max``?

    Parameters
    ----------
    log_df : DataFrame
        Rollout log with ``t`` (s) and contact-force columns (names containing
        ``cup`` / ``table`` and ``force`` or an ``f_`` prefix, see
        :func:`contact_columns`), N.
    parcels : Parcels
        The rollout's liquid (:func:`vicdmp.sim.pour.pour_parcels` of this log);
        its ``target`` is the cup judged.
    scene_cfg, bottle_cfg
        As in :func:`vicdmp.sim.pour.pour_parcels` (the trial's scene and bottle).
    spill_tolerance, contact_force_max
        The criterion of :func:`pour_success` (config ``experiments.success``).

    Returns
    -------
    dict
        JSON-serialisable: ``success`` (bool), ``reason`` (str), ``target_cup``,
        ``n_parcels``, ``n_in_target``; volumes in ml: ``fill_ml``,
        ``poured_ml``, ``landed_ml`` (in the target cup), ``spilled_ml``
        (poured, landed outside the target), ``remaining_ml``,
        ``volume_per_cup_ml`` ({cup: ml}); ``fraction_in_target`` (by volume,
        of the poured), ``parcel_fraction_in_target`` (by parcel count, i.e. of
        the pouring time), ``fraction_per_cup`` ({cup: volume fraction}),
        ``landed_cup`` (cup that got most of the liquid, or None),
        ``first_pour_t`` / ``last_pour_t`` (s or None), ``pour_duration`` (s),
        ``max_tilt_deg``, ``pour_angle_deg``, ``exit_speed_max`` (m/s),
        ``min_landing_distance`` (m, landing point to target centre, None
        without pour), ``mean_landing_offset`` ([dx, dy] m, volume-weighted),
        ``opening_radius`` (m), ``rim_height`` (m), ``touched_cup``,
        ``touched_table`` (bool), ``max_contact_force``, ``max_cup_force``,
        ``max_table_force``, ``peak_contact_force`` (the larger of cup and
        table, N), ``contact_duration_s`` (time with a bottle–cup or
        bottle–table force > 0, s), ``spill_tolerance``, ``contact_force_max``.
    """
    cup_name = parcels.target
    cups, r_open, height = cup_geometry(scene_cfg)
    cols = contact_columns(log_df.columns)
    if not cols["cup"] or not cols["table"]:
        raise InputError(
            "log: expected contact-force columns naming 'cup' and 'table' (e.g. f_bottle_cup, f_bottle_table); "
            f"got columns {list(log_df.columns)}"
        )

    def _abs(names: list[str]) -> np.ndarray:
        # the row-wise largest |force| (NaN ignored, 0 where none): the columns in turn, no copy of them
        # as a block (pandas' selection of a list of columns costs several times the arithmetic)
        out = np.zeros(len(log_df))
        for name in names:
            np.fmax(out, np.abs(log_df[name].to_numpy(dtype=float)), out=out)
        return out

    f_cup_t, f_table_t = _abs(cols["cup"]), _abs(cols["table"])
    f_cup, f_table = float(f_cup_t.max(initial=0.0)), float(f_table_t.max(initial=0.0))
    f_total = max(float(_abs(cols["total"]).max(initial=0.0)), f_cup, f_table)
    touched_cup, touched_table = f_cup > 0.0, f_table > 0.0
    peak_force = max(f_cup, f_table)
    t_log = log_df["t"].to_numpy(dtype=float)
    dt_log = np.append(np.diff(t_log), np.diff(t_log)[-1])
    contact_duration = float(dt_log[(f_cup_t > 0.0) | (f_table_t > 0.0)].sum())

    n = parcels.n
    pour_angle_deg = float(bottle_cfg["pour_angle_deg"])
    max_tilt_deg = float(np.rad2deg(parcels.tilt.max()))
    target = cups[cup_name]
    vol = parcels.volume
    poured = float(vol.sum())
    per_cup = {name: float(vol[mask].sum()) for name, mask in parcels.in_cup.items()}
    landed = per_cup[cup_name]
    spilled = float(vol[~parcels.in_cup[cup_name]].sum())
    frac = {name: (v / poured if poured > 0.0 else 0.0) for name, v in per_cup.items()}
    n_in = int(parcels.in_cup[cup_name].sum())
    landed_cup = max(frac, key=frac.get) if n and max(frac.values()) > 0.0 else None
    if n:
        d = np.linalg.norm(parcels.landing[:, :2] - target[:2], axis=1)
        min_d = float(d.min())
        mean_offset = np.average(parcels.landing[:, :2] - target[:2], axis=0, weights=vol).tolist()
    else:
        min_d, mean_offset = None, None

    success = pour_success(poured, spilled, peak_force, spill_tolerance, contact_force_max)
    reasons = []
    if n == 0:
        reasons.append(f"no pour: the liquid never rose above the mouth (max tilt {max_tilt_deg:.1f} deg, "
                       f"pour angle {pour_angle_deg:g} deg at the nominal fill)")
    elif spilled > spill_tolerance * poured:
        reasons.append(
            f"{1e6 * spilled:.1f} of {1e6 * poured:.1f} ml ({100 * spilled / poured:.2f} %, tolerance "
            f"{100 * spill_tolerance:g} %) missed cup {cup_name!r} (nearest landing {1e3 * min_d:.1f} mm from its "
            f"centre, opening radius {1e3 * r_open:.1f} mm; {_shares(frac)})"
        )
    if f_cup > contact_force_max:
        reasons.append(f"bottle touched a cup (max force {f_cup:.3g} N > {contact_force_max:g} N)")
    if f_table > contact_force_max:
        reasons.append(f"bottle touched the table (max force {f_table:.3g} N > {contact_force_max:g} N)")
    if success:
        reason = (f"{1e6 * landed:.1f} of {1e6 * poured:.1f} ml landed in cup {cup_name!r} "
                  f"({100 * spilled / poured:.2f} % spilled, peak contact force {peak_force:.3g} N)")
    else:
        reason = "; ".join(reasons)

    return {
        "success": bool(success),
        "reason": reason,
        "target_cup": cup_name,
        "n_parcels": n,
        "n_in_target": n_in,
        "fill_ml": 1e6 * parcels.fill,
        "poured_ml": 1e6 * poured,
        "landed_ml": 1e6 * landed,
        "spilled_ml": 1e6 * spilled,
        "remaining_ml": 1e6 * (parcels.fill - poured),
        "volume_per_cup_ml": {name: 1e6 * v for name, v in per_cup.items()},
        "fraction_in_target": float(landed / poured) if poured > 0.0 else 0.0,
        "parcel_fraction_in_target": float(n_in / n) if n else 0.0,
        "fraction_per_cup": frac,
        "landed_cup": landed_cup,
        "first_pour_t": float(parcels.t0[0]) if n else None,
        "last_pour_t": float(parcels.t0[-1]) if n else None,
        "pour_duration": float(parcels.t0[-1] - parcels.t0[0]) if n else 0.0,
        "max_tilt_deg": max_tilt_deg,
        "pour_angle_deg": pour_angle_deg,
        "exit_speed_max": float(parcels.v_exit.max()) if n else 0.0,
        "min_landing_distance": min_d,
        "mean_landing_offset": mean_offset,
        "opening_radius": float(r_open),
        "rim_height": float(target[2] + height),
        "touched_cup": bool(touched_cup),
        "touched_table": bool(touched_table),
        "max_contact_force": f_total,
        "max_cup_force": f_cup,
        "max_table_force": f_table,
        "peak_contact_force": peak_force,
        "contact_duration_s": contact_duration,
        "spill_tolerance": float(spill_tolerance),
        "contact_force_max": float(contact_force_max),
    }


