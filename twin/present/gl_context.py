"""The offscreen OpenGL context renders need, with no display: EGL (default) or OSMesa (fallback).

:func:`start_gl` starts one. MuJoCo's Python package picks a backend from ``MUJOCO_GL`` once, when ``mujoco`` is
first imported, and PyOpenGL fixes its platform (``PYOPENGL_PLATFORM``) once, when ``OpenGL`` is
first imported. aero-twin imports ``mujoco`` early everywhere (the physics needs it), so this
module does not rely on that import-time choice: it imports ``mujoco.egl`` or ``mujoco.osmesa``
itself when a render starts, which works whatever order the rest of the program imported things
in, provided nothing loaded PyOpenGL for another platform before. Whether EGL works is probed in a
short subprocess first, because a failed EGL start leaves PyOpenGL bound to EGL and the fallback
to OSMesa would then be impossible in this process. ``MUJOCO_GL=egl`` or ``MUJOCO_GL=osmesa``
forces one backend (no probe). When none can start: a :class:`~twin.core.errors.UserError` naming
the packages to install.

The scene drawn in it is :mod:`twin.present.scene`; replays are :mod:`twin.present.playback`
(docs/render.md tells the whole story).
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from dataclasses import dataclass

from twin.core.errors import UserError

#: Offscreen backends, in the order tried when MUJOCO_GL does not name one.
HEADLESS_BACKENDS = ("egl", "osmesa")
#: Debian 12 / Ubuntu packages each backend needs (scripts/setup installs them when run as root).
#: EGL: the glvnd loader (libegl1), Mesa's EGL vendor library (libegl-mesa0), Mesa's software
#: rasterizer for it (swrast_dri.so in libgl1-mesa-dri) and the GL dispatch PyOpenGL loads
#: (libOpenGL.so.0 in libopengl0). OSMesa: libosmesa6 alone.
PACKAGES = {"egl": "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0", "osmesa": "libosmesa6"}
#: Seconds the EGL probe may take (importing mujoco and creating a context: about half a second).
PROBE_TIMEOUT_S = 60.0

_PROBE = """
import importlib, sys
backend = sys.argv[1]
gl = importlib.import_module("mujoco." + backend)
ctx = gl.GLContext(16, 16)
ctx.make_current()
import mujoco
m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
con.free()
ctx.free()
"""


@dataclass
class GLBackend:
    """A started offscreen OpenGL context.

    Attributes
    ----------
    name : str
        ``"egl"`` or ``"osmesa"``.
    context : object
        The ``mujoco.egl.GLContext`` or ``mujoco.osmesa.GLContext``, current on this thread.
    """

    name: str
    context: object

    def free(self) -> None:
        """Release the context (explicitly, so nothing is left for interpreter shutdown)."""
        if self.context is not None:
            self.context.free()
            self.context = None


def _gl_errors() -> tuple:
    """Exception types a failing GL start raises (libraries missing, no device, no config)."""
    errors = [ImportError, OSError, RuntimeError, AttributeError, TypeError, ValueError]
    opengl_error = getattr(sys.modules.get("OpenGL.error"), "Error", None)
    if opengl_error is not None:
        errors.append(opengl_error)
    return tuple(errors)


def loaded_opengl_platform() -> str | None:
    """The platform PyOpenGL is bound to in this process (``"egl"``, ``"osmesa"``, ``"glx"``, ...),
    or None if it is not loaded yet.

    PyOpenGL 3 has one platform per API; PyOpenGL 4 has one ``linux`` platform that serves GLX and
    EGL alike, reported here as ``"egl"``, the offscreen backend it can start.
    """
    platform = getattr(sys.modules.get("OpenGL.platform"), "PLATFORM", None)
    if platform is None:
        return None
    name = type(platform).__module__.rsplit(".", 1)[-1].lower()
    if name == "linux":
        # PyOpenGL 4 binds one Linux platform for the keys linux, glx and egl and asks GLX and EGL
        # at run time which one owns the current context, so an EGL context can start under it.
        return "egl"
    return name


def requested_backends(environ=None) -> tuple[str, ...]:
    """Backends MUJOCO_GL asks for, in the order to try: the one it names, else EGL then OSMesa.

    Raises
    ------
    UserError
        If MUJOCO_GL names a backend that needs a display (glfw, glx) or is unknown.
    """
    environ = os.environ if environ is None else environ
    requested = environ.get("MUJOCO_GL", "").strip().lower()
    if requested in ("", "enable", "enabled", "on", "true", "1"):
        return HEADLESS_BACKENDS
    if requested in HEADLESS_BACKENDS:
        return (requested,)
    raise _not_offscreen(requested)


#: What MuJoCo's own ``import mujoco`` accepts in MUJOCO_GL on Linux (it raises for anything else).
MUJOCO_IMPORTABLE = ("", "disable", "disabled", "off", "false", "0", "enable", "enabled", "on", "true", "1",
                     "glfw", "glx", "egl", "osmesa")


def check_importable(environ=None) -> None:
    """Refuse, before anything imports MuJoCo, a MUJOCO_GL that makes ``import mujoco`` itself raise.

    Every command imports MuJoCo (the CLI calls this first); a value it accepts but that needs a display
    (glfw, glx) is refused by :func:`requested_backends` only when a render starts.

    Raises
    ------
    UserError
        The same sentence as :func:`requested_backends`.
    """
    environ = os.environ if environ is None else environ
    requested = environ.get("MUJOCO_GL", "").strip().lower()
    if requested not in MUJOCO_IMPORTABLE:
        raise _not_offscreen(requested)


def _not_offscreen(requested: str) -> UserError:
    return UserError(f"MUJOCO_GL={requested!r} is not an offscreen backend; aero-twin renders with "
                     f"MUJOCO_GL=egl or MUJOCO_GL=osmesa, or chooses itself when MUJOCO_GL is unset.")


def backend_candidates(environ=None) -> tuple[str, ...]:
    """:func:`requested_backends`, narrowed to the platform PyOpenGL is bound to if it is loaded.

    Raises
    ------
    UserError
        As :func:`requested_backends`, or if PyOpenGL is bound to a platform none of them can use.
    """
    candidates = requested_backends(environ)
    loaded = loaded_opengl_platform()
    if loaded is None:
        return candidates
    if loaded not in candidates:
        raise UserError(f"OpenGL is already loaded for platform '{loaded}' in this process, so "
                        f"{' or '.join(candidates)} cannot start; unset PYOPENGL_PLATFORM or set it to egl.")
    return (loaded,)


def probe_backend(name: str, timeout: float = PROBE_TIMEOUT_S) -> str | None:
    """Try to start backend ``name`` in a fresh Python process.

    Returns
    -------
    str or None
        None if a context and a MuJoCo render context could be made; otherwise the last line the
        attempt printed (the reason).
    """
    env = dict(os.environ, MUJOCO_GL=name)
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE, name], env=env, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return f"no answer within {timeout:g} s"
    if done.returncode == 0:
        return None
    lines = [ln for ln in done.stderr.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit status {done.returncode}"


def _start(name: str, width: int, height: int) -> GLBackend:
    # mujoco.egl / mujoco.osmesa need PYOPENGL_PLATFORM to be theirs when they first import PyOpenGL,
    # which reads it then and never again. Set it for that moment only, so that child processes
    # (other tools, other backends) do not inherit a choice made for this one.
    saved = os.environ.get("PYOPENGL_PLATFORM")
    if loaded_opengl_platform() is None:
        os.environ["PYOPENGL_PLATFORM"] = name
    try:
        module = importlib.import_module(f"mujoco.{name}")
        import OpenGL.platform  # noqa: F401  (binds PyOpenGL now, while the variable is set)
    finally:
        if saved is None:
            os.environ.pop("PYOPENGL_PLATFORM", None)
        else:
            os.environ["PYOPENGL_PLATFORM"] = saved
    context = module.GLContext(width, height)
    context.make_current()
    return GLBackend(name, context)


def start_gl(width: int, height: int, environ=None) -> GLBackend:
    """Start an offscreen OpenGL context of at least ``width`` x ``height`` pixels.

    EGL first, OSMesa if EGL cannot start (see the module docstring); one backend only when
    MUJOCO_GL names it or PyOpenGL is already bound to it.

    Raises
    ------
    UserError
        If no backend can start; the sentence names the packages to install.
    """
    candidates = backend_candidates(environ)
    reasons = {}
    for i, name in enumerate(candidates):
        last = i == len(candidates) - 1
        if not last and loaded_opengl_platform() is None:
            reason = probe_backend(name)
            if reason is not None:
                reasons[name] = reason
                continue
        try:
            return _start(name, width, height)
        except _gl_errors() as exc:
            reasons[name] = f"{type(exc).__name__}: {exc}".splitlines()[0]
            if loaded_opengl_platform() is not None:
                break  # PyOpenGL is now bound to this platform; no other can start here
    tried = "; ".join(f"{n.upper()}: {r}" for n, r in reasons.items())
    wanted = " (EGL) or ".join(PACKAGES[n] for n in candidates) + (" (OSMesa)" if "osmesa" in candidates else "")
    raise UserError(f"no offscreen OpenGL backend could start ({tried}); install {wanted}, "
                    f"for example by running scripts/setup as root.")
