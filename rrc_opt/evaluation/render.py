"""Videos and still frames of one episode, rendered offscreen by MuJoCo without a display or a GPU.

An episode runs once on a :class:`RecordingScene`, a :class:`~rrc_opt.model.mujoco_scene.MujocoScene`
that keeps its ``data.qpos`` at a fixed interval of simulated time (:func:`record_episode`); the frames are
drawn afterwards from the recorded states (:class:`OffscreenRenderer`), the goal shown as a translucent
green copy of the object (at level 4 in the goal's orientation; below, where only the position counts, in the
object's own). Recording does not change the episode: its numbers are those of the sweep.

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

The recording itself is :mod:`.recording`'s.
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
from ..errors import InvalidInputError, MissingDependencyError
from ..geometry import quat_to_matrix
from ..model.mujoco_scene import quat_wxyz_to_xyzw
from ..task import Goal
from .recording import Recording, record_episode, recording_scene
from .sweep import EpisodeSpec

__all__ = ["MissingDependencyError", "OffscreenRenderer", "View", "platform_views", "FREE_VIEW", "PLATFORM_CAMERAS",
           "CAMERA_FOVY", "GL_PACKAGES", "gl_backend", "check_gl", "render_frames", "write_video", "write_png",
           "render_episode", "render_frame"]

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
GOAL_SCALE = 1.03
"""Size of the goal's copy relative to the object: a little larger, so that the object at the goal shows
inside it rather than flickering through it."""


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
        hint = f"install the Debian package{'s' if len(packages) > 1 else ''}: apt-get install {' '.join(packages)}"
    else:
        hint = "glfw needs a display; set MUJOCO_GL=egl or MUJOCO_GL=osmesa to render without one"
    why = why.strip().rstrip(".")
    return MissingDependencyError(f"offscreen rendering with MUJOCO_GL={backend} is not available ({why}); {hint}")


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
        light = model.vis.headlight  # the scene has no lights of its own: a brighter headlight
        light.ambient[:], light.diffuse[:], light.specular[:] = (0.35,) * 3, (0.6,) * 3, (0.2,) * 3
        self._gl: _GLContext | None = _gl_context(self.backend, self.width, self.height)
        self._mjr: Any = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * int(model.ngeom) + 10))
        self._option = mujoco.MjvOption()
        self._data = mujoco.MjData(model)
        self._object_adr = int(model.jnt_qposadr[model.joint("object_joint").id])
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
            a = self._object_adr
            # Below level 4 the goal is a position: its copy takes the object's orientation.
            quat = goal.pose.orientation if goal.level == 4 else quat_wxyz_to_xyzw(d.qpos[a + 3 : a + 7])
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], type=mujoco.mjtGeom.mjGEOM_BOX,
                                size=GOAL_SCALE * np.asarray(goal.obj.half_size, dtype=float),
                                pos=np.asarray(goal.pose.position, dtype=float), mat=quat_to_matrix(quat).reshape(9),
                                rgba=np.array(GOAL_RGBA))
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
    scene = recording_scene(spec.obj, 1.0 / fps, spec.options().scene)
    with OffscreenRenderer(scene.model, width, height) as renderer:
        rec = record_episode(spec, scene.interval, scene)
        n = write_video(render_frames(rec, renderer, camera), path, fps, fmt)
    logger.info("wrote %s: %d frames of %d x %d px, %s", path, n, len(views) * width, height, rec.result)
    return rec


def render_frame(spec: EpisodeSpec, path: str | pathlib.Path, *, width: int = 320, height: int = 240,
                 camera: Camera = "cameras") -> Recording:
    """Run ``spec`` and write its last state as a PNG to ``path`` (views as :func:`render_episode`)."""
    scene = recording_scene(spec.obj, spec.duration, spec.options().scene)
    with OffscreenRenderer(scene.model, width, height) as renderer:
        rec = record_episode(spec, scene.interval, scene)
        image = next(render_frames(rec, renderer, camera, [len(rec.times) - 1]))
    write_png(image, path)
    logger.info("wrote %s: the state at t = %.3f s, %s", path, rec.times[-1], rec.result)
    return rec
