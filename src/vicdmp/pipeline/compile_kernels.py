"""Rules `compile_kernels_part` and `compile_kernels`: the numba kernels compiled once into the shared cache.

Every ``simulate`` (and ``sim_vs_real``) job takes the stamp of ``compile_kernels`` as an input, so
the kernels are compiled before any rollout rather than by each of the first jobs at the same time
(≈ 13 s CPU each); the later jobs load them from ``NUMBA_CACHE_DIR`` (set by the workflow to a
project-local folder, the same on every node of a cluster). The rules' inputs are the kernels'
source, so editing them recompiles. With the cache already filled, they only load.

The compilation is the critical path of the run's serial head, so it is split over two cores:
two ``compile_kernels_part`` jobs (:data:`PARTS`) compile disjoint sets of kernels at the same time
(:func:`compile_part`: the control step and its callees; the arm's model terms and the small
kernels), then ``compile_kernels`` compiles the loop (``control``, ``run``), whose callees numba
loads from the cache (each cached kernel keeps its LLVM bitcode for linking: the loop's code is
the one a single process compiles).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from vicdmp.fileio import atomic_path

__all__ = ["compile_kernels", "compile_part", "PARTS"]

#: The kernels each ``compile_kernels_part`` job compiles (with their callees), by part name.
PARTS = {
    "step": ("step",),
    "model": ("arm_terms", "arm_mass_matrix_inverse", "friction", "bottle_contacts"),
}


def compile_kernels(config: Mapping[str, Any], stamp: str | os.PathLike) -> dict:
    """Compile (or load) every kernel a rollout calls; write ``stamp`` (JSON: numba's cache folder, CPU s).

    A 20-step episode of the first bottle compiles the loop, the control step, the friction,
    the contact forces (both contact layouts) and the rotation read-back. What :func:`compile_part`
    already compiled into the cache is loaded, not compiled again. The quaternion DMP's kernel
    (:func:`vicdmp._kernels.quat_dmp_integrate`) is not compiled here: the ``dmp`` rule, which every
    rollout job waits for too, compiles it into the same cache (compiling it here as well, at the
    same time, doubled 0.8 s of the run's serial head).
    """
    t0 = time.process_time()
    import numba

    from vicdmp.config import controller
    from vicdmp.sim.kinematics import PandaKinematics
    from vicdmp.sim.rollout import run_episode
    from vicdmp.sim.scene import build_model

    robot, scene = config["robot"], config["scene"]
    model = build_model(robot, scene, next(iter(scene["bottles"].values())))
    kin = PandaKinematics.from_config(robot, scene["gravity"])
    q = np.asarray(robot["q_home"], float)
    p, quat = kin.fk(q)
    n = 20
    ref = {"t": np.arange(n) * float(robot["timestep"]), "P": np.tile(p, (n, 1)), "V": np.zeros((n, 3)),
           "Q": np.tile(quat, (n, 1)), "Omega": np.zeros((n, 3)), "K": np.tile([500.0] * 3 + [30.0] * 3, (n, 1))}
    run_episode(model, kin, ref, controller(config), q)
    info = {"numba": numba.__version__, "cache_dir": numba.config.CACHE_DIR or "(next to the sources)",
            "cpu_s": round(time.process_time() - t0, 3)}
    with atomic_path(stamp) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(info, fh, indent=1)
    return info


def compile_part(part: str, stamp: str | os.PathLike) -> dict:
    """Compile (or load) the kernels of ``PARTS[part]`` for the argument types a rollout passes them.

    The types are those of :func:`vicdmp.sim.rollout.run_episode`'s arrays (C-contiguous float64
    views of MuJoCo's state, the episode table and workspaces of :func:`vicdmp._kernels.pack_episode`,
    int64 flags; tests/test_workflow.py checks that :func:`compile_kernels` then compiles none of
    them again). Writes ``stamp`` (JSON: the part, its kernels, numba's cache folder, CPU s).
    """
    if part not in PARTS:
        raise ValueError(f"compile_part: expected one of {sorted(PARTS)}, got {part!r}")
    t0 = time.process_time()
    import numba

    from vicdmp import _kernels as K

    for name in PARTS[part]:
        for args in _example_arguments(K, name):
            getattr(K, name).compile(tuple(numba.typeof(a) for a in args))
    info = {"part": part, "kernels": list(PARTS[part]), "numba": numba.__version__,
            "cache_dir": numba.config.CACHE_DIR or "(next to the sources)", "cpu_s": round(time.process_time() - t0, 3)}
    with atomic_path(stamp) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(info, fh, indent=1)
    return info


def _example_arguments(K, name: str) -> list[tuple]:
    """Arguments of the types a rollout calls kernel ``name`` with (one tuple per specialisation)."""
    v7, v3, v9 = np.zeros(7), np.zeros(3), np.zeros(9)
    tab, ws, iws = np.full((2, K.N_COLS), np.nan), np.zeros(K.N_WS), np.zeros(K.N_IWS, dtype=np.int64)
    dyn, minv = np.zeros(K.N_DYN), np.zeros((7, 7))
    p, R, J, nle = np.zeros(3), np.zeros((3, 3)), np.zeros((6, 7)), np.zeros(7)
    lib = np.zeros(4, dtype=np.int64)
    return {
        "step": [(0, p, R, J, nle, minv, v7, v7, v7, v3, v9, tab, ws, iws)],
        "arm_terms": [(v7, v7, dyn, p, R, J, nle)],
        "arm_mass_matrix_inverse": [(v7, dyn, minv)],
        "friction": [(v7, np.zeros((3, 7)), v7)],
        # contiguous for one contact, strided views for several (vicdmp._kernels.load_bottle_contacts)
        "bottle_contacts": [(lib, np.zeros((1, 2), np.int32), np.zeros((1, 9)), lib, v3),
                            (lib, np.zeros((2, 4), np.int32)[:, :2], np.zeros((2, 18))[:, :9], lib, v3)],
    }[name]
