"""Experiment scenarios: goal pose from the cup and bottle geometry, stiffness modes, seeded trial variations.

A scenario (config ``experiments.scenarios.<name>``) names a cup, a bottle and
a stiffness mode. This module turns it, with a fitted skill, into the
reference a rollout tracks:

- **Goal pose** (``goal: cup``, the default): the skill's learned final
  orientation turned about the vertical by the change of the cup's azimuth
  seen from the robot base (:func:`cup_goal_orientation`), ``q_g``; the bottle
  axis at the goal is ``R(q_g) e_x``. The mouth must sit where the stream, falling from it,
  lands on the target cup's rim centre (:func:`vicdmp.sim.pour.mouth_for_landing`),
  at the same height above the rim as the learned skill holds its mouth over the
  cup it was taught on (``experiments.reference_cup``, with the bottle
  ``experiments.reference_bottle``), lifted where the bottle tipping into the pose would come closer
  than ``experiments.goal_clearance`` to a cup or the table, as little as clears it
  (:func:`clear_goal_pose`). The TCP goal is then
  ``p_g = mouth − R(q_g) m_ee`` with ``m_ee`` the bottle's mouth offset in the TCP
  frame. ``goal: learned`` runs the skill's own goal unchanged.
  ``goal_scaling`` picks how the DMP follows the new goals:
  ``goal`` (default, METHOD.md §5) scales the forcing terms by ``g − y0`` per
  dimension, ``none`` keeps the demonstration's scale, ``spatial`` maps the
  demonstrated path by one rotation and one uniform scale;
  ``stiffness_scaling`` (``goal``, ``none``, ``range``) how the stiffness
  follows new values (:meth:`vicdmp.learn.dmp.ExtendedDMP.rollout`).
- **Stiffness modes**: ``learned`` (the stiffness DMP with its own start and
  goal; a number for ``translation`` or ``rotation`` replaces that group by a
  constant), ``constant`` (numbers for both groups), ``generalized`` (the
  stiffness DMP run to the given ``start`` and ``goal``, the authors' E3 values),
  ``payload`` (the learned profile scaled per direction so that its goal meets
  the static-sag tolerance of :func:`payload_stiffness`).
- **Trial variations** (``experiments.variation``, :func:`draw_trial`) are
  drawn from a generator seeded by (config seed, scenario name, trial), what
  varies from one execution to the next on a real robot: where each cup stands
  (± ``cup_shift`` in x and y; the goal pose still aims at the nominal cup, as
  the robot is not told), the initial joint configuration (offsets of std
  ``q_init_std``), the bottle's mass (± ``mass_rel``) and centre of mass along
  its axis (± ``com_shift``), the fill volume (± ``fill_rel``), and the seed of
  the white measurement noise of the TCP pose.
- **Perturbed scenarios** (the push test, :mod:`vicdmp.sim.perturbation`): ``base:
  <scenario>`` takes every setting of that scenario (the scenario's own keys
  override them) and draws the trial variations under the base's name, so trial
  N of the perturbed scenario is trial N of its base plus the ``perturbation``.
"""

from __future__ import annotations

import copy
import logging
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from vicdmp.config import Controller, controller as resolved_controller, enum, scenario as scenario_settings
from vicdmp.errors import InputError
from vicdmp.sim.pour import mouth_for_landing
from vicdmp.quaternion import matrix_from_quat, qmul

__all__ = [
    "STIFFNESS_MODES",
    "Scenario",
    "trial_rng",
    "resolve_scenario",
    "cup_goal_position",
    "cup_goal_orientation",
    "goal_sweep_clearance",
    "clear_goal_pose",
    "rim_centre_for_goal",
    "payload_stiffness",
    "stiffness_targets",
    "vary_bottle",
    "draw_trial",
    "trial_scene",
    "k_bounds_from_config",
    "goal_pose",
    "reference_for",
]

STIFFNESS_MODES = enum("stiffness_mode")

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Scenario:
    """Everything a rollout of one scenario and trial needs, resolved from the config (:func:`resolve_scenario`).

    One field a key of a scenario's config (``bottle`` is ``bottle_name`` here, ``bottle`` the
    trial's varied bottle; ``sweep`` labels figures only), plus the trial's draws.
    """

    name: str
    trial: int
    experiment: str
    cup: str
    bottle_name: str
    bottle: dict  # the bottle config with this trial's mass and centre of mass
    stiffness: dict  # the scenario's stiffness block
    goal: str  # "cup" | "learned"
    goal_scaling: str  # how the DMP's pose follows the new goals: "goal" | "none" | "spatial"
    stiffness_scaling: str  # how the stiffness follows new start/goal values: "goal" | "none" | "range"
    q_init_offset: np.ndarray  # rad, shape (7,)
    position_noise: float  # m
    orientation_noise: float  # rad
    seed: int
    controller: Controller  # config ``controller`` with its profile and this scenario's overrides applied
    cups: dict = field(default_factory=dict)  # this trial's cup base centres {name: [x, y, z]}, m (empty: the config's)
    base: str | None = None  # the unperturbed scenario whose trials this one repeats
    perturbation: dict | None = None  # resolved by vicdmp.sim.perturbation.check_perturbation

    @property
    def stiffness_mode(self) -> str:
        """The stiffness mode (an entry of :data:`STIFFNESS_MODES`, checked by :func:`resolve_scenario`)."""
        return self.stiffness["mode"]


def trial_rng(seed: int, scenario: str, trial: int) -> np.random.Generator:
    """Generator for one trial, seeded by (config seed, CRC-32 of the scenario name, trial)."""
    return np.random.default_rng([int(seed), zlib.crc32(scenario.encode()), int(trial)])


def _uniform(rng: np.random.Generator, half_width: float, size=None):
    """Uniform draw in [-half_width, half_width] (always consumes the generator, so the draws of
    one variation never shift the others)."""
    return float(half_width) * rng.uniform(-1.0, 1.0, size)


def vary_bottle(bottle: Mapping, variation: Mapping, rng: np.random.Generator) -> dict:
    """A copy of ``bottle`` with its mass scaled by ``1 ± mass_rel``, its centre of mass shifted
    along the bottle axis (+x_ee) by ± ``com_shift`` m and its fill ``fill_ml_trial`` =
    ``fill_ml (1 ± fill_rel)`` (uniform draws, in this order)."""
    out = copy.deepcopy(dict(bottle))
    out["mass"] = float(bottle["mass"]) * (1.0 + _uniform(rng, variation["mass_rel"]))
    com = np.asarray(bottle["com"], dtype=float).copy()
    com[0] += _uniform(rng, variation["com_shift"])
    out["com"] = com.tolist()
    out["fill_ml_trial"] = float(bottle["fill_ml"]) * (1.0 + _uniform(rng, variation["fill_rel"]))
    return out


def draw_trial(variation: Mapping, rng: np.random.Generator, bottle: Mapping, cups: Mapping) -> dict:
    """Every random draw of one trial, in a fixed order: bottle (:func:`vary_bottle`), cup shifts
    (x and y of each cup in name order, ± ``cup_shift`` m), initial joint offsets (7, std
    ``q_init_std`` rad), the noise seed.

    Returns
    -------
    dict with ``bottle`` (dict), ``cups`` ({name: [x, y, z]} m), ``q_init_offset`` (ndarray (7,) rad), ``seed`` (int).
    """
    bottle = vary_bottle(bottle, variation, rng)
    shifted = {}
    for name in sorted(cups):
        pos = np.asarray(cups[name], dtype=float).copy()
        pos[:2] += _uniform(rng, variation["cup_shift"], 2)
        shifted[name] = pos.tolist()
    q_off = float(variation["q_init_std"]) * rng.standard_normal(7)
    seed = int(rng.integers(2**31 - 1))
    return {"bottle": bottle, "cups": {name: shifted[name] for name in cups}, "q_init_offset": q_off, "seed": seed}


def trial_scene(scene_cfg: Mapping, sc: "Scenario") -> dict:
    """Config ``scene`` with the cups where this trial placed them (the physics and the outcome use
    it; the goal pose uses the nominal ``scene_cfg``)."""
    scene = dict(scene_cfg)
    if sc.cups:
        scene["cups"] = {name: list(pos) for name, pos in sc.cups.items()}
    return scene


def resolve_scenario(config: Mapping, name: str, trial: int) -> Scenario:
    """Scenario ``name`` of a checked config (:func:`vicdmp.config.check`) with the variations of ``trial`` drawn.

    Its settings come resolved from the config boundary: :func:`vicdmp.config.scenario`
    (the base's keys under its own, the schema's defaults, the stiffness scaling) and
    :func:`vicdmp.config.controller` (the controller with its profile and the scenario's
    overrides); the cups, bottles, bases, enums and ranges are the schema's and the
    boundary's to check. What remains here is what a schema cannot state:

    - ``trial`` lies in ``[0, experiments.trials)`` (an argument, not a config value);
    - a perturbation's ``direction`` and ``axis`` are nonzero vectors (normalised by
      :func:`vicdmp.sim.perturbation.check_perturbation`).

    Raises
    ------
    InputError
        Naming the config key (an unknown ``name`` too).
    """
    exp = config["experiments"]
    where = f"experiments.scenarios.{name}"
    sc = scenario_settings(config, name)  # the base's keys under its own, the schema's defaults
    base = sc["base"] if "base" in sc else None
    perturbation = None
    if "perturbation" in sc:
        from vicdmp.sim.perturbation import check_perturbation

        perturbation = check_perturbation(sc["perturbation"], f"{where}.perturbation")
    n_trials = int(exp["trials"])
    if not 0 <= int(trial) < n_trials:
        raise InputError(f"{where}: trial {trial} out of range, experiments.trials = {n_trials}")
    cups, bottles = config["scene"]["cups"], config["scene"]["bottles"]
    cup, bottle_name, stiff = sc["cup"], sc["bottle"], dict(sc["stiffness"])
    goal, goal_scaling, stiffness_scaling = sc["goal"], sc["goal_scaling"], sc["stiffness_scaling"]
    variation = exp["variation"]
    draws = draw_trial(variation, trial_rng(config["seed"], name if base is None else base, trial), bottles[bottle_name], cups)
    return Scenario(
        name=name,
        trial=int(trial),
        experiment=str(sc["experiment"]),
        cup=cup,
        bottle_name=bottle_name,
        bottle=draws["bottle"],
        stiffness=stiff,
        goal=goal,
        goal_scaling=goal_scaling,
        stiffness_scaling=stiffness_scaling,
        q_init_offset=draws["q_init_offset"],
        position_noise=float(variation["position_noise"]),
        orientation_noise=float(variation["orientation_noise"]),
        seed=draws["seed"],
        controller=resolved_controller(config, sc["controller"]),
        cups=draws["cups"],
        base=base,
        perturbation=perturbation,
    )


def _rim_centre(scene_cfg: Mapping, cup: str) -> np.ndarray:
    base = np.asarray(scene_cfg["cups"][cup], dtype=float)
    return base + np.array([0.0, 0.0, float(scene_cfg["cup"]["height"])])


def cup_goal_position(
    q_goal: np.ndarray,
    learned_goal: np.ndarray,
    scene_cfg: Mapping,
    bottle: Mapping,
    cup: str,
    reference_cup: str,
    reference_bottle: Mapping,
    lift: float = 0.0,
) -> np.ndarray:
    """TCP goal position that puts the mouth of ``bottle`` where its stream lands in ``cup``.

    Parameters
    ----------
    q_goal : ndarray, shape (4,)
        Goal orientation (w, x, y, z), the skill's learned one.
    learned_goal : ndarray, shape (3,)
        The skill's learned TCP goal, m; with ``reference_bottle`` it fixes the
        mouth's height above the rim of ``reference_cup`` that the skill was taught.
    scene_cfg : mapping
        config ``scene`` (cups, cup, liquid).
    bottle, reference_bottle : mapping
        Bottle configs (mouth offset in the TCP frame, com, pour_angle_deg).
    cup, reference_cup : str
        Target cup and the cup of the demonstrations.
    lift : float
        m, raises the mouth this much above the learned height (:func:`clear_goal_pose`).

    Returns
    -------
    ndarray, shape (3,)
        ``p_g = mouth − R(q_g) m_ee``.
    """
    R = matrix_from_quat(np.asarray(q_goal, dtype=float))
    axis = R[:, 0]
    mouth_ref = np.asarray(learned_goal, float) + R @ np.asarray(reference_bottle["mouth"], float)
    height = float(mouth_ref[2] - _rim_centre(scene_cfg, reference_cup)[2])
    if height <= 0.0:
        raise ValueError(
            f"scene.cups.{reference_cup}: the learned goal holds the mouth {height:.3f} m above the rim; "
            "expected it above the rim (check experiments.reference_cup and the demonstrations)"
        )
    mouth = mouth_for_landing(_rim_centre(scene_cfg, cup), axis, height + float(lift), scene_cfg, bottle)
    return mouth - R @ np.asarray(bottle["mouth"], float)


def rim_centre_for_goal(p_tcp: np.ndarray, q_tcp: np.ndarray, rim_height: float, scene_cfg: Mapping,
                        bottle: Mapping) -> np.ndarray:
    """Where a cup's rim centre must be for the stream poured from a TCP pose to land on it.

    The inverse of :func:`cup_goal_position`: the mouth ``p + R m_ee`` is
    ``h = mouth_z − rim_height`` above the rim plane, the stream lands the
    horizontal distance it travels while falling ``h`` ahead of it
    (:func:`vicdmp.sim.pour.mouth_for_landing`). Used to lay the scene's cups out
    under the authors' TCP goal positions.
    """
    R = matrix_from_quat(np.asarray(q_tcp, dtype=float))
    mouth = np.asarray(p_tcp, float) + R @ np.asarray(bottle["mouth"], float)
    height = float(mouth[2] - rim_height)
    if height <= 0.0:
        raise ValueError(f"rim_height: the mouth is {height:.3f} m above the rim plane; expected it above")
    target = np.array([mouth[0], mouth[1], rim_height])
    # mouth_for_landing moves the mouth back by the stream's travel; that travel depends only
    # on the axis and the height, so the rim centre is the mouth moved forward by it.
    back = mouth_for_landing(target, R[:, 0], height, scene_cfg, bottle) - (target + np.array([0.0, 0.0, height]))
    return target - np.array([back[0], back[1], 0.0])


def cup_goal_orientation(q_goal: np.ndarray, scene_cfg: Mapping, cup: str, reference_cup: str) -> np.ndarray:
    """Goal orientation for ``cup``: the learned one turned about the vertical by the cup's change of azimuth.

    The teacher poured into ``reference_cup``; to pour into another cup the
    hand turns with the direction in which the cup is seen from the robot base
    (the base frame's z axis), so that the bottle meets each cup as it met the
    taught one: ``q = R_z(φ_cup − φ_ref) q_g``, ``φ = atan2(y, x)`` of the cup's
    centre. (In the authors' data the E1 goal orientation and the mean
    demonstrated one differ by 18.5° about the vertical; the azimuths of their
    TCP goals by 18.9°.)
    """
    cups = scene_cfg["cups"]
    for name in (cup, reference_cup):
        if name not in cups:
            raise ValueError(f"scene.cups: expected a cup {name!r}, have {sorted(cups)}")
    phi = float(np.arctan2(cups[cup][1], cups[cup][0]) - np.arctan2(cups[reference_cup][1], cups[reference_cup][0]))
    turn = np.array([np.cos(0.5 * phi), 0.0, 0.0, np.sin(0.5 * phi)])
    return qmul(turn, np.asarray(q_goal, dtype=float))


#: Highest lift of the mouth :func:`clear_goal_pose` tries, m, and its step.
MAX_LIFT, LIFT_STEP = 0.15, 0.005


def goal_sweep_clearance(p_goal: np.ndarray, q_goal: np.ndarray, scene_cfg: Mapping, bottle: Mapping,
                         cup: str, clearance=None) -> dict[str, float]:
    """Smallest clearance of the bottle (m) from every cup and the table while it tips into a goal pose.

    The poses are :func:`vicdmp.sim.clearance.tipping_poses` (the TCP at the goal, tilts from the
    upright to the goal's); the clearances :class:`vicdmp.sim.clearance.BottleClearance` (``clearance``:
    one built for ``bottle`` and ``scene_cfg`` already). Returns ``{cup name: m, "table": m}``; the
    target ``cup`` is included (the bottle's body must clear its rim).
    """
    from vicdmp.sim.clearance import BottleClearance, tipping_poses

    P, Q, _ = tipping_poses(p_goal, q_goal)
    c = (clearance or BottleClearance(bottle, scene_cfg))(P, Q)
    return {k: float(np.min(v)) for k, v in c.items()}


def clear_goal_pose(q_goal: np.ndarray, learned_goal: np.ndarray, scene_cfg: Mapping, bottle: Mapping, cup: str,
                    reference_cup: str, reference_bottle: Mapping, margin: float, taught: bool = False,
                    where: str = "experiments.goal_clearance") -> tuple[np.ndarray, np.ndarray, float]:
    """The goal position for ``cup`` nearest the learned mouth height that keeps the bottle clear by ``margin``.

    The mouth is lifted above the learned height (:func:`cup_goal_position`'s ``lift``: the mean
    stream still lands on the cup's centre, the orientation stays ``q_goal``) by 0, 5 mm, 10 mm, …
    up to :data:`MAX_LIFT` until the bottle, tipping into the pose (:func:`goal_sweep_clearance`),
    stays at least ``margin`` from every cup and the table. A long bottle poured along the row of
    cups lies over the neighbouring cup; its base end, swinging down as it tips, must pass above that
    cup's rim. ``taught``: the cup and bottle of the demonstrations, whose goal the teacher held
    there: it is kept as taught (lift 0).

    Returns
    -------
    q : ndarray (4,), p : ndarray (3,)
        The goal orientation (``q_goal``) and TCP position, m.
    lift : float
        m.

    When no lift up to :data:`MAX_LIFT` clears by ``margin`` (a skill whose goal is no pouring pose,
    a scene where the bottle does not fit), the lift with the largest clearance is returned and a
    warning names ``where``, the cup and that clearance.
    """
    from vicdmp.sim.clearance import BottleClearance

    q = np.asarray(q_goal, float)
    if taught:
        return q, cup_goal_position(q, learned_goal, scene_cfg, bottle, cup, reference_cup, reference_bottle), 0.0
    clearance = BottleClearance(bottle, scene_cfg)
    best = None
    for k in range(int(round(MAX_LIFT / LIFT_STEP)) + 1):
        lift = k * LIFT_STEP
        p = cup_goal_position(q, learned_goal, scene_cfg, bottle, cup, reference_cup, reference_bottle, lift)
        c = min(goal_sweep_clearance(p, q, scene_cfg, bottle, cup, clearance).values())
        if c >= margin:
            return q, p, lift
        if best is None or c > best[0]:
            best = (c, p, lift)
    c, p, lift = best
    log.warning("%s: no goal pose for cup %r with the mouth up to %g m above the learned height keeps the bottle "
                "%g m clear of the cups and the table; using the lift %.3f m with the largest clearance, %.4f m",
                where, cup, MAX_LIFT, margin, lift, c)
    return q, p, lift


def payload_stiffness(bottle: Mapping, scene_cfg: Mapping, sag_fraction: float) -> np.ndarray:
    """Minimum stiffness (6,) so that the unmodelled bottle's static sag stays within tolerance.

    The tolerance is ``sag_fraction`` of the cup's inner radius ``r_in``:
    translation ``k ≥ m g / (sag_fraction r_in)``; rotation, the weight's
    moment about the TCP at worst (lever ``|com|``) over the angle that moves the
    mouth by the same distance, ``k_rot ≥ m g |com| |mouth| / (sag_fraction r_in)``.
    """
    if not 0.0 < sag_fraction:
        raise ValueError(f"experiments.payload.sag_fraction: expected > 0, got {sag_fraction}")
    r_in = float(scene_cfg["cup"]["radius"]) - float(scene_cfg["cup"]["wall"])
    tol = sag_fraction * r_in
    weight = float(bottle["mass"]) * float(scene_cfg["gravity"])
    lever = float(np.linalg.norm(bottle["com"]))
    reach = float(np.linalg.norm(bottle["mouth"]))
    k_t = weight / tol
    k_r = weight * lever * reach / tol
    return np.array([k_t, k_t, k_t, k_r, k_r, k_r])


def k_bounds_from_config(exp_cfg: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """Hardware stiffness bounds (lower (6,), upper (6,)) from ``experiments.k_limits``."""
    lim = exp_cfg["k_limits"]
    lo_t, hi_t = lim["translation"]
    lo_r, hi_r = lim["rotation"]
    return np.array([lo_t] * 3 + [lo_r] * 3, float), np.array([hi_t] * 3 + [hi_r] * 3, float)


def stiffness_targets(
    stiffness: Mapping, k0_learned: np.ndarray, kg_learned: np.ndarray, payload_min: np.ndarray | None = None
) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """Start and goal of the stiffness DMP, and constant overrides, for a stiffness block.

    Returns
    -------
    k0, k_goal : ndarray (6,) or None
        None keeps the skill's own value.
    constant : ndarray (6,) of float with NaN where the DMP's profile is used, or None.
    """
    mode = stiffness["mode"]
    const = np.full(6, np.nan)
    for group, sl in (("translation", slice(0, 3)), ("rotation", slice(3, 6))):
        value = stiffness[group]
        if mode == "constant" and value == "learned":
            raise ValueError(f"stiffness.{group}: mode constant needs a number, got 'learned'")
        if value != "learned" and value is not None:
            const[sl] = float(value)
    if mode in ("learned", "constant"):
        return None, None, (const if np.isfinite(const).any() else None)
    if mode == "generalized":
        k0 = np.asarray(stiffness["start"], dtype=float)
        kg = np.asarray(stiffness["goal"], dtype=float)
        if k0.shape != (6,) or kg.shape != (6,):
            raise ValueError("stiffness.start/goal: expected 6 values (N/m ×3, N·m/rad ×3)")
        return k0, kg, (const if np.isfinite(const).any() else None)
    # payload: scale the learned start and goal by the factor its goal needs.
    if payload_min is None:
        raise ValueError("stiffness mode payload: payload_min is required")
    scale = np.maximum(1.0, np.asarray(payload_min, float) / np.asarray(kg_learned, float))
    return np.asarray(k0_learned, float) * scale, np.asarray(kg_learned, float) * scale, None


def goal_pose(skill, config: Mapping, sc: Scenario) -> tuple[np.ndarray | None, np.ndarray]:
    """The pose goal of a scenario trial: (position or None for the learned one, orientation (w, x, y, z)).

    With ``goal: cup`` the learned goal orientation is turned toward the trial's
    cup about the vertical (keeping the mouth's height over the taught cup,
    ``experiments.reference_cup`` / ``reference_bottle``), the position puts the
    stream onto the cup (:func:`cup_goal_position`) with the mouth lifted as little
    as keeps the bottle tipping into the pose ``experiments.goal_clearance`` clear
    of every cup and the table (:func:`clear_goal_pose`); with ``goal: learned``
    the skill's own goal stays.
    """
    q_goal = skill.orientation.goal
    if sc.goal != "cup":
        return None, q_goal
    exp, scene = config["experiments"], config["scene"]
    ref_cup = exp["reference_cup"]
    ref_bottle = scene["bottles"][exp["reference_bottle"]]
    q_goal = cup_goal_orientation(q_goal, scene, sc.cup, ref_cup)
    taught = sc.cup == ref_cup and sc.bottle_name == exp["reference_bottle"]
    q_goal, p_goal, _ = clear_goal_pose(q_goal, skill.position.goal, scene, sc.bottle, sc.cup, ref_cup, ref_bottle,
                                        float(exp["goal_clearance"]), taught)
    return p_goal, q_goal


def reference_for(skill, config: Mapping, sc: Scenario, cache: dict | None = None) -> tuple[dict, dict]:
    """The DMP reference (t, P, V, Q, Omega, K at the control rate) of a resolved scenario trial.

    ``skill`` is the :class:`vicdmp.learn.dmp.ExtendedDMP`; the pose goes to
    :func:`goal_pose`, the stiffness to :func:`stiffness_targets` (the values set by hand
    are inside ``experiments.k_limits``, :func:`vicdmp.config.check`; the DMP's profile is
    clamped to them), the scenario's goal and stiffness
    scalings apply, and ``experiments.max_sim_time`` truncates it.

    Returns the reference and a dict describing how it was made (goal, stiffness
    start/goal, clamping count) for the log's metadata. With ``cache`` (a dict
    kept across the trials of one skill and config), a reference whose inputs
    (goal, stiffness start / goal / constants, goal scaling) equal an earlier
    one's is reused; its arrays are read-only.
    """
    exp = config["experiments"]
    scene = config["scene"]
    dt = float(config["robot"]["timestep"])
    p_goal, q_goal = goal_pose(skill, config, sc)
    payload_min = payload_stiffness(sc.bottle, scene, float(exp["payload"]["sag_fraction"]))
    k0, k_goal, constant = stiffness_targets(sc.stiffness, skill.stiffness.y0, skill.stiffness.goal, payload_min)
    q_goal_arg = q_goal if sc.goal == "cup" else None
    key = None
    if cache is not None:
        key = (sc.goal_scaling, sc.stiffness_scaling, *(None if a is None else np.asarray(a, float).tobytes()
                                                        for a in (p_goal, q_goal_arg, k0, k_goal, constant)))
        if key in cache:
            reference, made = cache[key]
            return reference, {**made, "payload_min_stiffness": payload_min.tolist()}
    ro = skill.rollout(dt=dt, p_goal=p_goal, q_goal=q_goal_arg, k0=k0, k_goal=k_goal,
                       k_bounds=k_bounds_from_config(exp), goal_scaling=sc.goal_scaling,
                       stiffness_scaling=sc.stiffness_scaling)
    K = ro.K.copy()
    if constant is not None:
        mask = np.isfinite(constant)
        K[:, mask] = constant[mask]
    reference = {"t": ro.t, "P": ro.P, "V": ro.V, "Q": ro.Q, "Omega": ro.Omega, "K": K}
    max_t = exp["max_sim_time"]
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
        "stiffness_scaling": sc.stiffness_scaling,
        "payload_min_stiffness": payload_min.tolist(),
        "k_rate_max": np.abs(np.diff(K, axis=0)).max(axis=0).__truediv__(dt).tolist(),
    }
    if cache is not None:
        for a in reference.values():
            a.flags.writeable = False
        cache[key] = (reference, dict(made))
    return reference, made
