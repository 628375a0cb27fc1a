"""Rule `compile_kernels`: compile the numba kernels once into the shared cache, before any rollout job.

Every ``simulate`` (and ``sim_vs_real``) job takes this rule's stamp as an input, so the
kernels are compiled by one job rather than by each of the first jobs at the same time
(≈ 12 s CPU each); the later jobs load them from ``NUMBA_CACHE_DIR`` (set by the workflow
to a project-local folder, the same on every node of a cluster). The rule's inputs are the
kernels' source, so editing them recompiles. With the cache already filled, it only loads.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from vicdmp.fileio import atomic_path

__all__ = ["compile_kernels"]


def compile_kernels(config: Mapping[str, Any], stamp: str | os.PathLike) -> dict:
    """Compile (or load) every kernel a rollout calls; write ``stamp`` (JSON: numba's cache folder, CPU s).

    A 20-step episode of the first bottle compiles the loop, the control step, the friction,
    the contact forces (both contact layouts) and the rotation read-back; a 3-row quaternion
    DMP integration compiles :func:`vicdmp._kernels.quat_dmp_integrate`.
    """
    t0 = time.process_time()
    import numba

    from vicdmp import _kernels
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
    unit = np.array([1.0, 0.0, 0.0, 0.0])
    _kernels.quat_dmp_integrate(unit, unit.copy(), np.zeros(3), np.zeros((3, 3)), np.full(2, 1e-3),
                                25.0, 5.0, 1.0, 1e-12, np.empty((3, 4)), np.empty((3, 3)), np.empty((3, 3)))
    info = {"numba": numba.__version__, "cache_dir": numba.config.CACHE_DIR or "(next to the sources)",
            "cpu_s": round(time.process_time() - t0, 3)}
    with atomic_path(stamp) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(info, fh, indent=1)
    return info
