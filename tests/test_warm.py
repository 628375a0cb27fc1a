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


def test_preload_leaves_the_server_single_threaded_without_rerun():
    """After the preload the process has one thread (it may fork), the libraries and the rules' modules
    are loaded, and rerun (whose import starts its runtime's threads) is not."""
    code = ("import json, sys; from vicdmp.pipeline import warm; info = warm.preload(); "
            "print(json.dumps({'threads': warm.threads_now(), 'skipped': info['skipped'], "
            "'loaded': [m for m in ('pandas', 'numba', 'mujoco', 'pinocchio', 'sklearn.mixture', 'matplotlib.pyplot', "
            "'vicdmp.pipeline.simulate', 'vicdmp.sim.rollout', 'vicdmp.pipeline.gmr', 'rerun') if m in sys.modules]}))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["threads"] == 1
    assert out["loaded"] == ["pandas", "numba", "mujoco", "pinocchio", "sklearn.mixture", "matplotlib.pyplot",
                             "vicdmp.pipeline.simulate", "vicdmp.sim.rollout", "vicdmp.pipeline.gmr"]
    assert out["skipped"] == ["vicdmp.report.recording"]


#: A job's process as Snakemake writes it: the preamble's snakemake object and file names, then the script.
_PREAMBLE = "import pickle; snakemake = pickle.loads({blob!r}); __real_file__ = __file__; __file__ = {script!r}\n"

_SCRIPT = '''
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)

import json, os, signal, sys, tempfile, time
from vicdmp.pipeline import warm, write_job_usage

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
               "argv": sys.argv, "main": __name__}, f)
'''


def _job(tmp_path: Path, action: str, threads: int = 1, **env: str) -> tuple[list[str], dict, Path]:
    """The command, environment and output of a job of the test rule (a real snakemake object)."""
    from snakemake.iocontainers import InputFiles, Log, OutputFiles, Params, ResourceList, Snakemake, Wildcards

    out = tmp_path / f"{action}.json"
    params = Params(fromdict={"action": action})
    obj = Snakemake(InputFiles(), OutputFiles([str(out)]), params, Wildcards(), threads, ResourceList(), Log(), {},
                    "test_rule", 0, str(tmp_path))
    script = tmp_path / "script.py"
    script.write_text(_SCRIPT)
    job = tmp_path / f"job_{action}.py"
    job.write_text(_PREAMBLE.format(blob=pickle.dumps(obj, protocol=4), script=str(script)) + _SCRIPT)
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


def test_a_server_with_a_thread_after_its_preload_serves_nothing(tmp_path):
    """A thread alive when the preload ends (as a library's import could start) would be missing in every
    forked child: the server then never listens (every job runs in its own process) and waits for its end."""
    path = str(tmp_path / "socket")
    code = ("import sys, threading, time; threading.Thread(target=time.sleep, args=(120,), daemon=True).start(); "
            "from vicdmp.pipeline.warm import serve; sys.exit(serve(sys.argv[1], sys.argv[2]))")
    proc = subprocess.Popen([sys.executable, "-c", code, path, str(tmp_path / "usage.json")], env=_env(),
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = proc.stdout.readline()
    assert "2 threads after its preload" in line and "cannot fork jobs" in line, line
    assert not os.path.exists(path)
    proc.stdin.close()
    assert proc.wait(timeout=30) == 0
    assert json.loads((tmp_path / "usage.json").read_text())["served"] == 0
