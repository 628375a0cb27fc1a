"""The contact gate: steps on which MuJoCo's collision detection certainly finds nothing skip it.

Most steps of a rollout have no contact at all: the arm is in the air, the free cups sleep on
the table (MuJoCo does not collide a sleeping body with static ones or with another sleeping
one). On such a step MuJoCo's collision stage (the broadphase's bounding boxes of every geom,
the cups' 17 each, its sweep and the midphase's box tests: a third of ``mj_step``) returns no
contact, and every later stage reads ``ncon = 0``. So that step is the same, bit for bit, when it
is made on a copy of the model with contacts disabled (``mjDSBL_CONTACT``: ``mj_collision``
returns at once with ``ncon = 0``; the other uses of the flag are all "or ``ncon`` is 0").

:func:`contact_gate` builds, for a compiled scene, the bounding volumes of
:func:`vicdmp._kernels.contact_free`, which decides per step in the compiled loop:

- every moving arm body (a chain of hinges from the world, with the bodies welded to it) is a
  capsule containing the convex hulls of its collision geoms (MuJoCo collides meshes as their
  convex hulls), in the body's frame;
- every static geom (the world body's: the table, the robot base) is its own box, or a capsule
  containing its hull;
- every free body (a cup) is a box containing its geoms in its frame, and the gate passes only
  while all of them sleep (awake, a cup touches the table: contacts every step);
- the pairs are those MuJoCo would test: contype / conaffinity, the excluded body pairs, welded
  bodies and the parent filter as in its broadphase, so an excluded pair (e.g. link 3 and the
  table) never blocks the gate.

The loop knows MuJoCo's positions of the previous step (at q_k) and steps at
q_{k+1} = q_k + dt v_{k+1}; every arm capsule grows by dt Σ_j |v_j| ρ_j, ρ_j the reach of
the body's capsule ends from joint j's anchor (rigid distances along the chain), plus the
geoms' margins and 0.1 mm. A scene with anything else that collides (a mocap obstacle, a slide
joint, predefined pairs, flexes, planes) gets no gate (None): every step then collides.
tests/test_contact_gate.py checks that no step the gate passes has a contact, and that rollouts
with and without the gate are the same bit for bit.
"""

from __future__ import annotations

import weakref

import numpy as np

__all__ = ["contact_gate", "build_contact_gate", "contact_free_model", "twin_stepper", "GATE_SLACK"]

#: m, added to every bounding volume's radius besides the geoms' margins and the step's motion.
GATE_SLACK = 1.0e-4


def _rotation(quat) -> np.ndarray:
    import mujoco

    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    return R.reshape(3, 3)


def _geom_points(model, g: int) -> np.ndarray | None:
    """Points in the geom's body frame whose convex hull contains geom ``g`` (None: a type not bounded)."""
    import mujoco

    t = int(model.geom_type[g])
    s = model.geom_size[g]
    corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], dtype=float)
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        V = model.mesh_vert[model.mesh_vertadr[mid]: model.mesh_vertadr[mid] + model.mesh_vertnum[mid]]
        V = np.asarray(V, dtype=float)
    elif t == mujoco.mjtGeom.mjGEOM_BOX:
        V = corners * s
    elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:  # a circumscribed 32-gon at both ends
        n = 32
        a = 2 * np.pi * np.arange(n) / n
        ring = np.c_[np.cos(a), np.sin(a)] * (s[0] / np.cos(np.pi / n))
        V = np.r_[np.c_[ring, np.full(n, -s[1])], np.c_[ring, np.full(n, s[1])]]
    elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
        V = corners * s[0]
    elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        V = corners * [s[0], s[0], s[1] + s[0]]
    elif t == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        V = corners * s[:3]
    else:
        return None
    return V @ _rotation(model.geom_quat[g]).T + model.geom_pos[g]


def _capsule(P: np.ndarray) -> np.ndarray:
    """(end 0, end 1, radius) of a capsule containing the points P (n, 3): along their principal axis,
    the ends pulled in by the fraction of the radius that gives the smallest volume."""
    c = P.mean(axis=0)
    _, _, Vt = np.linalg.svd(P - c, full_matrices=False)
    a = Vt[0]
    t = (P - c) @ a
    off = (P - c) - np.outer(t, a)
    perp2 = np.einsum("ij,ij->i", off, off)
    r0 = np.sqrt(perp2.max())
    best = None
    for f in np.linspace(0.0, 1.0, 11):
        lo, hi = t.min() + f * r0, t.max() - f * r0
        if lo > hi:
            lo = hi = 0.5 * (t.min() + t.max())
        d = np.clip(t, lo, hi) - t
        r = float(np.sqrt((perp2 + d * d).max())) * (1 + 1e-12)
        vol = np.pi * r * r * (hi - lo) + 4.0 / 3.0 * np.pi * r ** 3
        if best is None or vol < best[0]:
            best = (vol, c + lo * a, c + hi * a, r)
    return np.r_[best[1], best[2], best[3]]


def contact_gate(model, dofs) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`build_contact_gate`, from a cache keyed by everything of the model it reads: a job's
    trials share their scene's gate (the free cups' placement and the bottle's mass do not change it).
    The float array is a fresh copy each call (the gate writes into its scratch block)."""
    import hashlib

    import mujoco

    m = model
    first = np.minimum(m.body_jntadr, m.njnt - 1)
    free = (m.body_jntadr >= 0) & (m.body_jntnum > 0) & (m.jnt_type[first] == mujoco.mjtJoint.mjJNT_FREE)
    h = hashlib.blake2b(digest_size=16)
    for a in (m.geom_type, m.geom_size, m.geom_pos, m.geom_quat, m.geom_bodyid, m.geom_contype, m.geom_conaffinity,
              m.geom_margin, m.geom_gap, m.geom_dataid, m.body_pos[~free], m.body_quat[~free], m.body_parentid,
              m.body_weldid, m.body_mocapid, m.body_rootid, m.body_jntadr, m.body_jntnum, m.body_dofnum, m.jnt_type,
              m.jnt_pos, m.jnt_axis, m.jnt_dofadr, m.exclude_signature,
              m.mesh_vertadr, m.mesh_vertnum, m.mesh_vert, np.asarray(list(dofs), dtype=np.int64),
              np.array([m.opt.timestep, m.opt.disableflags, m.npair, m.nflex], dtype=float)):
        h.update(np.ascontiguousarray(a).tobytes())
        h.update(b"|")
    key = h.digest()
    if key not in _CACHE:
        if len(_CACHE) >= 16:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = build_contact_gate(model, dofs)
    gate = _CACHE[key]
    return None if gate is None else (gate[0].copy(), gate[1])


_CACHE: dict = {}


def build_contact_gate(model, dofs) -> tuple[np.ndarray, np.ndarray] | None:
    """The gate's arrays ``(gf, gi)`` for :func:`vicdmp._kernels.contact_free` on ``model``, or None.

    Parameters
    ----------
    model : mujoco.MjModel
        The compiled scene, as the episode steps it (cups placed, bottle set).
    dofs : array_like of int
        The dof addresses of the velocity view the loop passes (the arm's 7): every arm body's
        chain must consist of these hinges.

    Returns
    -------
    (gf, gi) or None
        float64 and int64 arrays in the layout of :mod:`vicdmp._kernels` (``G_*``); None where the
        scene has a colliding part the gate does not bound (then every step collides).
    """
    import mujoco

    from vicdmp import _kernels as K

    m = model
    if m.npair or m.nflex:
        return None
    dofs = [int(x) for x in dofs]
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    collides = (m.geom_contype | m.geom_conaffinity) != 0
    weld = m.body_weldid
    HINGE, FREE = mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_FREE

    def chain(b):
        joints = []
        while b > 0:
            joints = list(range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])) + joints
            b = m.body_parentid[b]
        return joints

    kind = {}  # body -> "static" | "arm" | "sleeper" | "mover"
    for b in sorted({int(x) for x in m.geom_bodyid[collides]}):
        joints = chain(b)
        if m.body_mocapid[weld[b]] >= 0:
            kind[b] = "mover"  # a mocap body: moved from Python only, between the loop's calls
        elif weld[b] == 0:
            kind[b] = "static"
        elif all(m.jnt_type[j] == HINGE for j in joints) and all(m.jnt_dofadr[j] in dofs for j in joints):
            kind[b] = "arm"
        elif (len(joints) == 1 and m.jnt_type[joints[0]] == FREE and m.body_parentid[b] == 0
              and int(np.sum(m.body_rootid == b)) == 1):
            kind[b] = "sleeper"
        else:
            return None
    arm = [b for b in kind if kind[b] == "arm"]
    sleepers = [b for b in kind if kind[b] in ("sleeper", "mover")]  # boxes at their bodies' poses
    static = [int(g) for g in np.flatnonzero(collides) if kind[int(m.geom_bodyid[g])] == "static"]
    # the pairs MuJoCo's broadphase and bitmask filters leave (mujoco engine_collision_driver.c)
    g = np.flatnonzero(collides)
    g1, g2 = np.meshgrid(g, g, indexing="ij")
    up = g1 < g2
    g1, g2 = g1[up], g2[up]
    b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
    w1, w2 = weld[b1], weld[b2]
    ok = w1 != w2
    ok &= (m.body_dofnum[w1] != 0) | (m.body_dofnum[w2] != 0)
    ok &= ((m.geom_contype[g1] & m.geom_conaffinity[g2]) != 0) | ((m.geom_contype[g2] & m.geom_conaffinity[g1]) != 0)
    lo, hi = np.minimum(b1, b2), np.maximum(b1, b2)
    ok &= ~np.isin((lo.astype(np.int64) << 16) + hi, np.asarray(m.exclude_signature, dtype=np.int64))
    if not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT:
        pw1, pw2 = weld[m.body_parentid[w1]], weld[m.body_parentid[w2]]
        ok &= ~((w1 != 0) & (w2 != 0) & ((w1 == pw2) | (w2 == pw1)))
    ai = {b: k for k, b in enumerate(arm)}
    si = {geom: k for k, geom in enumerate(static)}
    ki = {b: k for k, b in enumerate(sleepers)}
    A = len(arm)
    pairs = set()
    bmask = np.zeros((len(static), A), dtype=np.int64)
    kmask = np.zeros((len(sleepers), A), dtype=np.int64)
    for x, y in zip(g1[ok], g2[ok]):
        bx, by = int(m.geom_bodyid[x]), int(m.geom_bodyid[y])
        kx, ky = kind[bx], kind[by]
        if kx == "arm" and ky == "arm":
            pairs.add((min(ai[bx], ai[by]), max(ai[bx], ai[by])))
        elif "arm" in (kx, ky):
            a, ob, og, ok_ = (ai[bx], by, int(y), ky) if kx == "arm" else (ai[by], bx, int(x), kx)
            if ok_ == "static":
                bmask[si[og], a] = 1
            else:
                kmask[ki[ob], a] = 1
        elif "mover" in (kx, ky) and "sleeper" in (kx, ky):
            return None  # a mocap body meets a sleeping one (MuJoCo tests that pair): not bounded
        # other pairs without an arm body: MuJoCo skips them while the sleepers sleep (or both are dof-less)
    # arm capsules (body frames) and their reach from each joint of their chain
    caps = np.zeros((A, 7))
    reach = np.zeros((A, len(dofs)))
    for b in arm:
        pts = [_geom_points(m, int(x)) for x in np.flatnonzero((m.geom_bodyid == b) & collides)]
        if any(p is None for p in pts):
            return None
        caps[ai[b]] = _capsule(np.concatenate(pts))
        R = data.xmat[b].reshape(3, 3)
        ends = data.xpos[b] + np.stack([caps[ai[b], :3], caps[ai[b], 3:6]]) @ R.T
        joints = chain(b)
        anchors = data.xanchor[joints]
        last = float(np.max(np.linalg.norm(ends - anchors[-1], axis=1)))
        steps = np.linalg.norm(np.diff(anchors, axis=0), axis=1)
        for k, j in enumerate(joints):
            reach[ai[b], dofs.index(int(m.jnt_dofadr[j]))] = float(np.sum(steps[k:])) + last
    # static geoms: boxes as themselves, other shapes as capsules (world frame)
    boxes, caps_s, bm, cm = [], [], [], []
    for k, geom in enumerate(static):
        if m.geom_type[geom] == mujoco.mjtGeom.mjGEOM_BOX:
            # axes by half size, thinnest first: the table's top separates most arm bodies at the first axis
            order = np.argsort(m.geom_size[geom], kind="stable")
            R = data.geom_xmat[geom].reshape(3, 3)[:, order]
            boxes.append(np.r_[data.geom_xpos[geom], R.reshape(-1), m.geom_size[geom][order]])
            bm.append(bmask[k])
        else:
            p = _geom_points(m, geom)
            if p is None:
                return None
            b = int(m.geom_bodyid[geom])
            pw = data.xpos[b] + p @ data.xmat[b].reshape(3, 3).T
            caps_s.append(_capsule(pw))
            cm.append(bmask[k])
    sboxes = np.zeros((len(sleepers), 6))
    for b in sleepers:
        pts = [_geom_points(m, int(x)) for x in np.flatnonzero((m.geom_bodyid == b) & collides)]
        if any(p is None for p in pts):
            return None
        P = np.concatenate(pts)
        lo_, hi_ = P.min(axis=0), P.max(axis=0)
        sboxes[ki[b]] = np.r_[0.5 * (lo_ + hi_), 0.5 * (hi_ - lo_) * (1 + 1e-12)]
    slack = GATE_SLACK + float(np.max(m.geom_margin, initial=0.0)) + float(np.max(m.geom_gap, initial=0.0))
    pair_list = sorted(pairs)
    gi = np.concatenate([
        np.array([A, len(pair_list), len(boxes), len(caps_s), len(sleepers), len(dofs)], dtype=np.int64),
        np.array(arm, dtype=np.int64),
        np.array(pair_list, dtype=np.int64).reshape(-1),
        np.array(bm, dtype=np.int64).reshape(-1),
        np.array(cm, dtype=np.int64).reshape(-1),
        np.array(sleepers, dtype=np.int64),
        np.array([kind[b] == "sleeper" for b in sleepers], dtype=np.int64),
        kmask.reshape(-1),
    ]).astype(np.int64)
    gf = np.concatenate([
        [float(m.opt.timestep), slack],
        caps.reshape(-1), reach.reshape(-1),
        np.array(boxes, dtype=float).reshape(-1), np.array(caps_s, dtype=float).reshape(-1),
        sboxes.reshape(-1), np.zeros(11 * A + 15),
    ]).astype(np.float64)
    assert gi.size == K.G_HEAD + A + 2 * len(pair_list) + (len(boxes) + len(caps_s)) * A + len(sleepers) * (2 + A)
    return gf, gi


def contact_free_model(model):
    """A copy of ``model`` with contacts disabled: the step :func:`vicdmp._kernels.run` makes where the gate passes."""
    import copy

    import mujoco

    free = copy.copy(model)
    free.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return free


def _spans(pairs) -> list[tuple[int, int, int]]:
    """(to, from, bytes) spans of 8-byte words copied from the (to, from) addresses ``pairs``, runs merged."""
    out: list[list[int]] = []
    for to, frm in sorted(pairs):
        if out and out[-1][0] + out[-1][2] == to and out[-1][1] + out[-1][2] == frm:
            out[-1][2] += 8
        else:
            out.append([to, frm, 8])
    return [tuple(x) for x in out]


def twin_stepper(model, data, twin, twin_data, gate) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The entries of :func:`vicdmp._kernels.run`'s ``lib`` after ``N_LIB`` (``L_TWIN_ON`` on) that step the
    gated rows on the cup-free ``twin`` of ``model`` (:func:`vicdmp.sim.scene.cup_free_twin`), and the bodies
    and dofs of ``model`` outside the twin; None where the twin does not apply.

    It applies where every body of ``model`` outside the twin is static, a mocap body, or a free body the
    ``gate`` requires asleep (a gated row's other trees all sleep, and nothing moves them: MuJoCo wakes
    a tree a force is applied to, so :func:`twin_forces_clear` must hold for a call of the loop). Elements
    are matched by name (:func:`vicdmp.sim.scene.twin_map`). The spans copy, where a run of twin rows
    starts, the joints' qpos, qvel, qacc_warmstart, the bodies' xfrc_applied and the time into the twin;
    before each twin step ctrl and qfrc_applied; after it the joints' qpos, qvel, qacc, qacc_warmstart,
    the bodies' xpos, xquat, xmat, xipos, ximat, the sites' site_xpos, site_xmat and the time back.
    """
    # a job's trials step one scene's data on one twin: their spans once (the addresses are the arrays')
    key = (model._address, twin._address, twin_data._address, model.nbody, model.njnt, model.nsite, model.nu,
           gate[1].tobytes())
    kept = _STEPPERS.get(data)
    if kept is not None and kept[0] == key:
        return kept[1]
    out = _twin_stepper(model, data, twin, twin_data, gate)
    _STEPPERS[data] = (key, out)
    return out


_STEPPERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _twin_stepper(model, data, twin, twin_data, gate):
    """:func:`twin_stepper` computed."""
    import mujoco

    from vicdmp import _kernels as K
    from vicdmp.sim.scene import twin_map

    O = mujoco.mjtObj
    try:
        bm, jm, am, sm = (twin_map(model, twin, k) for k in (O.mjOBJ_BODY, O.mjOBJ_JOINT, O.mjOBJ_ACTUATOR, O.mjOBJ_SITE))
    except KeyError:
        return None
    if twin.nu != model.nu or twin.na or model.na or twin.nmocap:
        return None  # every actuator of the scene in the twin, no actuator states, no mocap body in the twin
    gi = gate[1]
    A, P, S, C, Kn = (int(gi[k]) for k in (K.G_NARM, K.G_NPAIR, K.G_NBOX, K.G_NCAP, K.G_NSLEEP))
    o_sbody = K.G_HEAD + A + 2 * P + S * A + C * A
    asleep = {int(gi[o_sbody + k]) for k in range(Kn) if gi[o_sbody + Kn + k] != 0}
    inside = set(bm.values())
    outside = [b for b in range(model.nbody) if b not in inside]
    for b in outside:
        root = int(model.body_weldid[b])
        if not (root == 0 or model.body_mocapid[root] >= 0 or root in asleep):
            return None
        if root in asleep and int(np.sum(model.body_rootid == model.body_rootid[root])) != 1:
            return None  # a sleeping tree of more than its one body
    tj = sorted(jm)
    tdof = [int(twin.jnt_dofadr[t]) for t in tj]
    mdof = [int(model.jnt_dofadr[jm[t]]) for t in tj]
    tq = [int(twin.jnt_qposadr[t]) for t in tj]
    mq = [int(model.jnt_qposadr[jm[t]]) for t in tj]
    if any(int(twin.jnt_type[t]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)) for t in tj):
        return None
    inside_dofs = set(mdof)

    def words(arr_to, arr_from, rows_to, rows_from, width):
        a, b = arr_to.ctypes.data, arr_from.ctypes.data
        return [(a + 8 * (width * r + c), b + 8 * (width * f + c)) for r, f in zip(rows_to, rows_from) for c in range(width)]

    tb = sorted(bm)
    mb = [bm[t] for t in tb]
    ts = sorted(sm)
    ms = [sm[t] for t in ts]
    ta = sorted(am)
    ma = [am[t] for t in ta]
    t_time, m_time = twin_data._address + K.time_offset(), data._address + K.time_offset()
    D, T = data, twin_data
    enter = (words(T.qpos, D.qpos, tq, mq, 1) + words(T.qvel, D.qvel, tdof, mdof, 1)
             + words(T.qacc_warmstart, D.qacc_warmstart, tdof, mdof, 1)
             + words(T.xfrc_applied, D.xfrc_applied, tb, mb, 6) + [(t_time, m_time)])
    each = words(T.ctrl, D.ctrl, ta, ma, 1) + words(T.qfrc_applied, D.qfrc_applied, tdof, mdof, 1)
    out = (words(D.qpos, T.qpos, mq, tq, 1) + words(D.qvel, T.qvel, mdof, tdof, 1) + words(D.qacc, T.qacc, mdof, tdof, 1)
           + words(D.qacc_warmstart, T.qacc_warmstart, mdof, tdof, 1) + [(m_time, t_time)])
    for f, w in (("xpos", 3), ("xquat", 4), ("xmat", 9), ("xipos", 3), ("ximat", 9)):
        out += words(getattr(D, f), getattr(T, f), mb, tb, w)
    for f, w in (("site_xpos", 3), ("site_xmat", 9)):
        out += words(getattr(D, f), getattr(T, f), ms, ts, w)
    groups = [_spans(enter), _spans(each), _spans(out)]
    warn = twin_data.warning.number
    head = [1, twin._address, twin_data._address, twin_data._address + K._sizes_offset() + 12, warn.ctypes.data,
            warn.shape[0], *(len(g) for g in groups)]
    assert len(head) == K.L_SPANS - K.N_LIB and warn.strides[0] == 8
    tail = np.array(head + [x for g in groups for span in g for x in span], dtype=np.int64)
    return tail, np.array(outside, dtype=np.int64), np.array(sorted(set(range(model.nv)) - inside_dofs), dtype=np.int64)


def twin_forces_clear(data, bodies, dofs) -> bool:
    """True where no force is applied to the bodies and dofs outside the twin (:func:`twin_stepper`'s):
    MuJoCo wakes a sleeping tree with any nonzero byte in its ``xfrc_applied`` or ``qfrc_applied``."""
    return not (data.xfrc_applied[bodies].view(np.int64).any() or data.qfrc_applied[dofs].view(np.int64).any())
