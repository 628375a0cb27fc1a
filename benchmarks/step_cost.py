"""Where one MuJoCo step of the pouring scene goes, and what collision pruning could still save.

    python benchmarks/step_cost.py [--config config.yaml] [--bottle plastic] [--reps 7] [--n 3000]

The default scene (free cups that fall asleep, the bottle in the hand), the arm held by
constant gravity torques at the experiments' start pose after 300 settling steps, as
``benchmarks/free_cups.py`` part 1. For each variant of the compiled model, interleaved
``--reps`` times so that the machine's load changes all alike, the CPU time (one thread)
per call of ``mj_step`` and of the pieces of its position stage that can be called alone
(``mj_kinematics``, ``mj_collision``, ``mj_makeConstraint``), min and median over the
repetitions, then MuJoCo's own timers (``d.timer``, wall clock: noisy on a loaded machine).

Variants that keep the physics (the same contacts in the same order):

- ``as built``: :func:`vicdmp.sim.scene.build_model`, with the bindings' profiling timer;
- ``timers off``: the same model, MuJoCo's timers off (:func:`vicdmp._kernels.engine_timers_off`,
  as in every rollout's loop);
- ``excludes as bitmasks``: the SRDF's body excludes turned into contype / conaffinity bits
  (one bit per (body, mask) class), so excluded pairs leave the broadphase at its bitmask test
  instead of at the exclusion search;
- ``midphase off``: ``mjDSBL_MIDPHASE``, every geom pair of two multi-geom bodies tested directly
  instead of through their bounding-volume trees (MuJoCo sorts the midphase's contacts into the
  order of the direct test, so the contacts are the same);
- ``contacts off (gated)``: the contact-free copy of the model that the rollouts step where the
  contact gate passes (:mod:`vicdmp.sim.contact_gate`; here, cups asleep and the arm clear, the
  same physics): what a gated step costs in MuJoCo (the gate's own test, ~1 µs, is not included).

Attribution only (all with the timers on) (they drop geoms from collision, so they change the physics when those
geoms touch something): the cups', the world body's (table and robot base), the fingers',
links 3-7's and every geom's collision switched off. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

REPO = Path(__file__).resolve().parents[1]


def excludes_as_bitmasks(m: mujoco.MjModel, max_bits: int = 31) -> bool:
    """Replace the model's geom masks by one bit per (body, contype, conaffinity) class with the
    excluded body pairs left out: the same pairs pass MuJoCo's bitmask-and-exclude tests. False
    (model unchanged) when there are more classes than bits."""
    coll = np.flatnonzero((m.geom_contype | m.geom_conaffinity) != 0)
    key = {int(g): (int(m.geom_bodyid[g]), int(m.geom_contype[g]), int(m.geom_conaffinity[g])) for g in coll}
    classes = sorted(set(key.values()))
    if len(classes) > max_bits:
        return False
    excluded = {int(s) for s in m.exclude_signature}
    bit = {c: 1 << i for i, c in enumerate(classes)}
    aff = dict.fromkeys(classes, 0)
    for a in classes:
        for b in classes:
            lo, hi = sorted((a[0], b[0]))
            if ((a[1] & b[2]) or (b[1] & a[2])) and ((lo << 16) + hi) not in excluded:
                aff[a] |= bit[b]
    for g, c in key.items():
        m.geom_contype[g], m.geom_conaffinity[g] = bit[c], aff[c]
    _body_masks(m)
    return True


def _body_masks(m: mujoco.MjModel) -> None:
    for b in range(m.nbody):
        g = np.flatnonzero(m.geom_bodyid == b)
        if g.size:
            m.body_contype[b] = np.bitwise_or.reduce(m.geom_contype[g])
            m.body_conaffinity[b] = np.bitwise_or.reduce(m.geom_conaffinity[g])


def _off(m: mujoco.MjModel, geoms) -> mujoco.MjModel:
    m.geom_contype[geoms] = 0
    m.geom_conaffinity[geoms] = 0
    _body_masks(m)
    return m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=REPO / "config.yaml")
    ap.add_argument("--bottle", default="plastic")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--n", type=int, default=3000, help="calls per timing")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO / "src"))
    from vicdmp.config import load
    from vicdmp.sim.kinematics import PandaKinematics
    from vicdmp.sim.rollout import set_arm_state
    from vicdmp.sim.scene import arm_indices, build_model, scene_ids

    cfg = load(args.config)
    scene = cfg["scene"]
    kin = PandaKinematics.from_config(cfg["robot"], scene["gravity"])
    q = kin.ik(cfg["generate"]["start_position"], cfg["generate"]["start_quat"], np.asarray(cfg["robot"]["q_home"], float))

    def build():
        return build_model(cfg["robot"], scene, scene["bottles"][args.bottle])

    m0 = build()
    ids = scene_ids(m0)
    names = [m0.body(int(m0.geom_bodyid[g])).name for g in range(m0.ngeom)]
    fingers = [g for g in range(m0.ngeom) if "finger" in names[g]]
    links = [g for g in range(m0.ngeom) if names[g] in {f"panda_link{i}" for i in range(3, 8)}]
    bits = build()
    ok = excludes_as_bitmasks(bits)
    variants = {"as built": m0, "timers off": m0}
    if ok:
        variants["excludes as bitmasks"] = bits
    nomid = build()
    nomid.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    variants["midphase off"] = nomid
    from vicdmp.sim.contact_gate import contact_free_model

    variants["contacts off (gated)"] = contact_free_model(build())
    variants |= {
        "(cups off)": _off(build(), ids["cup_geoms"]),
        "(world off)": _off(build(), np.flatnonzero(m0.geom_bodyid == 0)),
        "(fingers off)": _off(build(), fingers),
        "(links 3-7 off)": _off(build(), links),
        "(all off)": _off(build(), np.arange(m0.ngeom)),
    }
    datas = {}
    for k, m in variants.items():
        d = mujoco.MjData(m)
        set_arm_state(m, d, q)
        _, da, aa = arm_indices(m)
        for _ in range(300):
            d.ctrl[aa] = d.qfrc_bias[da]
            mujoco.mj_step(m, d)
        d.ctrl[aa] = d.qfrc_bias[da]  # held from here on
        datas[k] = (d, aa, da)
    datas["timers off"] = (mujoco.MjData(m0), *datas["as built"][1:])
    mujoco.mj_copyData(datas["timers off"][0], m0, datas["as built"][0])
    gated = variants["contacts off (gated)"]  # settled with contacts (the cups asleep on the table), then gated
    datas["contacts off (gated)"] = (mujoco.MjData(gated), *datas["as built"][1:])
    mujoco.mj_copyData(datas["contacts off (gated)"][0], gated, datas["as built"][0])
    funcs = {"mj_step": mujoco.mj_step, "mj_kinematics": mujoco.mj_kinematics,
             "mj_collision": mujoco.mj_collision, "mj_makeConstraint": mujoco.mj_makeConstraint}
    res = {(k, f): [] for k in variants for f in funcs}
    from vicdmp import _kernels

    for _ in range(args.reps):
        for k, m in variants.items():
            d, aa, da = datas[k]
            if k == "timers off":
                _kernels.engine_timers_off()
            else:
                _kernels.engine_timers_restore()
            for f, fn in funcs.items():
                if f == "mj_step":  # the whole loop in C (constant torques)
                    t0 = time.thread_time()
                    fn(m, d, nstep=args.n)
                else:
                    t0 = time.thread_time()
                    for _ in range(args.n):
                        fn(m, d)
                res[(k, f)].append((time.thread_time() - t0) / args.n * 1e6)
    print(f"MuJoCo {mujoco.__version__}; ngeom {m0.ngeom}, nbody {m0.nbody}, nexclude {m0.nexclude}; "
          f"CPU µs per call (min / median of {args.reps}); a Python call costs ~0.3 µs of each but mj_step's (stepped in C)")
    print(f"{'variant':24s}" + "".join(f"{f:>22s}" for f in funcs) + f"{'ncon':>6s}")
    for k in variants:
        cells = "".join(f"{min(res[(k, f)]):10.2f} /{np.median(res[(k, f)]):8.2f}   " for f in funcs)
        print(f"{k:24s}{cells}{datas[k][0].ncon:6d}")
    base = min(res[("as built", "mj_step")])
    for k in variants:
        print(f"  mj_step {k:24s} {min(res[(k, 'mj_step')]) / base:5.3f} x as built")
    _kernels.engine_timers_restore()
    d = datas["as built"][0]
    print("MuJoCo's timers of 'as built' (wall clock, µs per call):")
    for name in ("STEP", "POSITION", "POS_KINEMATICS", "POS_INERTIA", "POS_COLLISION", "COL_BROAD", "COL_NARROW",
                 "POS_MAKE", "POS_PROJECT", "VELOCITY", "ACTUATION", "CONSTRAINT", "ADVANCE"):
        t = d.timer[int(getattr(mujoco.mjtTimer, f"mjTIMER_{name}"))]
        if t.number:
            print(f"  {name:16s} {t.duration / t.number * 1e6:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
