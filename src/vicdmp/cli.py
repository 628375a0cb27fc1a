"""Command-line interface of vicdmp (``vicdmp <command>`` or ``python -m vicdmp.cli``)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Sequence

from vicdmp.errors import InputError
from vicdmp.fileio import read_yaml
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
    return parser


def _load_config(path: Path) -> dict:
    try:
        return read_yaml(path)
    except InputError as exc:
        raise InputError(f"--config: {exc}") from exc


def _generate_demos(args: argparse.Namespace) -> int:
    from vicdmp.generate import generate_demos

    config = _load_config(args.config)
    seed = args.seed if args.seed is not None else config.get("seed")
    if not isinstance(seed, int):
        raise SystemExit(f"--seed: none given and the config's seed is not an integer (got {seed!r})")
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
