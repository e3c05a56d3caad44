"""Videos and frames of an episode: the recorder keeps the states without changing the episode, the views sit
where they are placed, frames show the scene, the goal and the object's motion, the files read back, and a
missing OpenGL library is a typed error that names the package."""

import ctypes.util
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from rrc_opt import InvalidInputError
from rrc_opt.cli import main
from rrc_opt.evaluation import EpisodeSpec, run_episode
from rrc_opt.evaluation import render as render_module
from rrc_opt.evaluation.recording import record_episode
from rrc_opt.evaluation.render import (
    PLATFORM_CAMERAS,
    MissingDependencyError,
    OffscreenRenderer,
    View,
    check_gl,
    gl_backend,
    platform_views,
    render_frames,
    write_png,
    write_video,
)

# The cube is carried from (-0.098, 0.048) to the centre from about t = 1.8 s on.
SPEC = EpisodeSpec("cube", 2, 0, duration=3.0)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def recording():
    return record_episode(SPEC, interval=0.1)


@pytest.fixture(scope="module")
def renderer(recording):
    with OffscreenRenderer(recording.scene.model, 96, 72) as r:
        yield r


def _green(img):
    """Pixels where green clearly dominates (the goal's translucent copy)."""
    i = img.astype(int)
    return int(np.sum((i[..., 1] > i[..., 0] + 30) & (i[..., 1] > i[..., 2] + 30)))


def test_recording_keeps_the_states_at_the_interval_without_changing_the_episode(recording):
    assert np.allclose(recording.times, np.arange(31) * 0.1)
    assert recording.qpos.shape == (31, recording.scene.model.nq)
    row = run_episode(SPEC)  # the sweep's own run on its own scene
    assert recording.result.reward == row["reward"] and recording.result.final_cost == row["final_cost"]
    assert recording.result.steps == row["steps"] == 3000
    end = recording.result.final_pose
    assert np.array_equal(recording.object_positions[-1], end.position)
    assert np.allclose(np.abs(recording.object_orientations[-1] @ end.orientation), 1.0)
    assert np.allclose(np.linalg.norm(recording.object_orientations, axis=1), 1.0)
    start = recording.object_positions[0]
    assert np.allclose(start, [-0.0982, 0.0483, 0.0325], atol=5e-4)
    assert np.linalg.norm(end.position[:2] - start[:2]) > 0.03  # carried towards the centre


def test_views_sit_at_the_platform_camera_positions_and_look_at_the_target():
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='.01'/></worldbody></mujoco>")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    scene = mujoco.MjvScene(model, maxgeom=10)
    views = platform_views()
    assert len(views) == 3
    for view, position in zip(views, PLATFORM_CAMERAS.values()):
        mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, view.camera(), mujoco.mjtCatBit.mjCAT_ALL,
                               scene)
        eye = (scene.camera[0].pos + scene.camera[1].pos) / 2  # MuJoCo's own camera placement
        assert np.allclose(eye, position, atol=1e-6)
        forward = scene.camera[0].forward
        to_target = np.array(view.target) - eye
        assert np.allclose(forward, to_target / np.linalg.norm(to_target), atol=1e-6)
        assert 0.45 < view.distance < 0.6 and -60 < view.elevation < -40
    with pytest.raises(InvalidInputError):
        View.looking_from((0.0, 0.0, 0.03))


def test_frames_show_the_scene_the_goal_and_the_moving_object(recording, renderer):
    first, last = render_frames(recording, renderer, "cameras", [0, len(recording.times) - 1])
    assert first.shape == last.shape == (72, 3 * 96, 3) and first.dtype == np.uint8
    for img in (first, last):
        assert img.std() > 10 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # not blank
    assert np.abs(first.astype(int) - last.astype(int)).mean() > 1.0
    q0 = recording.qpos[0]
    view = platform_views()[1]
    plain = renderer.render(q0, view)
    with_goal = renderer.render(q0, view, recording.goal)
    assert _green(with_goal) > 20 and _green(plain) < 5  # the goal's copy is drawn, and only with a goal
    moved = q0.copy()
    a = recording.scene.object_qpos_address
    moved[a : a + 7] = recording.qpos[-1, a : a + 7]  # the object alone where it ends
    assert np.abs(renderer.render(moved, view).astype(int) - plain.astype(int)).mean() > 0.5
    free = next(render_frames(recording, renderer, "free", [0]))
    assert free.shape == (72, 96, 3) and free.std() > 10
    with pytest.raises(InvalidInputError):
        next(render_frames(recording, renderer, "top", [0]))


def test_video_and_image_files_read_back(recording, renderer, tmp_path):
    import imageio.v2 as imageio
    from PIL import Image

    frames = list(render_frames(recording, renderer, "cameras", range(0, 31, 5)))
    mp4 = tmp_path / "clip.mp4"
    assert write_video(frames, mp4, fps=10.0) == 7
    with imageio.get_reader(mp4) as reader:
        back = [f for f in reader]  # not list(reader): a stream's len() is inf
    assert len(back) == 7 and back[0].shape == (72, 288, 3)
    assert back[0].std() > 10 and np.abs(back[0].astype(int) - back[-1].astype(int)).mean() > 1.0
    assert np.abs(back[0].astype(int) - frames[0].astype(int)).mean() < 8  # lossy, but the same picture
    gif = tmp_path / "clip.gif"
    assert write_video(frames, gif, fps=10.0, fmt="gif") == 7
    with Image.open(gif) as im:
        assert im.size == (288, 72) and im.n_frames >= 2
    png = write_png(frames[-1], tmp_path / "frame.png")
    assert png.read_bytes()[:8] == PNG_MAGIC
    with Image.open(png) as im:
        assert np.array_equal(np.asarray(im.convert("RGB")), frames[-1])
    with pytest.raises(InvalidInputError):
        write_video(frames, tmp_path / "clip.webm", fps=10.0, fmt="webm")
    with pytest.raises(InvalidInputError):
        write_video([], tmp_path / "empty.gif", fps=10.0, fmt="gif")
    with pytest.raises(InvalidInputError):
        write_video(frames, tmp_path / "slow.mp4", fps=0.0)


def test_render_command_writes_a_clip_and_a_frame(tmp_path, capsys):
    short = ["--object", "cube", "--level", "2", "--duration", "0.6", "--width", "48", "--height", "36"]
    clip = tmp_path / "clip.mp4"
    assert main(["render", *short, "--fps", "5", "--out", str(clip)]) == 0
    assert clip.stat().st_size > 1000 and "4 frames" in capsys.readouterr().out
    frame = tmp_path / "frame.png"
    assert main(["render", *short, "--camera", "free", "--frame", str(frame)]) == 0
    assert frame.read_bytes()[:8] == PNG_MAGIC
    assert main(["render", "--variant", "no_such_variant", "--frame", str(frame)]) == 2
    assert main(["render", "--set", "plan.mode=sideways", "--frame", str(frame)]) == 2
    assert main(["render", *short, "--width", "8", "--frame", str(frame)]) == 2


def test_backend_is_the_users_or_egl(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    assert gl_backend() == "egl" and os.environ["MUJOCO_GL"] == "egl"
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert gl_backend() == "osmesa"
    monkeypatch.setenv("MUJOCO_GL", "directx")
    with pytest.raises(InvalidInputError, match="MUJOCO_GL"):
        gl_backend()


def test_a_missing_library_is_a_typed_error_naming_the_package(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    with pytest.raises(MissingDependencyError, match="libegl-mesa0"):
        check_gl("egl")
    with pytest.raises(MissingDependencyError, match="libosmesa6"):
        check_gl("osmesa")
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert main(["render", "--duration", "0.5", "--frame", str(tmp_path / "f.png")]) == 2
    err = capsys.readouterr().err
    assert "apt-get install libosmesa6" in err and "Traceback" not in err
    assert not (tmp_path / "f.png").exists()
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(MissingDependencyError, match="display"):
        check_gl("glfw")
    assert issubclass(render_module.MissingDependencyError, RuntimeError)


def test_egl_without_a_driver_fails_with_the_package_names(tmp_path):
    """EGL's dispatch library finds no vendor driver (as without libegl-mesa0): the command says what to
    install, without a traceback."""
    env = {**os.environ, "MUJOCO_GL": "egl", "__EGL_VENDOR_LIBRARY_FILENAMES": str(tmp_path / "none.json")}
    env.pop("PYOPENGL_PLATFORM", None)
    proc = subprocess.run([sys.executable, "-m", "rrc_opt", "render", "--duration", "0.5", "--frame",
                           str(tmp_path / "f.png")], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "libegl-mesa0" in proc.stderr and "Traceback" not in proc.stderr
