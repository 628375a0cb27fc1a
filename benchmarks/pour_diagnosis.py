"""One rollout's pour, step by step: commanded vs actual bottle tilt, the mouth over the cup, when the
liquid flows, where it lands relative to the cup's opening.

    .venv/bin/python benchmarks/pour_diagnosis.py --config config.yaml \\
        --rollout data/interim/rollouts/e1_trans550/trial0 [--out reports/diagnosis/e1_trans550.png]

``--rollout`` is the path of a rollout's log and outcome without extension (``.parquet``, ``.json``,
as written by the simulate rule or ``vicdmp simulate``). Prints a table at a few times and the pour's
summary; writes a figure with the tilts (and the bottle's pour angle), the head over the mouth and the
landing points on the rim plane around the target cup's opening.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vicdmp.config import load as load_config
from vicdmp.fileio import read_json, read_table
from vicdmp.quaternion import matrix_from_quat
from vicdmp.sim.pour import pour_parcels


def diagnose(config: dict, rollout: Path, out: Path | None = None) -> dict:
    log, _ = read_table(rollout.with_suffix(".parquet"))
    outcome = read_json(rollout.with_suffix(".json"))
    scene = {**config["scene"], "cups": outcome["cups"]}  # the trial's cup placement
    bottle = {**config["scene"]["bottles"][outcome["bottle"]], "fill_ml_trial": outcome["fill_ml"]}
    cup = outcome["cup"]
    t = log["t"].to_numpy(float)
    R = matrix_from_quat(log[["q_w", "q_x", "q_y", "q_z"]].to_numpy(float))
    R_ref = matrix_from_quat(log[["q_ref_w", "q_ref_x", "q_ref_y", "q_ref_z"]].to_numpy(float))
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 0], -1, 1)))
    tilt_ref = np.degrees(np.arccos(np.clip(R_ref[:, 2, 0], -1, 1)))
    err = np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", R, R_ref) - 1) / 2, -1, 1)))
    mouth = log[["mouth_x", "mouth_y", "mouth_z"]].to_numpy(float)
    centre = np.asarray(scene["cups"][cup], float)
    rim = centre[2] + float(scene["cup"]["height"])
    r_open = float(scene["cup"]["radius"]) - float(scene["cup"]["wall"])
    parcels = pour_parcels(log, scene, bottle, cup)
    print(f"{rollout.name}: {outcome['scenario']} trial {outcome.get('trial')}, bottle {outcome['bottle']} "
          f"(pour angle {bottle['pour_angle_deg']}°, fill {outcome['fill_ml']:.0f} ml), cup {cup} at "
          f"({centre[0]:.3f}, {centre[1]:.3f}), opening radius {1e3 * r_open:.0f} mm")
    print("   t (s)  tilt cmd  tilt act  angle err  mouth - cup centre (mm)  mouth above rim (mm)")
    for tt in (4.0, 7.0, 9.0, 10.0, 11.0, t[-1]):
        i = min(int(np.searchsorted(t, tt)), t.size - 1)
        d = 1e3 * (mouth[i, :2] - centre[:2])
        print(f"  {t[i]:6.2f}  {tilt_ref[i]:8.1f}  {tilt[i]:8.1f}  {err[i]:9.1f}  ({d[0]:6.0f}, {d[1]:6.0f})"
              f"  {1e3 * (mouth[i, 2] - rim):20.0f}")
    summary = {"first_pour_t": outcome["first_pour_t"], "poured_ml": outcome["poured_ml"],
               "fraction_in_target": outcome["fraction_in_target"], "max_tilt_deg": outcome["max_tilt_deg"],
               "final_tilt_lag_deg": float(tilt_ref[-1] - tilt[-1]), "final_angle_error_deg": float(err[-1])}
    if parcels.n:
        w = parcels.volume / parcels.volume.sum()
        off = 1e3 * (w @ parcels.landing[:, :2] - centre[:2])
        summary["mean_landing_offset_mm"] = off.tolist()
        print(f"  liquid: first at {parcels.t0[0]:.2f} s, {1e6 * parcels.volume.sum():.0f} ml poured, "
              f"{100 * outcome['fraction_in_target']:.0f} % in the cup; mean landing {np.linalg.norm(off):.0f} mm "
              f"from the centre ({off[0]:.0f}, {off[1]:.0f}); exit speed up to {parcels.v_exit.max():.2f} m/s")
    else:
        print(f"  no liquid left: max tilt {outcome['max_tilt_deg']:.1f}° < pour angle {bottle['pour_angle_deg']}°")
    print(f"  at the end: tilt {tilt[-1]:.1f}° for a commanded {tilt_ref[-1]:.1f}° (lag {summary['final_tilt_lag_deg']:.1f}°),"
          f" orientation error {err[-1]:.1f}°")
    if out is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
        ax0.plot(t, tilt_ref, label="commanded")
        ax0.plot(t, tilt, label="actual")
        ax0.axhline(bottle["pour_angle_deg"], color="k", ls=":", label="pour angle (nominal fill)")
        if parcels.n:
            ax0.axvspan(parcels.t0[0], parcels.t0[-1], color="tab:blue", alpha=0.1, label="liquid flows")
        ax0.set(xlabel="time (s)", ylabel="bottle tilt from upright (°)", title="tilt")
        ax0.legend(loc="upper left", fontsize=8)
        th = np.linspace(0, 2 * np.pi, 200)
        ax1.plot(1e3 * r_open * np.cos(th), 1e3 * r_open * np.sin(th), "k-", label="cup opening")
        if parcels.n:
            d = 1e3 * (parcels.landing[:, :2] - centre[:2])
            ax1.scatter(d[:, 0], d[:, 1], s=4, c=parcels.t0, cmap="viridis", label="landing (colour: time)")
        m = 1e3 * (mouth[-1, :2] - centre[:2])
        ax1.plot(*m, "rx", label="mouth at the end")
        ax1.set(xlabel="x − cup centre (mm)", ylabel="y − cup centre (mm)", title="landing on the rim plane", aspect="equal")
        ax1.legend(loc="upper left", fontsize=8)
        fig.tight_layout()
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=110)
        print(f"  figure: {out}")
    return summary


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="config.yaml")
    ap.add_argument("--rollout", required=True, type=Path)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    diagnose(load_config(args.config), args.rollout, args.out)


if __name__ == "__main__":
    main()
