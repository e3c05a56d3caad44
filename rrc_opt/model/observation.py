"""What the loop sees of a platform: a camera model of the object's pose, joint sensors with noise, and a filter
that turns the camera's frames into the pose the loop decides on.

The TriFinger's object tracker fits a pose to each frame of its three cameras, at 10 Hz, with a confidence in
[0, 1]; the organisers' simulator shows that pose 90 steps (ms) after the frame was taken. No noise figure is
published. Teams that took policies from simulation to the real robot randomised the cube's observed pose by
±1 mm and ±0.1 rad about each axis, the joint positions by ±0.01 rad and the velocities and torques by
±0.005; the organisers warned that the cuboid's pose is noisier, that its turn about its long axis cannot be
told reliably and that its estimates flip end for end. :data:`PROFILES` holds those figures;
what no source gives (how often a frame is missed or flips, the cuboid's extra noise) is chosen and marked so.

- :class:`ObservationModel`: the parameters (a profile).
- :class:`PoseFilter`: the estimate from the frames: each frame's orientation folded onto the symmetric
  equivalent nearest the estimate (a flip end for end, or a quarter turn about the cuboid's long axis, is the
  same box), outliers held back until a second frame confirms them, frames averaged while the object rests
  and followed while it moves, a held object's slow creep in the grasp followed by a line through its
  frames, the resting object's pose put onto the floor, and a confidence.
- :class:`ObservedPlatform`: any :class:`~rrc_opt.model.platform.Platform` seen through a model: its
  :meth:`~ObservedPlatform.object_pose` is the filter's estimate (:attr:`~ObservedPlatform.observed_at`
  the capture time of the newest frame in it), its joints carry sensor noise, which the joint PD sees too.
  The reward keeps the true pose (:meth:`~ObservedPlatform.true_object_pose`).

Everything random comes from the seed given to :meth:`ObservedPlatform.reset`: the same seed gives the same
frames, noise included.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from functools import partial

import mujoco  # type: ignore[import-untyped]  # the MuJoCo bindings ship no type information
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from .._checks import as_array, as_mask, as_rng, check_fields, flag, instance, integer, number
from ..errors import InvalidInputError
from ..geometry import Pose, quat_to_matrix
from .objects import ObjectSpec
from .platform import Platform
from .trifinger import TriFinger

__all__ = ["ObservationModel", "FilterOptions", "PROFILES", "observation_model", "symmetry_rotations",
           "PoseFilter", "ObservedPlatform"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FilterOptions:
    """Options of :class:`PoseFilter`.

    Attributes:
        moving_gain: share of a frame's difference to the estimate taken while the object moves (1: the newest
            frame as it is).
        max_average: frames averaged at most while the object stays still (the gain falls as 1/n down to
            1/max_average).
        rest_position: a frame within this [m] of the estimate (and within ``rest_angle``) is taken as the
            object not having moved, and averaged in.
        rest_angle: [rad], see ``rest_position``.
        jump_position: a frame farther than this [m] from the estimate is an outlier until the next frame
            confirms it (then the estimate jumps to it).
        jump_angle: the same for the orientation [rad].
        min_confidence: frames of a lower confidence are ignored (the tracker's own threshold: 0.75).
        confidence_decay: the estimate's confidence is multiplied by this for every frame ignored or held back.
        floor_height: a resting estimate whose centre is within this [m] of a resting height, and whose tilt
            from lying on a face is below ``floor_tilt``, is put on the floor.
        floor_tilt: [rad], see ``floor_height``.
        trend_frames: while the object is held, from this many averaged frames on its position (in the
            fingertips' frame) is the least-squares line through them, evaluated at the newest frame's time,
            instead of their mean: an object creeping in the grasp (MuJoCo's soft contacts let a held cube
            sink by about 0.2 mm/s) is followed without the lag of a mean over ``max_average`` frames, which
            settles half that window behind (0: the mean always).
    """

    moving_gain: float = 0.6
    max_average: int = 50
    rest_position: float = 0.004
    rest_angle: float = 0.3
    jump_position: float = 0.02
    jump_angle: float = 0.5
    min_confidence: float = 0.75
    confidence_decay: float = 0.9
    floor_height: float = 0.005
    floor_tilt: float = 0.2
    trend_frames: int = 10

    def __post_init__(self) -> None:
        fraction = partial(number, high=1.0)
        positive = partial(number, strict=True)
        check_fields(self, "FilterOptions", moving_gain=partial(number, strict=True, high=1.0),
                     max_average=partial(integer, low=1), rest_position=positive, rest_angle=positive,
                     jump_position=positive, jump_angle=positive, min_confidence=fraction,
                     confidence_decay=fraction, floor_height=number, floor_tilt=number,
                     trend_frames=integer)


@dataclass(frozen=True)
class ObservationModel:
    """How the object's pose and the joints are observed. Noise is uniform in ± the figure given, drawn
    afresh per camera frame (pose) or per control period (joints, torques).

    Attributes:
        camera_rate: camera frames per second [Hz]; 0: the exact pose at every step (no camera, no noise on it).
        camera_delay: time [s] from a frame's capture to when its pose is seen.
        position_noise: [m] per axis, per frame.
        orientation_noise: [rad] per axis of a rotation vector applied to the true orientation, per frame.
        roll_noise: [rad] more about the object's long axis (its largest dimension), per frame.
        miss_probability: the share of frames in which the object is not found (confidence 0).
        flip_probability: the share of frames whose orientation is reported as another of the object's
            symmetric equivalents (for the cuboid: end for end, or a quarter turn about its long axis).
        joint_position_noise: [rad] per joint, in what the loop reads (drawn per control period).
        joint_velocity_noise: [rad/s] per joint, in what the loop reads (drawn per control period).
        torque_noise: [N m] per motor, added to every command.
        noise_in_pd: the platform's joint PD reads the noisy joints too, drawn afresh at every step (1 kHz,
            as the encoders are read). Off by default: the figures above are what teams put on their policies'
            inputs, not a measured encoder noise (a real TriFinger's is far smaller), and ±0.01 rad through
            the PD's 10 N m/rad is ±0.1 N m on every motor, a quarter of its torque limit.
        filter: :class:`FilterOptions` of the pose estimate.
    """

    camera_rate: float = 0.0
    camera_delay: float = 0.0
    position_noise: float = 0.0
    orientation_noise: float = 0.0
    roll_noise: float = 0.0
    miss_probability: float = 0.0
    flip_probability: float = 0.0
    joint_position_noise: float = 0.0
    joint_velocity_noise: float = 0.0
    torque_noise: float = 0.0
    noise_in_pd: bool = False
    filter: FilterOptions = field(default_factory=FilterOptions)

    def __post_init__(self) -> None:
        fraction = partial(number, high=1.0)
        check_fields(self, "ObservationModel", camera_rate=partial(number, high=1000.0), camera_delay=number,
                     position_noise=number, orientation_noise=partial(number, high=math.pi),
                     roll_noise=partial(number, high=math.pi), miss_probability=fraction,
                     flip_probability=fraction, joint_position_noise=number, joint_velocity_noise=number,
                     torque_noise=number, noise_in_pd=flag, filter=partial(instance, cls=FilterOptions))

    @property
    def exact(self) -> bool:
        """Whether the loop sees the platform as it is (no camera, no noise)."""
        return (self.camera_rate == 0.0 and self.joint_position_noise == 0.0 and self.joint_velocity_noise == 0.0
                and self.torque_noise == 0.0)



PROFILES: dict[str, ObservationModel] = {
    "exact": ObservationModel(),
    # 10 Hz and 90 ms: the tracker and the organisers' simulator; ±1 mm, ±0.1 rad and the joints: the
    # randomisation of teams that transferred to the real robot; 5 % missed frames: chosen.
    "cube": ObservationModel(camera_rate=10.0, camera_delay=0.09, position_noise=0.001, orientation_noise=0.1,
                             miss_probability=0.05, joint_position_noise=0.01, joint_velocity_noise=0.005,
                             torque_noise=0.005),
    # The cube's figures, and (chosen, no figure is published): twice the position noise, ±0.3 rad about the
    # long axis, 10 % missed frames and 5 % of frames flipped to another symmetric equivalent.
    "cuboid": ObservationModel(camera_rate=10.0, camera_delay=0.09, position_noise=0.002, orientation_noise=0.1,
                               roll_noise=0.3, miss_probability=0.1, flip_probability=0.05,
                               joint_position_noise=0.01, joint_velocity_noise=0.005, torque_noise=0.005),
}
"""Named observation profiles: ``exact`` (the simulated pose at every step), ``cube`` and ``cuboid``."""


def observation_model(value: ObservationModel | str, obj: ObjectSpec | None = None) -> ObservationModel:
    """The model ``value`` names (a key of :data:`PROFILES`, or ``"tracker"``: the profile named after ``obj``)
    or ``value`` itself."""
    if isinstance(value, ObservationModel):
        return value
    name = value
    if value == "tracker":
        if obj is None:
            raise InvalidInputError("the observation profile 'tracker' needs the object")
        name = obj.name
    if not isinstance(name, str) or name not in PROFILES:
        raise InvalidInputError(f"observation must be an ObservationModel or one of {(*PROFILES, 'tracker')}, "
                                f"got {value!r}")
    return PROFILES[name]


def symmetry_rotations(obj: ObjectSpec) -> Array:
    """(m, 3, 3) the rotations that map the object's box onto itself (24 for a cube, 8 for a square cuboid),
    the identity first."""
    size = np.asarray(obj.size, dtype=float)
    out = [np.eye(3)]
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            S = np.zeros((3, 3))
            S[np.arange(3), perm] = signs
            if np.linalg.det(S) > 0 and np.allclose(np.abs(S) @ size, size) and not np.allclose(S, np.eye(3)):
                out.append(S)
    return np.array(out)


def _rotvec(D: Array) -> Array:
    """The rotation vector (3,) of the rotation matrix ``D`` (3, 3)."""
    out: Array = Rotation.from_matrix(D).as_rotvec()
    return out


def _rotvec_matrix(v: Array) -> Array:
    """The rotation matrix (3, 3) of the rotation vector ``v`` (3,)."""
    out: Array = Rotation.from_rotvec(v).as_matrix()
    return out


def _angle(Ra: Array, Rb: Array) -> float:
    """The angle [rad] of the rotation from ``Rb`` to ``Ra``."""
    c = (float(np.trace(Ra @ Rb.T)) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, c)))


def _blend(Ra: Array, Rb: Array, t: float) -> Array:
    """The rotation ``t`` of the way from ``Ra`` to ``Rb`` (3, 3) along the geodesic."""
    return _rotvec_matrix(t * _rotvec(Rb @ Ra.T)) @ Ra


def _rotation(value: ArrayLike, name: str) -> Array:
    """``value`` as a (3, 3) rotation matrix (orthonormal to 1e-6, determinant +1)."""
    R = as_array(value, (3, 3), name)
    if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0.0):
        raise InvalidInputError(f"{name} must be a rotation matrix, got {R.tolist()}")
    return R


def _frame(value: object) -> tuple[Array, Array]:
    """``value`` as a reference frame: (origin (3,), rotation (3, 3))."""
    if not (isinstance(value, (tuple, list)) and len(value) == 2):
        raise InvalidInputError(f"frame must be a pair (origin (3,), rotation (3, 3)), got {value!r}")
    return as_array(value[0], (3,), "frame origin").copy(), _rotation(value[1], "frame rotation").copy()


def _cross(a: Array, b: Array) -> Array:
    """The cross product of two (3,) vectors (np.cross costs ten times more on one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _hand_frame(tips: Array, active: NDArray[np.bool_]) -> tuple[Array, Array]:
    """(origin (3,), rotation (3, 3)) of a frame fixed to the active fingertips (3, 3) [m]: the origin at their
    centroid, the first axis towards the first active tip; with three, the third normal to their plane; with
    two, the third as near the vertical as the first axis allows; with one, the world's axes."""
    P = tips[active]
    o = P.sum(axis=0) / len(P)
    if len(P) < 2:
        return o, np.eye(3)
    x = P[0] - o
    x /= max(math.sqrt(float(x @ x)), 1e-12)
    up = _cross(P[1] - P[0], P[2] - P[0]) if len(P) == 3 else np.array([0.0, 0.0, 1.0])
    z = up - (up @ x) * x
    n = math.sqrt(float(z @ z))
    if n < 1e-9:
        z = np.array([0.0, 1.0, 0.0]) - x[1] * x
        n = math.sqrt(float(z @ z))
    z /= n
    R = np.empty((3, 3))
    R[:, 0], R[:, 1], R[:, 2] = x, _cross(z, x), z
    return o, R


def _line_at(points: list[tuple[float, Array]], t: float) -> Array:
    """The least-squares line through ``points`` ((time [s], position (3,)) pairs) at time ``t``; their mean
    when they all have one time."""
    T = np.array([p[0] for p in points])
    P = np.array([p[1] for p in points])
    dt = T - T.mean()
    mean: Array = P.mean(axis=0)
    s = float(dt @ dt)
    if s <= 1e-12:
        return mean
    slope: Array = (dt @ (P - mean)) / s
    return mean + slope * (t - float(T.mean()))


class PoseFilter:
    """The object's pose from delayed, noisy camera frames (see the module docstring and :class:`FilterOptions`).

    The estimate is kept relative to a reference frame: the world's while the object lies free, a frame fixed
    to the fingertips while they hold it (:meth:`hold`), in which a held object does not move: its frames are
    then averaged whatever the fingers do, and the estimate follows the fingertips at once. Call :meth:`reset`
    with a first pose, then :meth:`update` with every frame in the order of capture.
    """

    def __init__(self, obj: ObjectSpec, options: FilterOptions | None = None) -> None:
        self.obj = obj
        self.options = FilterOptions() if options is None else instance(options, "options", FilterOptions)
        self.symmetries = symmetry_rotations(obj)
        self.reset(Pose([0.0, 0.0, obj.min_height]), 0.0)

    def reset(self, pose: Pose, t: float, confidence: float = 1.0) -> None:
        """Start from ``pose`` (world frame, the object free) taken at ``t`` [s]."""
        instance(pose, "pose", Pose)
        t = number(t, "t [s]", low=-math.inf)
        confidence = number(confidence, "confidence", high=1.0)
        self.frame = (np.zeros(3), np.eye(3))  # the reference frame: origin, rotation
        self.held = False
        self.position = np.array(pose.position, dtype=float)  # the estimate, in the reference frame
        self.rotation = quat_to_matrix(pose.orientation)
        self.t = float(t)  # capture time of the newest frame in the estimate
        self.confidence = float(confidence)
        self.n_rest = 1  # frames averaged since the estimate last moved
        self._pending: tuple[Array, Array] | None = None  # an outlier waiting for confirmation
        self._window: list[tuple[float, Array]] = [(self.t, self.position)]  # (time, position) since then

    @property
    def pose(self) -> Pose:
        """The estimate in the world frame."""
        p, R = self.world()
        wxyz = np.empty(4)
        mujoco.mju_mat2Quat(wxyz, R.ravel())  # unit, as scipy's; a few us instead of tens
        return Pose.unchecked(p, np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]]))

    def world(self, frame: tuple[Array, Array] | None = None) -> tuple[Array, Array]:
        """The estimate in the world frame (position (3,), rotation (3, 3)), with the reference frame at
        ``frame`` (default: where it was last set)."""
        o, F = self.frame if frame is None else frame
        return o + F @ self.position, F @ self.rotation

    def set_frame(self, frame: tuple[Array, Array], held: bool) -> None:
        """Move the reference frame to ``frame`` (origin (3,), rotation (3, 3)) with the estimate where it is in
        the world; ``held``: whether the frame is the fingertips' (a frame of the world otherwise)."""
        p, R = self.world()
        o, F = _frame(frame)
        self.frame = (o, F)
        self.position, self.rotation = F.T @ (p - o), F.T @ R
        if held != self.held:
            self.n_rest = 1
            self._pending = None
        self.held = held
        self._window = [(self.t, self.position)]

    def fold(self, R: Array) -> Array:
        """The symmetric equivalent of the orientation ``R`` (3, 3) nearest the estimate's (same frame)."""
        best, best_angle = R, math.inf
        for S in self.symmetries:
            C = R @ S
            a = _angle(C, self.rotation)
            if a < best_angle:
                best, best_angle = C, a
        return best

    def update(self, position: ArrayLike, rotation: ArrayLike, t: float, confidence: float,
               frame: tuple[Array, Array] | None = None) -> None:
        """Take in a frame: position (3,) [m] and orientation ``rotation`` (3, 3) in the world, captured at
        ``t`` [s] with the reference frame at ``frame`` (default: where it is now), with the tracker's
        ``confidence``."""
        self.update_unchecked(as_array(position, (3,), "position"), _rotation(rotation, "rotation"),
                              number(t, "t [s]", low=-math.inf), number(confidence, "confidence", high=1.0),
                              None if frame is None else _frame(frame))

    def update_unchecked(self, position: Array, rotation: Array, t: float, confidence: float,
                         frame: tuple[Array, Array] | None = None) -> None:
        """:meth:`update` of checked arguments (float64 arrays, a rotation matrix, a confidence in [0, 1])."""
        o = self.options
        org, F = self.frame if frame is None else frame
        if confidence < o.min_confidence:
            self.confidence *= o.confidence_decay
            return
        p = F.T @ (position - org)
        R = self.fold(F.T @ rotation)
        dp, da = float(np.linalg.norm(p - self.position)), _angle(R, self.rotation)
        if dp > o.jump_position or da > o.jump_angle:
            pending = self._pending
            if pending is None or (float(np.linalg.norm(p - pending[0])) > o.jump_position
                                   or _angle(R, pending[1]) > o.jump_angle):
                self._pending = (p, R)  # held back until a second frame agrees
                self.confidence *= o.confidence_decay
                return
            gain, self.n_rest = 1.0, 1  # confirmed: the object did move
        elif dp <= o.rest_position and da <= o.rest_angle:  # consistent with a still estimate: average
            self.n_rest = min(self.n_rest + 1, o.max_average)
            gain = 1.0 / self.n_rest
        else:
            gain, self.n_rest = o.moving_gain, 1
        self._pending = None
        if self.n_rest == 1:
            self._window = []
        elif len(self._window) >= o.max_average:
            del self._window[0]
        self._window.append((float(t), p))
        if self.held and 0 < o.trend_frames <= len(self._window):
            self.position = _line_at(self._window, float(t))
        else:
            self.position = self.position + gain * (p - self.position)
            if self.n_rest == 1:
                self._window[-1] = (float(t), self.position)
        self.rotation = _blend(self.rotation, R, gain)
        self.t = float(t)
        self.confidence = float(confidence)
        if self.n_rest > 1 and not self.held:
            self._onto_floor()

    def _onto_floor(self) -> None:
        """A free, still estimate near a resting height and nearly lying on a face: put it there exactly."""
        o = self.options
        R = self.rotation
        k = int(np.argmax(np.abs(R[2])))  # the object axis nearest the vertical
        axis = R[:, k] * np.sign(R[2, k])
        tilt = math.acos(min(1.0, abs(float(R[2, k]))))
        height = float(self.obj.size[k]) / 2.0
        if tilt > o.floor_tilt or abs(self.position[2] - height) > o.floor_height:
            return
        c = np.cross(axis, [0.0, 0.0, 1.0])  # the turn that makes that axis vertical
        s = float(np.linalg.norm(c))
        if s > 1e-12:
            self.rotation = _rotvec_matrix(c / s * math.asin(min(1.0, s))) @ R
        self.position[2] = height


class ObservedPlatform:
    """A :class:`~rrc_opt.model.platform.Platform` seen through an :class:`ObservationModel` (see the module
    docstring). It is a platform itself; ``inner`` is the one it wraps.

    Args:
        inner: the platform.
        model: the observation model or a profile name (see :func:`observation_model`).
        seed: the seed of the noise; :meth:`reset` starts the noise over from it (or from the seed given there).

    Attributes:
        blackouts: ``(start, end)`` times [s]: no frame is taken between them (the cameras blocked).
    """

    def __init__(self, inner: Platform, model: ObservationModel | str, seed: object = 0) -> None:
        if not isinstance(inner, Platform):
            raise InvalidInputError(f"inner must be a Platform, got {type(inner).__name__}")
        self.inner = inner
        self.obj: ObjectSpec = inner.obj
        self.model = observation_model(model, inner.obj)
        self.seed = seed
        self.filter = PoseFilter(inner.obj, self.model.filter)
        m = self.model
        dt = float(inner.timestep)
        self._period = max(1, int(round(1.0 / (m.camera_rate * dt)))) if m.camera_rate > 0 else 0
        self._delay = int(round(m.camera_delay / dt))
        self._long = int(np.argmax(inner.obj.size))
        self._robot: TriFinger | None = None
        self.blackouts: list[tuple[float, float]] = []  # (start, end) [s]: no camera frame is taken
        self._noisy_joints = bool(m.noise_in_pd and (m.joint_position_noise or m.joint_velocity_noise))
        self.reset_noise(seed)

    def reset_noise(self, seed: object) -> None:
        """Start the noise over from ``seed`` and forget the frames in flight."""
        self._rng = as_rng(seed)
        self._frames: list[tuple[int, Array, Array, float, tuple[Array, Array]]] = []
        self._step = 0
        self._active: NDArray[np.bool_] | None = None  # the fingertips holding the object (None: free)
        self._velocity = np.zeros(6)
        self._command = np.zeros(9)
        self._sample_joint_noise()

    # ------------------------------------------------------------------ the platform's own
    @property
    def timestep(self) -> float:
        return float(self.inner.timestep)

    @property
    def pd_gains(self) -> tuple[float, float]:
        return self.inner.pd_gains

    def set_pd_gains(self, kp: float, kd: float) -> None:
        self.inner.set_pd_gains(kp, kd)

    def true_object_pose(self) -> Pose:
        return self.inner.true_object_pose()

    def fingertip_positions(self) -> Array:
        """(3, 3) the true fingertip positions [m] (the loop computes its own from the measured joints)."""
        return self.inner.fingertip_positions()

    # ------------------------------------------------------------------ reset and stepping
    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, object_pose: Pose | None = None,
              seed: object = None) -> None:
        """Reset the platform (see :meth:`Platform.reset`) and the observation: the noise starts over from
        ``seed`` (None: the seed given when built), the estimate from the object's pose (at rest)."""
        self.inner.reset(q, dq, object_pose)
        self.reset_noise(self.seed if seed is None else seed)
        self.filter.reset(self.inner.true_object_pose(), 0.0)

    def grasped(self, active: ArrayLike | None) -> None:
        """The fingertips ``active`` (3,) bool hold the object from now on (None: none does): the estimate is
        kept in a frame fixed to them (see :class:`PoseFilter`), and the frames in flight are dropped (they
        were taken in the other frame)."""
        mask = None if active is None else as_mask(active, 3, "active")
        if mask is not None and not mask.any():
            mask = None
        self._active = mask
        self._frames.clear()
        self.filter.set_frame(self._reference(), held=mask is not None)

    def _reference(self) -> tuple[Array, Array]:
        """The estimate's reference frame now: the held fingertips' frame, or the world's."""
        if self._active is None:
            return np.zeros(3), np.eye(3)
        if self._robot is None:
            self._robot = TriFinger.load()
        tips = self._robot.fingertip_positions(self.joint_positions())
        return _hand_frame(tips, self._active)

    def advance(self, n: int, increment: NDArray[np.float64] | None, poses: NDArray[np.float64]) -> None:
        """``n`` steps of the platform (see :meth:`Platform.advance`), the camera's frames taken at their steps
        and given to the filter when their delay is over. With ``noise_in_pd``, one step at a time: the
        sensors' noise is drawn afresh for every step (1 kHz, as the encoders are read) and the joint PD
        responds to it; the loop reads the last step's."""
        before = self.filter.world() if self._period else None
        if self._noisy_joints:
            u = self._command
            for j in range(n):
                if j:
                    self._sample_joint_noise()
                    if increment is not None:
                        u = u + increment
                self._send(u)
                self.inner.advance(1, None, poses[j:])
            if increment is not None:
                self._command = u + increment
            self._sample_joint_noise()  # what the loop reads now and the next step's
        else:
            self.inner.advance(n, increment, poses)
        s0 = self._step
        self._step = s1 = s0 + n
        if not self._period:
            return
        frame = self._reference()
        first = -(-(s0 + 1) // self._period) * self._period
        for s in range(first, s1 + 1, self._period):
            row = poses[s - s0 - 1]
            self._capture(s, row[:3], row[3:7], frame)
        if self._active is not None:
            self.filter.frame = frame  # a held object moves with the fingertips
        frames, dt = self._frames, self.timestep
        while frames and frames[0][0] + self._delay <= s1:
            step, p, R, c, f = frames.pop(0)
            self.filter.update_unchecked(p, R, step * dt, c, f)
        after = self.filter.world()
        assert before is not None  # a camera: set above
        D = after[1] @ before[1].T  # a small turn: its rotation vector is the skew part of D
        v = np.array([*(after[0] - before[0]), (D[2, 1] - D[1, 2]) / 2, (D[0, 2] - D[2, 0]) / 2,
                      (D[1, 0] - D[0, 1]) / 2]) / (n * dt)
        self._velocity += 0.2 * (v - self._velocity)  # low-passed: the estimate moves in steps

    def _capture(self, step: int, position: Array, wxyz: Array, frame: tuple[Array, Array]) -> None:
        """A camera frame of the true pose (position, quaternion w, x, y, z) after ``step``."""
        m, rng = self.model, self._rng
        t = step * self.timestep
        if rng.random() < m.miss_probability or any(a <= t < b for a, b in self.blackouts):
            self._frames.append((step, np.zeros(3), np.eye(3), 0.0, frame))
            return
        R = quat_to_matrix(np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]]))
        noise = rng.uniform(-m.orientation_noise, m.orientation_noise, 3)
        roll = rng.uniform(-m.roll_noise, m.roll_noise)
        R = _rotvec_matrix(noise) @ R @ _rotvec_matrix(roll * np.eye(3)[self._long])
        if rng.random() < m.flip_probability:
            S = self.filter.symmetries
            R = R @ S[1 + int(rng.integers(len(S) - 1))]
        p = np.asarray(position, dtype=float) + rng.uniform(-m.position_noise, m.position_noise, 3)
        self._frames.append((step, p, R, 1.0, frame))

    def _sample_joint_noise(self) -> None:
        m, rng = self.model, self._rng
        self._noise_q = rng.uniform(-m.joint_position_noise, m.joint_position_noise, 9)
        self._noise_dq = rng.uniform(-m.joint_velocity_noise, m.joint_velocity_noise, 9)

    # ------------------------------------------------------------------ what the loop sees
    def joint_positions(self) -> Array:
        return self.inner.joint_positions() + self._noise_q

    def joint_velocities(self) -> Array:
        return self.inner.joint_velocities() + self._noise_dq

    def set_torques_unchecked(self, tau: Array) -> None:
        """The command ``tau`` (9,) [N m] (see :meth:`Platform.set_torques_unchecked`), with the torque noise
        (and the PD's response to the sensors' noise, with ``noise_in_pd``)."""
        self._command = np.array(tau, dtype=float)
        self._send(self._command)

    def _send(self, u: Array) -> None:
        """Send the command ``u`` (9,) with the torque noise (and the PD's response to this step's sensor noise
        where the PD reads it)."""
        m = self.model
        out = u
        if self._noisy_joints:
            kp, kd = self.inner.pd_gains
            out = u - kp * self._noise_q - kd * self._noise_dq
        if m.torque_noise:
            out = out + self._rng.uniform(-m.torque_noise, m.torque_noise, 9)
        self.inner.set_torques_unchecked(out)

    def object_pose(self) -> Pose:
        """The filter's estimate (the inner platform's pose where the model has no camera)."""
        return self.filter.pose if self._period else self.inner.object_pose()

    @property
    def observed_at(self) -> float:
        """When the pose :meth:`object_pose` returns holds [s]: while the fingertips hold the object, now (the
        estimate follows them); otherwise the capture time of the newest frame in it."""
        if not self._period:
            return self.inner.observed_at
        return self._step * self.timestep if self.filter.held else self.filter.t

    @property
    def pose_confidence(self) -> float:
        """The estimate's confidence in [0, 1] (1 where the model has no camera)."""
        return self.filter.confidence if self._period else 1.0

    def object_velocity(self) -> Array:
        """(6,) the object's velocity from the estimate (low-passed): linear [m/s] (world), angular [rad/s]
        (object frame, as MuJoCo gives it)."""
        if not self._period:
            return self.inner.object_velocity()
        v = self._velocity.copy()
        v[3:] = self.filter.world()[1].T @ v[3:]
        return v
