"""Perturbed worlds for robustness runs: physics randomised per episode, and faults injected at given times.

- :class:`Randomisation`: ranges of the object's mass, friction and size, the motors' torque gain and the
  joints' damping; :meth:`Randomisation.sample` draws one world from a seed and :func:`apply_physics` sets it
  on a :class:`~rrc_opt.model.mujoco_scene.MujocoScene` (``apply_physics(scene, None)`` restores the nominal).
  The mass and friction ranges are those of teams that transferred policies from simulation to the real
  TriFinger (±25 %, ×0.7-1.3); the others are chosen (no source gives them) and marked so.
- :class:`Fault` and :class:`FaultyPlatform`: a MuJoCo scene to which things happen: the object knocked (its
  velocity changed at once), pushed down out of the grasp (a drop), a finger blocked (its joints held where
  they are, as by an obstacle); a camera blackout is a fault of the observation
  (:class:`~rrc_opt.model.observation.ObservedPlatform` honours it). The planner and the controller keep the
  nominal models and are not told.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_rng, check_fields, choice, integer, number
from ..errors import InvalidInputError
from ..geometry import Pose, quat_to_matrix
from .mujoco_scene import MujocoScene

__all__ = ["Randomisation", "apply_physics", "Fault", "FAULT_KINDS", "FaultyPlatform"]

Array = NDArray[np.float64]


def _range(value: object, name: str) -> tuple[float, float]:
    """A (low, high) pair of finite numbers with low <= high."""
    if not (isinstance(value, (tuple, list)) and len(value) == 2):
        raise InvalidInputError(f"{name} must be a (low, high) pair, got {value!r}")
    low, high = (number(v, name, low=-np.inf) for v in value)
    if low > high:
        raise InvalidInputError(f"{name} must have low <= high, got {value!r}")
    return low, high


@dataclass(frozen=True)
class Randomisation:
    """Ranges of a randomised world, each a (low, high) of a uniform draw per episode.

    Attributes:
        mass: scale of the object's mass and inertia (teams' ±25 %).
        friction: scale of the object's friction coefficient (teams' ×0.7-1.3).
        size: change of each edge length of the object [m] (chosen: ±0.5 mm, a machined part's tolerance).
        torque_gain: scale of every motor's torque, its limit included (chosen: ±10 %): the torque applied is
            this times the one commanded (:meth:`~rrc_opt.model.mujoco_scene.MujocoScene.set_torque_gain`).
        joint_damping: scale of the joints' viscous damping (chosen: ×0.5-2).
    """

    mass: tuple[float, float] = (0.75, 1.25)
    friction: tuple[float, float] = (0.7, 1.3)
    size: tuple[float, float] = (-0.0005, 0.0005)
    torque_gain: tuple[float, float] = (0.9, 1.1)
    joint_damping: tuple[float, float] = (0.5, 2.0)

    def __post_init__(self) -> None:
        check_fields(self, "Randomisation", **dict.fromkeys(
            ("mass", "friction", "size", "torque_gain", "joint_damping"), _range))
        for name in ("mass", "friction", "torque_gain", "joint_damping"):
            if getattr(self, name)[0] <= 0.0:
                raise InvalidInputError(f"Randomisation.{name} must be a range of positive scales, got "
                                        f"{getattr(self, name)!r}")

    def sample(self, seed: object) -> dict[str, float]:
        """One world: a value from each range (keys the field names), drawn from ``seed``."""
        rng = as_rng(seed)
        return {name: float(rng.uniform(*getattr(self, name)))
                for name in ("mass", "friction", "size", "torque_gain", "joint_damping")}


def apply_physics(scene: MujocoScene, world: dict[str, float] | None) -> None:
    """Set the world ``world`` (:meth:`Randomisation.sample`'s values) on ``scene``, relative to the values it
    was built with; None restores those."""
    if not isinstance(scene, MujocoScene):
        raise InvalidInputError(f"randomised physics needs a MujocoScene, got {type(scene).__name__}")
    m = scene.model
    nominal: dict[str, Any] | None = getattr(scene, "_nominal_physics", None)
    body, geom = m.body("object").id, m.geom("object").id
    if nominal is None:
        nominal = {"mass": float(m.body_mass[body]), "inertia": m.body_inertia[body].copy(),
                   "friction": m.geom_friction[:, 0].copy(), "size": m.geom_size[geom].copy(),
                   "rbound": float(m.geom_rbound[geom]), "torque_gain": scene.torque_gain,
                   "damping": m.dof_damping.copy()}
        scene._nominal_physics = nominal  # type: ignore[attr-defined]
    w = {"mass": 1.0, "friction": 1.0, "size": 0.0, "torque_gain": 1.0, "joint_damping": 1.0}
    if world is not None:
        w.update(world)
    m.body_mass[body] = nominal["mass"] * w["mass"]
    m.body_inertia[body] = nominal["inertia"] * w["mass"]
    prior = m.geom_priority >= 1  # the geoms whose friction the object's contacts use
    m.geom_friction[:, 0] = np.where(prior, nominal["friction"] * w["friction"], nominal["friction"])
    m.geom_size[geom] = nominal["size"] + w["size"] / 2.0
    m.geom_rbound[geom] = nominal["rbound"] if w["size"] == 0.0 else float(np.linalg.norm(m.geom_size[geom]))
    scene.set_torque_gain(nominal["torque_gain"] * w["torque_gain"])
    fingers = np.zeros(m.nv, dtype=bool)
    fingers[scene.qvel_adr] = True
    m.dof_damping[:] = np.where(fingers, nominal["damping"] * w["joint_damping"], nominal["damping"])


FaultKind = Literal["knock", "drop", "block", "blackout"]
FAULT_KINDS: tuple[FaultKind, ...] = ("knock", "drop", "block", "blackout")


@dataclass(frozen=True)
class Fault:
    """Something that happens to an episode.

    Attributes:
        kind: ``"knock"`` (the object's velocity changed by ``size`` [m/s] horizontally, towards the arena's
            centre's opposite side, and ``10 size`` [rad/s] about the vertical), ``"drop"`` (the object pushed
            down at ``size`` [m/s]), ``"block"`` (finger ``finger``'s joints held where they are for
            ``duration`` [s]) or ``"blackout"`` (no camera frame for ``duration`` [s]; needs a camera
            observation model).
        time: when it happens [s from the episode's start].
        duration: how long (block, blackout) [s].
        size: the velocity change of a knock or a drop [m/s].
        finger: the blocked finger (0, 1, 2).
    """

    kind: FaultKind
    time: float
    duration: float = 1.0
    size: float = 0.3
    finger: int = 0

    def __post_init__(self) -> None:
        check_fields(self, "Fault", kind=partial(choice, choices=FAULT_KINDS), time=number, duration=number,
                     size=number, finger=partial(integer, high=2))

    @classmethod
    def of(cls, value: object) -> Fault:
        """A fault from a :class:`Fault` or a mapping of its fields (as in JSON overrides)."""
        if isinstance(value, Fault):
            return value
        if isinstance(value, dict):
            try:
                return cls(**value)
            except TypeError as exc:
                raise InvalidInputError(f"a fault must have the fields of Fault, got {value!r}: {exc}") from None
        raise InvalidInputError(f"a fault must be a Fault or a mapping of its fields, got {value!r}")


class FaultyPlatform:
    """A :class:`~rrc_opt.model.mujoco_scene.MujocoScene` to which the faults ``faults`` happen (blackouts
    aside: they belong to the camera). Otherwise it is the scene: every other attribute is the scene's."""

    def __init__(self, scene: MujocoScene, faults: tuple[Fault, ...]) -> None:
        if not isinstance(scene, MujocoScene):
            raise InvalidInputError(f"faults need a MujocoScene, got {type(scene).__name__}")
        self.inner = scene
        self.obj = scene.obj
        self.faults = tuple(Fault.of(f) for f in faults)
        self._step = 0
        self._held: dict[int, tuple[Array, int]] = {}  # finger -> (joint positions held, end step)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, object_pose: Pose | None = None) -> None:
        self.inner.reset(q, dq, object_pose)
        self._step = 0
        self._held.clear()

    def advance(self, n: int, increment: Array | None, poses: Array) -> None:
        """``n`` steps of the scene, the faults due in them applied at their step (one step at a time while a
        finger is blocked)."""
        dt = self.inner.timestep
        due = [f for f in self.faults if f.kind != "blackout" and self._step < round(f.time / dt) <= self._step + n]
        if not due and not self._held:
            self.inner.advance(n, increment, poses)
            self._step += n
            return
        d, inner = self.inner.data, self.inner
        for j in range(n):
            inner.advance(1, None, poses[j:])
            if increment is not None:
                inner.set_torques_unchecked(inner.data.ctrl[inner.actuator_ids] + increment)
            self._step += 1
            for f in due:
                if round(f.time / dt) == self._step:
                    self._apply(f)
            for finger, (q, end) in list(self._held.items()):
                idx = inner.qpos_adr[3 * finger : 3 * finger + 3]
                d.qpos[idx] = q
                d.qvel[inner.qvel_adr[3 * finger : 3 * finger + 3]] = 0.0
                if self._step >= end:
                    del self._held[finger]

    def _apply(self, fault: Fault) -> None:
        inner, d = self.inner, self.inner.data
        v = inner._obj_vadr
        if fault.kind == "knock":
            p = d.qpos[inner._obj_qadr : inner._obj_qadr + 2]
            away = p / max(float(np.linalg.norm(p)), 1e-9) if np.linalg.norm(p) > 1e-6 else np.array([1.0, 0.0])
            d.qvel[v : v + 2] += fault.size * away
            a = inner._obj_qadr
            R = quat_to_matrix(np.r_[d.qpos[a + 4 : a + 7], d.qpos[a + 3]])
            d.qvel[v + 3 : v + 6] += R.T @ [0.0, 0.0, 10.0 * fault.size]  # MuJoCo: angular in the object frame
        elif fault.kind == "drop":
            d.qvel[v + 2] -= fault.size
        elif fault.kind == "block":
            idx = inner.qpos_adr[3 * fault.finger : 3 * fault.finger + 3]
            self._held[fault.finger] = (d.qpos[idx].copy(), self._step + int(round(fault.duration / inner.timestep)))
