"""Rule `simulate`: the rollouts of one scenario (all its trials in one process), logged and recorded.

One job per scenario pays the imports, the numba cache load and the skill load
once for all its trials; each trial still has its own log, outcome and (for the
recorded trials, see config ``experiments.record_all_trials``) recording, so a change to
one scenario reruns only its own job. The scene is compiled once per bottle
geometry and job; trials whose reference inputs coincide (goal pose, stiffness
start / goal) share one DMP rollout (with the cup goal the pose follows each
trial's bottle centre of mass, so there every trial has its own).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vicdmp.columns import LOG_UNITS
from vicdmp.config import SIM_SECTIONS, Controller, scenario_view  # noqa: F401 (both part of this module's API)
from vicdmp.learn.dmp import ExtendedDMP
from vicdmp.errors import InputError
from vicdmp.fileio import atomic_path, config_sha256, file_sha256, write_table
from vicdmp.sim.kinematics import PandaKinematics
from vicdmp.report.criterion import pour_outcome
from vicdmp.report.metrics import rollout_metrics
from vicdmp.sim.pour import pour_parcels
from vicdmp.sim.passivity import damping_profile, kronander_billard
from vicdmp.sim.perturbation import Perturbation
from vicdmp.sim.rollout import episode_summary, run_episode
from vicdmp.sim.scenario import reference_for, resolve_scenario, trial_scene
from vicdmp.sim.scene import build_model, place_cups, set_bottle_mass

log = logging.getLogger(__name__)

#: Log columns written in float64 whatever ``experiments.log_dtype`` says (time is a key for joins).
_FLOAT64_COLUMNS = ("t",)

#: The bottle fields the compiled scene depends on besides mass and centre of mass (set in place):
#: those :func:`vicdmp.sim.scene.build_model` reads (its fill and capacity are the pour model's).
_BOTTLE_GEOMETRY = ("length", "radius", "mouth")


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
    for name, (a, _b) in exp["phases"].items():
        if a is not None and float(a) >= t_end:
            raise InputError(
                f"experiments.phases.{name}: starts at {a} s, but a rollout of {skill_path} ends at {t_end:g} s "
                "(skill duration + experiments.hold); the phase would hold no sample"
            )


def stability_check(reference: Mapping, controller: Controller, kin, q_init) -> dict:
    """The Kronander–Billard condition along the commanded stiffness and the damping its rule gives.

    The constant mass per direction is the diagonal of the Cartesian inertia
    ``Λ = (J M⁻¹ Jᵀ)⁻¹`` at the start configuration (the theorem assumes a
    constant inertia; :mod:`vicdmp.sim.passivity`).
    """
    J = kin.jacobian(q_init)
    lam = np.linalg.inv(J @ np.linalg.inv(kin.mass_matrix(q_init)) @ J.T)
    mass = np.diag(lam).copy()
    K = np.asarray(reference["K"], dtype=float)
    D = damping_profile(K, controller.damping, float(controller.zeta), mass)
    r = kronander_billard(np.asarray(reference["t"], float), K, D, mass)
    return {"ok": r["ok"], "n_violations": int(r["n_violations"].sum()),
            "margin_min": float(np.min(r["margin"])), "alpha_lo": r["alpha_lo"].tolist(),
            "alpha_hi": r["alpha_hi"].tolist(), "worst_t": [None if np.isnan(x) else float(x) for x in r["worst_t"]],
            "mass": mass.tolist()}


def _memoised(rollout):
    """``rollout`` (a DMP's, a pure function of its arguments) computed once per distinct arguments;
    each call gets its own copies of the arrays."""
    done: dict = {}

    def key(a):
        return ("array", a.dtype.str, a.shape, a.tobytes()) if isinstance(a, np.ndarray) else a

    def call(*args, **kwargs):
        k = (tuple(key(a) for a in args), tuple(sorted((n, key(v)) for n, v in kwargs.items())))
        if k not in done:
            done[k] = rollout(*args, **kwargs)
        return tuple(np.array(a, copy=True) for a in done[k])

    return call


class _Job:
    """What the trials of one job share: the config, the skill, the controller's kinematics, the references."""

    def __init__(self, skill_path: str | os.PathLike, config: Mapping[str, Any]):
        self.config = config
        self.skill_path = skill_path
        self.skill = ExtendedDMP.load(skill_path)
        check_skill(self.skill, skill_path, config)
        # The trials of a cup-goal scenario differ in the goal position only (it follows each trial's bottle):
        # the orientation and stiffness DMPs of their references are the same rollouts, made once per job.
        for dmp in (self.skill.orientation, self.skill.stiffness):
            dmp.rollout = _memoised(dmp.rollout)
        self.skill_sha256 = file_sha256(skill_path)
        self._config_sha256: dict = {}
        self.kin = PandaKinematics.from_config(config["robot"], config["scene"]["gravity"])
        self.references: dict = {}
        self._ik: dict = {}  # (start pose, seed) -> joint configuration (:meth:`ik`)
        self._models: dict = {}
        self._data: tuple | None = None  # (model, its mjData) for the episodes
        dtype = config["experiments"]["log_dtype"]
        if dtype not in ("float32", "float64"):
            raise ValueError(f"experiments.log_dtype: expected 'float32' or 'float64', got {dtype!r}")
        self.compact = dtype == "float32"
        self.rows: list | None = None  # the trials' metrics rows, when the job writes them (run_scenario's out_rows)

    def config_sha256(self, scenario: str) -> str:
        """Hash of the config a rollout of ``scenario`` sees (:func:`scenario_view`)."""
        if scenario not in self._config_sha256:
            self._config_sha256[scenario] = config_sha256(scenario_view(self.config, scenario))
        return self._config_sha256[scenario]

    def ik(self, p, quat, q_seed) -> np.ndarray:
        """``kin.ik(p, quat, q_seed)`` once per distinct pose and seed, a copy for each call: the references
        of a job's trials start at the skill's start pose whatever their goal (a DMP starts at its start),
        so a job mostly solves one IK. The solution is a function of the arguments alone (the kinematics'
        pinocchio data is a workspace each iteration overwrites)."""
        key = tuple((a.shape, a.tobytes()) for a in (np.asarray(x, dtype=float) for x in (p, quat, q_seed)))
        q = self._ik.get(key)
        if q is None:
            q = self._ik[key] = self.kin.ik(p, quat, q_seed)
        return q.copy()

    def model_for(self, scene: Mapping, bottle: Mapping, obstacle: Mapping | None = None) -> Any:
        """The trial's scene (its cups) with its bottle: compiled once per scene and bottle geometry,
        then the bottle's mass and centre of mass set in place (:func:`vicdmp.sim.scene.set_bottle_mass`)
        and free cups moved to the trial's positions (:func:`vicdmp.sim.scene.place_cups`), each equal
        to a fresh build. Static cups are part of the world body: trials that move them each compile their own."""
        free = bool(scene["cup"]["free"])
        shape = {**scene, "cups": sorted(scene["cups"])} if free else scene  # free cups: positions set in place
        geometry = {k: bottle[k] for k in _BOTTLE_GEOMETRY if k in bottle}  # the liquid is not in the model
        key = json.dumps([shape, geometry, obstacle],
                         sort_keys=True, default=lambda o: np.asarray(o, dtype=float).tolist())
        model = self._models.get(key)
        if model is None:
            self._models.clear()  # one scene at a time: a job whose trials move the cups keeps no stale models
            model = self._models[key] = build_model(self.config["robot"], scene, bottle, obstacle=obstacle)
        else:
            if free:
                place_cups(model, scene, set_const=False)  # set_bottle_mass's mj_setConst covers both
            set_bottle_mass(model, bottle, self.data_for(model))  # in the episodes' mjData (each resets it)
        return model

    def data_for(self, model: Any) -> Any:
        """The episodes' mjData of ``model``: one per compiled scene and job, which each episode resets
        (``mj_resetData``, the state of a fresh one: tests/test_pipeline_simulate.py compares the trials
        of a job with each run alone). A fresh mjData allocates MuJoCo's arena and buffer anew, its pages
        faulted in again every trial."""
        if self._data is None or self._data[0] is not model:
            import mujoco

            self._data = (model, mujoco.MjData(model))
        return self._data[1]


def run_scenario(
    skill_path: str | os.PathLike,
    config: Mapping[str, Any],
    scenario: str,
    out_logs: Sequence[str | os.PathLike],
    out_outcomes: Sequence[str | os.PathLike],
    out_recordings: Mapping[int, str | os.PathLike] | None = None,
    trials: Sequence[int] | None = None,
    progress: bool = False,
    out_rows: str | os.PathLike | None = None,
) -> list[dict]:
    """Roll out ``skill_path`` in every trial of ``scenario``; write each trial's log, outcome and recording.

    Parameters
    ----------
    out_logs, out_outcomes : sequence of paths
        One per trial, in the order of ``trials``.
    out_recordings : mapping trial -> path, optional
        The trials to record (the rule: the first, or all with ``experiments.record_all_trials``); the others get none.
    trials : sequence of int, optional
        Default ``range(experiments.trials)``.
    out_rows : path, optional
        JSON of every trial's row of the metrics table (:func:`metrics_row`, computed here where the log
        is in memory, so that the metrics rule reads no log) and what the metrics rule checks of its log
        (``log``: its metadata, row count, last time): ``{"scenario", "rollouts": [{"row", "log"}, ...]}``.

    Returns the outcomes in the order of ``trials``; each equals what :func:`run`
    returns for that trial alone.
    """
    trials = list(range(int(config["experiments"]["trials"]))) if trials is None else [int(t) for t in trials]
    if not (len(out_logs) == len(out_outcomes) == len(trials)):
        raise ValueError(f"simulate {scenario}: {len(trials)} trials but {len(out_logs)} log and "
                         f"{len(out_outcomes)} outcome paths")
    recordings = dict(out_recordings or {})
    unknown = sorted(set(recordings) - set(trials))
    if unknown:
        raise ValueError(f"simulate {scenario}: recordings asked for trials {unknown} not among {trials}")
    job = _Job(skill_path, config)
    if out_rows is not None:
        job.rows = []
    outcomes = [_run_trial(job, scenario, trial, lp, op, recordings.get(trial), progress)
                for trial, lp, op in zip(trials, out_logs, out_outcomes)]
    if out_rows is not None:
        with atomic_path(out_rows) as tmp:
            tmp.write_text(json.dumps({"scenario": scenario, "rollouts": job.rows}, default=_plain))  # row order kept
    return outcomes


def _plain(o: Any) -> Any:
    """JSON for the numpy scalars and arrays of a metrics row (their Python values, exact)."""
    return o.item() if isinstance(o, np.generic) else np.asarray(o).tolist()


def metrics_row(stored_log, outcome: Mapping, config: Mapping) -> dict:
    """A rollout's row of the metrics table (:func:`vicdmp.report.metrics.rollout_metrics`) from the log
    in memory, as the metrics rule would compute it from the files: the log at its stored precision
    (``stored_log``, :func:`vicdmp.fileio.stored_frame`) and the outcome as its JSON reads back."""
    robot = config["robot"]
    oc = json.loads(json.dumps(outcome, default=float))
    return rollout_metrics(stored_log, oc, config["experiments"]["phases"], robot["damping"],
                           robot["friction"] if "friction" in robot else None)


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
    return _run_trial(_Job(skill_path, config), scenario, trial, out_log, out_outcome, out_recording, progress)


def _run_trial(job: _Job, scenario: str, trial: int, out_log, out_outcome, out_recording, progress: bool) -> dict:
    config, kin = job.config, job.kin
    sc = resolve_scenario(config, scenario, trial)
    reference, made = reference_for(job.skill, config, sc, job.references)
    exp = config["experiments"]
    if exp["max_sim_time"] is None:
        _check_phases(exp, float(reference["t"][-1]) + float(exp["hold"]), job.skill_path)
    provenance = {"skill_sha256": job.skill_sha256, "config_sha256": job.config_sha256(scenario)}
    scene = trial_scene(config["scene"], sc)  # the cups where this trial placed them
    pert = sc.perturbation
    obstacle = pert if pert is not None and pert["kind"] == "body" else None
    model = job.model_for(scene, sc.bottle, obstacle)
    # The experiments' IK seed (their start posture, held in the null space), else robot.q_home.
    seed = config["experiments"]["q_seed"]
    q_seed = np.asarray(config["robot"]["q_home"] if seed is None else seed, dtype=float)
    if q_seed.shape != (7,):
        raise InputError(f"experiments.q_seed: expected 7 joint angles in rad or null, got {seed!r}")
    q_ik = job.ik(reference["P"][0], reference["Q"][0], q_seed)
    q_init = np.clip(q_ik + sc.q_init_offset, kin.lower + 1e-3, kin.upper - 1e-3)
    hold = float(exp["hold"]) if exp["max_sim_time"] is None else 0.0
    noise = {
        "position": sc.position_noise,
        "orientation": sc.orientation_noise,
        "seed": sc.seed,
    }
    controller = sc.controller
    dt = float(model.opt.timestep)
    n_steps = len(reference["t"]) + int(round(hold / dt))
    perturbation = None if pert is None else Perturbation(model, pert, n_steps, dt, reference["P"])
    log_df, status, info = run_episode(
        model, kin, reference, controller, q_init, extra_hold_s=hold, progress=progress,
        measurement_noise=noise, perturbation=perturbation, data=job.data_for(model),
    )
    criterion = {k: exp["success"][k] for k in ("spill_tolerance", "contact_force_max")}
    parcels = pour_parcels(log_df, scene, sc.bottle, sc.cup)
    outcome = pour_outcome(log_df, parcels, scene, sc.bottle, **criterion)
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
        stiffness_mode=sc.stiffness_mode,
        damping_rule=controller.damping,
        **episode_summary(status, info),
        reference=made,
        **provenance,
        tank={"enabled": bool(controller.tank["enabled"]),
              "n_refused": int(info["n_tank_refused"]), "final_j": float(info["tank_final_j"])},
        kronander_billard=stability_check(reference, controller, kin, q_init),
        perturbation=None if pert is None else {
            "name": str(pert["name"]), "kind": pert["kind"], "base": sc.base,
            "onset_s": float(perturbation.i_on * dt), "end_s": float(perturbation.i_off * dt),
            # the kind's own fields (the schema requires them per kind); the other kind's are absent
            "at": str(pert["at"]) if pert["kind"] == "force" else "capsule",
            "magnitude_n": float(pert["magnitude"]) if pert["kind"] == "force" else float("nan"),
            "speed_m_s": float(pert["speed"]) if pert["kind"] == "body" else float("nan"),
        },
    )
    meta = {"scenario": scenario, "trial": int(trial), "status": status, "outcome": outcome, "n_rows": len(log_df),
            **provenance,
            "units": LOG_UNITS}
    # with the rows, the log as the metrics rule would read it (fileio.stored_frame) from the block the file stores
    stored = write_table(log_df, out_log, meta, compact=job.compact, keep_float64=_FLOAT64_COLUMNS,
                         return_stored=job.rows is not None)
    if job.rows is not None:
        job.rows.append({"row": metrics_row(stored, outcome, config),
                         "log": {"meta": {k: v for k, v in meta.items() if k not in ("outcome", "units")},
                                 "n_rows": len(log_df), "t_end": float(log_df["t"].iloc[-1]) if len(log_df) else None}})
    if out_recording is not None:
        from vicdmp.report.recording import record_rollout  # rerun's import only where a recording is written

        record_rollout(out_recording, log_df, model, outcome=outcome, stream=parcels,
                       recording_name=f"{scenario}/trial{trial}", **config["recording"])
    with atomic_path(out_outcome) as tmp:
        tmp.write_text(json.dumps(outcome, indent=1, sort_keys=True, default=float))
    log.info("%s trial %d: status %s, success %s (%s)", scenario, trial, status, outcome["success"], outcome["reason"])
    return outcome
