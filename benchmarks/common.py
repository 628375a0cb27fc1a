"""Shared benchmark machinery: machine description, the real data, paired timing, tables, CSV, profiles."""

from __future__ import annotations

import cProfile
import csv
import importlib.metadata
import importlib.util
import io
import math
import os
import platform
import pstats
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: The eight real recordings (never copied into the project; see their README).
SHARED_DEMOS = ROOT.parent / "shared" / "demos" / "franka-pouring"
#: The project's own demonstrations, used when the shared recordings are absent.
PROJECT_DEMOS = ROOT / "data" / "demos"

#: Import name -> distribution name of the peer libraries (the ``bench`` extra).
PEERS = {"gmr": "gmr", "movement_primitives": "movement_primitives", "pytransform3d": "pytransform3d"}
#: Libraries whose versions head the report: (label, import name, distribution name).
LIBRARIES = (
    ("numpy", "numpy", "numpy"),
    ("scipy", "scipy", "scipy"),
    ("sklearn", "sklearn", "scikit-learn"),
    ("mujoco", "mujoco", "mujoco"),
    ("pinocchio", "pinocchio", "pin"),
    ("rerun", "rerun", "rerun-sdk"),
    ("gmr", "gmr", "gmr"),
    ("movement_primitives", "movement_primitives", "movement_primitives"),
    ("pytransform3d", "pytransform3d", "pytransform3d"),
    ("threadpoolctl", "threadpoolctl", "threadpoolctl"),
)
INSTALL_HINT = "pip install -e .[bench]"


# ---------------------------------------------------------------------- machine
def _version(module: str, dist: str) -> str:
    if importlib.util.find_spec(module) is None:
        return "not installed"
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        mod = __import__(module)
        return str(getattr(mod, "__version__", "?"))


def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (Linux), else platform.processor()."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def available_peers() -> dict[str, str | None]:
    """Version of each peer library, None where it is not installed."""
    out = {}
    for module, dist in PEERS.items():
        v = _version(module, dist)
        out[module] = None if v == "not installed" else v
    return out


def machine_info(threads: int | None) -> dict[str, str]:
    """What the numbers were measured on: CPU, cores, load, Python, library versions, BLAS threads."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        usable = os.cpu_count() or 0
    info = {
        "cpu": cpu_model(),
        "cores": f"{os.cpu_count()} logical, {usable} usable by this process",
        "load_average": " ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?",
        "python": f"{platform.python_version()} ({platform.python_implementation()}, {sys.platform})",
    }
    for label, module, dist in LIBRARIES:
        info[label] = _version(module, dist)
    try:
        from threadpoolctl import threadpool_info

        pools = sorted({f"{p['internal_api']} ({Path(p['filepath']).name}): {p['num_threads']}"
                        for p in threadpool_info()})
        info["thread_pools"] = ", ".join(pools) or "none"
    except ImportError:
        info["thread_pools"] = "threadpoolctl not installed (BLAS threads not limited)"
    info["threads_used"] = "unlimited (library defaults)" if threads is None else str(threads)
    info["thread_env"] = " ".join(f"{k}={os.environ[k]}" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                                   "MKL_NUM_THREADS") if k in os.environ) or "unset"
    return info


def cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) jiffies of all CPUs from /proc/stat (Linux), None elsewhere."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError, IndexError):
        return None
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def run_conditions(t_wall: float, ticks0: tuple[int, int] | None) -> str:
    """Process CPU time against wall time (> 1 means extra threads ran) and the hypervisor's steal time."""
    text = f"process CPU time {time.process_time():.0f} s over {t_wall:.0f} s wall"
    t1 = cpu_ticks()
    if ticks0 is not None and t1 is not None and t1[1] > ticks0[1]:
        text += f"; CPU steal time {100 * (t1[0] - ticks0[0]) / (t1[1] - ticks0[1]):.1f} % of all CPU time"
    if hasattr(os, "getloadavg"):
        text += f"; load average now {os.getloadavg()[0]:.2f}"
    return text


def preload() -> None:
    """Import every library with a thread pool (BLAS, OpenMP) so that threadpoolctl can limit them all.

    ``threadpool_limits`` acts on the libraries loaded when it is entered; a
    BLAS loaded later (scipy's own OpenBLAS) keeps its default pool, whose
    worker then competes with the main thread for the cores.
    """
    import scipy.linalg  # noqa: F401
    import scipy.special  # noqa: F401
    import scipy.stats  # noqa: F401
    import sklearn.cluster  # noqa: F401
    import sklearn.mixture  # noqa: F401

    for name in ("mujoco", "pinocchio", "pyarrow", *PEERS):
        if importlib.util.find_spec(name) is not None:
            __import__(name)


# ---------------------------------------------------------------------- data
def load_config() -> dict:
    """config.yaml through the config boundary (checked, its defaults filled)."""
    from vicdmp.config import load

    return load(ROOT / "config.yaml")


def demo_source(cfg: Mapping) -> tuple[Path, str, float, str | None, str]:
    """(folder, format, sample rate, pattern, note) of the benchmarks' demonstrations.

    The real recordings (libfranka ``O_T_EE`` text logs at 1 kHz) in
    ``../shared/demos/franka-pouring``; the project's ``data/demos`` if they are absent.
    """
    d = cfg["demos"]
    if SHARED_DEMOS.is_dir() and any(SHARED_DEMOS.glob("*.txt")):
        return SHARED_DEMOS, "libfranka", 1000.0, None, f"real recordings {SHARED_DEMOS} (libfranka O_T_EE, 1000 Hz)"
    note = (f"{SHARED_DEMOS} NOT FOUND: falling back to the project's own {PROJECT_DEMOS} "
            f"({d['format']}); numbers are not comparable with runs on the real recordings")
    return PROJECT_DEMOS, d["format"], float(d["sample_rate"]), d["pattern"], note


def load_aligned(cfg: Mapping) -> tuple[Any, str]:
    """Ingest and align the demonstrations (:func:`demo_source`) with vicdmp; returns (aligned DataFrame, note)."""
    from vicdmp.learn.align import align_demos
    from vicdmp.demos.io import read_demos
    from vicdmp.pipeline.align import align_kwargs

    d = cfg["demos"]
    path, fmt, rate, pattern, note = demo_source(cfg)
    df, _ = read_demos(path, fmt, rate, int(d["min_samples"]), float(d["quat_norm_tol"]),
                       float(d["rot_orth_tol"]), pattern=pattern)
    kw = align_kwargs(cfg["align"])
    aligned, _ = align_demos(df, **kw)
    n_demos = aligned["demo"].nunique()
    note += (f"; {n_demos} demos, {len(df)} raw samples, aligned to T = {kw['T']} s at {kw['rate']} Hz "
             f"({len(aligned)} samples)")
    return aligned, note


# ---------------------------------------------------------------------- context
@dataclass
class Context:
    """Everything a stage needs: config, data, sizes, repeats, the peers present, and a cache."""

    cfg: dict
    aligned: Any
    source: str
    repeats: int
    quick: bool
    out: Path
    gmr_rate: float
    n_init: int
    max_iter: int
    sim_seconds: float
    min_time: float
    budget_s: float
    peers: dict[str, str | None]
    cache: dict = field(default_factory=dict)

    @property
    def gmr_params(self) -> dict:
        return {**self.cfg["gmr"], "rate": self.gmr_rate, "n_init": self.n_init, "max_iter": self.max_iter}

    def has(self, *peers: str) -> bool:
        return all(self.peers.get(p) for p in peers)


def make_context(repeats: int | None, quick: bool, out: Path, aligned=None, source: str = "",
                 cfg: dict | None = None, **overrides: Any) -> Context:
    """Context with the paper's sizes, or the small ones of ``--quick``; ``overrides`` replace fields."""
    cfg = load_config() if cfg is None else cfg
    if aligned is None:
        aligned, source = load_aligned(cfg)
    sizes = dict(
        gmr_rate=100.0 if quick else float(cfg["gmr"]["rate"]),
        n_init=1 if quick else int(cfg["gmr"]["n_init"]),
        max_iter=100 if quick else int(cfg["gmr"]["max_iter"]),
        sim_seconds=1.0 if quick else 12.0,  # the full pouring episode: 11 s skill + 1 s hold
        min_time=0.005 if quick else 0.02,
        budget_s=15.0 if quick else 50.0,
    )
    sizes.update(overrides)
    return Context(cfg=cfg, aligned=aligned, source=source, repeats=int(repeats or (2 if quick else 5)),
                   quick=quick, out=Path(out), peers=available_peers(), **sizes)


# ---------------------------------------------------------------------- timing
def sample(fn: Callable[[], Any], min_time: float) -> tuple[float, Any]:
    """Wall time of one call of ``fn`` (s) and its result.

    A call shorter than ``min_time`` is repeated in a batch lasting at least
    ``min_time`` and the batch's mean is returned (perf_counter's resolution
    and call overheads would dominate a single microsecond call).
    """
    t0 = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t0
    if dt >= min_time:
        return dt, out
    number = int(math.ceil(min_time / max(dt, 1e-9)))
    t0 = time.perf_counter()
    for _ in range(number):
        out = fn()
    return (time.perf_counter() - t0) / number, out


@dataclass
class Paired:
    """Per-repeat times of vicdmp and of the peer (or reference), and the last results."""

    vic: list[float]
    peer: list[float]
    out_vic: Any
    out_peer: Any

    @property
    def ratios(self) -> list[float]:
        """vicdmp / peer, repeat by repeat."""
        return [v / p for v, p in zip(self.vic, self.peer)] if self.peer else []


#: Fewest timed repeats of a stage, whatever its time budget.
MIN_REPEATS = 3


def paired(vic: Callable[[], Any], peer: Callable[[], Any] | None, repeats: int, min_time: float,
           warm_vic: Callable[[], Any] | None = None, warm_peer: Callable[[], Any] | None = None,
           budget_s: float | None = None) -> Paired:
    """Warm up both, then time vicdmp and the peer alternately ``repeats`` times.

    The order alternates between repeats (vicdmp first, then peer first) so a
    slow drift of the machine's speed biases neither side. ``warm_*`` replace
    the warm-up call (a reduced input when one full peer call takes seconds).
    After :data:`MIN_REPEATS` repeats, a stage whose timed repeats have used
    more than ``budget_s`` stops early (the row reports how many ran): one
    peer run of the whole learning stage takes ~40 s.
    """
    (warm_vic or vic)()
    if peer is not None:
        (warm_peer or peer)()
    tv, tp = [], []
    out_v = out_p = None
    t_begin = time.perf_counter()
    for r in range(repeats):
        if budget_s is not None and r >= MIN_REPEATS and time.perf_counter() - t_begin > budget_s:
            break
        order = ("v", "p") if r % 2 == 0 else ("p", "v")
        for side in order:
            if side == "v":
                t, out_v = sample(vic, min_time)
                tv.append(t)
            elif peer is not None:
                t, out_p = sample(peer, min_time)
                tp.append(t)
    return Paired(tv, tp, out_v, out_p)


def median(x: Sequence[float]) -> float:
    return float(statistics.median(x)) if len(x) else float("nan")


# ---------------------------------------------------------------------- rows
def make_row(section: str, stage: str, size: str, timing: Paired | None = None, *,
             vic_s: float | None = None, peer_s: float | None = None, ratios: Sequence[float] | None = None,
             target: str = "", met: bool | None = None, accuracy: str = "", note: str = "",
             **metrics: Any) -> dict[str, Any]:
    """One result row; ``metrics`` become extra CSV columns."""
    if timing is not None:
        vic_list, peer_list, ratios = timing.vic, timing.peer, timing.ratios
        vic_s, peer_s = median(vic_list), median(peer_list)
        vic_min, peer_min = min(vic_list), (min(peer_list) if peer_list else float("nan"))
    else:
        vic_min = peer_min = float("nan")
    ratios = list(ratios or [])
    ratio = median(ratios)
    return {
        "section": section,
        "stage": stage,
        "size": size,
        "vicdmp_s": float("nan") if vic_s is None else vic_s,
        "peer_s": float("nan") if peer_s is None else peer_s,
        "vicdmp_min_s": vic_min,
        "peer_min_s": peer_min,
        "ratio": ratio,
        "speedup": median([1.0 / r for r in ratios]) if ratios else float("nan"),
        "repeats": len(ratios) if ratios else (len(timing.vic) if timing is not None else 0),
        "target": target,
        "met": "" if met is None else ("yes" if met else "NO"),
        "accuracy": accuracy,
        "note": note,
        **metrics,
    }


def fmt_time(s: float) -> str:
    if s is None or not np.isfinite(s):
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.1f} µs"
    if s < 1.0:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def fmt_ratio(r: float) -> str:
    if r is None or not np.isfinite(r):
        return "-"
    return f"{r:.3g}"


#: Column headers of the printed table per section: (time of vicdmp, time of the other side, ratio).
HEADERS = {
    "simulation": ("per step", "bare step", "ratio ×bare"),
}
_DEFAULT_HEADER = ("vicdmp", "peer", "vic/peer")


def print_section(title: str, rows: Sequence[Mapping[str, Any]], stream=None) -> None:
    """Print one section's rows as an aligned table (accuracy and notes below each row)."""
    stream = stream or sys.stdout
    if not rows:
        return
    h_v, h_p, h_r = HEADERS.get(rows[0]["section"], _DEFAULT_HEADER)
    head = ["stage", "size", "n", h_v, h_p, h_r, "speed-up", "target", "met"]
    body = [[r["stage"], r["size"], str(r["repeats"]), fmt_time(r["vicdmp_s"]), fmt_time(r["peer_s"]),
             fmt_ratio(r["ratio"]),
             (f"{r['speedup']:.3g}×" if np.isfinite(r["speedup"]) else "-"), r["target"] or "-", r["met"] or "-"]
            for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body)]
    line = "  ".join("{:<%d}" % w for w in widths)
    print(f"\n== {title} ==", file=stream)
    print(line.format(*head), file=stream)
    print("  ".join("-" * w for w in widths), file=stream)
    for r, b in zip(rows, body):
        print(line.format(*b), file=stream)
        if r["accuracy"]:
            print(f"    accuracy: {r['accuracy']}", file=stream)
        if r["note"]:
            print(f"    note: {r['note']}", file=stream)
    stream.flush()


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Rows to CSV (union of the rows' keys, first-seen order), written atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    keys: list[str] = []
    for r in rows:
        keys.extend(k for k in r if k not in keys)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)


# ---------------------------------------------------------------------- profiles
def profile(fn: Callable[[], Any], top: int = 12) -> list[dict[str, Any]]:
    """cProfile one call of ``fn``; the ``top`` functions by own time, with µs per call."""
    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    st = pstats.Stats(prof, stream=io.StringIO())
    total = sum(v[2] for v in st.stats.values())
    rows = []
    for (file, line, name), (cc, nc, tt, ct, _) in st.stats.items():
        rows.append({
            "function": f"{name} ({Path(file).name}:{line})" if line else name,
            "ncalls": nc,
            "tottime_s": tt,
            "cumtime_s": ct,
            "us_per_call": 1e6 * tt / max(nc, 1),
            "share": tt / total if total else float("nan"),
        })
    rows.sort(key=lambda r: r["tottime_s"], reverse=True)
    return rows[:top]


def print_profile(title: str, rows: Sequence[Mapping[str, Any]], path: Path | None = None) -> None:
    """Print a profile (and write it as CSV next to the benchmark tables)."""
    print(f"\n   profile: {title} (top functions by own time)")
    for r in rows:
        print(f"     {100 * r['share']:5.1f} %  {r['tottime_s'] * 1e3:8.1f} ms  {r['ncalls']:>8} calls  "
              f"{r['us_per_call']:9.2f} µs/call  {r['function']}")
    if path is not None:
        write_csv(path, rows)
