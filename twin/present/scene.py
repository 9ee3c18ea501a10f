"""The AERO's scene for offscreen renders: models/scene.xml at given attitudes, one RGB frame per call.

:class:`SceneRenderer` compiles the scene with a parameter set (through
:func:`twin.plants.mujoco_plant.load_spec`, so the rotor arms have the set's lengths), optionally with a
translucent *ghost* copy of the beam and shrouds that shows the reference attitude, and a text overlay
drawn by MuJoCo (``mjr_overlay``), in an offscreen GL context (:mod:`twin.present.gl_context`).
``mujoco`` is imported only once that context has started (see there why).

The state convention is the project's: ``theta`` (pitch, positive raises the front rotor) and ``psi``
(yaw), radians. MuJoCo's joint order is mapped by :class:`twin.plants.mujoco_plant.AxisMap` and by joint names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.core.errors import UserError
from twin.core.params import ParamSet
from twin.core.units import deg
from twin.plants import mujoco_plant as physics
from twin.present.gl_context import start_gl

#: Cameras of models/scene.xml.
CAMERAS = ("front", "side", "top", "tracking")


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
    import mujoco  # imported on use: a renderer starts its GL backend first (gl_context)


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
    import mujoco  # imported on use (gl_context): a model to look into means it is loaded already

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
        import mujoco  # after start_gl, which must see MUJOCO_GL first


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
    import mujoco  # imported on use (gl_context): the renderer has started GL and loaded it already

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
    def angle(x, r):
        return f"{deg(x):7.2f} deg" + (f"   ref {deg(r):7.2f} deg" if r is not None else "")

    r = ref if ref is not None else (None, None)
    labels, values = ["theta", "psi"], [angle(theta, r[0]), angle(psi, r[1])]
    if t is not None:
        labels.insert(0, "t")
        values.insert(0, f"{t:8.3f} s")
    return "\n".join(labels), "\n".join(values)
