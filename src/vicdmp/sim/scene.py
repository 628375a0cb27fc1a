"""Build the MuJoCo model of the pouring scene: Panda from its URDF, table, cups and a held bottle.

The robot comes from the SAME URDF as :mod:`vicdmp.sim.kinematics` (pinocchio),
parsed with ``mujoco.MjSpec.from_string`` after rewriting its ``package://``
mesh URIs to the installed share folder. Everything the URDF lacks, or that
is changed on the way, is listed once in :data:`URDF_ADDITIONS`.

Names in the compiled model (used by :mod:`vicdmp.sim.rollout`, the recording and
the pour outcome):

=========================  ======================================================
name                       element
=========================  ======================================================
``panda_joint1..7``        arm hinge joints (the only joints of the robot)
``motor1..7``              torque motors, ctrlrange ± URDF effort limit, N·m
``tcp``                    site at ``panda_hand_tcp`` (libfranka O_T_EE)
``flange``                 site at ``panda_link8`` (the flange, libfranka O_T_F)
``table``                  box geom, top at ``scene.table.height``
``cup_<name>``             body of cup <name> (base centre at the configured position)
``cup_<name>_wall<i>``     box geoms of the wall ring; ``cup_<name>_bottom`` cylinder
``cup_<name>_rim``         site at the centre of the cup's opening (top)
``bottle``                 body (child of the TCP, welded) and its cylinder geom
``bottle_mouth``           site at the mouth, oriented as the TCP (x = bottle axis)
``bottle_base``            site at the closed end of the bottle
=========================  ======================================================
"""

from __future__ import annotations

import copy
import functools
import logging
import re
import weakref
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence

import mujoco
import numpy as np

from vicdmp.errors import InputError
from vicdmp.sim.robot_assets import package_share_dir, panda_srdf_path, panda_urdf_path

__all__ = [
    "URDF_ADDITIONS",
    "ARM_JOINTS",
    "build_model",
    "cup_free_twin",
    "arm_indices",
    "scene_ids",
    "srdf_disabled_pairs",
    "friction_parameters",
    "joint_friction",
]

log = logging.getLogger(__name__)

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
# Finger joint -> its body; the URDF gives the right finger the mirrored axis (0, -1, 0).
_FINGERS = {"panda_finger_joint1": "panda_leftfinger", "panda_finger_joint2": "panda_rightfinger"}

#: What the model adds to, or changes in, the URDF, and why. The single place
#: where such choices are stated; values in braces come from config.yaml.
URDF_ADDITIONS: dict[str, str] = {
    "visual meshes": "dropped: they are COLLADA (.dae), which MuJoCo cannot load; "
    "the STL collision meshes are the geometry (collision and display).",
    "finger joints": "removed, with the <mimic> equality: the fingers are welded at "
    "{robot.finger_opening} m each, as in the pinocchio model (fingers locked), so both "
    "models have the same 7 DoF and the same inertia.",
    "joint armature": "{robot.armature} kg·m² per arm joint: reflected rotor inertia, "
    "absent from the URDF; without it joint 7 (0.0067 kg·m²) is within 1.5-3x of the "
    "explicit stability limit at 1 kHz (METHOD.md 6b). Menagerie's Panda uses 0.1.",
    "joint damping": "{robot.damping} N·m·s/rad viscous friction replaces the URDF's 0.003.",
    "joint friction": "{robot.friction}: the identified sigmoid friction of Gaz et al. (RA-L 2019), "
    "its parameters (phi1, phi2, phi3) stored per joint in jnt_user and applied by the rollout "
    "as a passive joint torque every step (see joint_friction), plus dry friction at rest as "
    "MuJoCo frictionloss (a constraint: a joint under a smaller torque stays put; its impedance "
    "{robot.friction.solimp} near-hard, so a joint held below the level does not creep).",
    "actuators": "one torque motor per arm joint (gear 1), ctrlrange = URDF effort limit.",
    "self-collision": "the SRDF's disabled pairs become contact excludes (pairs of links "
    "that are adjacent or can never touch); the base link is fused into the world body, "
    "so its pairs refer to 'world'. Welded bodies never collide in MuJoCo.",
    "unreachable pairs": "an arm body whose reach from its first joint stays clear of the table and "
    "the static cups in every configuration (panda_link1, panda_link2) is not paired with them "
    "(contype/conaffinity, see _filter_unreachable_pairs): no contact lost, less collision work.",
    "timestep, gravity, integrator": "{robot.timestep} s (1 kHz, the control rate), "
    "gravity (0, 0, -{scene.gravity}) m/s², integrator {robot.integrator} (joint damping implicit); "
    "MuJoCo's island decomposition off where the arm is the only tree with dofs (one island).",
    "table": "static box, top at {scene.table.height}, in front of the robot; the cups stand on it.",
    "cups": "static (or free, {scene.cup.free}) hollow cylinders: a ring of "
    "{scene.cup.n_walls} box walls plus a bottom disc, {scene.cup} dimensions.",
    "bottle": "body welded to the TCP frame: a cylinder along +x_ee with the configured "
    "length/radius, mass, and COM; inertia of a solid cylinder about the COM. "
    "Not in the controller's model. Collides with table and cups.",
}


# ---------------------------------------------------------------------- helpers
def _vec(value, n: int, key: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{key}: expected {n} finite numbers, got {value!r}")
    return a


def srdf_disabled_pairs(path=None) -> list[tuple[str, str]]:
    """Link pairs of the SRDF's ``<disable_collisions>`` elements, in file order."""
    root = ET.parse(str(path or panda_srdf_path())).getroot()
    return [(e.get("link1"), e.get("link2")) for e in root.iter("disable_collisions")]


def _urdf_text() -> str:
    text = panda_urdf_path().read_text()
    text = text.replace("package://", package_share_dir().as_posix() + "/")
    return re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)


def _quat_x_from_z() -> list[float]:
    """Quaternion (w, x, y, z) that turns a geom's z axis onto +x (rotation +90° about y)."""
    s = np.sqrt(0.5)
    return [s, 0.0, s, 0.0]


def friction_parameters(robot_cfg: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """Joint friction of config ``robot.friction``: sigmoid parameters (3, 7) and frictionloss (7,).

    Without a ``friction`` section both are zero (no friction beyond ``robot.damping``).
    ``phi1`` N·m, ``phi2`` s/rad, ``phi3`` rad/s (Gaz et al. 2019); ``frictionloss``
    N·m, one number for every joint or one per joint.
    """
    fr = robot_cfg.get("friction")
    if fr is None:
        return np.zeros((3, 7)), np.zeros(7)
    if not isinstance(fr, Mapping):
        raise ValueError(f"robot.friction: expected a mapping (phi1, phi2, phi3, frictionloss), got {fr!r}")
    phi = np.stack([_vec(fr[k], 7, f"robot.friction.{k}") for k in ("phi1", "phi2", "phi3")])
    loss = np.asarray(fr["frictionloss"], dtype=float)
    loss = np.broadcast_to(loss, (7,)).copy() if loss.ndim == 0 else _vec(loss, 7, "robot.friction.frictionloss")
    if np.any(phi[:2] < 0) or np.any(loss < 0) or not np.all(np.isfinite(loss)):
        raise ValueError("robot.friction: expected phi1, phi2 and frictionloss >= 0")
    return phi, loss


def _friction_solimp(robot_cfg: Mapping) -> list[float] | None:
    imp = (robot_cfg.get("friction") or {}).get("solimp")
    if imp is None:
        return None
    a = _vec(imp, 3, "robot.friction.solimp")
    if not (0 < a[0] <= a[1] < 1 and a[2] > 0):
        raise ValueError(f"robot.friction.solimp: expected 0 < d0 <= dwidth < 1 and width > 0, got {imp!r}")
    return a.tolist()


def joint_friction(v, phi, out=None) -> np.ndarray:
    r"""Identified joint friction torque of Gaz et al. (RA-L 2019), N·m, for joint velocities ``v`` (rad/s).

    .. math:: τ_f(\dot q) = \frac{φ_1}{1 + e^{-φ_2(\dot q + φ_3)}} - \frac{φ_1}{1 + e^{-φ_2 φ_3}}

    per joint (zero at rest). It is the torque the motor spends on friction
    (τ = M q̈ + c + g + τ_f), so it acts on the joint as −τ_f.

    Parameters
    ----------
    v : array_like, shape (7,) or (n, 7)
    phi : array_like, shape (3, 7)
        Rows φ1 (N·m), φ2 (s/rad), φ3 (rad/s).
    out : ndarray, optional
        Buffer of v's shape.
    """
    phi1, phi2, phi3 = np.asarray(phi, dtype=float)
    v = np.asarray(v, dtype=float)
    r = phi1 / (1.0 + np.exp(-phi2 * (v + phi3))) - phi1 / (1.0 + np.exp(-phi2 * phi3))
    if out is None:
        return r
    out[...] = r
    return out


# ---------------------------------------------------------------------- pieces
def _robot(spec: mujoco.MjSpec, robot_cfg: Mapping) -> None:
    armature = _vec(robot_cfg["armature"], 7, "robot.armature")
    damping = _vec(robot_cfg["damping"], 7, "robot.damping")
    if np.any(armature < 0) or np.any(damping < 0):
        raise ValueError("robot.armature, robot.damping: expected values >= 0")
    opening = float(robot_cfg["finger_opening"])
    if not 0.0 <= opening <= 0.04:
        raise ValueError(f"robot.finger_opening: expected a value in [0, 0.04] m, got {opening}")

    # Fingers: weld at the opening (delete the joints and the mimic equality).
    for eq in list(spec.equalities):
        spec.delete(eq)
    for jname, bname in _FINGERS.items():
        joint = spec.joint(jname)
        if joint is None:
            continue
        body = spec.body(bname)
        axis = np.asarray(joint.axis, dtype=float)
        body.pos = np.asarray(body.pos, dtype=float) + opening * axis
        spec.delete(joint)
    phi, loss = friction_parameters(robot_cfg)
    solimp = _friction_solimp(robot_cfg)
    spec.nuser_jnt = 3  # (phi1, phi2, phi3) of the sigmoid friction, read by the rollout
    for k, (name, a, c) in enumerate(zip(ARM_JOINTS, armature, damping)):
        joint = spec.joint(name)
        joint.armature = float(a)
        # MuJoCo 4: damping is (linear, higher-order terms); only the linear term is used.
        joint.damping = [float(c), 0.0, 0.0]
        joint.frictionloss = float(loss[k])
        if solimp is not None:
            joint.solimp_friction = solimp + [0.5, 2.0]  # MuJoCo's default midpoint and power
        joint.userdata = phi[:, k].tolist()
    for i, name in enumerate(ARM_JOINTS, start=1):
        act = spec.add_actuator(name=f"motor{i}", target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_motor()
        # effort limit read back after compile (URDF <limit effort>), see build_model
    tcp = spec.body("panda_hand_tcp")
    tcp.add_site(name="tcp", size=[0.005, 0.005, 0.005], rgba=[1, 0, 0, 1])
    spec.body("panda_link8").add_site(name="flange", size=[0.004, 0.004, 0.004])


def _self_collision(spec: mujoco.MjSpec) -> None:
    bodies = {b.name for b in spec.bodies}
    seen = set()
    for l1, l2 in srdf_disabled_pairs():
        # panda_link0 has no joint: it is fused into the world body at compile time.
        b1 = "world" if l1 == "panda_link0" else l1
        b2 = "world" if l2 == "panda_link0" else l2
        if b1 not in bodies or b2 not in bodies or (b1, b2) in seen:
            continue
        seen.add((b1, b2))
        spec.add_exclude(bodyname1=b1, bodyname2=b2)


def _table(spec: mujoco.MjSpec, scene_cfg: Mapping) -> None:
    table = scene_cfg["table"]
    size = _vec(table["size"], 3, "scene.table.size")
    xy = _vec(table["position"], 2, "scene.table.position")
    h = float(table["height"])
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=(size / 2).tolist(),
        pos=[xy[0], xy[1], h - size[2] / 2],
        rgba=[0.55, 0.4, 0.3, 1.0],
    )


def _cups(spec: mujoco.MjSpec, scene_cfg: Mapping, cup_names: Sequence[str]) -> None:
    cup = scene_cfg["cup"]
    cups = scene_cfg["cups"]
    r = float(cup["radius"])
    height = float(cup["height"])
    wall = float(cup["wall"])
    mass = float(cup["mass"])
    n_walls = int(cup["n_walls"])
    free = bool(cup["free"])
    tol = cup["sleep_tolerance"]
    if free and tol is not None:
        # MuJoCo's sleeping islands: a free cup at rest (all its velocities below tol, m/s, for 10 steps)
        # is taken out of the pipeline with its contacts on the table, and woken by any awake body that
        # touches it (MuJoCo docs, Computation, "Sleeping islands"). The arm (actuated) never sleeps.
        if not float(tol) > 0:
            raise InputError(f"scene.cup.sleep_tolerance: expected a velocity > 0 m/s or null, got {tol!r}")
        spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        spec.option.sleep_tolerance = float(tol)
    if not (0 < wall < r and height > wall and n_walls >= 6):
        raise ValueError(f"scene.cup: expected 0 < wall < radius, height > wall, n_walls >= 6, got {dict(cup)}")
    table_h = float(scene_cfg["table"]["height"])
    # A regular n-gon of boxes whose inner faces are tangent to the radius r - wall.
    r_mid = r - wall / 2
    half_chord = r * np.tan(np.pi / n_walls)
    wall_mass = mass * 0.8 / n_walls
    for name in cup_names:
        if name not in cups:
            raise ValueError(f"cup_names: {name!r} is not in scene.cups (have {list(cups)})")
        pos = _vec(cups[name], 3, f"scene.cups.{name}")
        if pos[2] < table_h - 1e-9:
            raise ValueError(f"scene.cups.{name}: base z {pos[2]} is below the table top {table_h}")
        body = spec.worldbody.add_body(name=f"cup_{name}", pos=pos.tolist())
        if free:
            body.add_freejoint(name=f"cup_{name}_free")
        rgba = [0.6, 0.8, 1.0, 0.6]
        for i in range(n_walls):
            a = 2 * np.pi * i / n_walls
            body.add_geom(
                name=f"cup_{name}_wall{i}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[wall / 2, half_chord, height / 2],
                pos=[r_mid * np.cos(a), r_mid * np.sin(a), height / 2],
                quat=[np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)],
                mass=wall_mass,
                rgba=rgba,
            )
        body.add_geom(
            name=f"cup_{name}_bottom",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[r, wall / 2, 0.0],
            pos=[0.0, 0.0, wall / 2],
            mass=mass * 0.2,
            rgba=rgba,
        )
        body.add_site(name=f"cup_{name}_rim", pos=[0.0, 0.0, height], size=[0.004, 0.004, 0.004])


def _bottle_inertia(m: float, L: float, r: float) -> list[float]:
    """Solid cylinder about its COM, axis along x: Ixx = m r²/2, Iyy = Izz = m(3r² + L²)/12."""
    i_ax = m * r * r / 2
    i_tr = m * (3 * r * r + L * L) / 12
    return [i_ax, i_tr, i_tr]


def set_bottle_mass(model: mujoco.MjModel, bottle_cfg: Mapping, data: mujoco.MjData | None = None) -> None:
    """Give a compiled scene's bottle the mass and centre of mass of ``bottle_cfg``, in place.

    A trial's variation of the bottle without compiling the scene again: the
    bottle body's mass, COM and inertia, then ``mj_setConst`` and the solver's
    ``stat.meaninertia`` (trace of M at qpos0 over nv, as the compiler sets it).
    The bottle's geometry (length, radius, mouth) must be the compiled one's.
    tests/test_scene.py checks the result against a fresh :func:`build_model`. ``data``: an mjData of
    ``model`` to compute in, reset first (``mj_resetData``: a fresh one's state; its previous state is lost),
    instead of a new one (its allocation was half of the call).
    """
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "bottle")
    if b < 0:
        raise ValueError("set_bottle_mass: the model has no bottle body")
    m = float(bottle_cfg["mass"])
    if not m > 0:
        raise ValueError(f"bottle.mass: expected a value > 0, got {m}")
    model.body_mass[b] = m
    model.body_ipos[b] = _vec(bottle_cfg["com"], 3, "bottle.com")
    model.body_inertia[b] = _bottle_inertia(m, float(bottle_cfg["length"]),
                                            float(bottle_cfg["radius"]))
    _mass_constants(model, mujoco.MjData(model) if data is None else data)
    model.stat.meanmass = float(np.mean(model.body_mass[1:]))  # viewer scale only, as the compiler's to rounding


def _mass_constants(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """After a body's mass, centre of mass or inertia changed in place: ``mj_setConst`` and the solver's
    ``stat.meaninertia`` (trace of M at qpos0 over nv, as the compiler sets it), computed in ``data``,
    which is reset first (``mj_resetData``: its previous state is lost)."""
    mujoco.mj_resetData(model, data)
    mujoco.mj_setConst(model, data)
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    model.stat.meaninertia = np.trace(M) / model.nv


def place_cups(model: mujoco.MjModel, scene_cfg: Mapping, set_const: bool = True) -> None:
    """Move the free cups of a compiled scene to the positions of ``scene_cfg['cups']``, in place.

    A trial's cup shift without compiling the scene again: each cup body's position and its free
    joint's reference and spring positions (``qpos0``, ``qpos_spring``), the base-overlap check of
    :func:`build_model`, then ``mj_setConst`` (the constants at qpos0). Equal to a fresh build
    (tests/test_scene.py). Static cups belong to the world body: a scene with them is built anew.
    ``set_const=False`` leaves the constants to a :func:`set_bottle_mass` that follows (its own
    ``mj_setConst`` then gives the fresh build of both changes: tests/test_scene.py).
    """
    cups = scene_cfg["cups"]
    table_h = float(scene_cfg["table"]["height"])
    for name, value in cups.items():
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"cup_{name}")
        if b < 0 or model.body_jntnum[b] != 1 or model.jnt_type[model.body_jntadr[b]] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"place_cups: cup {name!r} is not a free cup of this model (build the scene anew)")
        pos = _vec(value, 3, f"scene.cups.{name}")
        if pos[2] < table_h - 1e-9:
            raise ValueError(f"scene.cups.{name}: base z {pos[2]} is below the table top {table_h}")
        adr = model.jnt_qposadr[model.body_jntadr[b]]
        model.body_pos[b] = pos
        model.qpos0[adr : adr + 3] = pos
        model.qpos_spring[adr : adr + 3] = pos
    _check_cups_clear_of_base(model, scene_cfg, list(cups))
    if set_const:
        mujoco.mj_setConst(model, mujoco.MjData(model))


def _bottle(spec: mujoco.MjSpec, bottle_cfg: Mapping) -> None:
    m = float(bottle_cfg["mass"])
    L = float(bottle_cfg["length"])
    r = float(bottle_cfg["radius"])
    com = _vec(bottle_cfg["com"], 3, "bottle.com")
    mouth = _vec(bottle_cfg["mouth"], 3, "bottle.mouth")
    if not (m > 0 and L > 0 and r > 0):
        raise ValueError(f"bottle: expected mass, length, radius > 0, got {dict(bottle_cfg)}")
    tcp = spec.body("panda_hand_tcp")
    body = tcp.add_body(name="bottle")
    body.fuse = 0  # keep the bottle a body of its own in the compiled model
    body.explicitinertial = True
    body.mass = m
    body.ipos = com.tolist()
    body.inertia = _bottle_inertia(m, L, r)
    centre = mouth - np.array([L / 2, 0.0, 0.0])  # the mouth is the +x end of the cylinder
    body.add_geom(
        name="bottle",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[r, L / 2, 0.0],
        pos=centre.tolist(),
        quat=_quat_x_from_z(),
        mass=0.0,
        rgba=[0.3, 0.7, 0.3, 0.7],
    )
    body.add_site(name="bottle_mouth", pos=mouth.tolist(), size=[0.006, 0.006, 0.006], rgba=[0, 0, 1, 1])
    body.add_site(name="bottle_base", pos=(mouth - [L, 0.0, 0.0]).tolist(), size=[0.004, 0.004, 0.004])


# ---------------------------------------------------------------------- public
def build_model(
    robot_cfg: Mapping,
    scene_cfg: Mapping,
    bottle_cfg: Mapping | None = None,
    cup_names: Sequence[str] | None = None,
    obstacle: Mapping | None = None,
) -> mujoco.MjModel:
    """Compile the MuJoCo model of the Panda, the table, the cups and the bottle.

    Parameters
    ----------
    robot_cfg : mapping
        config.yaml ``robot``: armature (7,), damping (7,), timestep, and
        optionally finger_opening (m, default 0), integrator (default
        ``implicitfast``), self_collision (``srdf`` | ``off`` | ``all``, default srdf).
    scene_cfg : mapping
        config.yaml ``scene``: table, cup, cups.
    bottle_cfg : mapping or None
        One entry of ``scene.bottles`` (mass, length, radius, com, mouth in the
        TCP frame); None for a scene without bottle.
    cup_names : sequence of str, optional
        Cups to place (keys of ``scene.cups``); default all of them.
    obstacle : mapping, optional
        A ``kind: body`` perturbation: its capsule is added as a mocap body
        (:func:`vicdmp.sim.perturbation.add_obstacle`).

    Returns
    -------
    mujoco.MjModel
    """
    model = _build_model(robot_cfg, scene_cfg, bottle_cfg, cup_names, obstacle)
    if model.ntree > 1 and (cup_names is None or list(cup_names)):
        # trees besides the arm (free cups): the arguments of the scene without them (cup_free_twin)
        _BUILT[model] = copy.deepcopy((dict(robot_cfg), dict(scene_cfg), None if bottle_cfg is None else dict(bottle_cfg)))
    return model


def _build_model(robot_cfg, scene_cfg, bottle_cfg, cup_names, obstacle, geoms: bool = True) -> mujoco.MjModel:
    """:func:`build_model`; ``geoms=False``: without any geom (the bodies' inertias are explicit, not the geoms')."""
    if not isinstance(robot_cfg, Mapping) or not isinstance(scene_cfg, Mapping):
        raise ValueError("build_model: robot_cfg and scene_cfg must be mappings (config sections)")
    spec = mujoco.MjSpec.from_string(_urdf_text())
    spec.modelname = "vicdmp_pouring"
    dt = float(robot_cfg["timestep"])
    if not 0 < dt <= 0.01:
        raise ValueError(f"robot.timestep: expected a value in (0, 0.01] s, got {dt}")
    spec.option.timestep = dt
    spec.option.gravity = [0.0, 0.0, -float(scene_cfg["gravity"])]
    integrator = str(robot_cfg["integrator"])
    integrators = {
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    }
    if integrator not in integrators:
        raise ValueError(f"robot.integrator: expected one of {list(integrators)}, got {integrator!r}")
    spec.option.integrator = integrators[integrator]

    _robot(spec, robot_cfg)
    mode = str(robot_cfg["self_collision"])
    if mode == "srdf":
        _self_collision(spec)
    elif mode == "off":
        for g in spec.geoms:
            if g.parent.name.startswith("panda_"):
                # robot geoms: contype 2 collides only with conaffinity-1 geoms (scene),
                # conaffinity 1 lets scene geoms (contype 1) collide with them.
                g.contype, g.conaffinity = 2, 1
    elif mode != "all":
        raise ValueError(f"robot.self_collision: expected 'srdf', 'off' or 'all', got {mode!r}")
    _table(spec, scene_cfg)
    _cups(spec, scene_cfg, list(scene_cfg["cups"]) if cup_names is None else list(cup_names))
    if bottle_cfg is not None:
        _bottle(spec, bottle_cfg)
    if obstacle is not None:
        from vicdmp.sim.perturbation import add_obstacle

        add_obstacle(spec, obstacle)
    spec.worldbody.add_light(name="top", pos=[0.5, 0.0, 2.0], dir=[0.0, 0.0, -1.0])

    if not geoms:
        for g in list(spec.geoms):
            spec.delete(g)
    model = spec.compile()
    _check_cups_clear_of_base(model, scene_cfg, list(scene_cfg["cups"]) if cup_names is None else list(cup_names))
    # Torque limits = URDF effort limits (MuJoCo parsed them into jnt_actfrcrange).
    for i, name in enumerate(ARM_JOINTS):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        effort = float(model.jnt_actfrcrange[jid, 1])
        if not effort > 0:
            effort = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)[i]  # Franka datasheet
        model.actuator_ctrlrange[i] = (-effort, effort)
        model.actuator_ctrllimited[i] = 1
    _filter_unreachable_pairs(model)
    if model.ntree <= 1:
        # One kinematic tree with dofs (the arm; static cups, the bottle and a mocap obstacle add
        # none): a single island, so MuJoCo's island decomposition only adds bookkeeping to each
        # constraint solve. Same constraints, same solve: results identical bit for bit
        # (tests/test_scene.py), about 4 % less mj_step time on the default scene.
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND
    log.debug("build_model: nbody=%d ngeom=%d nq=%d nu=%d", model.nbody, model.ngeom, model.nq, model.nu)
    return model


#: build_model's arguments of the scenes with free cups (their cup-free twins are built from them)
_BUILT: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
#: per scene with free cups: its cup-free twin and an mjData of it
_TWINS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

# The twin's values that must equal the scene's, element by element (matched by name), for its step to be
# the scene's step of the arm: the elements' own parameters and the constants mj_setConst derives from them.
_TWIN_FIELDS = {
    mujoco.mjtObj.mjOBJ_BODY: ("body_pos", "body_quat", "body_ipos", "body_iquat", "body_mass", "body_inertia",
                               "body_subtreemass", "body_gravcomp", "body_dofnum",
                               "body_jntnum"),
    mujoco.mjtObj.mjOBJ_JOINT: ("jnt_type", "jnt_pos", "jnt_axis", "jnt_stiffness", "jnt_range", "jnt_limited",
                                "jnt_margin", "jnt_solref", "jnt_solimp", "jnt_user", "jnt_actfrcrange"),
    mujoco.mjtObj.mjOBJ_ACTUATOR: ("actuator_trntype", "actuator_dyntype", "actuator_gaintype",
                                   "actuator_biastype", "actuator_dynprm", "actuator_gainprm",
                                   "actuator_biasprm", "actuator_ctrlrange", "actuator_ctrllimited",
                                   "actuator_forcerange", "actuator_forcelimited", "actuator_gear",
                                   "actuator_actnum"),
    mujoco.mjtObj.mjOBJ_SITE: ("site_pos", "site_quat"),
}
_TWIN_DOF_FIELDS = ("dof_armature", "dof_damping", "dof_frictionloss", "dof_invweight0", "dof_M0", "dof_solref",
                    "dof_solimp")
_TWIN_OPT = ("timestep", "gravity", "wind", "magnetic", "density", "viscosity", "impratio", "tolerance",
             "ls_tolerance", "noslip_tolerance", "iterations", "ls_iterations", "noslip_iterations",
             "integrator", "cone", "jacobian", "solver", "enableflags", "o_margin", "o_solref", "o_solimp",
             "o_friction", "sleep_tolerance")


def _names(model: mujoco.MjModel, kind, n: int) -> list[str]:
    return [mujoco.mj_id2name(model, kind, i) or "" for i in range(n)]


def twin_map(model: mujoco.MjModel, twin: mujoco.MjModel, kind) -> dict[int, int]:
    """``{twin id: model id}`` of the twin's elements of ``kind`` (body, joint, actuator, site), by name
    (the world body is 0 in both); KeyError where the scene has no element of a twin's name."""
    n = {mujoco.mjtObj.mjOBJ_BODY: "nbody", mujoco.mjtObj.mjOBJ_JOINT: "njnt",
         mujoco.mjtObj.mjOBJ_ACTUATOR: "nu", mujoco.mjtObj.mjOBJ_SITE: "nsite"}[kind]
    out = {}
    for k, name in enumerate(_names(twin, kind, getattr(twin, n))):
        j = 0 if kind == mujoco.mjtObj.mjOBJ_BODY and k == 0 else mujoco.mj_name2id(model, kind, name) if name else -1
        if j < 0:
            raise KeyError(f"cup_free_twin: the scene has no {n[1:]} named {name!r} (twin's {k})")
        out[k] = j
    return out


def _twin_differs(model: mujoco.MjModel, twin: mujoco.MjModel) -> str | None:
    """The first value in which ``twin`` is not the arm of ``model`` (None: none): the mapped elements'
    :data:`_TWIN_FIELDS`, the dofs' :data:`_TWIN_DOF_FIELDS`, the options; the twin only joints, no
    actuator states, tendons, equalities, sensors, plugins or mocap bodies."""
    for what in ("na", "ntendon", "neq", "nsensor", "nplugin", "nmocap", "nflex"):
        if getattr(twin, what):
            return f"twin's {what} = {getattr(twin, what)}"
    try:
        maps = {kind: twin_map(model, twin, kind) for kind in _TWIN_FIELDS}
    except KeyError as exc:
        return str(exc)
    for kind, fields in _TWIN_FIELDS.items():
        k = np.array(list(maps[kind]), dtype=int)
        j = np.array([maps[kind][x] for x in k], dtype=int)
        if kind == mujoco.mjtObj.mjOBJ_BODY:  # the world's subtree holds the cups in the scene
            k, j = k[1:], j[1:]
        for f in fields:
            a, b = np.asarray(getattr(twin, f))[k], np.asarray(getattr(model, f))[j]
            if a.tobytes() != b.tobytes():
                return f"{f} of {list(k)}"
    jm = maps[mujoco.mjtObj.mjOBJ_JOINT]
    one = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    if twin.nv != len(jm) or any(int(twin.jnt_type[t]) not in one for t in jm):
        return "twin's joints are not hinges or slides (one dof each)"
    t = np.array(list(jm), dtype=int)
    j = np.array([jm[x] for x in t], dtype=int)
    for f in _TWIN_DOF_FIELDS:
        if np.asarray(getattr(twin, f))[twin.jnt_dofadr[t]].tobytes() != np.asarray(getattr(model, f))[model.jnt_dofadr[j]].tobytes():
            return f"{f} of joints {list(t)}"
    for f in _TWIN_OPT:
        if np.asarray(getattr(twin.opt, f)).tobytes() != np.asarray(getattr(model.opt, f)).tobytes():
            return f"opt.{f}"
    free = int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
    if (twin.opt.disableflags | free) != (model.opt.disableflags | free):
        return "opt.disableflags"
    return None


def cup_free_twin(model: mujoco.MjModel) -> tuple[mujoco.MjModel, mujoco.MjData] | None:
    """The scene of ``model`` without its free cups, contacts disabled, and an mjData of it; None where
    ``model`` is no :func:`build_model` scene with free cups, or the twin is not its arm value for value.

    While the cups sleep and no contact is possible, MuJoCo's step of the scene moves the arm as this
    twin's step does, bit for bit (one tree, 7 dofs instead of 25, no island bookkeeping, no geoms instead
    of 70: without contacts they only have their poses computed; tests/test_contact_gate.py): :func:`vicdmp._kernels.run` makes those steps on it. Built once per
    scene (kept while the scene lives) from :func:`build_model`'s arguments without the cups, then given the
    scene's current body masses, centres of mass and inertias (a trial's :func:`set_bottle_mass` in place),
    its constants (``mj_setConst``, ``stat.meaninertia`` as the compiler sets it) and checked against the
    scene (:func:`_twin_differs`, by name): any other difference gives None (every step on the scene).
    """
    args = _BUILT.get(model)
    if args is None:
        return None
    pair = _TWINS.get(model)
    if pair is None:
        twin = _build_model(args[0], args[1], args[2], [], None, geoms=False)
        twin.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        pair = _TWINS[model] = (twin, mujoco.MjData(twin))
    twin, data = pair
    try:
        bodies = twin_map(model, twin, mujoco.mjtObj.mjOBJ_BODY)
    except KeyError as exc:
        log.debug("%s", exc)
        return None
    k = np.array(list(bodies)[1:], dtype=int)
    j = np.array([bodies[x] for x in k], dtype=int)
    fields = ("body_mass", "body_ipos", "body_iquat", "body_inertia")
    if any(getattr(twin, f)[k].tobytes() != getattr(model, f)[j].tobytes() for f in fields):
        for f in fields:
            getattr(twin, f)[k] = getattr(model, f)[j]
        _mass_constants(twin, data)
    why = _twin_differs(model, twin)
    if why is not None:
        log.debug("cup_free_twin: not the scene's arm (%s)", why)
        return None
    return pair


#: contype / conaffinity bit that takes over bit 1 (MuJoCo's default) on every moving geom: a body
#: that can never reach the table or the static cups loses bit 1, so it no longer pairs with them
#: and pairs with everything else exactly as before (:func:`_filter_unreachable_pairs`).
_MOVING_BIT = 4


def _reach(model: mujoco.MjModel, data: mujoco.MjData, body: int) -> tuple[np.ndarray, float] | None:
    """A fixed point and a radius about it containing the body's geoms in every joint configuration.

    The point is the anchor of the body's first joint; the radius adds the (rigid) distances
    between consecutive joint anchors of its chain and the farthest reach of its geoms (bounding
    spheres) from its last joint's anchor (triangle inequality). None unless every joint of the
    chain is a hinge (a slide or free joint can carry it anywhere).
    """
    joints = []
    b = body
    while b > 0:
        joints = list(range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b])) + joints
        b = model.body_parentid[b]
    if not joints or any(model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in joints):
        return None
    anchors = data.xanchor[joints]
    geoms = np.flatnonzero(model.geom_bodyid == body)
    reach = max(np.linalg.norm(data.geom_xpos[g] - anchors[-1]) + model.geom_rbound[g] for g in geoms)
    return anchors[0], float(np.sum(np.linalg.norm(np.diff(anchors, axis=0), axis=1)) + reach)


def _distance_to_geoms(model: mujoco.MjModel, data: mujoco.MjData, p: np.ndarray, geoms: np.ndarray) -> float:
    """A lower bound on the distance from ``p`` to the nearest of the static ``geoms``: exact for boxes,
    else their bounding spheres'."""
    local = np.einsum("gji,gj->gi", data.geom_xmat[geoms].reshape(-1, 3, 3), p - data.geom_xpos[geoms])
    half = model.geom_size[geoms]
    box = np.linalg.norm(local - np.clip(local, -half, half), axis=1)
    sphere = np.linalg.norm(p - data.geom_xpos[geoms], axis=1) - model.geom_rbound[geoms]
    return float(np.min(np.where(model.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_BOX, box, sphere)))


def _filter_unreachable_pairs(model: mujoco.MjModel, clearance: float = 0.01) -> list[str]:
    """Drop from collision detection the pairs of an arm body and a static table / cup geom that can never touch.

    A body whose reach sphere (:func:`_reach`, plus ``clearance`` m and the geoms' margins)
    stays clear of every static scene geom (the table, cups without free joint) in any joint
    configuration moves contype / conaffinity bit 1 to :data:`_MOVING_BIT`; every other moving
    geom gets that bit beside bit 1 (its pairs unchanged). MuJoCo then skips the impossible pairs
    in its broadphase; a pair that cannot touch produces no contact, so the physics is unchanged
    (on the default scene: panda_link1 and panda_link2, about 2 % of mj_step). Returns the bodies filtered.
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    static = model.body_weldid[model.geom_bodyid] == 0
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(model.ngeom)]
    scene = np.array([g for g in np.flatnonzero(static) if names[g] == "table" or names[g].startswith("cup_")], int)
    if not scene.size:
        return []
    margin = float(np.max(model.geom_margin[scene]))
    others = np.setdiff1d(np.arange(model.ngeom), scene)
    for attr in ("geom_contype", "geom_conaffinity"):  # bit 1 mirrored on every geom but the scene's
        arr = getattr(model, attr)
        arr[others] |= np.where(arr[others] & 1, _MOVING_BIT, 0).astype(arr.dtype)
    far, clear = [], {}  # clear: the distance from a reach centre to the nearest scene geom
    for b in range(1, model.nbody):
        geoms = np.flatnonzero(model.geom_bodyid == b)
        bound = None if model.body_weldid[b] == 0 or not geoms.size else _reach(model, data, b)
        if bound is None:
            continue
        centre, radius = bound
        reach = radius + clearance + margin + float(np.max(model.geom_margin[geoms]))
        key = tuple(centre)
        if key not in clear:
            clear[key] = _distance_to_geoms(model, data, centre, scene)
        if clear[key] > reach:
            model.geom_contype[geoms] &= ~1
            model.geom_conaffinity[geoms] &= ~1
            far.append(model.body(b).name)
    for b in range(model.nbody):  # the broadphase's per-body masks: the union of the body's geoms'
        geoms = np.flatnonzero(model.geom_bodyid == b)
        if geoms.size:
            model.body_contype[b] = np.bitwise_or.reduce(model.geom_contype[geoms])
            model.body_conaffinity[b] = np.bitwise_or.reduce(model.geom_conaffinity[geoms])
    return far


def _check_cups_clear_of_base(model: mujoco.MjModel, scene_cfg: Mapping, cup_names: Sequence[str]) -> None:
    """A cup whose footprint overlaps the robot base's is a config error (:func:`cups_on_base`)."""
    for name, message in cups_on_base(scene_cfg, cup_names, _base_hull(model)).items():
        raise InputError(f"scene.cups.{name}: {message}")


def _base_points(model: mujoco.MjModel) -> np.ndarray | None:
    """The vertices (n, 2) of the world body's meshes (panda_link0) projected onto the table, or None."""
    pts = []
    for g in np.flatnonzero((model.geom_bodyid == 0) & (model.geom_type == mujoco.mjtGeom.mjGEOM_MESH)):
        mid = model.geom_dataid[g]
        V = model.mesh_vert[model.mesh_vertadr[mid] : model.mesh_vertadr[mid] + model.mesh_vertnum[mid]]
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, model.geom_quat[g])
        pts.append((V @ R.reshape(3, 3).T + model.geom_pos[g])[:, :2])
    return np.concatenate(pts) if pts else None


def _base_hull(model: mujoco.MjModel) -> np.ndarray | None:
    """Counter-clockwise convex hull (n, 2) of :func:`_base_points`, kept per base (:func:`_hull_of`)."""
    pts = _base_points(model)
    if pts is None:
        return None
    return _hull_of(pts.tobytes())


@functools.lru_cache(maxsize=8)
def _hull_of(points: bytes) -> np.ndarray:
    """:func:`convex_hull_2d` of the (n, 2) float64 points in ``points``' bytes, read-only, kept for the last
    8 bases: a job's trials move their cups in one model, and the hull of a base's ≈ 100 points (np.unique
    of rows, the monotone chain in Python) was ≈ 1.1 ms of every trial's cups check."""
    hull = convex_hull_2d(np.frombuffer(points, dtype=np.float64).reshape(-1, 2))
    hull.flags.writeable = False
    return hull


def convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Vertices (n, 2) of the convex hull of 2-D ``points``, counter-clockwise, without collinear points.

    Andrew's monotone chain (Andrew 1979): numpy alone, where scipy.spatial's import would cost a
    rollout job more than the whole hull (tests/test_scene.py compares it with scipy's ConvexHull).
    """
    pts = np.unique(np.asarray(points, dtype=float), axis=0)  # sorted by x, then y
    if len(pts) < 3:
        return pts

    def chain(seq):
        out: list = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = chain(pts), chain(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


@functools.cache
def _robot_base_hull() -> np.ndarray | None:
    """:func:`_base_hull` of the bare URDF model (compiles in a few ms, for the config check)."""
    return _base_hull(mujoco.MjSpec.from_string(_urdf_text()).compile())


def cups_on_base(scene_cfg: Mapping, cup_names: Sequence[str] | None = None,
                 hull: np.ndarray | None = None) -> dict[str, str]:
    """The cups whose footprint overlaps the robot base, each with the reason (empty: none).

    The base and the static cups are both fused into the world body, so MuJoCo
    would never report their contact: the overlap is checked on the convex hull
    of the base mesh's vertices projected onto the table (``hull``; default the
    bare URDF model's).
    """
    hull = _robot_base_hull() if hull is None else hull
    if hull is None:
        return {}
    r = float(scene_cfg["cup"]["radius"])
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    bad = {}
    for name in scene_cfg["cups"] if cup_names is None else cup_names:
        c = np.asarray(scene_cfg["cups"][name], dtype=float)[:2]
        a, b = hull, np.roll(hull, -1, axis=0)
        ab = b - a
        s = np.clip(np.einsum("ij,ij->i", c - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
        dist = float(np.min(np.linalg.norm(a + s[:, None] * ab - c, axis=1)))
        inside = bool(np.all(ab[:, 0] * (c[1] - a[:, 1]) - ab[:, 1] * (c[0] - a[:, 0]) >= 0.0))
        if inside or dist < r:
            bad[name] = (
                f"a cup of radius {r} m at ({c[0]:g}, {c[1]:g}) m overlaps the robot base "
                f"(panda_link0 spans x [{lo[0]:.3f}, {hi[0]:.3f}] m, y [{lo[1]:.3f}, {hi[1]:.3f}] m in the base frame); "
                "expected its footprint outside the base"
            )
    return bad


def arm_indices(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """qpos addresses, dof addresses and actuator ids of the 7 arm joints, each shape (7,)."""
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINTS]
    if min(jids) < 0:
        raise ValueError("model: not a vicdmp scene (arm joints panda_joint1..7 missing)")
    aids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"motor{i}") for i in range(1, 8)]
    return (
        np.array([model.jnt_qposadr[j] for j in jids]),
        np.array([model.jnt_dofadr[j] for j in jids]),
        np.array(aids),
    )


def scene_ids(model: mujoco.MjModel) -> dict:
    """Ids of the named elements the rollout needs (-1 where absent).

    Returns
    -------
    dict
        ``tcp_site``, ``mouth_site``, ``bottle_body``, ``bottle_geoms`` (array),
        ``cup_geoms`` (array, all cups), ``table_geom``, ``cups`` {name: geom ids}.
    """

    def oid(kind, name):
        return mujoco.mj_name2id(model, kind, name)

    bottle_body = oid(mujoco.mjtObj.mjOBJ_BODY, "bottle")
    geom_names = [model.geom(i).name for i in range(model.ngeom)]
    cups: dict[str, list[int]] = {}
    for i, n in enumerate(geom_names):
        if n.startswith("cup_"):
            cups.setdefault(n[4:].rsplit("_", 1)[0], []).append(i)
    return {
        "tcp_site": oid(mujoco.mjtObj.mjOBJ_SITE, "tcp"),
        "mouth_site": oid(mujoco.mjtObj.mjOBJ_SITE, "bottle_mouth"),
        "bottle_body": bottle_body,
        "bottle_geoms": np.array([i for i in range(model.ngeom) if bottle_body >= 0 and model.geom_bodyid[i] == bottle_body], dtype=int),
        "cup_geoms": np.array(sorted(g for ids in cups.values() for g in ids), dtype=int),
        "table_geom": oid(mujoco.mjtObj.mjOBJ_GEOM, "table"),
        "cups": {k: np.array(v, dtype=int) for k, v in cups.items()},
    }
