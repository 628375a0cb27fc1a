"""One rollout's pour, step by step: commanded vs actual bottle tilt, the mouth over the cup, when the
liquid flows, where it lands relative to the cup's opening, and what the bottle touches.

    .venv/bin/python benchmarks/pour_diagnosis.py --config config.yaml \\
        --rollout data/interim/rollouts/e1_trans550/trial0 [--out reports/diagnosis/e1_trans550.png]

``--rollout`` is the path of a rollout's log and outcome without extension (``.parquet``, ``.json``,
as written by the simulate rule or ``vicdmp simulate``). Prints a table at a few times and the pour's
summary; writes a figure with the tilts (and the bottle's pour angle), the head over the mouth and the
landing points on the rim plane around the target cup's opening. The contacts: when the bottle first
and last touched a cup (the log's ``f_cup``), which cup (the nearest to the bottle's surface then,
:mod:`vicdmp.sim.clearance`), where on the bottle (distance from the mouth along its axis), how
deep, at which commanded and actual tilt, and the clearance from every cup and the table of the
commanded goal pose (the reference's last pose) against the actual, lagging, final pose.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vicdmp.config import load as load_config
from vicdmp.fileio import read_json, read_table
from vicdmp.quaternion import matrix_from_quat
from vicdmp.sim.clearance import BottleClearance
from vicdmp.sim.pour import pour_parcels

_P, _Q = ["p_x", "p_y", "p_z"], ["q_w", "q_x", "q_y", "q_z"]
_P_REF, _Q_REF = ["p_ref_x", "p_ref_y", "p_ref_z"], ["q_ref_w", "q_ref_x", "q_ref_y", "q_ref_z"]


def _tilt_deg(Q: np.ndarray) -> np.ndarray:
    """Tilt of the bottle axis (+x of the TCP) from the upward vertical, °."""
    return np.degrees(np.arccos(np.clip(matrix_from_quat(Q)[..., 2, 0], -1.0, 1.0)))


def contacts(log, scene: dict, bottle: dict, stride: int = 10) -> dict:
    """What the bottle touched in a rollout log and how close it came to every cup and the table.

    Parameters
    ----------
    log : DataFrame
        A rollout log (``t``, the actual and commanded TCP poses, ``f_cup``, ``f_table``).
    scene : dict
        config ``scene`` with the trial's cup placement.
    bottle : dict
        The ``scene.bottles`` entry held.
    stride : int
        Clearances along the path are computed every ``stride`` rows (and at every contact row).

    Returns
    -------
    dict
        ``first_contact_t``, ``last_contact_t`` (s, None without contact), ``contact_s`` (s of rows
        with f_cup > 0), ``peak_cup_force`` (N) and ``peak_t``; at the first contact and at the peak
        (``at_first``, ``at_peak``): ``cup`` (the nearest cup), ``clearance_mm`` (negative: depth),
        ``along_mm`` (where on the bottle, from the mouth), ``tilt_deg`` and ``tilt_ref_deg``,
        ``tcp_to_goal_mm`` (the TCP's distance from the commanded goal position);
        ``goal`` and ``final``: clearances (mm) of the commanded goal pose and of the actual last pose
        from every cup and the table; ``min_path`` / ``min_path_ref``: {cup or table: (mm, t)} the
        smallest clearance along the actual and the commanded path.
    """
    clear = BottleClearance(bottle, scene)
    t = log["t"].to_numpy(float)
    P, Q = log[_P].to_numpy(float), log[_Q].to_numpy(float)
    P_ref, Q_ref = log[_P_REF].to_numpy(float), log[_Q_REF].to_numpy(float)
    f_cup = log["f_cup"].to_numpy(float)
    hit = np.flatnonzero(f_cup > 0)
    rows = np.union1d(np.arange(0, len(t), stride), [len(t) - 1, *hit])
    path = clear(P[rows], Q[rows], where=True)
    path_ref = clear(P_ref[rows], Q_ref[rows])
    names = [*scene["cups"], "table"]
    mm = lambda c: {k: 1e3 * float(c[k]) for k in names}  # noqa: E731
    out = {"goal": mm(clear(P_ref[-1], Q_ref[-1])), "final": mm(clear(P[-1], Q[-1])),
           "min_path": {k: (1e3 * float(path[k].min()), float(t[rows][np.argmin(path[k])])) for k in names},
           "min_path_ref": {k: (1e3 * float(path_ref[k].min()), float(t[rows][np.argmin(path_ref[k])]))
                            for k in names},
           "first_contact_t": None, "last_contact_t": None, "contact_s": 0.0, "peak_cup_force": 0.0,
           "peak_t": None, "at_first": None, "at_peak": None}
    if not hit.size:
        return out
    dt = float(np.median(np.diff(t)))
    tilt, tilt_ref = _tilt_deg(Q), _tilt_deg(Q_ref)

    def at(i: int) -> dict:
        j = int(np.searchsorted(rows, i))
        cup = min(scene["cups"], key=lambda c: path[c][j])
        return {"t": float(t[i]), "cup": cup, "clearance_mm": 1e3 * float(path[cup][j]),
                "along_mm": 1e3 * float(path[f"{cup}_along"][j]), "f_cup": float(f_cup[i]),
                "tilt_deg": float(tilt[i]), "tilt_ref_deg": float(tilt_ref[i]),
                "tcp_to_goal_mm": 1e3 * float(np.linalg.norm(P[i] - P_ref[-1]))}

    k = int(hit[np.argmax(f_cup[hit])])
    out.update(first_contact_t=float(t[hit[0]]), last_contact_t=float(t[hit[-1]]), contact_s=hit.size * dt,
               peak_cup_force=float(f_cup[k]), peak_t=float(t[k]), at_first=at(int(hit[0])), at_peak=at(k))
    return out


def _print_contacts(c: dict, bottle: dict) -> None:
    names = list(c["goal"])
    print("  clearance of the bottle (mm; negative: depth)  " + "  ".join(f"{n:>8}" for n in names))
    for label, key in (("commanded goal pose", "goal"), ("actual final pose", "final")):
        print(f"    {label:<44}" + "  ".join(f"{c[key][n]:8.1f}" for n in names))
    for label, key in (("smallest along the commanded path", "min_path_ref"), ("smallest along the actual path", "min_path")):
        print(f"    {label:<44}" + "  ".join(f"{c[key][n][0]:8.1f}" for n in names))
        print(f"    {'  at t (s)':<44}" + "  ".join(f"{c[key][n][1]:8.2f}" for n in names))
    if c["first_contact_t"] is None:
        print("  no bottle-cup contact")
        return
    L = 1e3 * float(bottle["length"])
    print(f"  bottle-cup contact from {c['first_contact_t']:.3f} to {c['last_contact_t']:.3f} s "
          f"({c['contact_s']:.3f} s in contact), peak {c['peak_cup_force']:.1f} N at {c['peak_t']:.3f} s")
    for label, key in (("first touch", "at_first"), ("peak", "at_peak")):
        a = c[key]
        print(f"    {label}: cup {a['cup']}, {a['clearance_mm']:.1f} mm, at {a['along_mm']:.0f} of {L:.0f} mm from "
              f"the mouth, tilt {a['tilt_deg']:.1f}° (commanded {a['tilt_ref_deg']:.1f}°), TCP "
              f"{a['tcp_to_goal_mm']:.0f} mm from the commanded goal")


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
    summary["contacts"] = contacts(log, scene, config["scene"]["bottles"][outcome["bottle"]])
    _print_contacts(summary["contacts"], bottle)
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
