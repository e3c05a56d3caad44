"""Pushes: one fingertip slides a resting object over the floor, out of a place where it cannot be grasped.

Near the arena's rim, in front of a finger's base, an object may lie where only that finger reaches it: no
grasp (two or three fingertips) exists there, and planning returns ``no_feasible_grasp`` however often it is
asked. Such places are small (a few centimetres inwards or along the rim, grasps exist again), and a push
moves the object out of one. The pushing fingertip comes down behind the object (on its side away from the
push), ``clearance`` from it, at the height of the object's centre (at least a little above the tip's
radius), and moves in a straight horizontal line; the other fingers wait at their home joints. A cuboid
standing on an end is 8 cm tall: behind it at that height, the pushing finger's lower link would pass through
it; where no push at the centre's height passes the checks, such an object is pushed again near its top,
which topples it: 1 cm below its top, a push of a seventh of its weight tips it about its far edge (2 cm
base), while sliding it over the floor (friction 0.5) takes half its weight. A push
towards the target (the arena's centre) goes until the object's centre would lie ``target_radius`` from
it; one beside it (the finger that reaches the object comes from beyond the wall and cannot get behind it
there) slides the object as near the target as its line comes, at least ``side_distance``. A push is checked
before it is used:

- reach: closed-form IK of the pushing finger every ``step`` along the line, each within the joint limits and
  no more than ``max_joint_step`` from the previous (no flip between IK branches mid-push);
- collisions (:class:`~rrc_opt.model.collision.CollisionModel`: links, other fingers, floor and wall): the
  fingers on the way from their home joints to the start, with the object where it lies (the tip must not
  touch it), and along the line with the object where the push carries it (the pushing tip may touch it);
- the object's corners inside the arena at the push's end.

Directions (``angles`` about the line from the object to the target) are tried nearest end first, fingers in
the order of their distance to the start point. The push is quasi-static at ``speed``: the object is pushed at
one point and may turn on the way, which does not matter here; the loop plans a grasp again afterwards.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, check_fields, instance, integer, number
from ..clock import Clock, WorkClock
from ..errors import InvalidInputError
from ..geometry import Pose
from ..model.collision import CollisionModel
from ..model.trifinger import IKResult, TriFinger
from ..workspace import START_SINK_TOLERANCE, workspace_violation

__all__ = ["PushOptions", "Push", "plan_push", "back_off"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]


def _angles(value: object, name: str) -> tuple[float, ...]:
    if not isinstance(value, (tuple, list)) or not value:
        raise InvalidInputError(f"{name} must be a non-empty sequence of angles [rad], got {value!r}")
    return tuple(number(v, name, low=-math.pi, high=math.pi) for v in value)


def _fractions(value: object, name: str) -> tuple[float, ...]:
    if not isinstance(value, (tuple, list)):
        raise InvalidInputError(f"{name} must be a sequence of fractions in [0, 1], got {value!r}")
    return tuple(number(v, name, low=0.0, high=1.0) for v in value)


@dataclass(frozen=True)
class PushOptions:
    """Options of :func:`plan_push` and of the episode loop's pushes.

    Attributes:
        target_radius: no push ends with the object's centre nearer than this [m] to the target.
        min_distance: no push is planned for an object within ``target_radius`` plus this [m] of the target.
        max_distance: the longest push [m]; a longer way is pushed in several pushes.
        clearance: the gap [m] between the tip's surface and the object before the push.
        lift: the tip comes down onto its start point from this high above it [m].
        step: IK and collision checks every this much [m] along the push.
        max_joint_step: largest change [rad] of any joint between two checks (a jump between IK branches).
        side_distance: the least push [m] (see the module docstring).
        speed: the tip's speed along the push [m/s]. The default is measured: against 0.05, the 7 of the
            cuboid's 80 episodes at levels 1-4 (20 seeds each) that push gain 0.08-3.5k each, the rest and the
            cube's repeat to the bit; starts anywhere gave the same share within 0.05 of the goal (README).
        angles: directions tried [rad], about the vertical, relative to the line from the object to the target.
        max_pushes: pushes per episode at most (0: none).
        top_offset: [m] where no push at the height of the object's centre passes its checks, an object whose
            top lies more than twice this above that height (a standing cuboid; the cube) is pushed again this
            much below its top: there the finger's links pass above the object, and a standing cuboid
            topples over.
        offsets: where no push through the centre passes its checks, pushes through points off it along the
            object's longest horizontal axis are tried, at these fractions of its half length on either side
            (the pushing tip meets a face nearer an end: the object turns as it goes).
    """

    target_radius: float = 0.06
    min_distance: float = 0.01
    max_distance: float = 0.15
    clearance: float = 0.008
    lift: float = 0.04
    step: float = 0.005
    max_joint_step: float = 0.3
    speed: float = 0.1
    side_distance: float = 0.03
    angles: tuple[float, ...] = (0.0, 0.35, -0.35, 0.7, -0.7, 1.05, -1.05, 1.4, -1.4, 1.75, -1.75)
    max_pushes: int = 4
    top_offset: float = 0.01
    offsets: tuple[float, ...] = (0.75, 0.4)

    def __post_init__(self) -> None:
        positive = partial(number, strict=True)
        check_fields(self, "PushOptions", target_radius=number, min_distance=number, max_distance=positive,
                     side_distance=number,
                     clearance=number, lift=positive, step=positive, max_joint_step=positive, speed=positive,
                     angles=_angles, max_pushes=integer, top_offset=number, offsets=_fractions)
        if self.side_distance > self.max_distance:
            raise InvalidInputError(f"PushOptions.side_distance ({self.side_distance}) must be <= max_distance "
                                    f"({self.max_distance})")


@dataclass(frozen=True)
class Push:
    """A planned push (:func:`plan_push`).

    Attributes:
        finger: the pushing finger (0, 1, 2).
        direction: (3,) the unit horizontal direction of the push.
        distance: how far [m] the tip moves along it (the clearance first, then with the object).
        above: (9,) joint positions [rad]: the tip above its start point, the other fingers at home.
        path: (n, 9) joint positions [rad] every ``step`` from the start point to the end of the push.
        back: (9,) joint positions [rad]: the tip backed off the object and raised after the push.
    """

    finger: int
    direction: Array
    distance: float
    above: Array
    path: Array
    back: Array


def support(obj_half_size: Array, rotation: Array, u: Array) -> float:
    """The box's extent [m] from its centre along the unit vector ``u`` (3,), its rotation ``rotation``."""
    return float(np.abs(rotation.T @ u) @ obj_half_size)


def box_distance(half_size: Array, pose: Pose, point: Array) -> float:
    """Distance [m] from ``point`` (3,) to the box of half sizes ``half_size`` at ``pose`` (0 inside)."""
    local = pose.rotation.T @ (point - pose.position)
    return float(np.linalg.norm(local - np.clip(local, -half_size, half_size)))


def behind(half_size: Array, pose: Pose, through: Array, u: Array, gap: float) -> Array:
    """The point on the line through ``through`` (3,) along ``-u`` at the distance ``gap`` [m] from the box:
    where a push along ``u`` starts (the distance grows along the line once outside: bisection)."""
    lo, hi = 0.0, support(half_size, pose.rotation, u) + float(np.linalg.norm(through - pose.position)) + gap
    for _ in range(40):  # to well below a micrometre
        mid = 0.5 * (lo + hi)
        if box_distance(half_size, pose, through - mid * u) < gap:
            lo = mid
        else:
            hi = mid
    out: Array = through - hi * u
    return out


def plan_push(robot: TriFinger, collision: CollisionModel, pose: Pose, q_home: ArrayLike,
              target: ArrayLike = (0.0, 0.0), options: PushOptions | None = None,
              clock: Clock | None = None) -> Push | None:
    """The push of the object resting at ``pose`` that brings it nearest the floor point ``target`` (2,) [m],
    or None when no finger can push it in any of the directions tried (or it lies within
    ``target_radius + min_distance`` of the target).

    Each direction's push is as long as brings the object nearest the target along it (no nearer than
    ``target_radius``), at least ``side_distance`` and at most ``max_distance``, and ends with the object's
    corners inside the arena. Directions are checked in the order of where their pushes would leave the
    object (nearest the target first), fingers in the order of their distance to the start point; the first
    push that passes every check is returned.

    Args:
        robot: the TriFinger. collision: its collision model with the object.
        pose: where the object rests. q_home: (9,) joint positions [rad] the other fingers wait at.
        target: (x, y) [m] of the point the object is pushed towards (default: the arena's centre).
        options: :class:`PushOptions`.
        clock: the clock the work is charged to (IK solutions as ``ik_point``, collision queries as
            ``collision``; default: a new work clock).
    """
    clk: Clock = WorkClock() if clock is None else clock
    o = PushOptions() if options is None else instance(options, "options", PushOptions)
    instance(pose, "pose", Pose)
    home = robot.check_q(q_home, "q_home").copy()
    goal = as_array(target, (2,), "target")
    c = np.asarray(pose.position, dtype=float)
    corners = collision.obj.corners
    to_target = goal - c[:2]
    if float(np.hypot(*to_target)) - o.target_radius < o.min_distance:
        return None
    base = math.atan2(to_target[1], to_target[0])
    candidates = []
    for angle in o.angles:
        u = np.array([math.cos(base + angle), math.sin(base + angle), 0.0])
        along = float(to_target @ u[:2])  # the nearest point of the line to the target
        across = math.sqrt(max(0.0, float(to_target @ to_target) - along * along))
        if across < o.target_radius:  # stop target_radius short of the target
            along -= math.sqrt(o.target_radius**2 - across * across)
        d = min(max(along, o.side_distance), o.max_distance)
        end = Pose.unchecked(c + d * u, pose.orientation)
        if workspace_violation(corners, end, START_SINK_TOLERANCE):  # resting: it may sink into the floor a little
            continue
        candidates.append((float(np.hypot(*(goal - end.position[:2]))), angle, u, d))
    r_tip = collision.tip_radius
    height = max(float(c[2]), r_tip + 0.002)
    lines = [np.array([c[0], c[1], height])]  # the points each push's line goes through, in the order tried
    top = float(np.max(pose.rotation @ corners.T, axis=1)[2] + c[2])
    if top - o.top_offset > height + o.top_offset:  # a tall object (a standing cuboid): also near its top
        lines.append(np.array([c[0], c[1], top - o.top_offset]))
    # Off the centre along the object's longest horizontal extent (a cuboid lying with an end by the wall).
    extent = np.abs(pose.rotation) * collision.obj.half_size  # (world axis, body axis) extents
    axis = int(np.argmax(np.hypot(extent[0], extent[1])))
    side = pose.rotation[:2, axis] * collision.obj.half_size[axis]
    lines += [np.array([c[0] + f * side[0], c[1] + f * side[1], height]) for s in o.offsets for f in (s, -s)]
    for through in lines:
        for _, _, u, d in sorted(candidates, key=lambda x: x[:2]):
            start = behind(collision.obj.half_size, pose, through, u, r_tip + o.clearance)
            order = np.argsort(np.linalg.norm(robot.fingertip_positions(home) - start, axis=1), kind="stable")
            for f in (int(k) for k in order):
                push = _finger_push(robot, collision, pose, home, f, u, start, d + o.clearance, o, clk)
                if push is not None:
                    return push
    return None


def back_off(robot: TriFinger, finger: int, q: Array, u: Array, options: PushOptions) -> Array | None:
    """(9,) joint positions [rad] that move the pushing ``finger``'s tip from where it is at ``q`` (9,) back by
    ``options.clearance`` against the push direction ``u`` (3,) and up by ``options.lift`` (the other fingers
    as in ``q``), or None when that is out of reach."""
    tip = robot.fingertip_positions(q)[finger] - options.clearance * u + [0.0, 0.0, options.lift]
    r = robot.ik_finger_unchecked(finger, tip, q[3 * finger : 3 * finger + 3], 1e-6)
    return _with_finger(q, finger, r.q) if r.found else None


def _with_finger(home: Array, finger: int, q3: Array) -> Array:
    q = home.copy()
    q[3 * finger : 3 * finger + 3] = q3
    return q


def _finger_push(robot: TriFinger, collision: CollisionModel, pose: Pose, home: Array, f: int, u: Array,
                 start: Array, distance: float, o: PushOptions, clock: Clock) -> Push | None:
    """The push by finger ``f`` along ``u`` from ``start``, checked (see the module docstring), or None."""

    def ik(target: Array, seed: Array) -> IKResult:
        clock.charge("ik_point")
        return robot.ik_finger_unchecked(f, target, seed, 1e-6)

    def collides(q: Array, at: Pose, pairs: frozenset[frozenset[str]] | None = None) -> bool:
        clock.charge("collision")
        return collision.in_collision(q, at, pairs)

    def fail(why: str) -> Push | None:
        logger.debug("push by finger %d along %s: %s", f, np.round(u[:2], 3).tolist(), why)
        return None

    seed = home[3 * f : 3 * f + 3]
    allowed = CollisionModel.tip_contacts([f])
    up = np.array([0.0, 0.0, o.lift])
    # Down onto the start point, the object where it lies: no contact at all.
    r = ik(start + up, seed)
    if not r.found:
        return fail("the point above the start is out of reach")
    above = _with_finger(home, f, r.q)
    if any(collides(home + s * (above - home), pose) for s in np.linspace(0.25, 1.0, 4)):
        return fail("a collision on the way above the start")
    prev = r.q
    for s in np.linspace(0.75, 0.0, 4):
        r = ik(start + s * up, prev)
        if not r.found or np.max(np.abs(r.q - prev)) > o.max_joint_step:
            return fail(f"out of reach {s * o.lift:.3f} m above the start")
        if collides(_with_finger(home, f, r.q), pose):
            return fail(f"a collision {s * o.lift:.3f} m above the start")
        prev = r.q
    # Along the line, the object pushed ahead of the tip once the clearance is closed.
    n = max(1, int(math.ceil(distance / o.step)))
    path = []
    for s in np.linspace(0.0, distance, n + 1):
        r = ik(start + s * u, prev)
        if not r.found or np.max(np.abs(r.q - prev)) > o.max_joint_step:
            return fail(f"out of reach {s:.3f} m along the push")
        q = _with_finger(home, f, r.q)
        moved = Pose.unchecked(pose.position + max(0.0, s - o.clearance) * u, pose.orientation)
        if collides(q, moved, allowed):
            return fail(f"a collision {s:.3f} m along the push")
        path.append(q)
        prev = r.q
    clock.charge("ik_point")
    back = back_off(robot, f, path[-1], u, o)
    if back is None:
        return fail("the point to back off to is out of reach")
    return Push(f, u, float(distance), above, np.array(path), back)
