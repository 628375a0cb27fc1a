"""Time of each learning stage of vicdmp on the demonstrations, as the workflow's rules run them.

The stages are the package functions the rules call, on the real recordings
(``../shared/demos/franka-pouring``, libfranka logs at 1 kHz) when present:
ingest -> align -> log map -> GMM-GMR -> stiffness -> extended DMP (fit + save).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from benchmarks.common import Context, demo_source, make_row, paired


def stage_stages(ctx: Context) -> list[dict]:
    from vicdmp.learn.align import align_demos
    from vicdmp.learn.dmp import ExtendedDMP
    from vicdmp.learn.gmr import encode
    from vicdmp.demos.io import read_demos
    from vicdmp.learn.logmap import tangent_table
    from vicdmp.pipeline.align import align_kwargs
    from vicdmp.learn.stiffness import stiffness_profiles

    cfg = ctx.cfg
    d = cfg["demos"]
    path, fmt, rate, pattern, _ = demo_source(cfg)
    align_kw = align_kwargs(cfg["align"])
    st = cfg["stiffness"]
    out = Path(tempfile.mkdtemp(prefix="vicdmp-stages-")) / "skill.npz"
    state: dict = {}

    def ingest():
        state["raw"], _ = read_demos(path, fmt, rate, int(d["min_samples"]), float(d["quat_norm_tol"]),
                                     float(d["rot_orth_tol"]), pattern=pattern)

    def align():
        state["aligned"], _ = align_demos(state["raw"], **align_kw)

    def logmap():
        state["tangent"], state["q_ref"] = tangent_table(state["aligned"], cfg["logmap"]["chart"])

    def gmr():
        state["gmr"] = encode(state["tangent"], state["q_ref"], ctx.gmr_params, seed=int(cfg["seed"]))

    def stiffness():
        state["k"] = stiffness_profiles(state["gmr"], st["translation"], st["rotation"], st["variant"])

    def dmp():
        g, k = state["gmr"], state["k"]
        skill = ExtendedDMP.from_config(cfg["dmp"]).fit(g["t"], g["mu_p"], g["Q"],
                                                        k[["k_x", "k_y", "k_z", "k_rx", "k_ry", "k_rz"]].to_numpy())
        skill.save(out, {"benchmark": "stages"})

    rows = []
    total = 0.0
    for name, fn, size in (
        ("ingest (read + validate)", ingest, f"{fmt} files in {path.name}"),
        ("align (onsets, resample)", align, f"T = {align_kw['T']} s at {align_kw['rate']} Hz"),
        ("logmap (chart, tangent vectors)", logmap, f"chart {cfg['logmap']['chart']}"),
        ("gmr (2 GMM fits + GMR on the grid)", gmr, f"H = {cfg['gmr']['n_components']}, {ctx.gmr_rate:g} Hz grid"),
        ("stiffness (indicator per direction)", stiffness, f"variant {st['variant']}"),
        ("dmp (fit + save skill file)", dmp, f"{cfg['dmp']['n_basis']} basis functions"),
    ):
        timing = paired(fn, None, ctx.repeats, ctx.min_time, budget_s=ctx.budget_s)
        rows.append(make_row("stages", name, size, timing))
        total += rows[-1]["vicdmp_s"]
    rows.append(make_row("stages", "all learning stages (sum of medians)", "", vic_s=total))
    return rows


STAGES = {"stages": stage_stages}
