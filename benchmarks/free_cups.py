"""What free cups cost: rollouts with static, free (sleeping) and free never-sleeping cups side by side.

    python benchmarks/free_cups.py [--skill data/interim/skill.npz] [--config config.yaml]
                                   [--overlay workflow/real_recordings.yaml] [--trials 3]
                                   [--scenarios e1_trans550 e2_left arm_pour_550 ...]

Part 1, one MuJoCo step: the mean CPU time of a bare ``mj_step`` (the arm held by
constant gravity torques at the experiments' start pose, 3 000 steps) of the scene
with static cups, with free cups that sleep (``scene.cup.sleep_tolerance``) and with
free cups that never sleep (``sleep_tolerance: null``), and the number of contacts
per step: the solver's extra work of cups standing on the table.

Part 2, whole rollouts: for each scenario and trial, the same rollout (the workflow's
``simulate`` code, :func:`vicdmp.pipeline.simulate.run_scenario`) with each of the
three cup settings, interleaved, so that the machine's load changes all alike;
prints the controlled loop's CPU time per rollout (``cpu_time_s``), the ratios to
static cups, the statuses, and for never-sleeping cups the split of the extra
cost into MuJoCo's extra stepping (part 1's difference × steps) and the rest (the
per-step return to Python that every step with contacts costs). CPU times of one
thread. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import copy
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

REPO = Path(__file__).resolve().parents[1]
SETTINGS = {"static": {"free": False}, "free": {"free": True, "sleep_tolerance": 1.0e-3},
            "free_nosleep": {"free": True, "sleep_tolerance": None}}


def _config(path: Path, overlay: Path | None) -> dict:
    from vicdmp.config import load

    cfg = load(path)
    if overlay is not None:
        import yaml

        def merge(a, b):
            for k, v in b.items():
                a[k] = merge(a.get(k, {}), v) if isinstance(v, dict) and isinstance(a.get(k), dict) else v
            return a

        cfg = merge(cfg, yaml.safe_load(overlay.read_text()))
    return cfg


def bare_step_cost(cfg: dict, setting: dict, n: int = 3000) -> tuple[float, float]:
    """(mean CPU s per mj_step, mean contacts per step) with the arm held at the start pose."""
    from vicdmp.sim.kinematics import PandaKinematics
    from vicdmp.sim.rollout import set_arm_state
    from vicdmp.sim.scene import arm_indices, build_model

    scene = copy.deepcopy(cfg["scene"])
    scene["cup"].update(setting)
    model = build_model(cfg["robot"], scene, scene["bottles"]["plastic"])
    data = mujoco.MjData(model)
    from vicdmp._kernels import engine_timers_off

    engine_timers_off()  # as in the rollout's loop
    kin = PandaKinematics.from_config(cfg["robot"], scene["gravity"])
    q = kin.ik(cfg["generate"]["start_position"], cfg["generate"]["start_quat"], np.asarray(cfg["robot"]["q_home"], float))
    set_arm_state(model, data, q)
    _, da, aa = arm_indices(model)
    data.ctrl[aa] = data.qfrc_bias[da]
    ncon = 0
    t0 = time.thread_time()
    for _ in range(n):
        mujoco.mj_step(model, data)
        ncon += data.ncon
    return (time.thread_time() - t0) / n, ncon / n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skill", type=Path, default=REPO / "data" / "interim" / "skill.npz")
    ap.add_argument("--config", type=Path, default=REPO / "config.yaml")
    ap.add_argument("--overlay", type=Path, default=None, help="a --configfile overlay, e.g. workflow/real_recordings.yaml")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--scenarios", nargs="+",
                    default=["e1_trans550", "e2_left", "e3_right_water", "push_reach_learned", "arm_pour_learned",
                             "arm_pour_550"])
    args = ap.parse_args(argv)
    if not args.skill.exists():
        print(f"--skill: no skill at {args.skill} (run `snakemake --cores 2 data/interim/skill.npz` first)")
        return 2
    from vicdmp.pipeline.simulate import run_scenario

    cfg = _config(args.config, args.overlay)
    print("one mj_step, arm held at the start pose (3000 steps):")
    step = {}
    for name, setting in SETTINGS.items():
        step[name], ncon = bare_step_cost(cfg, setting)
        print(f"  {name:<13} {1e6 * step[name]:7.1f} µs/step  {ncon:6.1f} contacts/step")
    print(f"\n{'scenario':<20} {'static s':>9} {'free s':>8} {'ratio':>6} {'nosleep s':>10} {'ratio':>6}"
          f" {'mujoco':>7} {'python':>7}   statuses (static / free / nosleep)")
    total = {k: 0.0 for k in SETTINGS}
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in args.scenarios:
            cpu = {k: 0.0 for k in SETTINGS}
            status = {k: [] for k in SETTINGS}
            for trial in range(args.trials):
                for name, setting in SETTINGS.items():
                    c = copy.deepcopy(cfg)
                    c["scene"]["cup"].update(setting)
                    out = run_scenario(args.skill, c, scenario, [f"{tmp}/log.parquet"], [f"{tmp}/out.json"],
                                       trials=[trial])[0]
                    cpu[name] += out["cpu_time_s"] / args.trials
                    status[name].append(out["status"])
            n_steps = _steps(args.skill, cfg, scenario)
            mj = n_steps * (step["free_nosleep"] - step["static"])
            py = cpu["free_nosleep"] - cpu["static"] - mj
            for k in SETTINGS:
                total[k] += cpu[k]
            summary = " / ".join(_count(status[k]) for k in SETTINGS)
            print(f"{scenario:<20} {cpu['static']:9.3f} {cpu['free']:8.3f} {cpu['free'] / cpu['static']:6.2f}"
                  f" {cpu['free_nosleep']:10.3f} {cpu['free_nosleep'] / cpu['static']:6.2f} {mj:7.3f} {py:7.3f}   {summary}",
                  flush=True)
    print(f"{'all':<20} {total['static']:9.3f} {total['free']:8.3f} {total['free'] / total['static']:6.2f}"
          f" {total['free_nosleep']:10.3f} {total['free_nosleep'] / total['static']:6.2f}")
    return 0


def _steps(skill, cfg: dict, scenario: str) -> int:
    """Control steps of a full rollout of ``scenario`` (reference and hold)."""
    from vicdmp.learn.dmp import ExtendedDMP
    from vicdmp.sim.scenario import reference_for, resolve_scenario

    ref, _ = reference_for(ExtendedDMP.load(skill), cfg, resolve_scenario(cfg, scenario, 0))
    return len(ref["t"]) + int(round(float(cfg["experiments"]["hold"]) / float(cfg["robot"]["timestep"])))


def _count(statuses: list[str]) -> str:
    ok = statuses.count("ok")
    return f"{ok}/{len(statuses)} ok"


if __name__ == "__main__":
    sys.exit(main())
