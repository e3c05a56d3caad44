"""Videos and still frames of one episode, rendered offscreen by MuJoCo without a display or a GPU.

An episode runs once on a :class:`RecordingScene`, a :class:`~rrc_opt.model.mujoco_scene.MujocoScene`
that keeps its ``data.qpos`` at a fixed interval of simulated time (:func:`record_episode`); the frames are
drawn afterwards from the recorded states (:class:`OffscreenRenderer`), the goal shown as a translucent
green copy of the object. Recording does not change the episode: its numbers are those of the sweep.

Views (``camera``):

- ``"cameras"``: three views tiled side by side (``camera60``, ``camera180``, ``camera300``), placed like
  the TriFinger platform's three cameras: about 0.5 m from the arena centre, 0.4 m above the floor, looking
  down at it at 45-55 deg, around the arena (:data:`PLATFORM_CAMERAS`: the default camera positions of the
  TriFinger simulation, with a 52 deg vertical field of view). The placements are approximate, not a
  calibration of a real platform;
- ``"free"``: one view of the whole arena, obliquely from above (:data:`FREE_VIEW`).

OpenGL: MuJoCo renders through EGL (the default; Mesa's llvmpipe software rasteriser works without a GPU,
Debian packages ``libegl1``, ``libegl-mesa0``, ``libgl1-mesa-dri``), OSMesa (``MUJOCO_GL=osmesa``, Debian
package ``libosmesa6``) or GLFW (``MUJOCO_GL=glfw``, needs a display). ``MUJOCO_GL`` is set to ``egl`` when
it is not set. The renderer makes its own OpenGL context for the chosen backend, so the choice holds even
when MuJoCo was imported before. A missing library raises :class:`MissingDependencyError` naming the package.

Files: MP4 (H.264, through ``imageio`` and the ``ffmpeg`` that ``imageio-ffmpeg`` ships), GIF and PNG
(through Pillow).
"""

from __future__ import annotations

import ctypes.util
import importlib
import importlib.util
import logging
import os
import pathlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import mujoco  # type: ignore[import-untyped]  # the MuJoCo bindings ship no type information
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array
from ..control.episode import EpisodeResult, plan_and_execute
from ..errors import InvalidInputError, RrcOptError
from ..geometry import Pose, quat_to_matrix
from ..model.mujoco_scene import MujocoScene, build_scene, quat_wxyz_to_xyzw
from ..model.objects import ObjectSpec
from ..task import Goal
from .problems import episode_problem
from .sweep import EpisodeSpec

__all__ = ["MissingDependencyError", "RecordingScene", "Recording", "record_episode", "OffscreenRenderer", "View",
           "platform_views", "FREE_VIEW", "PLATFORM_CAMERAS", "CAMERA_FOVY", "GL_PACKAGES", "gl_backend",
           "check_gl", "render_frames", "write_video", "write_png", "render_episode", "render_frame"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]
Image = NDArray[np.uint8]
Camera = Literal["cameras", "free"]
VideoFormat = Literal["mp4", "gif"]

GL_PACKAGES: dict[str, tuple[str, ...]] = {
    "egl": ("libegl1", "libegl-mesa0", "libgl1-mesa-dri"),
    "osmesa": ("libosmesa6",),
    "glfw": (),
}
"""The Debian packages each OpenGL backend (``MUJOCO_GL``) needs for software rendering."""
_GL_LIBRARY = {"egl": "EGL", "osmesa": "OSMesa"}
PLATFORM_CAMERAS: dict[str, tuple[float, float, float]] = {
    "camera60": (0.2496, 0.2458, 0.4190),
    "camera180": (0.0047, -0.2834, 0.4558),
    "camera300": (-0.2470, 0.2513, 0.3943),
}
"""Positions [m] of the platform-like cameras (world frame); each looks at :data:`CAMERA_TARGET`."""
CAMERA_FOVY = 52.0
"""Vertical field of view [deg] of every view."""
CAMERA_TARGET = (0.0, 0.0, 0.03)
"""The point [m] every view looks at: just above the arena centre."""
GOAL_RGBA = (0.1, 0.8, 0.2, 0.35)
"""Colour and opacity of the goal's translucent copy of the object."""


class MissingDependencyError(RrcOptError, RuntimeError):
    """A figure or a video cannot be made here: a system library (OpenGL) or an optional Python package
    (matplotlib, imageio, Pillow) is missing. The message names what to install."""


# ------------------------------------------------------------------ recording
class RecordingScene(MujocoScene):
    """A :class:`~rrc_opt.model.mujoco_scene.MujocoScene` that keeps ``data.qpos`` every ``interval`` seconds
    of simulated time, from the last :meth:`reset` on (the state after the reset included).

    Frame ``k`` is the state after step ``round(k * interval / timestep)``. Attributes: ``interval`` [s];
    :attr:`times` (m,) [s] and :attr:`qpos` (m, nq) of the kept states.
    """

    def __init__(self, model: Any, obj: ObjectSpec, interval: float) -> None:
        super().__init__(model, obj)
        if not np.isfinite(interval) or interval <= 0.0:
            raise InvalidInputError(f"interval must be a number > 0 [s], got {interval!r}")
        self.interval = float(interval)
        self._steps = 0
        self._kept = 0
        self._times: list[float] = []
        self._qpos: list[Array] = []

    def _keep(self) -> None:
        self._times.append(self._steps * float(self.model.opt.timestep))
        self._qpos.append(np.array(self.data.qpos, dtype=float))
        self._kept += 1

    def _next_step(self) -> int:
        return int(round(self._kept * self.interval / float(self.model.opt.timestep)))

    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, object_pose: Pose | None = None) -> None:
        """:meth:`MujocoScene.reset <rrc_opt.model.mujoco_scene.MujocoScene.reset>`, then the record starts
        anew with the reset state."""
        super().reset(q, dq, object_pose)
        self._steps = self._kept = 0
        self._times, self._qpos = [], []
        self._keep()

    def step(self, n: int = 1) -> None:
        """:meth:`MujocoScene.step <rrc_opt.model.mujoco_scene.MujocoScene.step>`, keeping the state when a
        kept time is reached."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InvalidInputError(f"n must be a positive integer, got {n!r}")
        for _ in range(int(n)):
            super().step()
            self._steps += 1
            if self._steps >= self._next_step():
                self._keep()

    @property
    def object_qpos_address(self) -> int:
        """Address of the object's free joint in ``data.qpos`` (position (3,), then (w, x, y, z))."""
        return int(self.model.jnt_qposadr[self.model.joint("object_joint").id])

    @property
    def times(self) -> Array:
        """(m,) simulated times [s] of the kept states."""
        return np.array(self._times, dtype=float)

    @property
    def qpos(self) -> Array:
        """(m, nq) kept ``data.qpos`` (MuJoCo's layout: object quaternions (w, x, y, z))."""
        return np.array(self._qpos, dtype=float).reshape(-1, int(self.model.nq))


@dataclass(frozen=True)
class Recording:
    """One recorded episode.

    Attributes:
        spec: the episode. goal: its goal. result: the :class:`~rrc_opt.control.episode.EpisodeResult`.
        scene: the :class:`RecordingScene` it ran on (its model renders the frames).
        times: (m,) simulated times [s]. qpos: (m, nq) MuJoCo states at those times.
    """

    spec: EpisodeSpec
    goal: Goal
    result: EpisodeResult
    scene: RecordingScene
    times: Array
    qpos: Array

    @property
    def object_positions(self) -> Array:
        """(m, 3) object centre positions [m], world frame."""
        a = self.scene.object_qpos_address
        return self.qpos[:, a : a + 3].copy()

    @property
    def object_orientations(self) -> Array:
        """(m, 4) object orientations (x, y, z, w)."""
        a = self.scene.object_qpos_address
        return np.array([quat_wxyz_to_xyzw(q) for q in self.qpos[:, a + 3 : a + 7]]).reshape(-1, 4)


def recording_scene(obj: str, interval: float) -> RecordingScene:
    """A freshly built scene of ``obj`` (:func:`~rrc_opt.model.mujoco_scene.build_scene`) that records every
    ``interval`` seconds."""
    base = build_scene(obj)
    return RecordingScene(base.model, base.obj, interval)


def record_episode(spec: EpisodeSpec, interval: float = 0.01, scene: RecordingScene | None = None) -> Recording:
    """Run the episode ``spec`` as the sweep runs it (:func:`~rrc_opt.evaluation.run_episode`), keeping the
    state every ``interval`` [s] of simulated time (and the start and the end). ``scene``: a
    :class:`RecordingScene` of the spec's object to run on (default: a new one)."""
    sim = recording_scene(spec.obj, interval) if scene is None else scene
    state, goal = episode_problem(spec.obj, spec.level, spec.index, spec.base_seed)
    result = plan_and_execute(state, goal, options=spec.options(), sim=sim)
    times, qpos = sim.times, sim.qpos
    if times[-1] < result.steps * float(sim.model.opt.timestep) - 1e-12:  # the end state as well
        times = np.append(times, result.steps * float(sim.model.opt.timestep))
        qpos = np.vstack([qpos, np.array(sim.data.qpos, dtype=float)])
    return Recording(spec, goal, result, sim, times, qpos)


# ------------------------------------------------------------------ OpenGL
def gl_backend() -> str:
    """The OpenGL backend: ``MUJOCO_GL`` (set to ``"egl"`` when unset). Raises
    :class:`~rrc_opt.InvalidInputError` for a value other than ``egl``, ``osmesa`` or ``glfw``."""
    name = os.environ.setdefault("MUJOCO_GL", "egl").strip().lower()
    if name not in GL_PACKAGES:
        raise InvalidInputError(f"MUJOCO_GL must be one of {tuple(GL_PACKAGES)} for rendering, got {name!r}")
    return name


def _missing(backend: str, why: str) -> MissingDependencyError:
    packages = GL_PACKAGES[backend]
    if packages:
        hint = f"install the Debian package(s) {' '.join(packages)} (apt-get install {' '.join(packages)})"
    else:
        hint = "glfw needs a display; set MUJOCO_GL=egl or MUJOCO_GL=osmesa to render without one"
    return MissingDependencyError(f"offscreen rendering with MUJOCO_GL={backend} is not available: {why}; {hint}")


def check_gl(backend: str) -> None:
    """Raise :class:`MissingDependencyError`, naming the package to install, when ``backend``'s library is not found
    (``egl``: libEGL, ``osmesa``: libOSMesa; ``glfw``: a display)."""
    library = _GL_LIBRARY.get(backend)
    if library is not None and ctypes.util.find_library(library) is None:
        raise _missing(backend, f"the library lib{library} is not installed")
    if backend == "glfw" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise _missing(backend, "no display")


class _GLContext(Protocol):
    def make_current(self) -> None: ...

    def free(self) -> None: ...


def _gl_context(backend: str, width: int, height: int) -> _GLContext:
    check_gl(backend)
    try:
        module = importlib.import_module(f"mujoco.{backend}")
        ctx: _GLContext = module.GLContext(width, height)
        ctx.make_current()
    except Exception as exc:  # OpenGL's loaders fail with ImportError, RuntimeError, OSError or their own types
        raise _missing(backend, f"{type(exc).__name__}: {exc}") from exc
    return ctx


@dataclass(frozen=True)
class View:
    """A free camera: it looks at ``target`` [m] from ``distance`` [m], ``azimuth`` [deg] (the direction of
    view about the vertical, MuJoCo's convention) and ``elevation`` [deg] (negative: from above)."""

    azimuth: float
    elevation: float
    distance: float
    target: tuple[float, float, float] = CAMERA_TARGET

    @classmethod
    def looking_from(cls, position: ArrayLike, target: tuple[float, float, float] = CAMERA_TARGET) -> View:
        """The view from ``position`` (3,) [m] towards ``target`` [m]."""
        d = np.asarray(target, dtype=float) - as_array(position, (3,), "position")
        dist = float(np.linalg.norm(d))
        if dist < 1e-6:
            raise InvalidInputError(f"the camera must not sit on its target {target}, got {position!r}")
        return cls(float(np.degrees(np.arctan2(d[1], d[0]))), float(np.degrees(np.arcsin(d[2] / dist))), dist,
                   target)

    def camera(self) -> Any:
        """The view as a ``mujoco.MjvCamera``."""
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self.target
        cam.distance, cam.azimuth, cam.elevation = self.distance, self.azimuth, self.elevation
        return cam


def platform_views() -> tuple[View, ...]:
    """The three platform-like views (:data:`PLATFORM_CAMERAS`, in that order; approximate)."""
    return tuple(View.looking_from(p) for p in PLATFORM_CAMERAS.values())


FREE_VIEW = View(azimuth=135.0, elevation=-35.0, distance=0.55)
"""The ``"free"`` view: the whole arena, seen obliquely from above."""


class OffscreenRenderer:
    """Draws states of a scene's model offscreen into (height, width, 3) uint8 RGB images.

    Args:
        model: the ``mujoco.MjModel`` (its offscreen buffer is enlarged to ``width`` x ``height`` if needed).
        width, height: image size [px], 16-4096.
        backend: the OpenGL backend (default :func:`gl_backend`).

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, model: Any, width: int, height: int, backend: str | None = None) -> None:
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 16 <= v <= 4096:
                raise InvalidInputError(f"{name} must be an integer in [16, 4096] [px], got {v!r}")
        self.width, self.height = int(width), int(height)
        self.model = model
        self.backend = gl_backend() if backend is None else backend
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), self.width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), self.height)
        model.vis.global_.fovy = CAMERA_FOVY
        self._gl: _GLContext | None = _gl_context(self.backend, self.width, self.height)
        self._mjr: Any = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * int(model.ngeom) + 10))
        self._option = mujoco.MjvOption()
        self._data = mujoco.MjData(model)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.zeros((self.height, self.width, 3), dtype=np.uint8)

    def render(self, qpos: ArrayLike, view: View, goal: Goal | None = None) -> Image:
        """The state ``qpos`` (nq,) seen from ``view``, with ``goal`` as a translucent copy of the object."""
        if self._gl is None:
            raise InvalidInputError("the renderer is closed")
        d = self._data
        d.qpos[:] = np.asarray(qpos, dtype=float)
        mujoco.mj_forward(self.model, d)
        self._gl.make_current()
        scene = self._scene
        mujoco.mjv_updateScene(self.model, d, self._option, None, view.camera(), mujoco.mjtCatBit.mjCAT_ALL, scene)
        if goal is not None and scene.ngeom < scene.maxgeom:
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], type=mujoco.mjtGeom.mjGEOM_BOX,
                                size=goal.obj.half_size.astype(float), pos=goal.pose.position.astype(float),
                                mat=quat_to_matrix(goal.pose.orientation).reshape(9), rgba=np.array(GOAL_RGBA))
            scene.ngeom += 1
        mujoco.mjr_render(self._rect, scene, self._mjr)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._mjr)
        return np.flipud(self._rgb).copy()

    def close(self) -> None:
        """Free the OpenGL resources (idempotent)."""
        if self._gl is not None:
            self._gl.make_current()
            self._mjr.free()
            self._gl.free()
            self._gl = None

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _views(camera: Camera) -> tuple[View, ...]:
    if camera == "cameras":
        return platform_views()
    if camera == "free":
        return (FREE_VIEW,)
    raise InvalidInputError(f"camera must be 'cameras' or 'free', got {camera!r}")


def render_frames(recording: Recording, renderer: OffscreenRenderer, camera: Camera = "cameras",
                  indices: Sequence[int] | None = None) -> Iterator[Image]:
    """The recorded states (all, or those at ``indices``) as images: for ``"cameras"`` the three views side
    by side ((height, 3 width, 3)), for ``"free"`` one view ((height, width, 3))."""
    views = _views(camera)
    for i in range(len(recording.times)) if indices is None else indices:
        yield np.hstack([renderer.render(recording.qpos[i], v, recording.goal) for v in views])


# ------------------------------------------------------------------ files
def write_png(image: ArrayLike, path: str | pathlib.Path) -> pathlib.Path:
    """Write an (h, w, 3) uint8 image as a PNG (Pillow)."""
    try:
        from PIL import Image as PILImage
    except ImportError as exc:
        raise MissingDependencyError("writing PNG and GIF files needs Pillow: pip install 'pillow>=9'") from exc
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    PILImage.fromarray(np.asarray(image, dtype=np.uint8)).save(p, optimize=True)
    return p


def write_video(frames: Iterator[Image] | Sequence[Image], path: str | pathlib.Path, fps: float,
                fmt: VideoFormat = "mp4") -> int:
    """Write ``frames`` ((h, w, 3) uint8) as an MP4 (H.264 through imageio-ffmpeg; even sizes are padded) or
    a GIF (Pillow, looping) at ``fps`` frames per second. Returns the number of frames written."""
    if not np.isfinite(fps) or fps <= 0:
        raise InvalidInputError(f"fps must be a number > 0, got {fps!r}")
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    n = 0
    if fmt == "gif":
        try:
            from PIL import Image as PILImage
        except ImportError as exc:
            raise MissingDependencyError("writing GIF files needs Pillow: pip install 'pillow>=9'") from exc
        images = [PILImage.fromarray(f) for f in frames]
        if not images:
            raise InvalidInputError("no frames to write")
        images[0].save(p, save_all=True, append_images=images[1:], duration=max(10, round(1000.0 / fps)), loop=0)
        return len(images)
    if fmt != "mp4":
        raise InvalidInputError(f"format must be 'mp4' or 'gif', got {fmt!r}")
    if importlib.util.find_spec("imageio") is None or importlib.util.find_spec("imageio_ffmpeg") is None:
        raise MissingDependencyError("writing MP4 files needs imageio and imageio-ffmpeg (which ships ffmpeg): "
                          "pip install 'imageio>=2.30' 'imageio-ffmpeg>=0.4'")
    import imageio.v2 as imageio
    writer = imageio.get_writer(p, format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
                                macro_block_size=1, quality=7, ffmpeg_log_level="error")
    try:
        for f in frames:
            h, w = f.shape[:2]
            writer.append_data(np.pad(f, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge"))  # yuv420p: even sizes
            n += 1
    finally:
        writer.close()
    if n == 0:
        raise InvalidInputError("no frames to write")
    return n


def render_episode(spec: EpisodeSpec, path: str | pathlib.Path, *, fps: float = 30.0, width: int = 320,
                   height: int = 240, camera: Camera = "cameras", fmt: VideoFormat = "mp4") -> Recording:
    """Run ``spec`` and write its video to ``path`` (``fps`` frames per second of simulated time, each view
    ``width`` x ``height`` px, see the module docstring). The OpenGL backend is checked before the episode
    runs. Returns the :class:`Recording`."""
    if not np.isfinite(fps) or not 0 < fps <= 1000:
        raise InvalidInputError(f"fps must lie in (0, 1000] frames per second, got {fps!r}")
    views = _views(camera)
    scene = recording_scene(spec.obj, 1.0 / fps)
    with OffscreenRenderer(scene.model, width, height) as renderer:
        rec = record_episode(spec, scene.interval, scene)
        n = write_video(render_frames(rec, renderer, camera), path, fps, fmt)
    logger.info("wrote %s: %d frames of %d x %d px, %s", path, n, len(views) * width, height, rec.result)
    return rec


def render_frame(spec: EpisodeSpec, path: str | pathlib.Path, *, width: int = 320, height: int = 240,
                 camera: Camera = "cameras") -> Recording:
    """Run ``spec`` and write its last state as a PNG to ``path`` (views as :func:`render_episode`)."""
    scene = recording_scene(spec.obj, spec.duration)
    with OffscreenRenderer(scene.model, width, height) as renderer:
        rec = record_episode(spec, scene.interval, scene)
        image = next(render_frames(rec, renderer, camera, [len(rec.times) - 1]))
    write_png(image, path)
    logger.info("wrote %s: the state at t = %.3f s, %s", path, rec.times[-1], rec.result)
    return rec
