"""Offscreen renders of the twin: models/scene.xml at logged or given attitudes, with no display.

Three layers, each usable alone (docs/render.md tells the whole story):

* **GL backend** (:func:`start_gl`): an offscreen OpenGL context from EGL (default) or OSMesa
  (fallback). MuJoCo's Python package picks a backend from ``MUJOCO_GL`` once, when ``mujoco`` is
  first imported, and PyOpenGL fixes its platform (``PYOPENGL_PLATFORM``) once, when ``OpenGL`` is
  first imported. aero-twin imports ``mujoco`` early everywhere (the physics needs it), so this
  module does not rely on that import-time choice: it imports ``mujoco.egl`` or ``mujoco.osmesa``
  itself when a render starts, which works whatever order the rest of the program imported things
  in, provided nothing loaded PyOpenGL for another platform before. Whether EGL works is probed in a
  short subprocess first, because a failed EGL start leaves PyOpenGL bound to EGL and the fallback
  to OSMesa would then be impossible in this process. ``MUJOCO_GL=egl`` or ``MUJOCO_GL=osmesa``
  forces one backend (no probe). When none can start: a :class:`~twin.core.errors.UserError` naming
  the packages to install.
* **Scene renderer** (:class:`SceneRenderer`): the scene compiled with a parameter set (through
  :func:`twin.plants.mujoco_plant.load_spec`, so the rotor arms have the set's lengths), optionally with a
  translucent *ghost* copy of the beam and shrouds that shows the reference attitude, a text overlay
  drawn by MuJoCo (``mjr_overlay``), one RGB frame per call.
* **Replay** (:func:`render_recording`, :func:`render_snapshot`, :func:`add_camera_to_log`): a
  :class:`~twin.core.recording.Recording` resampled to the video's frame rate (sample-and-hold) into an
  H.264 MP4 (:mod:`twin.present.video`) or into a copy of its MCAP log as ``foxglove.CompressedVideo``; or
  one attitude into a PNG. :func:`measure_render_fps` times the replay (a benchmark).

The state convention is the project's: ``theta`` (pitch, positive raises the front rotor) and ``psi``
(yaw), radians. MuJoCo's joint order is mapped by :class:`twin.plants.mujoco_plant.AxisMap` and by joint names.
"""

from __future__ import annotations

import importlib
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from twin.core.errors import UserError
from twin.core.params import ParamSet

#: Offscreen backends, in the order tried when MUJOCO_GL does not name one.
HEADLESS_BACKENDS = ("egl", "osmesa")
#: Debian 12 / Ubuntu packages each backend needs (scripts/setup installs them when run as root).
#: EGL: the glvnd loader (libegl1), Mesa's EGL vendor library (libegl-mesa0), Mesa's software
#: rasterizer for it (swrast_dri.so in libgl1-mesa-dri) and the GL dispatch PyOpenGL loads
#: (libOpenGL.so.0 in libopengl0). OSMesa: libosmesa6 alone.
PACKAGES = {"egl": "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0", "osmesa": "libosmesa6"}
#: Cameras of models/scene.xml.
CAMERAS = ("front", "side", "top", "tracking")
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


# -- GL backend -------------------------------------------------------------------------------------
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
    raise UserError(f"MUJOCO_GL={requested!r} is not an offscreen backend; aero-twin renders with "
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


# -- the render model -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Quality:
    """Renderer settings that trade looks for speed on a software rasterizer.

    Attributes
    ----------
    samples : int
        Multisample anti-aliasing samples of the offscreen buffer.
    shadows, reflection : bool
        Shadow mapping from the lights and the floor's mirror reflection (each redraws the scene).
    finite_floor : bool
        Draw the scene's infinite floor plane as a finite one, :data:`FLOOR_HALF_SIZE_M` wide in
        tiles of :data:`FLOOR_GRID_M`: MuJoCo draws an infinite plane as a dense grid reaching the far
        clip plane, which costs a software rasterizer about a third of a frame; the finite plane
        looks the same except at the horizon.
    """

    samples: int
    shadows: bool
    reflection: bool
    finite_floor: bool


#: "fast": what videos use, many times cheaper than "best" on Mesa's llvmpipe (docs/render.md, "Quality
#: and speed", has the frame rates and the command).
#: "best": what snapshots use.
QUALITIES = {"fast": Quality(samples=0, shadows=False, reflection=False, finite_floor=True),
             "best": Quality(samples=4, shadows=True, reflection=True, finite_floor=False)}
#: The finite floor of the "fast" quality: half of its side and its render grid, m. MuJoCo draws an
#: infinite plane as a dense grid out to the far clip plane, a large share of a frame on llvmpipe
#: (docs/render.md, "Quality and speed"); the texture, in texels per metre, is unchanged.
FLOOR_HALF_SIZE_M, FLOOR_GRID_M = 50.0, 5.0
#: Name of the floor geom in models/scene.xml.
FLOOR_GEOM = "floor"

#: Colour of the reference ghost: light cyan, 35 % opaque (visible over the black beam and the sky).
GHOST_RGBA = (0.55, 0.90, 1.0, 0.35)
GHOST_PREFIX = "ghost_"
#: Geoms of aero.xml the ghost keeps: the beam and the two shrouds outline the attitude; the
#: blades, struts, motors and the yoke would add clutter and cost (transparent geoms are drawn
#: after sorting; docs/render.md, "Quality and speed", has what each costs a frame).
GHOST_GEOMS = ("beam_tube", "pitch_shroud", "yaw_shroud")


def render_spec(p: ParamSet, size: tuple[int, int], ghost: bool, finite_floor: bool = False):
    """models/scene.xml with ``p`` applied, an offscreen buffer of ``size``, and optionally the ghost.

    ``finite_floor``: see :class:`Quality`.

    The ghost is a copy of the yoke subtree (its own ``ghost_yaw`` and ``ghost_pitch`` hinges, no
    actuators or sensors) keeping only :data:`GHOST_GEOMS`, with every material translucent
    (:data:`GHOST_RGBA`). Keyframes are dropped (they size qpos).
    """
    import mujoco

    from twin.plants import mujoco_plant as physics

    spec = physics.load_spec(p, scene=True)
    glob = spec.visual.global_
    glob.offwidth = max(int(glob.offwidth), int(size[0]))
    glob.offheight = max(int(glob.offheight), int(size[1]))
    if ghost:
        source = physics.load_spec(p, scene=False)
        # attached under the yoke's parent at the yoke's own position: the two hinges coincide
        copy = spec.body("base").add_frame().attach_body(source.body(physics.YOKE_BODY), GHOST_PREFIX, "")
        for geom in copy.find_all(mujoco.mjtObj.mjOBJ_GEOM):
            if geom.name[len(GHOST_PREFIX):] not in GHOST_GEOMS:
                spec.delete(geom)
        for element in [*spec.actuators, *spec.sensors]:
            if element.name.startswith(GHOST_PREFIX):
                spec.delete(element)
        for material in spec.materials:
            if material.name.startswith(GHOST_PREFIX):
                material.rgba = GHOST_RGBA
                material.specular = 0.0
                material.reflectance = 0.0
    floor = spec.geom(FLOOR_GEOM)
    if finite_floor and floor is not None and floor.type == mujoco.mjtGeom.mjGEOM_PLANE and floor.size[0] == 0:
        floor.size = [FLOOR_HALF_SIZE_M, FLOOR_HALF_SIZE_M, FLOOR_GRID_M]
    for key in list(spec.keys):
        spec.delete(key)
    return spec


def _hinge_address(model, name: str) -> int:
    import mujoco

    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    if jid < 0:
        raise RuntimeError(f"the render model has no joint '{name}'")
    return int(model.jnt_qposadr[jid])


class SceneRenderer:
    """Renders the AERO at given attitudes into RGB frames.

    Parameters
    ----------
    params : ParamSet
        Sets the rotor arms' lengths (the only geometry a parameter set changes).
    size : (int, int)
        Width and height, pixels.
    camera : str
        One of :data:`CAMERAS`.
    ghost : bool
        Add the translucent copy that :meth:`render` poses at the reference attitude.
    quality : str
        A key of :data:`QUALITIES`.

    Raises
    ------
    UserError
        Unknown camera or quality, or no GL backend.
    """

    def __init__(self, params: ParamSet, size=(640, 480), camera: str = "tracking", ghost: bool = False,
                 quality: str = "fast"):
        if camera not in CAMERAS:
            raise UserError(f"unknown camera '{camera}'; the scene has {', '.join(CAMERAS)}.")
        if quality not in QUALITIES:
            raise UserError(f"unknown quality '{quality}'; choose {' or '.join(QUALITIES)}.")
        self.width, self.height = (int(v) for v in size)
        self.camera_name = camera
        self.ghost = ghost
        q = QUALITIES[quality]
        # GL first: it checks MUJOCO_GL before mujoco is imported (an unknown value makes that import raise)
        self.gl = start_gl(self.width, self.height)
        import mujoco

        from twin.plants import mujoco_plant as physics

        try:
            self.model = render_spec(params, (self.width, self.height), ghost, q.finite_floor).compile()
            self.model.vis.quality.offsamples = q.samples
            self.data = mujoco.MjData(self.model)
            self.axes = physics.AxisMap.of(self.model)
            self._ghost_qpos = ([_hinge_address(self.model, GHOST_PREFIX + n)
                                 for n in (physics.PITCH_JOINT, physics.YAW_JOINT)] if ghost else None)
            self._rotor_qpos = ([_hinge_address(self.model, f"{w}_spin") for w in ("main", "tail")]
                                if params.fidelity == "rotor" else None)
            self.context = mujoco.MjrContext(self.model, _font_scale(self.height))
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
            self.scene = mujoco.MjvScene(self.model, maxgeom=max(100, 2 * self.model.ngeom))
            self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = q.shadows
            self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = q.reflection
            self.option = mujoco.MjvOption()
            self.perturb = mujoco.MjvPerturb()
            self.camera = mujoco.MjvCamera()
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            self.camera.fixedcamid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            self.viewport = mujoco.MjrRect(0, 0, self.width, self.height)
            self._rgb = np.empty((self.height, self.width, 3), np.uint8)
        except BaseException:
            self.gl.free()
            raise
        self._mujoco = mujoco

    @property
    def backend(self) -> str:
        """The GL backend in use, ``"egl"`` or ``"osmesa"``."""
        return self.gl.name

    def pose(self, theta: float, psi: float, ref: tuple[float, float] | None = None,
             rotors: tuple[float, float] | None = None) -> None:
        """Set the attitude (and the ghost's), rad, and update the kinematics and cameras.

        ``rotors``: the (main, tail) propeller angles, rad, on the stand twin (a rotor-fidelity set).
        """
        d = self.data
        d.qpos[self.axes.qpos] = (theta, psi)
        if rotors is not None and self._rotor_qpos is not None:
            d.qpos[self._rotor_qpos] = rotors
        if self._ghost_qpos is not None:
            d.qpos[self._ghost_qpos] = ref if ref is not None else (theta, psi)
        self._mujoco.mj_kinematics(self.model, d)
        self._mujoco.mj_comPos(self.model, d)  # subtree centres of mass: the tracking camera's target
        self._mujoco.mj_camlight(self.model, d)

    def render(self, theta: float, psi: float, ref: tuple[float, float] | None = None,
               text: tuple[str, str] | None = None, rotors: tuple[float, float] | None = None) -> np.ndarray:
        """One frame at pitch ``theta`` and yaw ``psi``, rad.

        Parameters
        ----------
        ref : (float, float), optional
            The ghost's (theta, psi), rad; ignored without a ghost.
        text : (str, str), optional
            Two columns of overlay text (labels, values), drawn top left.

        Returns
        -------
        ndarray, uint8, shape (height, width, 3)
            Top row first. A view of a buffer the next call overwrites: copy it to keep it.
        """
        mj = self._mujoco
        self.pose(theta, psi, ref, rotors)
        mj.mjv_updateScene(self.model, self.data, self.option, self.perturb, self.camera,
                           mj.mjtCatBit.mjCAT_ALL, self.scene)
        mj.mjr_render(self.viewport, self.scene, self.context)
        if text is not None:
            mj.mjr_overlay(mj.mjtFont.mjFONT_NORMAL, mj.mjtGridPos.mjGRID_TOPLEFT, self.viewport,
                           text[0], text[1], self.context)
        mj.mjr_readPixels(self._rgb, None, self.viewport, self.context)
        return self._rgb[::-1]

    def close(self) -> None:
        """Free the MuJoCo render context and the GL context."""
        if getattr(self, "context", None) is not None:
            self.context.free()
            self.context = None
        self.gl.free()

    def __enter__(self) -> "SceneRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _font_scale(height: int):
    """MuJoCo's overlay font scale for a frame height: text about 1/30 of the height."""
    import mujoco

    scales = ((360, mujoco.mjtFontScale.mjFONTSCALE_100), (720, mujoco.mjtFontScale.mjFONTSCALE_150),
              (1080, mujoco.mjtFontScale.mjFONTSCALE_200))
    for limit, scale in scales:
        if height <= limit:
            return scale
    return mujoco.mjtFontScale.mjFONTSCALE_250


def overlay_text(theta: float, psi: float, ref: tuple[float, float] | None = None,
                 t: float | None = None) -> tuple[str, str]:
    """The overlay's two columns (labels, values): time in s if given, angles and references in degrees.

    ASCII only: MuJoCo's overlay font has no degree sign or Greek letters.
    """
    from twin.core.units import deg

    def angle(x, r):
        return f"{deg(x):7.2f} deg" + (f"   ref {deg(r):7.2f} deg" if r is not None else "")

    r = ref if ref is not None else (None, None)
    labels, values = ["theta", "psi"], [angle(theta, r[0]), angle(psi, r[1])]
    if t is not None:
        labels.insert(0, "t")
        values.insert(0, f"{t:8.3f} s")
    return "\n".join(labels), "\n".join(values)


# -- replay of a recording ------------------------------------------------------------------------
@dataclass(frozen=True)
class FrameTrack:
    """A recording resampled at a video's frame times.

    Attributes
    ----------
    t : ndarray
        Recording time shown by each frame, s.
    theta, psi : ndarray
        Attitude, rad.
    ref : ndarray or None
        Shape (n, 2): reference (theta, psi), rad; None if the recording has none.
    fps : float
    """

    t: np.ndarray
    theta: np.ndarray
    psi: np.ndarray
    ref: np.ndarray | None
    fps: float

    def __len__(self) -> int:
        return len(self.t)


def frame_count(t: np.ndarray, fps: float) -> int:
    """Frames a video of a recording with sample times ``t`` gets.

    The recording covers ``[t[0], t[-1] + dt)`` (each sample holds for one step ``dt``, the median
    spacing), and the video is as long: ``floor(span * fps)`` frames, at least one.
    """
    if len(t) < 2:
        return 1
    dt = float(np.median(np.diff(t)))
    span = float(t[-1] - t[0]) + dt
    return max(1, int(math.floor(span * fps + 1e-6)))


def sample_and_hold(t: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The last sample at or before each of ``times`` (the first sample before the recording starts)."""
    idx = np.searchsorted(t, times, side="right") - 1
    return values[np.clip(idx, 0, len(t) - 1)]


def _attitude_channel(recording, axis: str) -> np.ndarray:
    """True angle where the plant knows it; the measured one otherwise (hardware logs)."""
    if axis in recording and np.isfinite(recording[axis]).any():
        return recording[axis]
    if f"meas_{axis}" in recording:
        return recording[f"meas_{axis}"]
    raise UserError(f"the recording has neither a '{axis}' nor a 'meas_{axis}' channel, so it cannot be replayed.")


def frame_track(recording, fps: float) -> FrameTrack:
    """Resample a recording at ``fps`` frames per second (sample-and-hold at the frame times).

    Raises
    ------
    UserError
        If the recording is empty, has no time or attitude channels, or ``fps`` is not positive.
    """
    if not (fps > 0 and math.isfinite(fps)):
        raise UserError(f"--fps must be a positive number of frames per second, got {fps}.")
    if "t" not in recording or len(recording.data) == 0:
        raise UserError("the recording has no samples (or no 't' channel), so there is nothing to render.")
    t = recording["t"]
    theta, psi = _attitude_channel(recording, "theta"), _attitude_channel(recording, "psi")
    times = t[0] + np.arange(frame_count(t, fps)) / fps
    ref = None
    if "ref_theta" in recording and "ref_psi" in recording:
        ref = np.column_stack((sample_and_hold(t, recording["ref_theta"], times),
                               sample_and_hold(t, recording["ref_psi"], times)))
    return FrameTrack(t=times, theta=sample_and_hold(t, theta, times), psi=sample_and_hold(t, psi, times),
                      ref=ref, fps=float(fps))


def rotor_angles(recording, p: ParamSet, times: np.ndarray) -> np.ndarray:
    """Propeller angles (main, tail), rad, at ``times`` for a recording of the stand twin.

    The angles are the running integral of the recorded rotor speeds (``rotor.omega_main``,
    ``rotor.omega_tail``, which a run of the stand twin records). A recording without them (a log from
    elsewhere) has its speeds integrated again from the applied voltages (``v_p``, ``v_y``) with the rotors'
    own equation (:func:`twin.core.rotor_equations.spin_up`: the beam's coupling, below 1e-3 of the speed,
    left out). For the picture only.
    """
    from twin.core import rotor_equations
    from twin.sim.loop import ROTOR_CHANNELS

    t = recording["t"]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
    if all(name in recording for name in ROTOR_CHANNELS):
        w = np.column_stack([recording[name] for name in ROTOR_CHANNELS])
    else:
        volts = np.column_stack((recording["v_p"], recording["v_y"]))
        w = rotor_equations.spin_up(rotor_equations.StandModel.of(p), volts, dt)[:-1]
    angle = np.concatenate([np.zeros((1, 2)), np.cumsum(0.5 * (w[:-1] + w[1:]) * dt, axis=0)])
    return sample_and_hold(t, angle, times)


def recording_params(recording) -> ParamSet:
    """The parameter set a recording ran with: its values if logged, else its name, else ``paper``."""
    from twin.core import params

    meta = recording.meta
    name = str(meta.get("params") or "paper")
    values = meta.get("params_values")
    if isinstance(values, dict):
        return params.from_flat(dict(values), name, where="the recording's params_values")
    if name in params.BUILTIN:
        return params.load(name)
    return params.load("paper")


def render_recording(recording, path, fps: float = 30, size=(640, 480), camera: str = "tracking",
                     ghost: bool = False, progress: Callable[[int, int], None] | None = None,
                     quality: str = "fast", writer=None) -> Path:
    """Replay a recording in the scene and encode it as an H.264 MP4.

    Parameters
    ----------
    recording : twin.core.recording.Recording
        Needs channels ``t`` and ``theta``/``psi`` (or ``meas_theta``/``meas_psi``); uses
        ``ref_theta``/``ref_psi`` for the overlay and the ghost when present; ``meta['params']`` /
        ``meta['params_values']`` for the rotor arm lengths.
    path : str or Path
        The .mp4 to write (replaced if it exists; deleted again if rendering fails).
    fps : float
        Video frame rate; frames show the recording sample-and-hold at ``t0 + k / fps``.
    size : (int, int)
        Width and height, pixels (even).
    camera : str
        One of :data:`CAMERAS`.
    ghost : bool
        Show the reference attitude as a translucent copy of the beam.
    progress : callable, optional
        Called as ``progress(frames_done, frames_total)`` about a hundred times.
    quality : str
        ``"fast"`` (default) or ``"best"``, see :data:`QUALITIES`.
    writer : class, optional
        :class:`twin.present.video.Mp4Writer` (default) or :class:`twin.present.video.AnnexBWriter` (raw H.264 for
        :func:`add_camera_to_log`).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    UserError
        Bad size, camera or fps, an unusable recording, ``ghost`` without reference channels, no GL.
    """
    from twin.present.video import Mp4Writer, check_size

    writer = writer or Mp4Writer
    width, height = (int(v) for v in size)
    check_size(width, height)
    track = frame_track(recording, fps)
    if ghost and track.ref is None:
        raise UserError("the recording has no ref_theta/ref_psi channels, so the reference ghost has nothing to show.")
    total = len(track)
    every = max(1, total // 100)
    p = recording_params(recording)
    spin = rotor_angles(recording, p, track.t) if p.fidelity == "rotor" else None
    with SceneRenderer(p, (width, height), camera, ghost, quality) as renderer:
        with writer(path, (width, height), fps) as video:
            for k in range(total):
                ref = None if track.ref is None else (float(track.ref[k, 0]), float(track.ref[k, 1]))
                text = overlay_text(track.theta[k], track.psi[k], ref, t=track.t[k])
                rot = None if spin is None else (float(spin[k, 0]), float(spin[k, 1]))
                video.write(renderer.render(track.theta[k], track.psi[k], ref, text, rot))
                if progress is not None and (k % every == 0 or k == total - 1):
                    progress(k + 1, total)
    return Path(path)


def render_snapshot(theta: float, psi: float, path, params: ParamSet, camera: str = "tracking",
                    size=(640, 480), ref: tuple[float, float] | None = None, overlay: bool = False,
                    quality: str = "best") -> Path:
    """One frame at (``theta``, ``psi``), rad, as a PNG file.

    ``ref`` adds the ghost at that attitude; ``overlay`` adds the angle text.

    Raises
    ------
    UserError
        Bad camera, size or output directory, or no GL backend.
    """
    from PIL import Image

    from twin.present.video import check_size

    width, height = (int(v) for v in size)
    check_size(width, height, even=False)
    path = Path(path)
    if not path.parent.is_dir():
        raise UserError(f"{path}: the directory {path.parent} does not exist.")
    with SceneRenderer(params, (width, height), camera, ghost=ref is not None, quality=quality) as renderer:
        text = overlay_text(theta, psi, ref) if overlay else None
        image = np.ascontiguousarray(renderer.render(theta, psi, ref, text))
    try:
        Image.fromarray(image).save(path, format="PNG", optimize=True)
    except OSError as exc:
        raise UserError(f"{path}: cannot be written ({exc}).") from None
    return path


# -- video inside the log -------------------------------------------------------------------------
#: Topic of the camera video that :func:`add_camera_to_log` adds (``foxglove.CompressedVideo``).
CAMERA_TOPIC = "/aero/camera"


def camera_frames(recording, fps: float = 30, size=(640, 480), camera: str = "tracking", ghost: bool = False,
                  quality: str = "fast", progress=None) -> list[tuple[float, bytes]]:
    """The replay of :func:`render_recording` as H.264 access units, one per frame.

    Returns
    -------
    list of (float, bytes)
        Recording time each frame shows, s, and its Annex B data (SPS/PPS before every keyframe).
    """
    import tempfile

    from twin.present.video import AnnexBWriter, access_units

    track = frame_track(recording, fps)
    with tempfile.TemporaryDirectory() as tmp:
        stream = Path(tmp) / "camera.h264"
        render_recording(recording, stream, fps=fps, size=size, camera=camera, ghost=ghost, progress=progress,
                         quality=quality, writer=AnnexBWriter)
        units = access_units(stream.read_bytes())
    if len(units) != len(track):
        raise RuntimeError(f"ffmpeg wrote {len(units)} access units for {len(track)} frames")
    return list(zip(track.t.tolist(), units))


def add_camera_to_log(log_path, out_path, fps: float = 30, size=(640, 480), camera: str = "tracking",
                      ghost: bool = False, quality: str = "fast", progress=None, recording=None) -> Path:
    """Copy an MCAP log, adding the replay as ``foxglove.CompressedVideo`` on :data:`CAMERA_TOPIC`.

    Every record of the log is copied unchanged (schemas, channels with their metadata, messages
    with their times and sequence numbers, metadata, attachments), so the copy reads back into the
    same recording; the video's messages are merged in by log time (simulation time, ns), one per
    frame, format ``h264``, ``frame_id`` the camera's name. Foxglove's Image panel plays the topic
    next to the plots. ``recording``: the log's recording if already read (else it is read here).

    Raises
    ------
    UserError
        If ``out_path`` is ``log_path``, or as :func:`twin.io.log.read_recording` and
        :func:`render_recording`.
    """
    from twin.io.log import read_recording
    from twin.present.video import copy_log_with_video

    log_path, out_path = Path(log_path), Path(out_path)
    if out_path.resolve() == log_path.resolve():
        raise UserError(f"{out_path}: the log with video must be a new file, not the log it is made from.")
    if not out_path.parent.is_dir():
        raise UserError(f"{out_path}: the directory {out_path.parent} does not exist.")
    recording = read_recording(log_path) if recording is None else recording
    frames = camera_frames(recording, fps, size, camera, ghost, quality, progress)
    copy_log_with_video(log_path, out_path, frames, CAMERA_TOPIC, frame_id=camera)
    return out_path


# -- benchmark ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RenderBenchmark:
    """Throughput of :func:`render_recording`.

    Attributes
    ----------
    fps : float
        Frames rendered and encoded per wall-clock second.
    frames : int
    wall_s : float
        Wall-clock seconds, monotonic clock (model compile and GL start included).
    backend : str
        GL backend used.
    size : (int, int)
    quality : str
    """

    fps: float
    frames: int
    wall_s: float
    backend: str
    size: tuple[int, int]
    quality: str


def synthetic_recording(seconds: float, rate_hz: float = 1000.0):
    """A recording of a swinging beam (pitch ±30 deg at 0.5 Hz, yaw ±90 deg at 0.2 Hz), references lagging."""
    from twin.core.recording import Recording

    t = np.arange(int(round(seconds * rate_hz))) / rate_hz
    theta = math.radians(30) * np.sin(2 * math.pi * 0.5 * t)
    psi = math.radians(90) * np.sin(2 * math.pi * 0.2 * t)
    ref_theta = math.radians(30) * np.sin(2 * math.pi * 0.5 * t + 0.3)
    ref_psi = math.radians(90) * np.sin(2 * math.pi * 0.2 * t + 0.3)
    data = np.column_stack((t, theta, psi, ref_theta, ref_psi))
    return Recording(["t", "theta", "psi", "ref_theta", "ref_psi"], data, {"params": "paper"})


def measure_render_fps(seconds: float = 10.0, fps: float = 30, size=(640, 480), camera: str = "tracking",
                       ghost: bool = False, quality: str = "fast", path=None) -> RenderBenchmark:
    """Time :func:`render_recording` on a synthetic ``seconds``-long recording (a benchmark, not a test).

    ``path`` is the MP4 to write (a temporary file, deleted afterwards, by default).
    """
    import tempfile

    recording = synthetic_recording(seconds)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(path) if path is not None else Path(tmp) / "bench.mp4"
        start = time.monotonic()
        render_recording(recording, out, fps=fps, size=size, camera=camera, ghost=ghost, quality=quality)
        wall = time.monotonic() - start
    frames = frame_count(recording.t, fps)
    backend = (loaded_opengl_platform() or "?")
    return RenderBenchmark(fps=frames / wall, frames=frames, wall_s=wall, backend=backend,
                           size=tuple(size), quality=quality)
