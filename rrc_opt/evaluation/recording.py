"""Recorded episodes: an episode run on a scene that keeps its MuJoCo state at a fixed interval of simulated
time, for figures and videos (:mod:`.plots`, :mod:`.render`). Recording does not change the episode: its
numbers are those of the sweep."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import positive
from ..control.episode import EpisodeResult, plan_and_execute
from ..errors import InvalidInputError
from ..geometry import Pose
from ..model.mujoco_scene import MujocoScene, SceneOptions, quat_wxyz_to_xyzw
from ..model.objects import ObjectSpec
from ..task import Goal
from .problems import episode_problem
from .sweep import EpisodeSpec

__all__ = ["RecordingScene", "Recording", "recording_scene", "record_episode"]

Array = NDArray[np.float64]


class RecordingScene(MujocoScene):
    """A :class:`~rrc_opt.model.mujoco_scene.MujocoScene` that keeps ``data.qpos`` every ``interval`` seconds
    of simulated time, from the last :meth:`reset` on (the state after the reset included).

    Frame ``k`` is the state after step ``round(k * interval / timestep)``. Attributes: ``interval`` [s];
    :attr:`times` (m,) [s] and :attr:`qpos` (m, nq) of the kept states.
    """

    def __init__(self, model: Any, obj: ObjectSpec, interval: float) -> None:
        super().__init__(model, obj)
        self.interval = positive(interval, "interval [s]")
        self._steps = 0
        self._kept = 0
        self._kept_times: list[float] = []
        self._kept_qpos: list[Array] = []

    def _keep(self) -> None:
        self._kept_times.append(self._steps * float(self.model.opt.timestep))
        self._kept_qpos.append(np.array(self.data.qpos, dtype=float))
        self._kept += 1

    def _next_step(self) -> int:
        return int(round(self._kept * self.interval / float(self.model.opt.timestep)))

    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, object_pose: Pose | None = None) -> None:
        """:meth:`MujocoScene.reset <rrc_opt.model.mujoco_scene.MujocoScene.reset>`, then the record starts
        anew with the reset state."""
        super().reset(q, dq, object_pose)
        self._steps = self._kept = 0
        self._kept_times, self._kept_qpos = [], []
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

    def advance(self, n: int, increment: Array | None, poses: Array) -> None:
        """:meth:`MujocoScene.advance <rrc_opt.model.mujoco_scene.MujocoScene.advance>`, keeping the state
        when a kept time is reached."""
        for j in range(n):
            super().advance(1, increment, poses[j : j + 1])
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
        return np.array(self._kept_times, dtype=float)

    @property
    def qpos(self) -> Array:
        """(m, nq) kept ``data.qpos`` (MuJoCo's layout: object quaternions (w, x, y, z))."""
        return np.array(self._kept_qpos, dtype=float).reshape(-1, int(self.model.nq))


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


def recording_scene(obj: str, interval: float, options: SceneOptions | None = None) -> RecordingScene:
    """A freshly built scene of ``obj`` (:meth:`SceneOptions.build <rrc_opt.model.mujoco_scene.SceneOptions.build>`
    of ``options``, default the nominal world) that records every ``interval`` seconds."""
    base = (options or SceneOptions()).build(obj)
    return RecordingScene(base.model, base.obj, interval)


def record_episode(spec: EpisodeSpec, interval: float = 0.01, scene: RecordingScene | None = None) -> Recording:
    """Run the episode ``spec`` as the sweep runs it (:func:`~rrc_opt.evaluation.run_episode`), keeping the
    state every ``interval`` [s] of simulated time (and the start and the end). ``scene``: a
    :class:`RecordingScene` of the spec's object to run on, with its own interval (default: a new one)."""
    options = spec.options()
    sim = recording_scene(spec.obj, interval, options.scene) if scene is None else scene
    state, goal = episode_problem(spec.obj, spec.level, spec.index, spec.base_seed, spec.starts)
    result = plan_and_execute(state, goal, options=options, platform=sim)
    times, qpos = sim.times, sim.qpos
    if times[-1] < result.steps * float(sim.model.opt.timestep) - 1e-12:  # the end state as well
        times = np.append(times, result.steps * float(sim.model.opt.timestep))
        qpos = np.vstack([qpos, np.array(sim.data.qpos, dtype=float)])
    return Recording(spec, goal, result, sim, times, qpos)


# ------------------------------------------------------------------ OpenGL
