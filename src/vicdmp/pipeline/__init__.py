"""Entry points of the workflow's rules: one module per rule, paths and params in, files out."""

from __future__ import annotations

import datetime
import logging
import os
import resource
import signal
import sys
import time
import traceback
from typing import NoReturn, TextIO

__all__ = ["setup_logging", "setup_rule_log", "exit_on_sigterm", "simulation_environment", "without_coverage",
           "lapack_for_numba", "finish_rule", "write_job_usage", "cancel_timers"]

_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def setup_logging(log_path: str | os.PathLike | None = None, level: int = logging.INFO) -> None:
    """Send the package's log records to ``log_path`` (a rule's ``log:``) or stderr."""
    handler: logging.Handler
    if log_path is None:
        handler = logging.StreamHandler(sys.stderr)
    else:
        os.makedirs(os.path.dirname(os.path.abspath(log_path)), exist_ok=True)
        handler = logging.FileHandler(log_path, mode="w")
    handler.setFormatter(logging.Formatter(_FORMAT))
    root = logging.getLogger("vicdmp")
    root.handlers[:] = [handler]
    root.setLevel(level)


def simulation_environment(threads: int) -> None:
    """Set what a simulation job's process needs before numpy and MuJoCo load (the simulate rule's script
    calls it first; benchmarks/simulate_job.py too).

    The job's declared threads bound the BLAS / OpenMP pools (Snakemake sets these for shell jobs only:
    idle OpenBLAS workers spin, taking the core another job has been given). ``MUJOCO_GL=disable``: the
    job renders nothing (its recordings are rerun's), so ``import mujoco`` leaves out its OpenGL
    renderer and the GLFW library's loading (about 20 ms of CPU and 50 ms of wall time a job). numba
    runs without coverage.py (:func:`without_coverage`) and finds LAPACK without the rest of
    scipy.linalg (:func:`lapack_for_numba`).
    """
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(int(threads))
    os.environ["MUJOCO_GL"] = "disable"
    without_coverage()
    lapack_for_numba()


#: The environment variables with which coverage.py measures a process it starts in (its ``.pth`` hook).
_COVERAGE_VARS = ("COVERAGE_PROCESS_START", "COVERAGE_PROCESS_CONFIG")


def without_coverage() -> bool:
    """Keep the ``coverage`` package out of a job that numba runs in; True where it was kept out.

    numba imports coverage.py wherever it is installed (``numba.misc.coverage_support``, on
    ``import numba``) to report the lines of compiled functions to a running measurement; a rule's
    job measures nothing, and the import is 40-80 ms of CPU a job (a dev install has coverage).
    ``sys.modules["coverage"] = None`` makes ``import coverage`` raise ``ImportError``, as where
    it is not installed, which numba handles as "no coverage". Nothing of numba is changed; a
    process coverage.py measures (it has imported it already, or one of its variables is set) keeps
    it. Call before numba is imported (tests/test_pipeline_simulate.py checks that the job's imports
    then leave coverage out and its kernels still load).
    """
    if "coverage" in sys.modules or any(os.environ.get(var) for var in _COVERAGE_VARS):
        return False
    sys.modules["coverage"] = None
    return True


#: scipy's Cython BLAS and LAPACK modules, through whose function tables numba calls BLAS and LAPACK
#: (``np.linalg.eigh`` in the control kernel).
_SCIPY_CYTHON_LINALG = ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")


def lapack_for_numba() -> bool:
    """Load scipy's Cython BLAS and LAPACK modules alone, without the rest of ``scipy.linalg``; True where
    they were loaded here.

    numba finds BLAS and LAPACK by importing ``scipy.linalg.cython_blas`` (when its compiler context is
    set up, at a job's first kernel load) and ``scipy.linalg.cython_lapack`` (at the first LAPACK call),
    and takes the functions from their ``__pyx_capi__`` tables. Imported the usual way, each first
    executes the package ``scipy.linalg`` (its Python API, 0.1-0.15 s CPU of a simulate job, which calls
    none of it). Loaded here from their files and entered in ``sys.modules`` under their names, the same
    extension modules answer numba's imports: the same functions of the same library, the same results
    bit for bit. A later ``import scipy.linalg`` executes the package as usual (only its attributes
    ``cython_blas`` / ``cython_lapack`` stay unset; ``from scipy.linalg import cython_lapack`` finds the
    module). Nothing is loaded where ``scipy.linalg`` is imported already or the two modules are not
    extension files of the installed scipy (numba then imports them itself). Call before numba's first
    kernel load (tests/test_fileio.py: the job's kernels then run without ``scipy.linalg``, the same bits).
    """
    if any(name in sys.modules for name in ("scipy.linalg", *_SCIPY_CYTHON_LINALG)):
        return False
    import importlib.machinery
    import importlib.util

    try:
        package = importlib.util.find_spec("scipy.linalg")  # imports the package scipy, not scipy.linalg
    except ImportError:
        return False
    where = package.submodule_search_locations if package is not None else None
    if not where:
        return False
    specs = [importlib.machinery.PathFinder.find_spec(name, list(where)) for name in _SCIPY_CYTHON_LINALG]
    if not all(spec is not None and isinstance(spec.loader, importlib.machinery.ExtensionFileLoader)
               for spec in specs):
        return False
    try:
        for spec in specs:
            module = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = module
            spec.loader.exec_module(module)
    except ImportError:
        for name in _SCIPY_CYTHON_LINALG:
            sys.modules.pop(name, None)
        return False
    return True


def exit_on_sigterm() -> None:
    """Turn SIGTERM (a cluster's or Snakemake's kill) into ``SystemExit(143)``.

    The exception unwinds through :func:`vicdmp.fileio.atomic_path`, which then
    removes its temporary file: a killed job leaves no ``*.tmp.*`` behind.
    """

    def _raise(signum, frame):  # noqa: ARG001
        logging.getLogger("vicdmp").error("terminated by signal %d; temporary files removed", signum)
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _raise)


#: Where :func:`finish_rule` writes the job's resource usage (:func:`setup_rule_log`'s ``usage``).
_usage_path: str | None = None


def setup_rule_log(log_path: str | os.PathLike, level: int = logging.INFO, *,
                   usage: str | os.PathLike | None = None) -> TextIO:
    """Make a rule's ``log:`` file hold everything its script emits, the failure included; with ``usage``
    (the rule's ``log: usage=`` file), :func:`finish_rule` writes the job's resource usage there
    (:func:`write_job_usage`; a stale one is removed now, so a failed job leaves none).

    Called first by every ``workflow/scripts/*.py``. The file receives the
    package's log records, Python warnings, everything written to stderr (file
    descriptor 2, so also the C libraries' messages) and, if the script fails,
    the full traceback. Snakemake's own stderr keeps one line naming the error
    and this file. SIGTERM exits cleanly (:func:`exit_on_sigterm`).

    Returns the original stderr (as a text stream).
    """
    global _usage_path
    if usage is not None:
        _usage_path = os.path.abspath(usage)
        if os.path.exists(_usage_path):
            os.remove(_usage_path)
    path = os.path.abspath(log_path)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    sys.stderr.flush()
    console = os.fdopen(os.dup(2), "w", buffering=1)
    fh = open(path, "w", buffering=1, encoding="utf-8")  # noqa: SIM115 (lives as long as the process)
    os.dup2(fh.fileno(), 2)  # shares fh's file offset: records and raw stderr interleave in order
    sys.stderr = fh
    handler = logging.StreamHandler(fh)
    handler.setFormatter(logging.Formatter(_FORMAT))
    for name in ("vicdmp", "py.warnings"):
        logger = logging.getLogger(name)
        logger.handlers[:] = [handler]
        logger.setLevel(level)
        logger.propagate = False
    logging.captureWarnings(True)

    def _hook(exc_type, exc, tb):
        text = "".join(traceback.format_exception(exc_type, exc, tb))
        logging.getLogger("vicdmp").error("rule failed:\n%s", text.rstrip())
        fh.flush()
        console.write(f"{exc_type.__name__}: {exc} (traceback in {log_path})\n")
        console.flush()

    sys.excepthook = _hook
    exit_on_sigterm()
    return console


#: The columns of Snakemake's ``benchmark:`` files, in their order.
USAGE_COLUMNS = ("s", "h:m:s", "max_rss", "max_vms", "max_uss", "max_pss", "io_in", "io_out", "mean_load", "cpu_time")


def _proc_fields(name: str) -> dict[str, int]:
    """``key: value`` lines of /proc/self/<name> as integers (their first field), or {} where there is none."""
    try:
        with open(f"/proc/self/{name}", encoding="ascii") as f:
            lines = f.read().splitlines()
    except OSError:
        return {}
    out = {}
    for line in lines:
        key, _, value = line.partition(":")
        if value.split() and value.split()[0].isdigit():
            out[key.strip()] = int(value.split()[0])
    return out


#: In a job the warm server forked (vicdmp.pipeline.warm): (pid of the job's own process, its CPU seconds
#: before it handed the job over, the time.monotonic() then); :func:`write_job_usage` counts them.
_job_base: tuple[int, float, float] | None = None


def _process_age(pid: int | str = "self") -> float:
    """Seconds since process ``pid`` started (/proc: its start and the uptime in clock ticks, 10 ms), else
    from psutil (Snakemake's dependency; its start time rests on the boot time's whole seconds), else NaN."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            start = int(f.read().rpartition(")")[2].split()[19]) / os.sysconf("SC_CLK_TCK")
        with open("/proc/uptime", encoding="ascii") as f:
            return float(f.read().split()[0]) - start
    except (OSError, ValueError, IndexError):
        pass
    try:
        import psutil

        return time.time() - psutil.Process(None if pid == "self" else int(pid)).create_time()
    except (ImportError, OSError):
        return float("nan")


def write_job_usage(path: str | os.PathLike) -> None:
    """Write this process's resource usage as one row of Snakemake's ``benchmark:`` TSV (:data:`USAGE_COLUMNS`).

    The rules' jobs write it themselves (a second ``log:`` file) instead of a ``benchmark:`` directive, whose
    thread in Snakemake's process samples the job's process tree twice a second, reading every process
    of the machine and the job's memory maps each time (≈ 10 ms CPU a sample, half of Snakemake's own
    CPU in a run), and whose CPU time is its last sample's (it missed 10-15 % of the jobs' CPU). Here:
    ``s`` the process's wall time from its start (Snakemake's: from before its start to its exit, a few ms
    more), ``cpu_time`` its user + system CPU and its waited
    children's, exact; ``max_rss`` / ``max_vms`` its peaks (VmHWM, VmPeak), ``max_uss`` / ``max_pss``
    at its end (smaps_rollup), ``io_in`` / ``io_out`` the bytes it read and wrote (MB; /proc/self/io),
    ``mean_load`` CPU over wall in percent. Fields the system does not give are ``NA``.
    In a child of the warm server (:data:`_job_base`): ``s`` from the start of the job's own process (the
    one Snakemake started, which waits for the child), ``cpu_time`` the child's (its rusage starts at
    zero at the fork) and that process's before it handed the job over; the memory and I/O the child's
    (its peaks count the server's pages it maps).
    """
    s = _process_age() if _job_base is None else _process_age(_job_base[0])
    if s != s and _job_base is not None:  # the job's process is gone: from the hand-over on
        s = time.monotonic() - _job_base[2]
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime + (_job_base[1] if _job_base else 0.0)
    status, rollup, io = _proc_fields("status"), _proc_fields("smaps_rollup"), _proc_fields("io")
    mb = 1024.0  # /proc gives kB

    def field(value: float | None) -> str:
        return "NA" if value is None or value != value else f"{value:.2f}"

    uss = (rollup["Private_Clean"] + rollup["Private_Dirty"]) / mb if {"Private_Clean", "Private_Dirty"} <= set(rollup) else None
    row = [
        field(s),
        "NA" if s != s else str(datetime.timedelta(seconds=int(s))),
        field(status["VmHWM"] / mb if "VmHWM" in status else None),
        field(status["VmPeak"] / mb if "VmPeak" in status else None),
        field(uss),
        field(rollup["Pss"] / mb if "Pss" in rollup else None),
        field(io["read_bytes"] / 2**20 if "read_bytes" in io else None),
        field(io["write_bytes"] / 2**20 if "write_bytes" in io else None),
        field(100.0 * cpu / s if s > 0 else None),
        field(cpu),
    ]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        f.write("\t".join(USAGE_COLUMNS) + "\n" + "\t".join(row) + "\n")


def finish_rule() -> NoReturn:
    """End a rule's script at once, without the interpreter's teardown (the last line of every
    ``workflow/scripts/*.py``), after writing the job's resource usage where :func:`setup_rule_log` was
    told (:func:`write_job_usage`).

    Every output is written and closed by then (atomic renames; a recording flushed and disconnected);
    finalising the modules a job loaded (numba and LLVM, MuJoCo, pandas, scipy, rerun) writes nothing
    and costs 0.1-0.2 s CPU a learning or report job and 0.4-0.6 s a ``simulate`` job. The log
    handlers and the standard streams are flushed first; the exit status is 0 (a failure never gets
    here: its exception ends the script before).
    """
    if _usage_path is not None:
        write_job_usage(_usage_path)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):  # closed or broken: nothing left to lose
            pass
    os._exit(0)


def cancel_timers() -> int:
    """Cancel this process's pending ``threading.Timer`` threads; returns how many were pending.

    The Snakefile's ``onsuccess`` / ``onerror`` handlers call it in Snakemake's process once the run is
    over: Snakemake's scheduler arms a timer at the end of every round that had jobs waiting (its
    ``--max-jobs-per-timespan`` limiter re-checks after one span; none is ever cancelled) and the
    interpreter's exit waits for every one of them (they are not daemon threads). The default profile's
    span of 10 s makes a tenth of the rounds of the default 1 s; without this the run's end would wait up
    to a span. Nothing waits for them once the scheduler has returned.
    """
    import threading

    timers = [t for t in threading.enumerate() if isinstance(t, threading.Timer) and t.is_alive()]
    for t in timers:
        t.cancel()
    return len(timers)
