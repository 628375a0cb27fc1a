"""Rule jobs forked from one warm interpreter: the libraries and the package imported once per run.

A fresh interpreter for each of a run's jobs pays 1.6-2 s CPU before its first line of work (pandas,
numba and its compiler context, MuJoCo, pinocchio, scikit-learn, matplotlib, the package's modules).
On a local run, the Snakefile's ``onstart`` handler starts one server (:func:`start`), which imports
them once (:func:`preload`) and then, for each job whose script asks (:func:`serve_job`, the first
line of every ``workflow/scripts/*.py``), forks a child that runs the script with the job's
``snakemake`` object, cwd, environment, argv, sys.path and standard streams. The job's own process
(the one Snakemake started) waits, forwards SIGTERM / SIGINT / SIGHUP to the child and exits with its
status; where no server answers, or the job does not match it, the script runs in the job's process
as before.

What a job is served only where it computes what a fresh interpreter computes:

- the server is single-threaded when it forks but for rerun's idle runtime threads (:func:`preload`
  checks ``/proc/self/task``; pyarrow's jemalloc purges without its background thread,
  ``JE_ARROW_MALLOC_CONF``). ``import rerun_bindings`` builds a Tokio runtime (its ``tokio-rt-worker``
  threads) for its performance telemetry, which stays off unless ``TELEMETRY_ENABLED`` is set; the
  workers park at once and run nothing. A forked child has none of them, and what a job does with rerun
  never needs them: a recording to a file (``RecordingStream``, ``save``, ``log`` / ``send_columns``,
  ``flush``, ``disconnect``) runs on threads the stream starts in the child itself (its batcher and
  the file sink's writer); only rerun's gRPC and web servers, viewer connections, catalog and login
  calls use the runtime. So rerun is preloaded (:data:`THREADED`), and the server forks only while
  those threads are the runtime's alone and have not woken since they parked (their context switches:
  :func:`runtime_threads`); else it serves nothing (tests/test_warm.py: the same recording forked as
  in a fresh process, 100 forks in a row);
- the job's environment equals the server's but for the temporary-directory variables Snakemake sets
  per job (:data:`PER_JOB_VARS`), which the child takes on (and ``tempfile`` forgets its cached
  directory); its threads are 1 (the server's BLAS / OpenMP pools); the interpreter, the host and
  the package's location are the server's; no preloaded module of the package changed on disk since;
- a child's ``random`` is reseeded at fork (CPython), everything else it computes is seeded from the
  config, as in a fresh interpreter.

Off: ``VICDMP_WARM=0`` in Snakemake's environment (the Snakefile then starts no server; every job
runs in its own interpreter). The setting is not in config.yaml: it changes how a job's process
starts, never what it writes (tests/test_warm.py: the same bytes either way).

The client side imports only socket, os, pickle, struct and signal (it runs in every job's process).
"""

from __future__ import annotations

import os
import pickle
import signal
import socket
import struct
import sys

#: Environment variable naming the server's socket (set by :func:`start` in Snakemake's environment,
#: which every local job inherits).
SOCKET_VAR = "VICDMP_WARM_SOCKET"
#: Environment variable that turns the server off (``0``).
SWITCH_VAR = "VICDMP_WARM"
#: Environment variable: seconds a job waits for a server still preloading (its :func:`ready_path`; default
#: 0: it is forked from what the server has loaded so far, or runs in its own process at once where the server
#: does not listen yet; the tests and benchmarks that need every job forked after the whole preload set it).
WAIT_VAR = "VICDMP_WARM_WAIT"
#: What Snakemake's shell sets in a job's environment for the job's threads (snakemake.shell).
THREAD_VARS = ("OMP_NUM_THREADS", "GOTO_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
#: Variables Snakemake sets per job (its ``tmpdir`` resource) that no preloaded library reads at import;
#: a child takes the job's values. ``_`` and the shell's bookkeeping differ between any two processes.
PER_JOB_VARS = frozenset({"TMPDIR", "TMP", "TEMP", "TEMPDIR", "_", "SHLVL", "PWD", "OLDPWD"})
#: The threads of the server (the BLAS / OpenMP pools of what it preloads).
THREADS = 1

#: True in a child the server forked for a job (the script's own :func:`serve_job` call is then a no-op).
_in_child = False
#: Why the last :func:`serve_job` ran its job in-process (None where it was served), for tests and logs.
last_refusal: str | None = None

_HEADER = struct.Struct(">Q")
_STATUS = struct.Struct(">qq")  # (kind, value): (0, child pid) accepted, (1, wait status) ended, (2, n) refused


def _send(sock: socket.socket, payload: bytes, fds: list[int] | None = None) -> None:
    header = _HEADER.pack(len(payload))
    if fds:
        socket.send_fds(sock, [header], fds)
    else:
        sock.sendall(header)
    sock.sendall(payload)


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    chunks, got = [], 0
    while got < n:
        chunk = sock.recv(min(n - got, 1 << 20))
        if not chunk:
            raise ConnectionError(f"connection closed after {got} of {n} bytes")
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def _host() -> str:
    return socket.gethostname()


def _kernels_stamp(snakemake) -> str | None:
    """The absolute path of the job's input named ``kernels`` (the ``compile_kernels`` rule's stamp: the
    simulate and sim_vs_real rules), or None."""
    try:
        stamp = snakemake.input.kernels
    except (AttributeError, KeyError):
        return None
    return os.path.abspath(str(stamp)) if stamp else None


def _skill(snakemake) -> str | None:
    """The absolute path of the job's input named ``skill`` (the ``dmp`` rule's output), or None."""
    try:
        skill = snakemake.input.skill
    except (AttributeError, KeyError):
        return None
    return os.path.abspath(str(skill)) if skill else None


def serve_job(snakemake, script: str, listen_wait: float = 0.0) -> None:
    """Run this job in a child of the run's warm server and exit with its status; return where no server
    serves it (the script then runs in this process, as without a server).

    ``snakemake`` is the script's injected object, ``script`` its ``__file__`` (Snakemake's preamble sets
    it to the script's real path). ``listen_wait``: seconds to wait for a server that does not listen yet
    (a job at the run's start that needs only what the server loads first, :data:`COMPILER`: its own import
    of numba would take about as long as the server's). A no-op in the server's child itself.
    """
    global last_refusal
    if _in_child:
        return
    path = os.environ.get(SOCKET_VAR)
    if not path or os.environ.get(SWITCH_VAR, "1") == "0":
        last_refusal = "no server"
        return
    wait = float(os.environ.get(WAIT_VAR) or 0.0)
    for mark, seconds in ((ready_path(path), wait), (path, listen_wait)):
        if seconds > 0 and not os.path.exists(mark):
            import time

            end = time.monotonic() + seconds
            while not os.path.exists(mark) and time.monotonic() < end:
                time.sleep(0.01)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.connect(path)
    except OSError as exc:
        sock.close()
        last_refusal = f"no server at {path} ({exc})"
        return
    import vicdmp  # imported already by the script's import of this module

    times = os.times()
    request = {
        "script": os.path.realpath(script),
        "job": f"{getattr(snakemake, 'rule', '?')} {dict(getattr(snakemake, 'wildcards', {}) or {})}",
        "globals": {k: v for k, v in sys.modules["__main__"].__dict__.items() if k == "__real_file__"},
        "cwd": os.getcwd(),
        "env": dict(os.environ),
        "argv": list(sys.argv),
        "path": list(sys.path),
        "threads": int(snakemake.threads),
        "python": (sys.executable, sys.version),
        "vicdmp": os.path.realpath(vicdmp.__file__),
        "host": _host(),
        "pid": os.getpid(),
        "cpu_s": times.user + times.system,
        "kernels": _kernels_stamp(snakemake),
        "skill": _skill(snakemake),
        "snakemake": pickle.dumps(snakemake, protocol=pickle.HIGHEST_PROTOCOL),
    }
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    try:
        _send(sock, pickle.dumps(request, protocol=pickle.HIGHEST_PROTOCOL), [0, 1, 2])
        kind, value = _STATUS.unpack(_recv_exact(sock, _STATUS.size))
        if kind == 2:
            last_refusal = _recv_exact(sock, value).decode("utf-8", "replace")
            sock.close()
            return
    except OSError as exc:  # the server went away before it took the job: run it here
        sock.close()
        last_refusal = f"server at {path} did not take the job ({exc})"
        return
    child = value

    def _forward(signum, frame):  # noqa: ARG001
        try:
            os.kill(child, signum)
        except ProcessLookupError:
            pass

    for signum in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(signum, _forward)
    try:
        kind, status = _STATUS.unpack(_recv_exact(sock, _STATUS.size))
    except (OSError, struct.error) as exc:
        os.write(2, f"vicdmp.pipeline.warm: the server ended before job process {child} did ({exc})\n".encode())
        os._exit(1)
    code = os.waitstatus_to_exitcode(status)
    if code < 0:  # killed by a signal: end the same way, so Snakemake sees what a fresh process shows
        signal.signal(-code, signal.SIG_DFL)
        os.kill(os.getpid(), -code)
        code = 128 - code
    os._exit(code)


# ---------------------------------------------------------------- the server (never imported by a job)

#: Libraries the rules' modules import (at their top or where used) that start no thread at import.
PRELOAD = ("numpy", "numpy.linalg", "scipy", "scipy.linalg", "scipy.interpolate", "scipy.ndimage", "scipy.optimize",
           "scipy.special", "scipy.spatial.transform", "pyarrow", "pyarrow.parquet", "pandas", "numba",
           "numba.extending", "llvmlite", "mujoco", "pinocchio", "sklearn.mixture", "yaml", "jsonschema",
           "matplotlib", "matplotlib.pyplot", "matplotlib.backends.backend_agg", "matplotlib.figure",
           "matplotlib.patches", "matplotlib.lines", "snakemake.iocontainers", "snakemake.logging",
           # what the jobs imported on top of the above, each job anew (their children's sys.modules): the
           # job object's classes (its unpickling), pyarrow's dataset layer (pq.read_table) and pandas
           # conversion, pandas' CSV writer, the zip entries' codepage (np.load of an .npz), the image
           # plugins Pillow's first save registers (Image.preinit's, in its order): ≈ 15 ms a simulate
           # job, ≈ 45 ms a figure job
           "snakemake.io", "pyarrow.dataset", "pyarrow.pandas_compat", "pandas.io.formats.csvs", "encodings.cp437",
           "PIL.BmpImagePlugin", "PIL.GifImagePlugin", "PIL.JpegImagePlugin", "PIL.PpmImagePlugin",
           "PIL.PngImagePlugin")
#: Libraries whose import starts threads that a forked child never needs (the module docstring): rerun's
#: Tokio runtime, for its telemetry. Imported after :data:`PRELOAD` (which starts none: checked), so that the
#: threads they start are told apart, and before the package's modules (its recording module imports rerun).
THREADED = ("rerun", "rerun.blueprint", "rerun.chunk")
#: The names (``/proc/self/task/*/comm``) of the threads :data:`THREADED` may start.
RUNTIME_THREAD_NAMES = frozenset({"tokio-rt-worker"})


def threads_now() -> int:
    """The threads of this process (``/proc/self/task``)."""
    return len(os.listdir("/proc/self/task"))


def _thread_state(tid: str) -> tuple[str, str, int]:
    """(name, state letter, voluntary + involuntary context switches) of this process's thread ``tid``."""
    base = f"/proc/self/task/{tid}/"
    with open(base + "comm", encoding="utf-8") as f:
        name = f.read().strip()
    with open(base + "stat", encoding="ascii") as f:
        state = f.read().rpartition(")")[2].split()[0]
    switches = 0
    with open(base + "status", encoding="ascii") as f:
        for line in f:
            if "ctxt_switches:" in line:
                switches += int(line.split(":")[1])
    return name, state, switches


def runtime_threads() -> dict[str, tuple[str, str, int]]:
    """This process's threads but the main one: ``{tid: (name, state, context switches)}``."""
    main = str(os.getpid())
    out = {}
    for tid in os.listdir("/proc/self/task"):
        if tid != main:
            try:
                out[tid] = _thread_state(tid)
            except FileNotFoundError:  # (ended meanwhile)
                continue
    return out


#: What the preload imports first, before it serves any job: numba's compiler with its typing and target
#: contexts and the kernels' modules (a ``compile_kernels`` job needs nothing else).
COMPILER = ("numba", "numba.extending", "llvmlite", "vicdmp._kernels", "vicdmp.pipeline.compile_kernels")


def preload(between=None) -> dict:
    """Import what the rules' jobs import and set what their processes set first (this process then forks
    them): :func:`vicdmp.pipeline.simulation_environment` of one thread, pyarrow's allocator without its
    background thread, :data:`COMPILER` and numba's typing and target contexts, :data:`PRELOAD`,
    :data:`THREADED`, every module of the package. Returns what it did (``runtime``: the threads
    :data:`THREADED` started, as :func:`runtime_threads` gives them); raises ``RuntimeError`` where the
    process has any other thread afterwards, or one of those that is not parked (it must not fork then).

    ``between()``: called after :data:`COMPILER` and after each module of :data:`PRELOAD` (none of which
    starts a thread: the process has its main thread alone there), where the server forks the jobs that
    came meanwhile (they import what is not loaded yet themselves, as their own processes would)."""
    import importlib
    import pkgutil
    import time

    t0 = time.process_time()
    from vicdmp.pipeline import simulation_environment

    simulation_environment(THREADS)
    for var in THREAD_VARS:
        os.environ[var] = str(THREADS)
    os.environ.setdefault("JE_ARROW_MALLOC_CONF", "background_thread:false")
    before = runtime_threads()
    if before:
        raise RuntimeError(f"the warm server has {len(before) + 1} threads before its preload "
                           f"({sorted(n for n, _, _ in before.values())}): it cannot fork jobs")
    from numba.core.registry import cpu_target

    for name in COMPILER:
        importlib.import_module(name)
    cpu_target.typing_context.refresh()
    cpu_target.target_context.refresh()
    for name in (None, *PRELOAD):
        if name is not None:
            importlib.import_module(name)
        if between is not None:
            between()
    why = _not_forkable({})
    if why:
        raise RuntimeError(f"the warm server {why} after its preload: it cannot fork jobs")
    for name in THREADED:
        importlib.import_module(name)
    started = set(runtime_threads())
    import vicdmp

    skipped = []
    for info in pkgutil.walk_packages(vicdmp.__path__, "vicdmp."):
        try:
            importlib.import_module(info.name)
        except ImportError:
            skipped.append(info.name)
    cpu_target.typing_context.refresh()
    cpu_target.target_context.refresh()
    runtime = {tid: state for tid, state in runtime_threads().items() if tid in started}
    why = _not_forkable(runtime)
    if why:
        raise RuntimeError(f"the warm server {why} after its preload: it cannot fork jobs")
    return {"cpu_s": time.process_time() - t0, "modules": len(sys.modules), "skipped": skipped,
            "runtime": runtime}


def _not_forkable(runtime: dict[str, tuple[str, str, int]]) -> str | None:
    """Why this process must not fork now, or None: a thread that is not one of ``runtime`` (rerun's,
    as :func:`preload` found them: :data:`RUNTIME_THREAD_NAMES` alone), or one of them that is not
    asleep or has switched context since."""
    now = runtime_threads()
    names = [n for n, _, _ in now.values()]
    if set(now) - set(runtime) or any(n not in RUNTIME_THREAD_NAMES for n, _, _ in runtime.values()):
        return f"has {len(now) + 1} threads (python and {sorted(names)})"
    for tid, (name, state, switches) in now.items():
        if state not in "SD" or switches != runtime[tid][2]:
            return (f"has a {name} thread that woke ({tid}: state {state}, {switches} context switches, "
                    f"{runtime[tid][2]} when parked)")
    return None


def _sources() -> dict[str, tuple[int, int]]:
    """(mtime_ns, size) of the source file of every loaded module of the package."""
    out = {}
    for name, module in list(sys.modules.items()):
        path = getattr(module, "__file__", None)
        if (name == "vicdmp" or name.startswith("vicdmp.")) and path:
            try:
                st = os.stat(path)
            except OSError:
                continue
            out[path] = (st.st_mtime_ns, st.st_size)
    return out



def _load_kernels(kernels, what: str) -> None:
    """Load ``kernels`` (:func:`vicdmp.pipeline.compile_kernels.load_kernels`'s argument; None: the rollout
    kernels) from numba's cache in this process and print how many came from it; a failure is printed, not
    raised: each job then loads its own, as without the server."""
    try:
        from vicdmp.pipeline.compile_kernels import load_kernels

        info = load_kernels() if kernels is None else load_kernels(kernels)
    except Exception as exc:  # noqa: BLE001 (each job then loads its own, as without the server)
        print(f"loading {what} failed: {exc!r}", flush=True)
        return
    print(f"loaded {what}: {info['cache_hits']} from the cache, {info['compiled']} compiled", flush=True)


class _Server:
    def __init__(self, path: str, env: dict[str, str], parent: int = 0):
        import selectors

        self.path, self.env, self.parent = path, env, parent
        try:  # a child's end is watched through its pidfd (Linux 5.3)
            os.close(os.pidfd_open(os.getpid()))
        except (AttributeError, OSError) as exc:
            raise RuntimeError(f"the warm server needs os.pidfd_open ({exc!r}): it cannot watch its children") from exc
        self.children: dict[int, dict] = {}  # pid -> conn, pidfd, kill deadline
        self.served = self.refused = 0
        self.kernels: str | None = None  # the compile_kernels stamp whose kernels this process loaded
        self.skill_kernels = False  # whether it loaded the skill's (load_skill_kernels)
        self.listener: socket.socket | None = None
        self.sel = selectors.DefaultSelector()
        self.sel.register(parent, selectors.EVENT_READ, ("parent", None))
        self.info: dict = {"runtime": {}}  # while it preloads: no thread but the main one
        self.sources: dict = {}
        self.vicdmp: str | None = None
        self.listening: float | None = None  # (epoch s: when it began to listen)

    def preload(self) -> None:
        """:func:`preload`, listening from the end of its compiler part on (the jobs that come meanwhile are
        forked between its imports); then ready (:func:`ready_path` exists). Where it raises, this process
        listens no more and only waits for the children it forked."""
        try:
            info = preload(between=self._between)
        except BaseException:
            self.unlisten()
            raise
        self.info = info
        self.sources = _sources()
        if self.listener is None:
            self._between()
        with open(ready_path(self.path), "w", encoding="utf-8"):
            pass

    def _between(self) -> None:
        """During the preload: listen (the first call), then serve the jobs that came since, without waiting."""
        import selectors
        import time

        self.sources = _sources()
        if self.listener is None:
            self.vicdmp = os.path.realpath(sys.modules["vicdmp"].__file__)
            listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            tmp = f"{self.path}.{os.getpid()}"
            listener.bind(tmp)
            listener.listen(64)
            os.rename(tmp, self.path)
            self.listener, self.listening = listener, time.time()
            self.sel.register(listener, selectors.EVENT_READ, ("accept", None))
        if not self.handle(0.0):
            raise SystemExit(0)  # Snakemake exited during the preload

    def unlisten(self) -> None:
        """Stop listening: the socket closed and removed (and the ready mark), so that every later job runs in
        its own process."""
        for name in (ready_path(self.path),) + ((self.path,) if self.listener is not None else ()):
            try:
                os.unlink(name)
            except OSError:
                pass
        if self.listener is not None:
            self.sel.unregister(self.listener)
            self.listener.close()
            self.listener = None

    def load_kernels(self, stamp: str | None) -> bool:
        """Load the rollout kernels from numba's cache in this process, once, for the first job whose
        input ``kernels`` names the ``compile_kernels`` stamp (Snakemake starts it only after that job
        has compiled them, or found them compiled): its children then find them loaded (≈ 0.05 s CPU a
        job, :func:`vicdmp.pipeline.compile_kernels.load_kernels`), the same machine code from the same
        cache files as their own load. A kernel source changed since the preload refuses the jobs
        (:meth:`refusal`). True where it loaded them now (an error is printed: the jobs load them)."""
        if stamp is None or self.kernels is not None or not os.path.exists(stamp):
            return False
        self.kernels = stamp
        _load_kernels(None, f"the kernels of {stamp}")
        return True

    def load_skill_kernels(self, skill: str | None) -> bool:
        """Load a skill's rollout kernels (:data:`vicdmp.pipeline.compile_kernels.SKILL_KERNELS`, the
        quaternion DMP's) from numba's cache in this process, once, for the first job whose input ``skill``
        exists: the ``dmp`` rule that wrote it compiled them into the cache first, and every rollout job
        (its references) loaded them on its own (≈ 10 ms a job). True where it loaded them now."""
        if skill is None or self.skill_kernels or not os.path.exists(skill):
            return False
        self.skill_kernels = True
        from vicdmp.pipeline.compile_kernels import SKILL_KERNELS

        _load_kernels(SKILL_KERNELS, f"the skill's kernels ({skill})")
        return True

    def refusal(self, req: dict) -> str | None:
        """Why the job of ``req`` must run in its own process, or None."""
        if req.get("host") != _host():
            return f"host {req.get('host')!r}, the server's {_host()!r}"
        if tuple(req.get("python", ())) != (sys.executable, sys.version):
            return f"interpreter {req.get('python')!r}, the server's {(sys.executable, sys.version)!r}"
        if req.get("threads") != THREADS:
            return f"threads {req.get('threads')}, the server's {THREADS}"
        if req.get("vicdmp") != self.vicdmp:
            return f"package at {req.get('vicdmp')}, the server's at {self.vicdmp}"
        env = req.get("env", {})
        differ = sorted(k for k in set(env) | set(self.env)
                        if k not in PER_JOB_VARS and env.get(k) != self.env.get(k))
        if differ:
            return f"environment variables differ from the server's: {', '.join(differ)}"
        if _sources() != self.sources:
            return "a module of the package changed since the server loaded it"
        why = _not_forkable(self.info["runtime"])
        if why:
            return f"the server {why}"
        return None

    def run(self) -> None:
        """Serve until Snakemake exits (the end of :attr:`parent`)."""
        import time

        while True:
            deadlines = [c["kill_at"] for c in self.children.values() if c["kill_at"] is not None]
            timeout = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
            if not self.handle(timeout):
                return

    def handle(self, timeout: float | None) -> bool:
        """One round: a job's request, a child's end, a job's process gone, the kill deadlines; False where
        Snakemake exited (or stop() closed the pipe)."""
        import time

        for key, _ in self.sel.select(timeout):
            kind, pid = key.data
            if kind == "parent":
                if not os.read(self.parent, 4096):
                    return False
            elif kind == "accept":
                conn, _ = self.listener.accept()
                self.take(conn)
            elif kind == "exit":
                self.reap(pid)
            elif kind == "client":
                child = self.children.get(pid)
                if child is not None and not self._recv_or_gone(child["conn"]):
                    self.stop_child(pid)  # the job's process is gone (killed): stop its work
        now = time.monotonic()
        for pid, child in list(self.children.items()):
            if child["kill_at"] is not None and now >= child["kill_at"]:
                self._kill(pid, signal.SIGKILL)
                child["kill_at"] = None
        return True

    @staticmethod
    def _recv_or_gone(conn: socket.socket) -> bool:
        try:
            return bool(conn.recv(4096))
        except OSError:
            return False

    def take(self, conn: socket.socket) -> None:
        conn.settimeout(30.0)
        fds: list[int] = []
        try:
            msg, fds, _, _ = socket.recv_fds(conn, _HEADER.size, 3)
            if len(msg) < _HEADER.size:
                msg += _recv_exact(conn, _HEADER.size - len(msg))
            req = pickle.loads(_recv_exact(conn, _HEADER.unpack(msg)[0]))
            why = self.refusal(req) if len(fds) == 3 else f"{len(fds)} standard streams passed, not 3"
            if why is None and (self.load_kernels(req.get("kernels")) | self.load_skill_kernels(req.get("skill"))):
                why = self.refusal(req)  # (numba's load starts no thread: checked all the same)
        except (OSError, ConnectionError, pickle.UnpicklingError, EOFError, struct.error) as exc:
            for fd in fds:
                os.close(fd)
            conn.close()
            print(f"request failed: {exc!r}", flush=True)
            return
        if why is not None:
            self.refused += 1
            text = why.encode()
            try:
                conn.sendall(_STATUS.pack(2, len(text)) + text)
            except OSError:
                pass
            for fd in fds:
                os.close(fd)
            conn.close()
            print(f"refused {req.get('job')} (job process {req.get('pid')}): {why}", flush=True)
            return
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            try:
                self._child(conn, fds, req)
            finally:
                os._exit(70)
        for fd in fds:
            os.close(fd)
        self.served += 1
        print(f"forked {pid} for {req.get('job')} (job process {req.get('pid')})", flush=True)
        pidfd = os.pidfd_open(pid)
        self.children[pid] = {"conn": conn, "pidfd": pidfd, "kill_at": None}
        self.sel.register(pidfd, 1, ("exit", pid))
        self.sel.register(conn, 1, ("client", pid))
        try:
            conn.sendall(_STATUS.pack(0, pid))
        except OSError:
            self.stop_child(pid)

    def reap(self, pid: int) -> None:
        _, status = os.waitpid(pid, 0)
        child = self.children.pop(pid)
        for f in (child["pidfd"], child["conn"]):
            self.sel.unregister(f)
        os.close(child["pidfd"])
        try:
            child["conn"].sendall(_STATUS.pack(1, status))
        except OSError:
            pass
        child["conn"].close()

    def _kill(self, pid: int, signum: int) -> None:
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass

    def stop_child(self, pid: int, grace: float = 5.0) -> None:
        """SIGTERM (the script's handler removes its temporary files), SIGKILL after ``grace`` seconds."""
        import time

        child = self.children[pid]
        if child["kill_at"] is None:
            self._kill(pid, signal.SIGTERM)
            child["kill_at"] = time.monotonic() + grace

    def shutdown(self) -> None:
        """Stop the children still running (SIGTERM, then SIGKILL) and reap them."""
        import time

        for pid in list(self.children):
            self.stop_child(pid, grace=5.0)
        end = time.monotonic() + 5.0
        while self.children and time.monotonic() < end:
            for pid in list(self.children):
                if os.waitpid(pid, os.WNOHANG)[0]:
                    child = self.children.pop(pid)
                    os.close(child["pidfd"])
                    child["conn"].close()
            time.sleep(0.01)
        for pid in list(self.children):
            self._kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            self.children.pop(pid)

    def _child(self, conn: socket.socket, fds: list[int], req: dict) -> None:
        """In the forked child: become the job's process and run its script; never returns."""
        global _in_child
        _in_child = True
        for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        self.sel.close()
        if self.listener is not None:
            self.listener.close()
        os.close(self.parent)
        for other in self.children.values():
            other["conn"].close()
            os.close(other["pidfd"])
        conn.close()
        for target, fd in zip((0, 1, 2), fds):
            os.dup2(fd, target)
            os.close(fd)
        sys.stdin = open(0, encoding=sys.stdin.encoding, closefd=False)  # noqa: SIM115
        sys.stdout = open(1, "w", encoding=sys.stdout.encoding, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", encoding=sys.stderr.encoding, errors="backslashreplace", buffering=1,  # noqa: SIM115
                          closefd=False)
        sys.__stdin__, sys.__stdout__, sys.__stderr__ = sys.stdin, sys.stdout, sys.stderr
        os.chdir(req["cwd"])
        os.environ.clear()
        os.environ.update(req["env"])
        import tempfile

        tempfile.tempdir = None  # the job's TMPDIR
        sys.argv[:] = req["argv"]
        sys.path[:] = req["path"]
        import time

        import vicdmp.pipeline as pipeline

        pipeline._job_base = (req["pid"], req["cpu_s"], time.monotonic())
        code = run_script(req["script"], pickle.loads(req["snakemake"]), req["globals"])
        os._exit(code)


def run_script(script: str, snakemake, extra_globals: dict | None = None) -> int:
    """Run a rule's script as ``python`` runs Snakemake's copy of it: as the module ``__main__``, with the
    preamble's globals (``snakemake``, ``logger``, ``Snakemake``; ``__file__`` the script's path) and
    sys.argv untouched; returns the exit status a fresh interpreter would end with."""
    import builtins
    import logging
    import types

    from snakemake.iocontainers import Snakemake
    from snakemake.logging import logger

    main = types.ModuleType("__main__")
    main.__dict__.update(__file__=script, __builtins__=builtins, __cached__=None, __spec__=None, __package__=None,
                         snakemake=snakemake, logger=logger, Snakemake=Snakemake, **(extra_globals or {}))
    sys.modules["__main__"] = main
    try:
        with open(script, "rb") as f:
            code = compile(f.read(), script, "exec")
        exec(code, main.__dict__)  # noqa: S102 (the rule's own script)
        status = 0
    except SystemExit as exc:
        if exc.code is None:
            status = 0
        elif isinstance(exc.code, int):
            status = exc.code
        else:
            print(exc.code, file=sys.stderr)
            status = 1
    except BaseException:  # noqa: BLE001 (what the interpreter does with an uncaught exception)
        sys.excepthook(*sys.exc_info())
        status = 1
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    return status


def ready_path(path: str) -> str:
    """The file a server at socket ``path`` creates once its preload is done (:func:`start` ``wait``, and the
    jobs that wait for the preload, ``VICDMP_WARM_WAIT``)."""
    return f"{path}.ready"


def serve(path: str, usage: str | None = None) -> int:
    """The server's main: preload, listen at ``path`` (bound once numba's compiler is loaded, so that a
    ``compile_kernels`` job at the start of the run is forked instead of importing numba on its own; a job
    that comes during the rest of the preload is forked between its imports), fork jobs until stdin ends
    (Snakemake exited or :func:`stop`), then stop the children still running and write this process's CPU
    (its own and its children's) to ``usage`` (JSON)."""
    import json
    import resource
    import time

    env = dict(os.environ)  # what the jobs' environments must equal (PER_JOB_VARS aside)
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches Snakemake and the jobs' processes
    stop = {"signum": None, "stopping": False}

    def _term(signum, frame):  # noqa: ARG001
        stop["signum"] = signum
        if not stop["stopping"]:  # (the end of stdin and PR_SET_PDEATHSIG come together: clean up once)
            raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _term)
    t0 = time.monotonic()
    started, ready = time.time(), None  # (epoch s: benchmarks/workflow_time.py places them in the run)
    server = None
    try:
        try:
            server = _Server(path, env)
        except (RuntimeError, OSError) as exc:  # (no /proc: not Linux)
            print(exc, flush=True)
            # serve nothing: every job runs in its own process; wait for the end of the run
            while os.read(0, 4096):
                pass
            return 0
        try:
            server.preload()
        except RuntimeError as exc:
            print(exc, flush=True)
            # serve nothing more: every later job runs in its own process; those forked meanwhile end here
            server.run()
            return 0
        ready = time.time()
        print(f"preloaded {server.info['modules']} modules in {server.info['cpu_s']:.2f} s CPU "
              f"(left out: {', '.join(server.info['skipped']) or 'none'})", flush=True)
        server.run()
    except SystemExit:
        pass
    finally:
        stop["stopping"] = True
        if server is not None:
            server.unlisten()
        if os.path.basename(os.path.dirname(path)).startswith(_FOLDER_PREFIX):  # start()'s folder, its alone
            try:
                os.rmdir(os.path.dirname(path))
            except OSError:
                pass
        if server is not None:
            server.shutdown()
        if usage:
            own, children = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
            row = {"server_cpu_s": own.ru_utime + own.ru_stime,
                   "children_cpu_s": children.ru_utime + children.ru_stime,
                   "preload_cpu_s": server.info.get("cpu_s") if server else None,
                   "served": server.served if server else 0, "refused": server.refused if server else 0,
                   "wall_s": time.monotonic() - t0, "started_epoch_s": started,
                   "listening_epoch_s": server.listening if server else None, "ready_epoch_s": ready}
            os.makedirs(os.path.dirname(os.path.abspath(usage)), exist_ok=True)
            with open(usage, "w", encoding="utf-8") as f:
                json.dump(row, f)
        print("stopped", flush=True)
    return 0


def main(argv: list[str]) -> None:
    """The server process's entry (:func:`start`; never returns): :func:`serve` ``(*argv)``, then its
    streams flushed and ``os._exit`` with its status, without the interpreter's teardown: with the preloaded libraries that
    teardown (modules, rerun's runtime) wrote nothing and took ≈ 0.8 s, which the run's end waited for
    in :func:`stop` (benchmarks/warm_preload.py --stop)."""
    code = 1
    try:
        code = serve(*argv)
    except BaseException:  # noqa: BLE001 (what the interpreter prints for an uncaught exception)
        import traceback

        traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


def _die_with_parent() -> None:
    """SIGTERM this process when the one that started it exits, however (Linux's PR_SET_PDEATHSIG); the
    end of stdin stops it too."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() == 1:
        raise SystemExit(0)


# ---------------------------------------------------------------- started and stopped from the Snakefile

_server = None  # (Popen, socket folder) of the server this process started
#: The prefix of the private folder (mode 0700) of a server's socket; the server removes it at its end.
_FOLDER_PREFIX = "vicdmp-warm-"


def enabled() -> bool:
    """False where ``VICDMP_WARM=0`` turns the server off."""
    return os.environ.get(SWITCH_VAR, "1") != "0"


def start(log: str | None = None, usage: str | None = None, wait: bool = False):
    """Start this process's warm server and name its socket in this process's environment (which the jobs
    inherit); returns its ``Popen``. The server gets this environment with the threads variables
    Snakemake's shell sets for a job of :data:`THREADS` thread. ``log``: its stdout and stderr;
    ``usage``: its CPU at exit (:func:`serve`). ``wait``: return once it listens."""
    global _server
    import subprocess
    import tempfile
    import time

    if _server is not None:
        return _server[0]
    folder = tempfile.mkdtemp(prefix=_FOLDER_PREFIX)
    path = os.path.join(folder, "socket")
    os.environ[SOCKET_VAR] = path
    env = dict(os.environ, **{var: str(THREADS) for var in THREAD_VARS})
    if log:
        os.makedirs(os.path.dirname(os.path.abspath(log)), exist_ok=True)
    out = open(log, "w", encoding="utf-8") if log else subprocess.DEVNULL  # noqa: SIM115
    cmd = [sys.executable, "-c", "import sys; from vicdmp.pipeline.warm import main; main(sys.argv[1:])",
           path, *([usage] if usage else [])]
    # the jobs' environment: the server imports the package the jobs would (refusal() checks its path)
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                            env=env)
    if log:
        out.close()
    _server = (proc, folder)
    if wait:
        while not os.path.exists(ready_path(path)) and proc.poll() is None:
            time.sleep(0.02)
    return proc


def stop(timeout: float = 30.0) -> int | None:
    """Stop the server :func:`start` started (the end of its stdin) and wait for it (its CPU and its
    children's then count in this process's); its exit status, None where none runs."""
    global _server
    import shutil
    import subprocess

    if _server is None:
        return None
    proc, folder = _server
    _server = None
    preloading = not os.path.exists(ready_path(os.environ.pop(SOCKET_VAR, "")))
    try:
        proc.stdin.close()
    except OSError:
        pass
    if preloading:  # (a run that ended early): no job of it runs there, SIGTERM ends the preload
        proc.terminate()
    try:  # idle, it ends at the end of its stdin
        code = proc.wait(5.0)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            code = proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
    shutil.rmtree(folder, ignore_errors=True)
    return code
