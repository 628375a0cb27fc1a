"""Rule `sim_vs_real`: replay a real execution's reference in the simulator and compare the errors."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vicdmp.fileio import atomic_path
from vicdmp.sim.replay import replay
from vicdmp.report.sim_to_real import compare_table, error_series, plot_sim_vs_real, read_execution, window_errors

log = logging.getLogger(__name__)


def run(config: Mapping[str, Any], out_dir: str | os.PathLike, out_table: str | os.PathLike,
        out_figure: str | os.PathLike) -> None:
    """Replay ``config['sim_vs_real']``'s execution; write the rollout to ``out_dir``, the table (CSV) and the figure.

    The simulation starts at the reference's first pose (IK), tracks it with the
    execution's constant stiffness and holds its last pose for as long as the real
    run was logged, holding the configured bottle.
    """
    s2r = config["sim_vs_real"]
    dt = float(config["robot"]["timestep"])
    ex = read_execution(s2r["dir"], s2r["reference"], s2r["executed"], dt, s2r["stiffness"])
    sim_log, outcome = replay(config, ex["reference"], s2r["bottle"], out_dir, hold=ex["hold"], recording=False,
                              name="sim_vs_real")
    if outcome["status"] != "ok":
        raise RuntimeError(f"sim_vs_real: the replay ended with status {outcome['status']} ({outcome['stop_reason']})")
    windows = s2r["windows"]
    e_real = error_series(ex["P"], ex["Q"], ex["P_ref"], ex["Q_ref"])
    cols = lambda pre, names: sim_log[[f"{pre}{a}" for a in names]].to_numpy()  # noqa: E731
    e_sim = error_series(cols("p_", "xyz"), cols("q_", "wxyz"), cols("p_ref_", "xyz"), cols("q_ref_", "wxyz"))
    t_sim = sim_log["t"].to_numpy()
    table = compare_table(window_errors(ex["t"], *e_real, windows), window_errors(t_sim, *e_sim, windows))
    with atomic_path(out_table) as tmp:
        table.to_csv(tmp, index=False, float_format="%.4g")
    k = np.asarray(s2r["stiffness"], dtype=float)
    plot_sim_vs_real(ex["t"], e_real, t_sim, e_sim, table, out_figure,
                     title=f"{Path(s2r['executed']).name}: K = {k[0]:g} N/m, {k[3]:g} N·m/rad, bottle {s2r['bottle']}")
    for _, r in table.iterrows():
        log.info("%s: position %.1f mm real, %.1f mm sim (x%.2f); rotation %.1f° real, %.1f° sim (x%.2f)",
                 r["window"], r["real_pos_mm"], r["sim_pos_mm"], r["pos_ratio"], r["real_rot_deg"], r["sim_rot_deg"],
                 r["rot_ratio"])
