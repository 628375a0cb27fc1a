"""The warm server (vicdmp.pipeline.warm): it forks only single-threaded, a job it serves behaves as the same
job in its own process (exit status, traceback, streams, signals, usage row), a job that does not match it
runs in its own process, and the server never outlives the process that started it."""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from vicdmp.pipeline import warm

REPO = Path(__file__).resolve().parents[1]
SRC = str(REPO / "src")


def _env(**extra: str) -> dict[str, str]:
    """This process's environment with this checkout's package first (as the server gets it)."""
    path = os.pathsep.join(filter(None, [SRC, os.environ.get("PYTHONPATH")]))
    return dict(os.environ, PYTHONPATH=path, **extra)


def _gone(pid: int, timeout: float = 15.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with open(f"/proc/{pid}/stat", encoding="ascii") as f:
                if f.read().rpartition(")")[2].split()[0] == "Z":  # a zombie: ended, not yet reaped
                    return True
        except FileNotFoundError:
            return True
        try:  # our own child: reap it
            if os.waitpid(pid, os.WNOHANG)[0]:
                return True
        except ChildProcessError:
            pass
        time.sleep(0.05)
    return False


def test_preload_leaves_only_reruns_parked_runtime_threads():
    """After the preload the libraries, rerun and every module of the package are loaded, and the process
    has no thread but its main one and rerun's runtime workers, asleep since they parked (it may fork)."""
    code = ("import json, sys; from vicdmp.pipeline import warm; info = warm.preload(); "
            "print(json.dumps({'threads': warm.threads_now(), 'skipped': info['skipped'], "
            "'runtime': info['runtime'], 'now': warm.runtime_threads(), 'woke': warm._not_forkable("
            "{t: (n, s, c - 1) for t, (n, s, c) in info['runtime'].items()}), "
            "'loaded': [m for m in ('pandas', 'numba', 'mujoco', 'pinocchio', 'sklearn.mixture', 'matplotlib.pyplot', "
            "'vicdmp.pipeline.simulate', 'vicdmp.sim.rollout', 'vicdmp.pipeline.gmr', 'rerun', 'rerun.blueprint', "
            "'vicdmp.report.recording') if m in sys.modules]}))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["loaded"] == ["pandas", "numba", "mujoco", "pinocchio", "sklearn.mixture", "matplotlib.pyplot",
                             "vicdmp.pipeline.simulate", "vicdmp.sim.rollout", "vicdmp.pipeline.gmr", "rerun",
                             "rerun.blueprint", "vicdmp.report.recording"]
    assert out["skipped"] == []
    assert out["threads"] == 1 + len(out["runtime"]) and out["now"] == out["runtime"]
    assert {name for name, _, _ in out["runtime"].values()} <= warm.RUNTIME_THREAD_NAMES
    assert all(state == "S" for _, state, _ in out["runtime"].values())
    assert out["woke"].startswith("has a tokio-rt-worker thread that woke"), out["woke"]


#: After the preload, in a forked child: what the rules' jobs do besides their own code (unpickle a job's
#: object and clone its lists, read a log's columns, write a CSV, load an .npz, save a PNG); prints the modules it imported.
_JOB_STEPS = r"""
import os, sys, pickle
from vicdmp.pipeline import warm
warm.preload()
folder = sys.argv[1]
from snakemake.iocontainers import InputFiles  # (its objects' making imports more: made by the test)
with open(folder + "/job.pickle", "rb") as f:
    job = f.read()
import numpy as np
import pandas as pd
from vicdmp.fileio import read_table, write_table
write_table(pd.DataFrame({"t": np.arange(50) * 1e-3, "p_x": np.linspace(0, 1, 50)}), folder + "/log.parquet", {},
            compact=True, keep_float64=("t",))
np.savez(folder + "/a.npz", x=np.arange(3))
r, w = os.pipe()
if os.fork() == 0:
    before = set(sys.modules)
    InputFiles(toclone=pickle.loads(job))  # (as the job object's params, input, ... properties clone theirs)
    read_table(folder + "/log.parquet", select=["p_x"])
    pd.DataFrame({"a": [1.0]}).to_csv(folder + "/a.csv")
    np.load(folder + "/a.npz")["x"]
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(1, 1))
    fig.savefig(folder + "/a.png", format="png")
    os.write(w, " ".join(sorted(set(sys.modules) - before)).encode())
    os._exit(0)
os.close(w)
print(os.read(r, 1 << 16).decode())
"""


def test_the_preload_leaves_a_jobs_common_steps_nothing_to_import(tmp_path):
    """A forked job imports nothing to unpickle its object and clone its lists, read a log, write a CSV, load an .npz or save
    a PNG: the server preloaded it (each job would import it anew)."""
    from snakemake.iocontainers import InputFiles

    (tmp_path / "job.pickle").write_bytes(pickle.dumps(InputFiles(["a.parquet"])))
    proc = subprocess.run([sys.executable, "-c", _JOB_STEPS, str(tmp_path)], capture_output=True, text=True,
                          env=_env(MPLBACKEND="Agg"), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "a.png").stat().st_size > 0
    assert proc.stdout.splitlines()[-1:] in ([], [""]), proc.stdout


#: Writes one recording of a small arm's rollout (argv: the path), in a fresh interpreter (argv[2] "fresh") or
#: after the server's preload in ``n`` forked children in a row (argv[2] = n): each must end within 30 s.
_RECORD = r"""
import os, sys, time
if sys.argv[2] != "fresh":
    from vicdmp.pipeline import warm
    info = warm.preload()
import mujoco
import numpy as np
import pandas as pd
from vicdmp.report.recording import record_rollout
XML = ('<mujoco><worldbody><geom type="box" size="0.6 0.7 0.02" pos="0.5 0 -0.02"/>'
       '<body name="link1" pos="0 0 0.3"><joint name="j1" type="hinge" axis="0 0 1"/>'
       '<geom name="l1" type="capsule" size="0.04 0.1" pos="0 0 0.1"/><body name="link2" pos="0 0 0.2">'
       '<joint name="j2" type="hinge" axis="0 1 0"/><geom type="cylinder" size="0.03 0.15" pos="0.15 0 0"/>'
       '</body></body></worldbody></mujoco>')
model = mujoco.MjModel.from_xml_string(XML)
t = np.arange(0.0, 2.0, 0.002)
log = pd.DataFrame({"t": t, "q0": 0.8 * np.sin(5 * t), "q1": 0.5 * np.cos(3 * t), "tilt": 0.1 * t})
outcome = {"success": True, "target_cup": None, "spilled": 0.0}
if sys.argv[2] == "fresh":
    record_rollout(sys.argv[1], log, model, outcome=outcome, rate_hz=50.0, recording_name="small")
    sys.exit(0)
for i in range(int(sys.argv[2])):
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            record_rollout(f"{sys.argv[1]}.{i}", log, model, outcome=outcome, rate_hz=50.0, recording_name="small")
            code = 0
        finally:
            os._exit(code)
    end = time.monotonic() + 30.0
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > end:
            os.kill(pid, 9)
            sys.exit(f"fork {i}: no recording after 30 s (a hang)")
        time.sleep(0.002)
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"fork {i}: exit status {os.waitstatus_to_exitcode(status)}")
print(warm.runtime_threads() == info["runtime"])
"""


def test_a_forked_child_writes_the_recording_a_fresh_process_writes(tmp_path):
    """rerun preloaded and its runtime threads absent in the child: 100 children forked in a row after the
    preload each write their recording (none hangs, each within 30 s), the same data as the recording a
    fresh interpreter writes (read back; the start time aside), and the server's runtime threads never woke."""
    from vicdmp.report.recording import same_read_back as same, untimed_read_back as data

    fresh, forked = tmp_path / "fresh.rrd", tmp_path / "forked.rrd"
    proc = subprocess.run([sys.executable, "-c", _RECORD, str(fresh), "fresh"], capture_output=True, text=True,
                          env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    proc = subprocess.run([sys.executable, "-c", _RECORD, str(forked), "100"], capture_output=True, text=True,
                          env=_env(), timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split() == ["True"]

    expected = data(fresh)
    assert len(expected) > 5
    for i in (0, 1, 50, 99):
        got = data(f"{forked}.{i}")
        assert same(got, expected), [e for e in expected if not same(got.get(e), expected[e])]
    assert all(Path(f"{forked}.{i}").stat().st_size > 0.5 * fresh.stat().st_size for i in range(100))


#: A job's process as Snakemake writes it: the preamble's snakemake object and file names, then the script.
_PREAMBLE = "import pickle; snakemake = pickle.loads({blob!r}); __real_file__ = __file__; __file__ = {script!r}\n"

_SCRIPT = '''
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__{listen_wait})

import json, os, signal, sys, tempfile, time
from vicdmp.pipeline import warm, write_job_usage

preloaded = "rerun" in sys.modules  # (the server imports it after its libraries, before the package's modules)

action = snakemake.params["action"]
out = snakemake.output[0]
with open(out + ".started", "w") as f:
    f.write(str(os.getpid()))
print("stdout of", action, flush=True)
if action == "fail":
    raise ValueError("this job fails")
if action == "exit3":
    sys.exit(3)
if action == "sleep":
    time.sleep(120)
write_job_usage(out + ".tsv")
with open(out, "w") as f:
    json.dump({"pid": os.getpid(), "in_child": warm._in_child, "cwd": os.getcwd(), "tmp": tempfile.gettempdir(),
               "argv": sys.argv, "main": __name__, "preloaded": preloaded}, f)
'''


def _job(tmp_path: Path, action: str, threads: int = 1, listen_wait: float = 0.0,
         **env: str) -> tuple[list[str], dict, Path]:
    """The command, environment and output of a job of the test rule (a real snakemake object)."""
    from snakemake.iocontainers import InputFiles, Log, OutputFiles, Params, ResourceList, Snakemake, Wildcards

    out = tmp_path / f"{action}.json"
    params = Params(fromdict={"action": action})
    obj = Snakemake(InputFiles(), OutputFiles([str(out)]), params, Wildcards(), threads, ResourceList(), Log(), {},
                    "test_rule", 0, str(tmp_path))
    code = _SCRIPT.replace("{listen_wait}", f", listen_wait={listen_wait}" if listen_wait else "")
    script = tmp_path / "script.py"
    script.write_text(code)
    job = tmp_path / f"job_{action}.py"
    job.write_text(_PREAMBLE.format(blob=pickle.dumps(obj, protocol=4), script=str(script)) + code)
    # Snakemake's environment when it started the server (pytest's per-test variable aside), as its shell
    # gives it to a job of these threads
    job_env = dict(_STARTER_ENV or os.environ, **{v: str(threads) for v in warm.THREAD_VARS}, **env)
    return [sys.executable, str(job)], job_env, out


_STARTER_ENV: dict[str, str] = {}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """One warm server of this process (as the Snakefile's onstart starts it), stopped at the end."""
    old = {k: os.environ.get(k) for k in ("PYTHONPATH", warm.SOCKET_VAR)}
    os.environ["PYTHONPATH"] = _env()["PYTHONPATH"]
    folder = tmp_path_factory.mktemp("warm")
    proc = warm.start(log=str(folder / "server.log"), usage=str(folder / "server.json"), wait=True)
    assert proc.poll() is None, (folder / "server.log").read_text()
    _STARTER_ENV.update(os.environ)
    yield {"proc": proc, "folder": folder}
    warm.stop()
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def test_a_served_job_runs_in_a_child_with_the_jobs_streams_cwd_and_environment(server, tmp_path):
    cmd, env, out = _job(tmp_path, "ok", TMPDIR=str(tmp_path))  # Snakemake's tmpdir resource: per job
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert stdout == "stdout of ok\n"  # the job's own stdout, passed to the child
    got = json.loads(out.read_text())
    assert got["in_child"] is True and got["pid"] != proc.pid
    assert got["cwd"] == str(tmp_path) and got["tmp"] == str(tmp_path)
    assert got["main"] == "__main__" and got["argv"] == cmd[1:]


def test_a_job_whose_environment_differs_runs_in_its_own_process(server, tmp_path):
    cmd, env, out = _job(tmp_path, "ok", SOME_OTHER_VAR="1")
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(out.read_text())
    assert got["in_child"] is False and got["pid"] == int((tmp_path / "ok.json.started").read_text())
    cmd, env, out = _job(tmp_path, "ok", threads=2)  # the server's pools have one thread
    subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120, check=True)
    assert json.loads(out.read_text())["in_child"] is False


def test_a_failing_served_job_exits_as_its_own_process_would(server, tmp_path):
    cmd, env, _ = _job(tmp_path, "fail")
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "ValueError: this job fails" in proc.stderr and "Traceback" in proc.stderr
    cmd, env, _ = _job(tmp_path, "exit3")
    assert subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, timeout=120).returncode == 3
    assert (tmp_path / "exit3.json.started").read_text() != ""


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_a_cancelled_job_stops_its_child(server, tmp_path, how):
    """SIGTERM of the job's process is forwarded to the child (the process then ends as by the signal);
    a job's process killed outright (SIGKILL) makes the server stop the child."""
    cmd, env, out = _job(tmp_path, "sleep")
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    started = Path(str(out) + ".started")
    end = time.monotonic() + 60
    while not started.exists() and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(0.1)
    child = int(started.read_text())
    assert child != proc.pid
    proc.send_signal(getattr(signal, how))
    assert proc.wait(timeout=30) == -getattr(signal, how)
    assert _gone(child)


def test_a_served_jobs_usage_row_counts_its_process_and_the_child(server, tmp_path):
    cmd, env, out = _job(tmp_path, "ok")
    t0 = time.monotonic()
    subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, timeout=120, check=True)
    wall = time.monotonic() - t0
    assert json.loads(out.read_text())["in_child"] is True
    header, row = Path(str(out) + ".tsv").read_text().splitlines()
    usage = dict(zip(header.split("\t"), row.split("\t")))
    # the job's process's start-up (Python, the preamble) is in both: more than the child alone could show
    assert 0.0 < float(usage["cpu_time"]) and 0.0 < float(usage["s"]) <= wall + 0.05


def test_stop_waits_for_the_server_which_writes_its_cpu(server, tmp_path):
    """(The last test of the module's server.) stop() ends it and waits; its usage file counts its own CPU
    (the preload) and its children's; its socket is gone and no longer named in the environment."""
    socket_path = os.environ[warm.SOCKET_VAR]
    assert warm.stop() == 0
    usage = json.loads((server["folder"] / "server.json").read_text())
    assert usage["served"] >= 5 and usage["refused"] >= 2
    assert usage["preload_cpu_s"] > 0 and usage["children_cpu_s"] > 0
    assert usage["server_cpu_s"] >= usage["preload_cpu_s"]
    assert not os.path.exists(socket_path) and warm.SOCKET_VAR not in os.environ
    # its process ends through warm.main's os._exit (no interpreter teardown): its log written to the end
    assert (server["folder"] / "server.log").read_text().rstrip().endswith("stopped")


def test_the_server_entry_exits_with_the_status_of_serve_or_1_with_its_traceback():
    """warm.main (the server process's entry) ends the process with os._exit: serve's status, its output
    flushed; an exception out of serve prints its traceback and ends it with status 1."""
    for body, status in (("print('served', end=''); return 3", 3), ("raise RuntimeError('no socket')", 1)):
        code = (f"import sys\nfrom vicdmp.pipeline import warm\ndef serve(*argv):\n    {body}\n"
                "warm.serve = serve\nwarm.main(sys.argv[1:])\nprint('not reached')")
        proc = subprocess.run([sys.executable, "-c", code, "x"], env=_env(), capture_output=True, text=True, timeout=60)
        assert proc.returncode == status, proc.stderr
        assert "not reached" not in proc.stdout
        if status == 3:
            assert proc.stdout == "served"
        else:
            assert "RuntimeError: no socket" in proc.stderr and "Traceback" in proc.stderr


@pytest.mark.parametrize("how", ["SIGKILL", "SIGINT"])
def test_the_server_ends_with_the_process_that_started_it(tmp_path, how):
    """Killed outright or interrupted without stop(), the starter leaves no server behind."""
    # The starter takes Ctrl-C as an interactive Snakemake does: a process started in the background by a
    # shell without job control inherits SIGINT ignored (CPython then installs no KeyboardInterrupt handler).
    code = textwrap.dedent(f"""
        import os, signal, sys, time
        signal.signal(signal.SIGINT, signal.default_int_handler)
        from vicdmp.pipeline import warm
        proc = warm.start(log={str(tmp_path / 'server.log')!r}, wait=True)
        print(proc.pid, os.environ[warm.SOCKET_VAR], flush=True)
        time.sleep(120)
    """)
    parent = subprocess.Popen([sys.executable, "-c", code], env=_env(), stdout=subprocess.PIPE, text=True)
    pid, path = parent.stdout.readline().split()
    assert os.path.exists(path)
    parent.send_signal(getattr(signal, how))
    parent.wait(timeout=30)
    assert _gone(int(pid)), (tmp_path / "server.log").read_text()
    assert not os.path.exists(os.path.dirname(path)), (tmp_path / "server.log").read_text()  # the socket's folder too


def test_the_client_side_imports_no_library():
    """A job's process (every rule's first line) imports only the standard library's socket, pickle,
    struct and signal for the hand-over: no numpy, pandas, numba or Snakemake module beyond the preamble's."""
    code = ("import sys; before = set(sys.modules); import vicdmp.pipeline.warm; "
            "print(' '.join(sorted(m for m in set(sys.modules) - before if not m.startswith('_'))))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), check=True)
    new = set(proc.stdout.split())
    assert {"vicdmp", "vicdmp.pipeline", "vicdmp.pipeline.warm"} <= new
    heavy = {m for m in new if m.split(".")[0] in {"numpy", "pandas", "numba", "scipy", "mujoco", "snakemake", "subprocess"}}
    assert not heavy, heavy


def test_a_job_that_comes_during_the_preload_is_forked_from_what_is_loaded(tmp_path):
    """The server listens once numba's compiler is loaded (COMPILER) and forks a job that comes during the
    rest of its preload between two imports: the child has what was loaded by then (not rerun, imported after
    the libraries) and imports the rest itself. A job started before the server listens waits for it with
    listen_wait (the compile_kernels jobs at the run's start); the ready mark follows the whole preload."""
    path = str(tmp_path / "socket")
    (tmp_path / "slow_import.py").write_text("import time\ntime.sleep(3.0)\n")  # a library's long import
    code = ("import sys; from vicdmp.pipeline import warm; warm.PRELOAD += ('slow_import',); "
            "sys.exit(warm.serve(sys.argv[1], sys.argv[2]))")
    # the environment of Snakemake's server and of its jobs (start() and Snakemake's shell give them these)
    env = _env(**{warm.SOCKET_VAR: path}, **{v: "1" for v in warm.THREAD_VARS})
    env["PYTHONPATH"] += os.pathsep + str(tmp_path)
    server = subprocess.Popen([sys.executable, "-c", code, path, str(tmp_path / "usage.json")], env=env,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        cmd, _, out = _job(tmp_path, "ok", listen_wait=120.0)
        job = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
        assert job.returncode == 0, job.stderr
        got = json.loads(out.read_text())
        assert got["in_child"] is True and got["preloaded"] is False, got
        end = time.monotonic() + 120
        while not os.path.exists(warm.ready_path(path)) and time.monotonic() < end:
            time.sleep(0.05)
        assert os.path.exists(path) and os.path.exists(warm.ready_path(path))
        cmd, _, out = _job(tmp_path, "ok")  # after the preload: every library loaded
        job = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
        assert job.returncode == 0, job.stderr
        assert json.loads(out.read_text())["preloaded"] is True
    finally:
        server.stdin.close()
        assert server.wait(timeout=60) == 0
    log = server.stdout.read().splitlines()
    assert log[0].startswith("forked ") and log[1].startswith("preloaded ") and log[2].startswith("forked "), log
    assert not os.path.exists(path) and not os.path.exists(warm.ready_path(path))
    assert json.loads((tmp_path / "usage.json").read_text())["served"] == 2


def test_a_server_with_a_thread_after_its_preload_serves_nothing(tmp_path):
    """A thread alive when the preload ends (as a library's import could start) would be missing in every
    forked child: the server then never listens (every job runs in its own process) and waits for its end."""
    path = str(tmp_path / "socket")
    (tmp_path / "starts_a_thread.py").write_text(
        "import threading, time\nthreading.Thread(target=time.sleep, args=(120,), daemon=True).start()\n")
    code = ("import sys; from vicdmp.pipeline import warm; warm.PRELOAD += ('starts_a_thread',); "
            "sys.exit(warm.serve(sys.argv[1], sys.argv[2]))")
    env = _env()
    env["PYTHONPATH"] += os.pathsep + str(tmp_path)
    proc = subprocess.Popen([sys.executable, "-c", code, path, str(tmp_path / "usage.json")], env=env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = proc.stdout.readline()
    assert "threads (python and [" in line and "'python'" in line and "after its preload" in line, line
    assert "cannot fork jobs" in line, line
    assert not os.path.exists(path)
    proc.stdin.close()
    assert proc.wait(timeout=30) == 0
    assert json.loads((tmp_path / "usage.json").read_text())["served"] == 0


def test_cancel_timers_ends_the_pending_timers_without_running_them():
    """The Snakefile's end handlers cancel the scheduler's pending re-evaluation timers: each ends at once
    (the exit joins it) and its function never runs; a thread that is not a timer is left alone."""
    import threading

    from vicdmp.pipeline import cancel_timers

    ran = []
    timers = [threading.Timer(600.0, ran.append, args=(i,)) for i in range(3)]
    for t in timers:
        t.start()
    other = threading.Event()
    worker = threading.Thread(target=other.wait, args=(60.0,), daemon=True)
    worker.start()
    try:
        assert cancel_timers() >= 3
        for t in timers:
            t.join(timeout=10.0)
            assert not t.is_alive()
        assert ran == [] and worker.is_alive()
    finally:
        other.set()
        for t in timers:
            t.cancel()
