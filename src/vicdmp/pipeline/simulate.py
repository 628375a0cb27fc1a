"""Rule `simulate`: one rollout of a learned skill for one scenario and trial, logged and recorded."""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from vicdmp.control import resolve_controller
from vicdmp.dmp import ExtendedDMP
from vicdmp.errors import InputError
from vicdmp.fileio import atomic_path, config_sha256, file_sha256, write_table
from vicdmp.kinematics import PandaKinematics
from vicdmp.outcome import pour_outcome, pour_parcels
from vicdmp.passivity import damping_profile, kronander_billard
from vicdmp.perturbation import Perturbation
from vicdmp.recording import record_rollout
from vicdmp.rollout import run_episode
from vicdmp.scenario import (
    check_k_limits,
    cup_goal_position,
    k_bounds_from_config,
    payload_stiffness,
    resolve_scenario,
    stiffness_targets,
    trial_scene,
)
from vicdmp.scene import build_model

log = logging.getLogger(__name__)

#: Config sections a rollout depends on besides ``experiments`` (mirrors ``_SIM_SECTIONS`` of
#: workflow/rules/common.smk: the config hash in a log's metadata is over these).
SIM_SECTIONS = ("seed", "robot", "controller", "scene", "recording", "align", "gmr", "dmp")


def scenario_view(config: Mapping, scenario: str) -> dict:
    """The part of ``config`` a rollout of ``scenario`` sees (as common.smk's ``scenario_config``)."""
    exp = {k: v for k, v in config["experiments"].items() if k != "scenarios"}
    scenarios = config["experiments"]["scenarios"]
    exp["scenarios"] = {scenario: scenarios[scenario]}
    base = scenarios[scenario].get("base")
    if base in scenarios:  # a perturbed scenario repeats its base's trials
        exp["scenarios"][base] = scenarios[base]
    if "success" in exp:  # the sensitivity grid is the metrics' business
        exp["success"] = {k: v for k, v in exp["success"].items() if k != "sensitivity"}
    cfg = {k: config[k] for k in SIM_SECTIONS if k in config}
    cfg["experiments"] = exp
    return cfg


def check_skill(skill: ExtendedDMP, skill_path: str | os.PathLike, config: Mapping) -> None:
    """Compare the config values the skill was learned with (its provenance) against ``config``.

    Raises :class:`InputError` naming the skill file, the config key, the skill's
    value and the config's. A skill without recorded dependencies (made by hand)
    is logged as unchecked.
    """
    depends = skill.provenance.get("depends")
    if not isinstance(depends, Mapping):
        log.warning("%s: the skill records no config it was learned with (provenance 'depends'); not checked",
                    skill_path)
        return
    for key, made_with in sorted(depends.items()):
        section, _, name = key.partition(".")
        if not isinstance(config.get(section), Mapping) or name not in config[section]:
            continue  # a config without this key (a rollout by hand with a partial config)
        now = config[section][name]
        if now != made_with:
            raise InputError(
                f"{skill_path}: the skill was learned with {key} = {made_with!r}, the config has {key} = {now!r}; "
                "rerun the learning rules (snakemake) or use the config the skill was made with"
            )


def _check_phases(exp: Mapping, t_end: float, skill_path) -> None:
    """Every phase of experiments.phases must start inside the rollout [0, t_end) s."""
    for name, (a, _b) in dict(exp.get("phases") or {}).items():
        if a is not None and float(a) >= t_end:
            raise InputError(
                f"experiments.phases.{name}: starts at {a} s, but a rollout of {skill_path} ends at {t_end:g} s "
                "(skill duration + experiments.hold); the phase would hold no sample"
            )


def reference_for(skill: ExtendedDMP, config: Mapping, sc) -> tuple[dict, dict]:
    """The DMP reference (t, P, V, Q, Omega, K at the control rate) of a resolved scenario.

    Returns the reference and a dict describing how it was made (goal, stiffness
    start/goal, clamping count) for the log's metadata.
    """
    exp = config["experiments"]
    scene = config["scene"]
    dt = float(config["robot"]["timestep"])
    q_goal = skill.orientation.goal
    p_goal = None
    if sc.goal == "cup":
        ref_bottle = scene["bottles"][exp.get("reference_bottle", "plastic")]
        p_goal = cup_goal_position(
            q_goal, skill.position.goal, scene, sc.bottle, sc.cup, exp.get("reference_cup", "middle"), ref_bottle
        )
    payload_min = payload_stiffness(sc.bottle, scene, float(exp["payload"]["sag_fraction"]))
    check_k_limits(sc.name, sc.stiffness, exp)
    k0, k_goal, constant = stiffness_targets(sc.stiffness, skill.stiffness.y0, skill.stiffness.goal, payload_min)
    ro = skill.rollout(dt=dt, p_goal=p_goal, k0=k0, k_goal=k_goal, k_bounds=k_bounds_from_config(exp),
                       goal_scaling=sc.goal_scaling)
    K = ro.K.copy()
    if constant is not None:
        mask = np.isfinite(constant)
        K[:, mask] = constant[mask]
    reference = {"t": ro.t, "P": ro.P, "V": ro.V, "Q": ro.Q, "Omega": ro.Omega, "K": K}
    max_t = exp.get("max_sim_time")
    if max_t is not None:
        n = min(len(ro.t), int(round(float(max_t) / dt)) + 1)
        reference = {k: v[:n] for k, v in reference.items()}
    made = {
        "p_goal": (skill.position.goal if p_goal is None else p_goal).tolist(),
        "q_goal": np.asarray(q_goal).tolist(),
        "k0": K[0].tolist(),
        "k_goal": K[-1].tolist(),
        "n_clamped": int(ro.n_clamped),
        "goal_scaling": sc.goal_scaling,
        "payload_min_stiffness": payload_min.tolist(),
        "k_rate_max": np.abs(np.diff(K, axis=0)).max(axis=0).__truediv__(dt).tolist(),
    }
    return reference, made


def stability_check(reference: Mapping, controller: Mapping, kin, q_init) -> dict:
    """The Kronander–Billard condition along the commanded stiffness and the damping its rule gives.

    The constant mass per direction is the diagonal of the Cartesian inertia
    ``Λ = (J M⁻¹ Jᵀ)⁻¹`` at the start configuration (the theorem assumes a
    constant inertia; :mod:`vicdmp.passivity`).
    """
    J = kin.jacobian(q_init)
    lam = np.linalg.inv(J @ np.linalg.inv(kin.mass_matrix(q_init)) @ J.T)
    mass = np.diag(lam).copy()
    K = np.asarray(reference["K"], dtype=float)
    D = damping_profile(K, controller["damping"], float(controller.get("zeta", 1.0)), mass)
    r = kronander_billard(np.asarray(reference["t"], float), K, D, mass)
    return {"ok": r["ok"], "n_violations": int(r["n_violations"].sum()),
            "margin_min": float(np.min(r["margin"])), "alpha_lo": r["alpha_lo"].tolist(),
            "alpha_hi": r["alpha_hi"].tolist(), "worst_t": [None if np.isnan(x) else float(x) for x in r["worst_t"]],
            "mass": mass.tolist()}


def run(
    skill_path: str | os.PathLike,
    config: Mapping[str, Any],
    scenario: str,
    trial: int,
    out_log: str | os.PathLike,
    out_outcome: str | os.PathLike,
    out_recording: str | os.PathLike | None = None,
    progress: bool = False,
) -> dict:
    """Roll out ``skill_path`` in ``scenario`` / ``trial``; write the log, the outcome and the recording.

    The rollout never raises for a diverging episode: its status ends up in the
    outcome (``status`` != ``ok``) so the workflow goes on.
    """
    sc = resolve_scenario(config, scenario, trial)
    skill = ExtendedDMP.load(skill_path)
    check_skill(skill, skill_path, config)
    reference, made = reference_for(skill, config, sc)
    exp = config["experiments"]
    if exp.get("max_sim_time") is None:
        _check_phases(exp, float(reference["t"][-1]) + float(exp.get("hold", 0.0)), skill_path)
    provenance = {"skill_sha256": file_sha256(skill_path), "config_sha256": config_sha256(scenario_view(config, scenario))}
    scene = trial_scene(config["scene"], sc)  # the cups where this trial placed them
    pert = sc.perturbation
    obstacle = pert if pert is not None and pert["kind"] == "body" else None
    model = build_model(config["robot"], scene, sc.bottle, obstacle=obstacle)
    kin = PandaKinematics.from_config(config["robot"])
    q_seed = np.asarray(config["robot"]["q_home"], dtype=float)
    q_ik = kin.ik(reference["P"][0], reference["Q"][0], q_seed)
    q_init = np.clip(q_ik + sc.q_init_offset, kin.lower + 1e-3, kin.upper - 1e-3)
    hold = float(exp.get("hold", 0.0)) if exp.get("max_sim_time") is None else 0.0
    noise = {
        "position": sc.position_noise,
        "orientation": sc.orientation_noise,
        "seed": sc.seed,
    }
    controller = resolve_controller({**config["controller"], **sc.controller})
    if "tank" in sc.controller:  # a scenario's tank settings complete the config's
        controller["tank"] = {**config["controller"].get("tank", {}), **sc.controller["tank"]}
    dt = float(model.opt.timestep)
    n_steps = len(reference["t"]) + int(round(hold / dt))
    perturbation = None if pert is None else Perturbation(model, pert, n_steps, dt, reference["P"])
    log_df, status, info = run_episode(
        model, kin, reference, controller, q_init, extra_hold_s=hold, progress=progress,
        measurement_noise=noise, perturbation=perturbation,
    )
    criterion = {k: exp["success"][k] for k in ("spill_tolerance", "contact_force_max")}
    parcels = pour_parcels(log_df, scene, sc.bottle, sc.cup)
    outcome = pour_outcome(log_df, scene, sc.bottle, sc.cup, parcels=parcels, **criterion)
    outcome.update(
        scenario=scenario,
        trial=int(trial),
        experiment=sc.experiment,
        cup=sc.cup,
        bottle=sc.bottle_name,
        bottle_mass=sc.bottle["mass"],
        bottle_com=sc.bottle["com"],
        cups=sc.cups,
        q_init_offset=np.asarray(sc.q_init_offset).tolist(),
        stiffness_mode=sc.stiffness["mode"],
        damping_rule=controller["damping"],
        status=status,
        stop_reason=info.get("stop_reason", ""),
        n_saturated=int(info.get("n_saturated", 0)),
        n_rate_limited=int(info.get("n_rate_limited", 0)),
        n_warnings=int(info.get("n_warnings", 0)),
        wall_time_s=float(info.get("wall_time_s", np.nan)),
        step_cost_s=float(info.get("step_cost_s", np.nan)),
        reference=made,
        **provenance,
        tank={"enabled": bool(controller.get("tank", {}).get("enabled", False)),
              "n_refused": int(info["n_tank_refused"]), "final_j": float(info["tank_final_j"])},
        kronander_billard=stability_check(reference, controller, kin, q_init),
        perturbation=None if pert is None else {
            "name": str(pert["name"]), "kind": pert["kind"], "base": sc.base,
            "onset_s": float(perturbation.i_on * dt), "end_s": float(perturbation.i_off * dt),
            "at": str(pert.get("at", "capsule")), "magnitude_n": float(pert.get("magnitude", np.nan)),
            "speed_m_s": float(pert.get("speed", np.nan)),
        },
    )
    meta = {"scenario": scenario, "trial": int(trial), "status": status, "outcome": outcome, "n_rows": len(log_df),
            **provenance,
            "units": {"t": "s", "p_*": "m", "e_r*": "rad", "k_x..k_z": "N/m", "k_r*": "N*m/rad", "tau*": "N*m"}}
    write_table(log_df, out_log, meta)
    if out_recording is not None:
        record_rollout(out_recording, log_df, model, outcome=outcome, stream=parcels,
                       recording_name=f"{scenario}/trial{trial}", **config.get("recording", {}))
    with atomic_path(out_outcome) as tmp:
        tmp.write_text(json.dumps(outcome, indent=1, sort_keys=True, default=float))
    log.info("%s trial %d: status %s, success %s (%s)", scenario, trial, status, outcome["success"], outcome["reason"])
    return outcome
