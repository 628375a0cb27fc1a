"""Rollouts with and without the contact gate side by side: the same logs, and the loop's CPU.

    python benchmarks/contact_gate.py [--skill data/interim/skill.npz] [--config config.yaml]
                                      [--trials 3] [--scenarios e1_trans550 e2_left push_pour_learned ...] [--twin]

For each scenario and trial the workflow's ``simulate`` code (:func:`vicdmp.pipeline.simulate.run_scenario`)
runs the rollout twice, interleaved so that the machine's load changes both alike: with the gate
(:mod:`vicdmp.sim.contact_gate`: a step that certainly has no contact skips MuJoCo's collision
detection) and without it (every step collides). It prints the controlled loop's CPU per rollout
(``cpu_time_s``, one thread) of both and their ratio, and whether the two logs and outcomes are the
same bit for bit (every column, every row; the outcomes but their timings). Then, for each scenario's
trial 0, the share of its steps the gate passes: the rollout once more row by row through the
bindings (a callback), the plain gate asked after every step as the compiled loop asks it outside its
window (the rows a perturbation moves its obstacle in are never gated; the loop's window passes a
subset of the plain gate's rows), and every passed step checked to have had no contact. Measures;
asserts nothing.

``--twin``: the two rollouts are the gate's with and without the cup-free twin's steps instead
(``vicdmp.sim.rollout.TWIN_STEPS``: the gated rows stepped on the scene without its sleeping cups, or on
the scene's contact-free copy); the gate's share is not measured.
"""

from __future__ import annotations

import argparse
import copy
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ["e1_trans550", "e2_left", "e3_middle_water", "arm_pour_learned", "push_pour_learned", "damp_sqrt2k_glass"]
TIMINGS = {"wall_time_s", "cpu_time_s", "step_cost_s"}


def _same(a: dict, b: dict) -> bool:
    ka = {k: v for k, v in a.items() if k not in TIMINGS}
    kb = {k: v for k, v in b.items() if k not in TIMINGS}
    return repr(ka) == repr(kb)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skill", type=Path, default=REPO / "data" / "interim" / "skill.npz")
    ap.add_argument("--config", type=Path, default=REPO / "config.yaml")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--scenarios", nargs="+", default=SCENARIOS)
    ap.add_argument("--twin", action="store_true", help="with and without the cup-free twin's steps")
    args = ap.parse_args(argv)
    if not args.skill.exists():
        print(f"--skill: no skill at {args.skill} (run `snakemake --cores 2 data/interim/skill.npz` first)")
        return 2
    sys.path.insert(0, str(REPO / "src"))
    import pandas as pd

    import vicdmp.sim.rollout as rollout
    from vicdmp.config import load
    from vicdmp.pipeline.simulate import run_scenario

    cfg = load(args.config)
    gate = rollout.contact_gate
    twin = rollout.TWIN_STEPS
    on_off = ("twin s", "no twin s") if args.twin else ("gate s", "no gate s")
    print(f"{'scenario':<22} {on_off[0]:>8} {on_off[1]:>10} {'ratio':>6}  same logs / outcomes")
    tot = {True: 0.0, False: 0.0}
    all_same = True
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in args.scenarios:
            cpu = {True: 0.0, False: 0.0}
            same = 0
            for trial in range(args.trials):
                out, logs = {}, {}
                for on in (True, False):
                    if args.twin:
                        rollout.TWIN_STEPS = on
                    else:
                        rollout.contact_gate = gate if on else (lambda model, dofs: None)
                    try:
                        log = f"{tmp}/log_{on}.parquet"
                        out[on] = run_scenario(args.skill, copy.deepcopy(cfg), scenario, [log], [f"{tmp}/out_{on}.json"],
                                               trials=[trial])[0]
                    finally:
                        rollout.contact_gate, rollout.TWIN_STEPS = gate, twin
                    logs[on] = pd.read_parquet(log)
                    cpu[on] += out[on]["cpu_time_s"] / args.trials
                ok = logs[True].equals(logs[False]) and _same(out[True], out[False])
                same += ok
                all_same &= ok
            for on in cpu:
                tot[on] += cpu[on]
            print(f"{scenario:<22} {cpu[True]:8.3f} {cpu[False]:10.3f} {cpu[True] / cpu[False]:6.2f}  "
                  f"{same} of {args.trials}", flush=True)
    print(f"{'all':<22} {tot[True]:8.3f} {tot[False]:10.3f} {tot[True] / tot[False]:6.2f}  "
          f"{'all the same' if all_same else 'DIFFERENT'}")
    if args.twin:
        return 0
    print(f"\n{'scenario':<22} {'steps gated':>12} {'passed with a contact':>22}")
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in args.scenarios:
            share, bad = _gate_share(args.skill, cfg, scenario, tmp)
            print(f"{scenario:<22} {share:12.1%} {bad:22d}", flush=True)
    return 0


def _gate_share(skill, cfg: dict, scenario: str, tmp: str) -> tuple[float, int]:
    """(share of the steps of trial 0 the gate passes, passed steps that had a contact)."""
    import vicdmp.pipeline.simulate as simulate
    from vicdmp import _kernels as K
    from vicdmp.sim.contact_gate import contact_gate
    from vicdmp.sim.scene import arm_indices

    run_episode = simulate.run_episode
    count = {"steps": 0, "pass": 0, "bad": 0}

    def counted(model, kin, reference, controller, q_init, perturbation=None, **kw):
        da = arm_indices(model)[1]
        gate = contact_gate(model, da)
        busy = (-1, -1) if perturbation is None else perturbation.active_rows()
        last = {"pass": False}

        def callback(i, t, data):
            if last["pass"] and data.ncon:
                count["bad"] += 1
            ok = (gate is not None and not busy[0] - 1 <= i <= busy[1]
                  and bool(K.contact_free(*gate, data.xpos, data.xmat, data.body_awake, data.qvel[da], 0.0)))
            last["pass"] = ok
            count["steps"] += 1
            count["pass"] += ok
            return False

        return run_episode(model, kin, reference, controller, q_init, perturbation=perturbation,
                           callback=callback, **kw)

    simulate.run_episode = counted
    try:
        run_scenario_ = simulate.run_scenario
        run_scenario_(skill, copy.deepcopy(cfg), scenario, [f"{tmp}/log.parquet"], [f"{tmp}/out.json"], trials=[0])
    finally:
        simulate.run_episode = run_episode
    return count["pass"] / max(count["steps"], 1), count["bad"]


if __name__ == "__main__":
    raise SystemExit(main(argv=None))
