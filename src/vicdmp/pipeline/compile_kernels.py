"""Rule `compile_kernels`: compile the numba kernels once into the shared cache, before any rollout job.

Every ``simulate`` (and ``sim_vs_real``) job takes this rule's stamp as an input, so the
kernels are compiled by these jobs rather than by each of the first rollout jobs at the same time
(≈ 10 s CPU each); the later jobs load them from ``NUMBA_CACHE_DIR`` (set by the workflow
to a project-local folder, the same on every node of a cluster). The rule's inputs are the
kernels' source, so editing them recompiles. With the cache already filled, it only loads.

The compile is the critical path of the run's serial head, so it compiles and nothing else: each kernel
for the argument types a rollout passes it (:func:`_example_arguments`), without building a scene,
running an episode or importing MuJoCo, pinocchio or pandas (≈ 3 s CPU less than compiling through a
short episode). It runs as :data:`PARTS`, each a job of its own: the first two side by side (each
compiles disjoint kernels with their callees into the shared cache) at the start of the run, the
learning chain after the shorter one on its core (forked from the warm server by then); the last,
``loop``, after both: its kernels' callees are then loaded from the cache (their code there,
with the IR numba keeps for linking, is what the loop links: the same machine code as one process
compiling them all: benchmarks/serial_head.py), so that the head's two cores share the ≈ 15 s
of compiling instead of one core compiling while the other waits for it after the learning chain.
Each part pays numba's import and its context and re-compiles the small numba-internal
implementations its kernels use (≈ 0.7 s CPU).
"""

from __future__ import annotations

import json
import os
import tempfile
import time

import numpy as np

__all__ = ["compile_kernels", "load_kernels", "KERNELS", "PARTS", "SKILL_KERNELS"]

#: The kernels a rollout calls from Python; their callees (the control step, the arm's model terms)
#: compile with them.
KERNELS = ("control", "run", "friction", "step_contacts", "quat_from_rows")

#: The rule's jobs and what each compiles (with the callees no earlier part compiled): ``step`` and
#: ``terms`` side by side (disjoint: no function of one is a callee of the other), ``loop`` after both
#: (``run`` calls all of them, ``control`` the control step and the arm's terms). Together: every kernel
#: of :data:`KERNELS` and, once, each of their callees. The first two are balanced for the head: ``step``
#: (≈ 6 s CPU) runs before the learning chain on its core (≈ 4 s forked from the warm server), ``terms``
#: (≈ 7.5 s) before the loop's part (≈ 3 s) on the other.
PARTS = {
    # the control step (and its _refresh, _lu_solve), the contact forces, the friction, the log's quaternions,
    # the cup-free twin's copies and warnings
    "step": ("step", "step_contacts", "friction", "quat_from_rows", "_copy_spans", "_twin_warnings"),
    # the arm's model terms, the contact gate (and its window's bound and sleep test)
    "terms": ("_arm_terms", "_arm_mass_matrix_inverse", "_contact_free", "_window_left", "_asleep"),
    "loop": ("control", "run"),
}


def compile_kernels(stamp: str | os.PathLike, part: str | None = None) -> dict:
    """Compile (or load) the kernels of :data:`PARTS` ``[part]`` (all parts in turn: ``None``); write ``stamp``
    (JSON: numba's cache folder, the part, the functions it compiled, CPU s).

    Each kernel for the argument types a rollout passes it (tests/test_workflow.py checks that an episode
    afterwards compiles nothing, and that the parts in their order compile each function once). The
    quaternion DMP's kernel (:func:`vicdmp._kernels.quat_dmp_integrate`) is not compiled here: the
    ``dmp`` rule, which every rollout job waits for too, compiles it into the same cache (compiling it
    here as well, at the same time, doubled 0.8 s of the run's serial head).
    """
    if part is not None and part not in PARTS:
        raise ValueError(f"compile_kernels: unknown part {part!r}; expected one of {sorted(PARTS)}")
    t0 = time.process_time()
    import numba
    from numba.core import event

    from vicdmp import _kernels as K

    with event.install_recorder("numba:compile") as rec:
        _compile(K, PARTS[part] if part is not None else [k for p in PARTS.values() for k in p])
    compiled = sorted({e.data["dispatcher"].py_func.__name__ for _, e in rec.buffer
                       if e.is_start and getattr(e.data["dispatcher"].py_func, "__module__", None) == K.__name__})
    info = {"numba": numba.__version__, "cache_dir": numba.config.CACHE_DIR or "(next to the sources)",
            "part": part or "all", "compiled": compiled, "cpu_s": round(time.process_time() - t0, 3)}
    _write_stamp(stamp, info)
    return info


#: The kernels a skill's rollout calls (its quaternion DMP), compiled into the same cache by the ``dmp`` rule
#: (:func:`compile_kernels`), whose skill every rollout job waits for.
SKILL_KERNELS = ("quat_dmp_integrate",)


def load_kernels(names=KERNELS) -> dict[str, int]:
    """Compile, or load from numba's cache, the kernels ``names`` (:data:`KERNELS`, or :data:`SKILL_KERNELS`)
    for the argument types a rollout passes them; returns the specialisations found in the cache and those
    compiled (``{"cache_hits": n, "compiled": m}``)."""
    from vicdmp import _kernels as K

    dispatchers = _compile(K, names)
    return {"cache_hits": sum(sum(d.stats.cache_hits.values()) for d in dispatchers),
            "compiled": sum(sum(d.stats.cache_misses.values()) for d in dispatchers)}


def _compile(K, names) -> list:
    """Compile (or load from numba's cache) the kernels ``names`` of ``K`` (:mod:`vicdmp._kernels`) for the
    argument types a rollout passes them (:func:`_example_arguments`); returns their dispatchers."""
    import numba

    dispatchers = [getattr(K, name) for name in names]
    for name, disp in zip(names, dispatchers):
        for args in _example_arguments(K, name):
            disp.compile(tuple(numba.typeof(a) for a in args))
    return dispatchers


def _write_stamp(stamp: str | os.PathLike, info: dict) -> None:
    """Write ``info`` as JSON to ``stamp`` through a temporary file renamed onto it (nothing half-written
    is left behind; :func:`vicdmp.fileio.atomic_path`'s way, without importing pandas for it)."""
    folder = os.path.dirname(os.path.abspath(stamp))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".stamp.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(info, fh, indent=1)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, stamp)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _example_arguments(K, name: str) -> list[tuple]:
    """Arguments of the types :func:`vicdmp.sim.rollout.run_episode` calls kernel ``name`` with (one tuple
    per specialisation): C-contiguous float64 views of MuJoCo's state, the episode table and workspaces of
    :func:`vicdmp._kernels.pack_episode`, int64 flags."""
    v7, v3, v9 = np.zeros(7), np.zeros(3), np.zeros(9)
    tab, ws, iws = np.full((2, K.N_COLS), np.nan), np.zeros(K.N_WS), np.zeros(K.N_IWS, dtype=np.int64)
    dyn, minv = np.zeros(K.N_DYN), np.zeros((7, 7))
    lib = np.zeros(5, dtype=np.int64)
    gate = (np.zeros(2), np.zeros(K.G_HEAD, dtype=np.int64), np.zeros((2, 3)), np.zeros((2, 9)), np.zeros(2, np.int32))
    m33, j67 = np.zeros((3, 3)), np.zeros((6, 7))
    return {
        "control": [(0, v7, v7, v7, v3, v9, tab, ws, iws, dyn, minv)],
        # the inner kernels as control and run call them: the scratch arrays on the stack (C-contiguous)
        "step": [(0, v3, m33, j67, v7, minv, v7, v7, v7, v3, v9, tab, ws, iws)],
        "_arm_terms": [(v7, v7, dyn, v3, m33, j67, v7)],
        "_arm_mass_matrix_inverse": [(v7, dyn, minv)],
        "_contact_free": [(gate[0], gate[1], gate[2], gate[3], gate[4], v7, 0.0)],
        # the window's dof count (an entry of the gate's int64 array), its scratch arrays on the stack, q
        "_window_left": [(0, v7, v7, v7)],
        "_asleep": [(gate[1], gate[4])],
        # the cup-free twin's spans (lib, the first entry, their number) and its warnings (lib)
        "_copy_spans": [(lib, 0, 0)],
        "_twin_warnings": [(lib,)],
        # lib: the C addresses (int64), sizes: the view of mjData's ncon ... nefc (int32); then the contact
        # gate's arrays and the views of mjData's xpos, xmat (float64) and body_awake (int32); then a mocap
        # body's mocap_pos row, its path and first row, the geoms' kinds, the contact force logs, the last row
        "run": [(0, 0, lib, v7, v7, v7, v7, np.zeros((3, 7)), v3, v9, np.zeros(5, np.int32), tab, ws, iws, dyn, minv,
                 *gate, v3, np.zeros((2, 3)), 0, np.zeros(2, np.int64), np.zeros((2, 3)), np.zeros((2, 3)), 0)],
        "friction": [(v7, np.zeros((3, 7)), v7)],
        "quat_from_rows": [(tab, K.C_R, np.zeros((2, 4)))],
        # a contact row stepped from Python: its row, data.ncon, the geoms' kinds, the force logs, no obstacle rows
        "step_contacts": [(lib, 0, 0, np.zeros(2, np.int64), np.zeros((2, 3)), np.zeros((0, 3)), 0, -1)],
        # a quaternion DMP's rollout (vicdmp.learn.dmp.QuaternionDMP.rollout): goal, start, η₀, the forcing
        # term (n, 3), the steps, α β, α, τ, the small angle, Q (n, 4), η and η̇ (n, 3)
        "quat_dmp_integrate": [(np.zeros(4), np.zeros(4), v3, np.zeros((2, 3)), np.zeros(1), 0.0, 0.0, 0.0, 0.0,
                                np.zeros((2, 4)), np.zeros((2, 3)), np.zeros((2, 3)))],
    }[name]
