"""Shared fixtures: the repository root, the CLI as a real subprocess, a SIGKILLed logging child."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

# A suite started in the background of a non-interactive shell (``nohup scripts/test &``) inherits SIGINT
# ignored, and so would every command the tests start, which they stop with SIGINT as a user's Ctrl-C does:
# a handler here (not inherited across exec, unlike "ignored") gives the children the default again.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

ROOT = Path(__file__).resolve().parents[1]


def no_gl(reason: str):
    """Where no offscreen GL backend starts: a failure, since scripts/setup installs EGL and OSMesa,
    or a skip when AERO_TWIN_ALLOW_NO_GL=1 says this machine was set up without them."""
    if os.environ.get("AERO_TWIN_ALLOW_NO_GL"):
        pytest.skip(f"no offscreen GL backend: {reason}")
    pytest.fail(f"no offscreen GL backend, though scripts/setup installs them: {reason}")


def run_cli(*args, timeout=300, cwd=None, env=None):
    """Run ``python -m twin ARGS`` as a real subprocess; returns CompletedProcess (text).

    The process is forked from this worker's warm interpreter (tests/cli_zygote.py) when its environment
    is the one that interpreter started with, else a fresh ``python -m twin``; both run the same main."""
    e = dict(os.environ)
    e.setdefault("MPLBACKEND", "Agg")
    if env:
        e.update(env)
    argv = [str(a) for a in args]
    cmd = [sys.executable, "-m", "twin", *argv]
    zygote = _zygote()
    if zygote is None or _import_time(e) != _import_time(zygote.env):
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd or ROOT, env=e)
    return zygote.run(cmd, argv, str(cwd or ROOT), e, timeout)


def _import_time(env: dict) -> dict:
    """``env`` without what pytest changes per test (PYTEST_CURRENT_TEST), which nothing reads at import."""
    return {k: v for k, v in env.items() if k != "PYTEST_CURRENT_TEST"}


class _Zygote:
    """The worker's warm interpreter (tests/cli_zygote.py) and how to ask it for a command line."""

    def __init__(self, env: dict):
        import tempfile
        self.env = env
        self.dir = Path(tempfile.mkdtemp(prefix="aero-twin-zygote-"))
        self.socket = str(self.dir / "zygote.sock")
        self.proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / "cli_zygote.py"), self.socket],
                                     stdout=subprocess.PIPE, text=True, cwd=ROOT, env=env)
        if self.proc.stdout.readline().strip() != "ready":
            raise RuntimeError("the CLI zygote did not start")
        self.count = 0

    def run(self, cmd, argv, cwd: str, env: dict, timeout: float) -> subprocess.CompletedProcess:
        import json
        self.count += 1
        out, err = self.dir / f"{self.count}.out", self.dir / f"{self.count}.err"
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as conn:
            conn.connect(self.socket)
            conn.sendall((json.dumps({"argv": argv, "cwd": cwd, "env": env, "stdout": str(out),
                                      "stderr": str(err)}) + "\n").encode())
            conn.settimeout(timeout)
            reply, pid, code = b"", None, None
            try:
                while code is None:
                    got = conn.recv(4096)
                    if not got:
                        break
                    reply += got
                    for line in reply.decode().splitlines():
                        word, _, value = line.partition(" ")
                        pid = int(value) if word == "pid" else pid
                        code = int(value) if word == "exit" else code
            except socket.timeout:
                if pid is not None:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGKILL)
                raise subprocess.TimeoutExpired(cmd, timeout, _read(out), _read(err)) from None
        if code is None:                  # it ended without saying how: killed by a signal
            code = -signal.SIGKILL
        result = subprocess.CompletedProcess(cmd, code, _read(out), _read(err))
        for f in (out, err):
            f.unlink(missing_ok=True)
        return result

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait()
        import shutil
        shutil.rmtree(self.dir, ignore_errors=True)


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


_ZYGOTE: list = []


def _zygote() -> _Zygote | None:
    """This worker's zygote, started on first use (None where AERO_TWIN_TEST_ZYGOTE=0 asks for fresh
    interpreters throughout)."""
    if os.environ.get("AERO_TWIN_TEST_ZYGOTE", "1") == "0":
        return None
    if not _ZYGOTE:
        import atexit
        env = dict(os.environ)
        env.setdefault("MPLBACKEND", "Agg")
        _ZYGOTE.append(_Zygote(env))
        atexit.register(_ZYGOTE[0].close)
    return _ZYGOTE[0]


def sigkill_logging_child(tmp_path: Path, source: str, mode: str, after_s: float = 2.5):
    """Run ``source`` (a Python program that logs to ``argv[1]`` in recorder mode ``argv[2]`` and prints
    ``ready``) for ``after_s`` seconds, SIGKILL it, recover its log; returns (recording, kill time).

    The kill time is ``time.time()`` just before the signal, to compare with the rows' wall clock.
    """
    import signal
    import time

    from twin.io.log import read_recording, recover
    path = tmp_path / "killed.mcap"
    script = tmp_path / "child.py"
    script.write_text(source)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, str(script), str(path), mode], stdout=subprocess.PIPE, text=True,
                            cwd=ROOT, env=env)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(after_s)
        killed_at = time.time()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    fixed = tmp_path / "fixed.mcap"
    recover(path, fixed)
    return read_recording(fixed), killed_at


@pytest.fixture
def cli():
    return run_cli


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A UDP (or, with ``socket.SOCK_STREAM``, TCP) port on 127.0.0.1 that nothing is bound to now."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def vehicle_process(*, mode="lockstep", backend="twin", params="paper", log=None, cwd=None, gcs=None, extra=(),
                    transport="udp"):
    """``aero-twin vehicle`` as a subprocess; yields the URL ``fly`` connects to.

    ``gcs``: the URL of a ground-station link (none by default); ``extra``: more options
    (``--foxglove PORT``, ...); ``transport``: ``udp`` (127.0.0.1, a free port) or ``shm`` (a
    shared-memory link of a fresh name, yielded once the vehicle has created it). On leaving it is
    terminated and must have exited 0 (its stderr is the assertion's message).
    """
    if transport == "shm":
        name = f"test-{os.getpid()}-{time.monotonic_ns() % 10**9}"
        listen = connect = f"shm:{name}"
    else:
        port = free_port()
        listen, connect = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    cmd = [sys.executable, "-m", "twin", "vehicle", "--backend", backend, "--mode", mode, "--params", params,
           "--listen", listen, "--duration", "120", "--quiet"]
    cmd += ["--no-gcs"] if gcs is None else ["--gcs", gcs]
    cmd += ["--no-log"] if log is None else ["--log", str(log)]
    cmd += [str(a) for a in extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd)
    try:
        if transport == "shm":
            from twin.io.mavlink.shm_link import wait_served
            assert wait_served(name, 60.0, alive=lambda: proc.poll() is None), \
                proc.stderr.read() if proc.poll() is not None else f"no {connect} within 60 s"
        yield connect
    finally:
        _, err = stop(proc)
        assert proc.returncode == 0, err


def stop(proc, timeout_s: float = 10.0):
    """SIGTERM ``proc`` (if it still runs), SIGKILL it after ``timeout_s``; its ``(stdout, stderr)``."""
    if proc.poll() is None:
        proc.terminate()
    try:
        return proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


class PD:
    """A small PD controller for plant and protocol tests (the paper's controllers are tested elsewhere)."""

    name = "pd"

    def reset(self):
        pass

    def update(self, t, m, ref):
        r, r_dot, _ = ref
        return 60.0 * (r - m.angles) + 20.0 * (r_dot - m.rates)

    def internals(self):
        return {}

