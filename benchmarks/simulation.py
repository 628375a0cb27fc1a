"""Simulation benchmark: the controlled 1 kHz rollout (and its recording) against a bare mj_step loop of the same scene."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import Context, make_row, median
from benchmarks.learning import prepare
from vicdmp.config import controller

#: Targets of the controlled rollout with recording and of the controlled loop alone, in units of the bare step.
TARGET_RATIO = 2.0
TARGET_LOOP = 1.5


def setup(ctx: Context) -> dict:
    """Scene with the plastic bottle, payload-free kinematics, a DMP reference of ``ctx.sim_seconds``."""
    if "sim" in ctx.cache:
        return ctx.cache["sim"]
    from vicdmp.sim.kinematics import PandaKinematics
    from vicdmp.sim.scene import build_model

    cfg = ctx.cfg
    robot, scene = cfg["robot"], cfg["scene"]
    skill = prepare(ctx)["skill"]
    dt = float(robot["timestep"])
    ro = skill.rollout(dt=dt)
    n = min(len(ro.t), int(round(ctx.sim_seconds / dt)) + 1)
    reference = {"t": ro.t[:n], "P": ro.P[:n], "V": ro.V[:n], "Q": ro.Q[:n], "Omega": ro.Omega[:n], "K": ro.K[:n]}
    model = build_model(robot, scene, scene["bottles"]["plastic"])
    kin = PandaKinematics.from_config(robot, scene["gravity"])
    q_init = kin.ik(reference["P"][0], reference["Q"][0], np.asarray(robot["q_home"], float))
    sim = {"model": model, "kin": kin, "reference": reference, "q_init": q_init, "n": n, "dt": dt}
    ctx.cache["sim"] = sim
    return sim


def _bare_replay(model, q_init: np.ndarray, tau: np.ndarray) -> float:
    """Wall time (s) of a bare mj_step loop that replays the episode's torques from the same start.

    Same scene, same states (to the accuracy of an open-loop replay), only
    ``ctrl = tau[i]; mj_step`` per step: the physics limit of the rollout.
    """
    import mujoco

    from vicdmp.sim.rollout import set_arm_state
    from vicdmp.sim.scene import arm_indices

    return _bare_replay_times(model, q_init, tau)[0]


def _bare_replay_times(model, q_init: np.ndarray, tau: np.ndarray) -> tuple[float, float]:
    """Wall and CPU (this thread's) time, s, of :func:`_bare_replay`'s loop."""
    import mujoco

    from vicdmp.sim.rollout import set_arm_state
    from vicdmp.sim.scene import arm_indices

    from vicdmp._kernels import engine_timers_off

    data = mujoco.MjData(model)
    engine_timers_off()  # as in the rollout's loop (MuJoCo's profiling timers read the clock ~20 times a step)
    set_arm_state(model, data, q_init)
    _, _, aa = arm_indices(model)
    ctrl, step = data.ctrl, mujoco.mj_step
    a0, a1 = int(aa[0]), int(aa[-1]) + 1
    t0, c0 = time.perf_counter(), time.thread_time()
    for row in tau:
        ctrl[a0:a1] = row
        step(model, data)
    return time.perf_counter() - t0, time.thread_time() - c0


def _per_call(fn, n: int) -> float:
    """Mean wall time of ``fn()`` over ``n`` calls after one warm-up call, s."""
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def _cpu_per_call(fn, n: int) -> float:
    """Mean CPU time (this thread's) of ``fn()`` over ``n`` calls after one warm-up call, s."""
    fn()
    t0 = time.thread_time()
    for _ in range(n):
        fn()
    return (time.thread_time() - t0) / n


def _compiled_repeats():
    """The arm-term kernels called ``n`` times from compiled code (no dispatch per call, as in the loop)."""
    import numba

    from vicdmp import _kernels

    @numba.njit(cache=False)
    def terms(n, q, v, dyn, p, R, J, nle):
        for _ in range(n):
            _kernels.arm_terms(q, v, dyn, p, R, J, nle)

    @numba.njit(cache=False)
    def minv(n, q, dyn, Mi):
        for _ in range(n):
            _kernels.arm_mass_matrix_inverse(q, dyn, Mi)

    return terms, minv


def step_budget(ctx: Context, log_df, loop_per_step: float, bare_per_step: float) -> list[dict]:
    """CPU cost of the pieces of a controlled step at a state of the rollout, and what remains.

    ``loop_per_step`` and ``bare_per_step`` are the loop's and the bare replay's CPU time per
    step. The compiled arm terms (pose, Jacobian, nle) and M⁻¹ (refreshed every
    ``controller.dynamics_update_every`` steps) are timed in a compiled loop of 10 000 calls,
    as ``vicdmp._kernels.run`` calls them; pinocchio's ``controller_terms`` from Python (what
    the loop used before) is shown for comparison. The rest (the control step
    ``vicdmp._kernels.step``: pose error, refresh of Λ / projector / damping, torque, log row;
    friction; the contact gate) is the loop's time minus the timed parts, left out where that is negative: the
    loop's gated steps skip the collision stage the bare replay's steps run.
    """
    sim = setup(ctx)
    kin = sim["kin"]
    i = len(log_df) // 2
    q = log_df[[f"q{j}" for j in range(7)]].to_numpy(float)[i]
    v = np.full(7, 0.1)
    every = controller(ctx.cfg).dynamics_update_every
    n = 10000
    dyn = kin.chain_parameters()
    p, R, J, nle, Mi = np.empty(3), np.empty((3, 3)), np.empty((6, 7)), np.empty(7), np.empty((7, 7))
    terms, minv = _compiled_repeats()
    parts = {
        "mujoco.mj_step (the bare replay's step, CPU time)": bare_per_step,
        "compiled arm terms (_kernels.arm_terms: pose, J, nle)": _cpu_per_call(
            lambda: terms(n, q, v, dyn, p, R, J, nle), 3) / n,
        f"compiled M⁻¹ (_kernels.arm_mass_matrix_inverse) / {every} steps": _cpu_per_call(
            lambda: minv(n, q, dyn, Mi), 3) / n / every,
    }
    rest = loop_per_step - sum(parts.values())
    if rest >= 0:
        parts["rest of the loop body (compiled _kernels.step, friction, the contact gate)"] = rest
    # else the loop's steps cost less than the bare replay's: most are gated (vicdmp.sim.contact_gate: no
    # collision stage), the replay's never are, so the rest is no difference of the two (benchmarks/step_cost.py
    # times a gated step; benchmarks/loop_instructions.py splits a loop step by library)
    parts["for comparison: pinocchio's kin.controller_terms from Python (not in the loop)"] = _cpu_per_call(
        lambda: kin.controller_terms(q, v), 5000)
    rows = []
    for name, sec in parts.items():
        rows.append(make_row("simulation", f"  step budget: {name}", "per call" if "rest" not in name else "per step",
                             vic_s=sec, peer_s=bare_per_step, ratios=[sec / bare_per_step],
                             accuracy=f"{100 * sec / loop_per_step:.0f} % of the controlled loop's step (CPU)",
                             us_per_step=1e6 * sec))
    return rows


def stage_simulation(ctx: Context) -> list[dict]:
    """Per-step cost of bare stepping, the controlled rollout, and rollout + recording; ratios; real-time factor."""
    from vicdmp.report.recording import record_rollout
    from vicdmp.sim.rollout import run_episode, time_bare_steps

    cfg = ctx.cfg
    sim = setup(ctx)
    model, kin, ref, q_init, dt = sim["model"], sim["kin"], sim["reference"], sim["q_init"], sim["dt"]
    rec_cfg = cfg["recording"]
    tau_cols = [f"tau{i}" for i in range(7)]

    def episode():
        return run_episode(model, kin, ref, controller(cfg), q_init)

    with tempfile.TemporaryDirectory(prefix="vicdmp-bench-") as tmp:
        rrd = Path(tmp) / "rollout.rrd"

        def record(log_df):
            record_rollout(rrd, log_df, model, **rec_cfg)

        # Warm-up: one episode, one recording, one replay.
        log_df, status, info = episode()
        record(log_df)
        tau = log_df[tau_cols].to_numpy(float)
        _bare_replay(model, q_init, tau)
        t_bare, t_free, t_ctrl, t_loop, t_rec = [], [], [], [], []
        c_bare, c_loop = [], []  # CPU times: a shared machine's load changes them much less than wall times
        c_both = []  # process CPU time (all threads: rerun's too) of the whole call + recording
        for r in range(ctx.repeats):
            c0 = time.process_time()
            t0 = time.perf_counter()
            log_df, status, info = episode()
            t_ctrl.append(time.perf_counter() - t0)
            t_loop.append(info["wall_time_s"])
            c_loop.append(info["cpu_time_s"])
            t0 = time.perf_counter()
            record(log_df)
            t_rec.append(time.perf_counter() - t0)
            c_both.append(time.process_time() - c0)
            tau = log_df[tau_cols].to_numpy(float)
            wall_bare, cpu_bare = _bare_replay_times(model, q_init, tau)
            t_bare.append(wall_bare)
            c_bare.append(cpu_bare)
            t_free.append(time_bare_steps(model, n=len(tau), q=q_init) * len(tau))
        rrd_mb = rrd.stat().st_size / 1e6
        # Recording cost = fixed (static scene, meshes, blueprint, flush) + per simulated step: fit both
        # from a recording of the first quarter and of the whole log.
        n_q = max(2, len(log_df) // 4)
        t_quarter = min(_per_call(lambda: record(log_df.iloc[:n_q]), 1) for _ in range(3))
        t_full = min(_per_call(lambda: record(log_df), 1) for _ in range(3))
        rec_per_step = (t_full - t_quarter) / (len(log_df) - n_q)
        rec_fixed = t_full - rec_per_step * len(log_df)
        n = len(log_df)
        per = lambda xs: [x / n for x in xs]  # noqa: E731
        bare = per(t_bare)
        ctrl = per(t_ctrl)
        loop = per(t_loop)
        both = per([c + r for c, r in zip(t_ctrl, t_rec)])
        rec = per(t_rec)
        sim_time = n * dt
        rtf = lambda xs: sim_time / median([x * n for x in xs])  # noqa: E731
        size = f"{n} steps ({sim_time:g} s at {1 / dt:g} Hz)"
        ratio = lambda xs: [x / b for x, b in zip(xs, bare)]  # noqa: E731
        r_both = median(ratio(both))
        r_both_cpu = [c / b for c, b in zip(c_both, c_bare)]
        met = bool(median(r_both_cpu) <= TARGET_RATIO)
        rows = [
            make_row("simulation", "bare mj_step loop, replayed torques (physics limit)", size,
                     vic_s=median(bare), peer_s=median(bare), ratios=[1.0] * len(bare),
                     accuracy=f"real-time factor {rtf(bare):.1f}×",
                     note="same scene (Panda + plastic bottle + cups), same start and torques as the rollout",
                     per_step_s=median(bare), rtf=rtf(bare)),
            make_row("simulation", "bare mj_step, vicdmp.sim.rollout.time_bare_steps (free fall)", size,
                     vic_s=median(per(t_free)), peer_s=median(bare), ratios=ratio(per(t_free)),
                     accuracy=f"real-time factor {rtf(per(t_free)):.1f}×", per_step_s=median(per(t_free)),
                     rtf=rtf(per(t_free))),
            make_row("simulation", "controlled rollout, run_episode (loop only)", size,
                     vic_s=median(loop), peer_s=median(bare), ratios=ratio(loop),
                     accuracy=f"real-time factor {rtf(loop):.1f}×; status {status}",
                     per_step_s=median(loop), rtf=rtf(loop)),
            make_row("simulation", "controlled rollout, run_episode (loop only), CPU time vs bare CPU time", size,
                     vic_s=median(per(c_loop)), peer_s=median(per(c_bare)),
                     ratios=[c / b for c, b in zip(c_loop, c_bare)], target=f"≤{TARGET_LOOP}× bare",
                     met=bool(median([c / b for c, b in zip(c_loop, c_bare)]) <= TARGET_LOOP),
                     per_step_s=median(per(c_loop))),
            make_row("simulation", "controlled rollout, run_episode (whole call)", size,
                     vic_s=median(ctrl), peer_s=median(bare), ratios=ratio(ctrl),
                     accuracy=f"real-time factor {rtf(ctrl):.1f}×", per_step_s=median(ctrl), rtf=rtf(ctrl)),
            make_row("simulation", "recording alone, record_rollout after the rollout", size,
                     vic_s=median(rec), peer_s=median(bare), ratios=ratio(rec),
                     accuracy=f"{rrd_mb:.2f} MB .rrd at {rec_cfg.get('rate_hz', 50)} Hz; fitted cost "
                              f"{1e3 * rec_fixed:.0f} ms fixed + {1e6 * rec_per_step:.1f} µs per simulated step"
                              + (" (per-step part below the timing noise)" if rec_per_step < 0 else ""),
                     per_step_s=median(rec), rrd_mb=rrd_mb, rec_fixed_s=rec_fixed, rec_per_step_s=rec_per_step),
            make_row("simulation", "controlled rollout + recording", size,
                     vic_s=median(both), peer_s=median(bare), ratios=ratio(both),
                     accuracy=f"real-time factor {rtf(both):.1f}×", per_step_s=median(both), rtf=rtf(both)),
            make_row("simulation", "controlled rollout + recording, process CPU time vs bare CPU time", size,
                     vic_s=median(per(c_both)), peer_s=median(per(c_bare)), ratios=r_both_cpu,
                     target=f"≤{TARGET_RATIO}× bare", met=met, per_step_s=median(per(c_both))),
        ]
        rows += step_budget(ctx, log_df, median(per(c_loop)), median(per(c_bare)))
    return rows


def profile_target(ctx: Context):
    """The vicdmp work behind the simulation target: one controlled rollout and its recording."""
    from vicdmp.report.recording import record_rollout
    from vicdmp.sim.rollout import run_episode

    sim = setup(ctx)

    def whole():
        log_df, _, _ = run_episode(sim["model"], sim["kin"], sim["reference"], controller(ctx.cfg), sim["q_init"])
        with tempfile.TemporaryDirectory(prefix="vicdmp-bench-") as tmp:
            record_rollout(Path(tmp) / "profile.rrd", log_df, sim["model"], **ctx.cfg["recording"])

    return f"controlled rollout + recording, {sim['n']} steps", whole


STAGES = {"simulation": stage_simulation}
PROFILES = {"simulation": profile_target}
