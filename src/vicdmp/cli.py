"""Command-line interface of vicdmp (``vicdmp <command>`` or ``python -m vicdmp.cli``)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Sequence

from vicdmp.errors import InputError
from vicdmp.config import load as load_config
from vicdmp.pipeline import exit_on_sigterm, setup_logging

__all__ = ["main", "build_parser"]

log = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with one sub-command per task."""
    parser = argparse.ArgumentParser(prog="vicdmp", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    sub = parser.add_subparsers(dest="command", required=True, metavar="command")

    gen = sub.add_parser(
        "generate-demos",
        help="write synthetic kinesthetic pouring demonstrations (Parquet, one file per demo)",
        description="Write synthetic kinesthetic pouring demonstrations from the config's "
        "generate: section (checked for feasibility on the Panda).",
    )
    gen.add_argument("--config", required=True, type=Path, help="config.yaml")
    gen.add_argument("--out", required=True, type=Path, help="output folder, e.g. data/demos")
    gen.add_argument("--seed", type=int, default=None, help="root seed (default: the config's seed)")
    gen.add_argument("--n-demos", type=int, default=None, help="number of demos (default: generate.n_demos)")
    gen.set_defaults(func=_generate_demos)

    sim = sub.add_parser(
        "simulate",
        help="roll out a skill in one scenario and trial by hand (with a progress bar)",
        description="Run one rollout as the workflow's simulate rule does, with a progress bar "
        "on a terminal: writes <out>/<scenario>_trial<N>.parquet, .json and .rrd.",
    )
    sim.add_argument("--config", required=True, type=Path, help="config.yaml")
    sim.add_argument("--skill", required=True, type=Path, help="skill file, e.g. data/interim/skill.npz")
    sim.add_argument("--scenario", required=True, help="a key of experiments.scenarios")
    sim.add_argument("--trial", type=int, default=0, help="trial index (default 0)")
    sim.add_argument("--out", type=Path, default=Path("."), help="output folder (default: here)")
    sim.add_argument("--no-recording", action="store_true", help="skip the .rrd recording")
    sim.set_defaults(func=_simulate)

    rep = sub.add_parser(
        "replay",
        help="run a given reference (pose + stiffness at the control rate) on the simulated Panda",
        description="Run a reference file in the simulator from its first pose (IK): a CSV or Parquet "
        "table with columns t, p_x p_y p_z, q_w q_x q_y q_z, k_x k_y k_z, k_rx k_ry k_rz (optional "
        "v_x v_y v_z, w_x w_y w_z), or a .txt of 7 rows x y z qx qy qz qw with --stiffness. Writes "
        "<out>/log.parquet, outcome.json and recording.rrd.",
    )
    rep.add_argument("--config", required=True, type=Path, help="config.yaml")
    rep.add_argument("--reference", required=True, type=Path, help="reference file (.csv, .parquet or 7-row .txt)")
    rep.add_argument("--bottle", required=True, help="a key of scene.bottles (the held bottle)")
    rep.add_argument("--out", required=True, type=Path, help="output folder")
    rep.add_argument("--stiffness", default=None,
                     help="7-row layout only: 6 numbers k_x,k_y,k_z,k_rx,k_ry,k_rz (N/m, N·m/rad) or a 6-row file")
    rep.add_argument("--cup", default=None, help="target cup of the pour outcome (default experiments.reference_cup)")
    rep.add_argument("--hold", type=float, default=0.0, help="s to hold the last sample after the reference (default 0)")
    rep.add_argument("--scenario", default=None,
                     help="apply this scenario's trial variation (bottle, cup, controller, initial offset, noise); "
                     "replaces --bottle's nominal bottle, as the workflow's rollout")
    rep.add_argument("--trial", type=int, default=0, help="trial of --scenario (default 0)")
    rep.add_argument("--no-recording", action="store_true", help="skip the .rrd recording")
    rep.set_defaults(func=_replay)

    exp = sub.add_parser(
        "export",
        help="write a skill's reference for a scenario (pose + stiffness at 1 kHz) as CSV",
        description="Write the reference the workflow's rollout of a scenario tracks (the DMP's pose, "
        "twist and stiffness at the control rate, the final hold included) in the layout vicdmp replay "
        "reads, ready for a real robot's Cartesian impedance controller.",
    )
    exp.add_argument("--config", required=True, type=Path, help="config.yaml")
    exp.add_argument("--skill", required=True, type=Path, help="skill file, e.g. data/interim/skill.npz")
    exp.add_argument("--scenario", required=True, help="a key of experiments.scenarios")
    exp.add_argument("--trial", type=int, default=0, help="trial index (default 0)")
    exp.add_argument("--out", required=True, type=Path, help="output file (.csv or .parquet)")
    exp.set_defaults(func=_export)
    return parser


def _load_config(path: Path) -> dict:
    """The config file, validated, defaults filled and checked across sections (vicdmp.config)."""
    try:
        return load_config(path)
    except InputError as exc:
        raise InputError(f"--config: {exc}") from exc


def _generate_demos(args: argparse.Namespace) -> int:
    from vicdmp.demos.generate import generate_demos

    config = _load_config(args.config)
    seed = args.seed if args.seed is not None else config["seed"]
    paths = generate_demos(args.out, config, seed, n_demos=args.n_demos)
    log.info("wrote %d demonstrations to %s (seed %d)", len(paths), args.out, seed)
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from vicdmp.pipeline.simulate import run

    config = _load_config(args.config)
    stem = args.out / f"{args.scenario}_trial{args.trial}"
    outcome = run(args.skill, config, args.scenario, args.trial, stem.with_suffix(".parquet"),
                  stem.with_suffix(".json"), None if args.no_recording else stem.with_suffix(".rrd"), progress=True)
    log.info("%s trial %d: status %s, pour %s (%s)", args.scenario, args.trial, outcome["status"],
             "succeeded" if outcome["success"] else "failed", outcome["reason"])
    return 0 if outcome["status"] == "ok" else 1


def _replay(args: argparse.Namespace) -> int:
    from vicdmp.sim.replay import parse_stiffness, read_reference, replay
    from vicdmp.sim.scenario import resolve_scenario

    config = _load_config(args.config)
    dt = float(config["robot"]["timestep"])
    tol = float(config["demos"]["quat_norm_tol"])
    reference = read_reference(args.reference, dt, parse_stiffness(args.stiffness), tol)  # before anything is written
    variation = resolve_scenario(config, args.scenario, args.trial) if args.scenario else None
    if variation is not None and variation.bottle_name != args.bottle:
        raise ValueError(f"--bottle: {args.bottle!r}, but scenario {args.scenario!r} holds {variation.bottle_name!r}")
    if variation is None and args.bottle not in config["scene"]["bottles"]:
        raise ValueError(f"--bottle: {args.bottle!r} is not in scene.bottles (have {sorted(config['scene']['bottles'])})")
    _, outcome = replay(config, reference, args.bottle, args.out, cup=args.cup, hold=args.hold, variation=variation,
                        progress=True, recording=not args.no_recording, name=args.reference.stem)
    return 0 if outcome["status"] == "ok" else 1


def _export(args: argparse.Namespace) -> int:
    from vicdmp.learn.dmp import ExtendedDMP
    from vicdmp.pipeline.simulate import check_skill
    from vicdmp.sim.replay import held_reference, write_reference
    from vicdmp.sim.scenario import reference_for, resolve_scenario

    config = _load_config(args.config)
    sc = resolve_scenario(config, args.scenario, args.trial)
    skill = ExtendedDMP.load(args.skill)
    check_skill(skill, args.skill, config)
    reference, _ = reference_for(skill, config, sc)
    exp = config["experiments"]
    hold = float(exp["hold"]) if exp["max_sim_time"] is None else 0.0
    reference = held_reference(reference, hold, float(config["robot"]["timestep"]))
    write_reference(args.out, reference)
    log.info("wrote %s: %d samples, %.3f s (scenario %s)", args.out, len(reference["t"]),
             reference["t"][-1] - reference["t"][0], args.scenario)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vicdmp`` console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    setup_logging(None, logging.DEBUG if args.verbose else logging.INFO)
    exit_on_sigterm()
    try:
        return int(args.func(args))
    except ValueError as exc:  # InputError (a bad file or config) or infeasible demos: one line, no traceback
        log.error("%s", str(exc).strip().replace("\n", " "))
        return 2


if __name__ == "__main__":
    sys.exit(main())
