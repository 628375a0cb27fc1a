"""Where the real pours went: the cups of config ``scene.cups`` from the authors' recordings.

The eight kinesthetic demonstrations (../shared/demos/franka-pouring) and the real E1 execution
(../shared/demos/franka-executions) are pours that happened: their logged poses are the poses the
bottle actually had. This script runs the pour model of :mod:`vicdmp.sim.pour` on them (the plastic
bottle of config.yaml) and prints where their liquid lands on the rims' plane:

- ``middle``: the mean of the demonstrations' mean landing points (the cup they poured into);
- ``right``: the mean landing point of the real E1 execution (the authors' E1 cup);
- ``left``: no real pour into it is in ../shared; the demonstrations' mean pour (TCP goal → landing,
  turned about the vertical by the change of azimuth) moved to the authors' E2 TCP goal minus the
  offset at rest between the E1 execution's achieved and commanded TCP positions (the same
  controller lags the same way at a neighbouring pose).

    .venv/bin/python benchmarks/real_pours.py [--config config.yaml] [--shared ../shared]

tests/test_scene.py checks that config.yaml's cups are these values (skipped without ../shared).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from vicdmp.demos.io import read_demo
from vicdmp.demos.stats import pour_landing
from vicdmp.config import load as load_config

#: The authors' E2 TCP goal, m (METHOD.md §8).
E2_GOAL = np.array([0.706, 0.374, 0.585])


def _execution(shared: Path) -> tuple[pd.DataFrame, np.ndarray]:
    """The real E1 execution as a pose table (1 kHz) and the commanded final position."""
    ex = shared / "demos" / "franka-executions"
    df, _ = read_demo(ex / "executed_pose_k550_r20.txt", "libfranka", 1000.0, 50, 1e-2, 1e-4)
    ref = np.loadtxt(ex / "reference_pose_e1.txt")
    return df, ref[:3, -1]


def cups_from_real_pours(config: dict, shared: Path) -> dict:
    """The cups' base centres (m) from the real pours, and the landings behind them."""
    scene = config["scene"]
    bottle = scene["bottles"][config["experiments"]["reference_bottle"]]
    top = float(scene["table"]["height"])
    rim = top + float(scene["cup"]["height"])
    demos = []
    for f in sorted((shared / "demos" / "franka-pouring").glob("cartesian_pose*.txt")):
        df, _ = read_demo(f, "libfranka", 1000.0, 50, 1e-2, 1e-4)
        demos.append((f.name, pour_landing(df, scene, bottle, rim)))
    poured = [d for _, d in demos if d["landing"] is not None]
    middle = np.mean([d["landing"] for d in poured], axis=0)
    goal = np.mean([d["final_position"] for d in poured], axis=0)
    df, commanded = _execution(shared)
    e1 = pour_landing(df, scene, bottle, rim)
    lag = e1["final_position"] - commanded
    phi = np.arctan2(E2_GOAL[1], E2_GOAL[0]) - np.arctan2(goal[1], goal[0])
    rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    left = (E2_GOAL + lag)[:2] + rot @ (middle - goal[:2])
    cups = {name: [round(float(x), 3) for x in xy] + [top] for name, xy in
            (("left", left), ("middle", middle), ("right", e1["landing"]))}
    return {"cups": cups, "demos": demos, "e1": e1, "lag": lag, "demo_goal": goal}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="config.yaml")
    ap.add_argument("--shared", default="../shared")
    args = ap.parse_args(argv)
    config = load_config(args.config)
    out = cups_from_real_pours(config, Path(args.shared))
    bottle = config["scene"]["bottles"][config["experiments"]["reference_bottle"]]
    print(f"bottle {config['experiments']['reference_bottle']}: pour angle {bottle['pour_angle_deg']}°, fill {bottle['fill_ml']} ml")
    print("recording                 final tilt  first pour  poured   mean landing (m)   spread (mm)")
    for name, d in out["demos"] + [("E1 execution", out["e1"])]:
        land = "-" if d["landing"] is None else f"({d['landing'][0]:.3f}, {d['landing'][1]:.3f})"
        spread = "-" if d["spread"] is None else f"{1e3 * d['spread']:.1f}"
        first = "-" if d["first_pour_t"] is None else f"{d['first_pour_t']:.2f} s"
        print(f"{name:24s} {d['final_tilt_deg']:8.1f}°  {first:>10s}  {d['poured_ml']:5.0f} ml  {land:18s} {spread:>8s}")
    print("E1 execution: achieved minus commanded TCP position at rest (mm):", np.round(1e3 * out["lag"], 1))
    print("scene.cups (base centres, m):")
    for name, c in out["cups"].items():
        print(f"  {name}: {c}")


if __name__ == "__main__":
    main()
