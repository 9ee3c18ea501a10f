"""A warm ``python -m twin`` for the tests' CLI runs: one process per test worker that has imported the
package, and forks a child per command line (:func:`conftest.run_cli`).

Each child is a real process running the real ``twin.cli.main`` with the command line, working
directory and environment it is given, its stdout and stderr in files, its exit status reported
back; what it saves is the 0.6-1 s of imports a fresh interpreter spends before it parses (about 280
command lines in the suite). A command line whose environment changes what is read at import time
(``MUJOCO_GL``, ``PYOPENGL_PLATFORM``, ``MPLBACKEND``, ``PYTHONPATH``, ...) still gets a fresh
interpreter: conftest uses this one only when the child's environment equals the one it started with. Run as ``python tests/cli_zygote.py SOCKET``: it serves the Unix socket
until its parent (the test worker) is gone.

The protocol, one connection per command line: the request is one JSON line ``{"argv", "cwd", "env",
"stdout", "stderr"}``; the child answers ``pid N`` when it starts and ``exit N`` when it ends.
"""

from __future__ import annotations

import atexit
import json
import os
import select
import socket
import sys
import traceback


def _child(conn: socket.socket, req: dict) -> int:
    """Become the command line ``req`` describes; its exit status."""
    os.chdir(req["cwd"])
    os.environ.clear()
    os.environ.update(req["env"])
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    out = os.open(req["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    err = os.open(req["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(out, 1)
    os.dup2(err, 2)
    for fd in (devnull, out, err):
        os.close(fd)
    import twin
    sys.argv = [os.path.join(os.path.dirname(twin.__file__), "__main__.py"), *req["argv"]]   # as python -m
    conn.sendall(f"pid {os.getpid()}\n".encode())
    from twin.cli import main
    try:
        code = main(req["argv"])
    except SystemExit as exc:                   # argparse's --help (0) and refusals (2)
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if isinstance(exc.code, str):
            print(exc.code, file=sys.stderr)
    except BaseException:                       # as the interpreter reports an uncaught exception
        traceback.print_exc()
        code = 1
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    return int(code or 0)


def serve(path: str) -> None:
    """Import the package, then fork a child per connection on the Unix socket ``path``."""
    sys.path[0] = ""                                # as python -m: the working directory first
    from twin import cli
    cli.build_parser()                              # every command's module
    assert "OpenGL" not in sys.modules, "a command module imports PyOpenGL at start"
    parent = os.getppid()
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(path)
    server.listen(16)
    print("ready", flush=True)
    while os.getppid() == parent:
        if select.select([server], [], [], 1.0)[0]:
            conn, _ = server.accept()
            line = b""
            while not line.endswith(b"\n"):
                got = conn.recv(65536)
                if not got:
                    break
                line += got
            if os.fork() == 0:
                server.close()
                code = 1
                try:
                    code = _child(conn, json.loads(line))
                    conn.sendall(f"exit {code}\n".encode())
                finally:
                    os._exit(code)
            conn.close()
        while True:                                 # reap the children that ended
            try:
                pid, _ = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break


if __name__ == "__main__":
    serve(sys.argv[1])
