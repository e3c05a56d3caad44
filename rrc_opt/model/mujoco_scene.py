"""MuJoCo scene of the TriFinger, the object, the floor and the arena wall.

Built at run time from the same URDF as the Pinocchio model
(:func:`~rrc_opt.model.trifinger.urdf_path`); nothing is copied. What the
builder adds to the URDF import:

- mesh paths: MuJoCo does not resolve ``package://``; every mesh file is
  rewritten to its absolute path in :func:`package_dir`, mapped by file name
  from the URDF's own mesh URIs (the names are unique there, which is checked);
- one actuator per finger joint, in the project's joint order (``data.ctrl[:9]``):
  a torque motor whose force MuJoCo clamps to ±0.396 N m. It can also run a joint
  PD law at every physics step (:meth:`MujocoScene.set_pd_gains`), so that a
  controller updating its feed-forward less often still closes the joint loop at
  the simulation rate, as the robot's own 1 kHz loop does;
- viscous joint damping (the URDF has none);
- the object: a body with a free joint and a box geom of the object's size,
  mass and inertia; its geom has contact priority, so its friction is the one
  used in all its contacts (fingers, floor, wall);
- the floor, a plane at z = 0;
- the arena wall. The package's ``high_table_boundary.stl`` is shown as a
  visual-only mesh (MuJoCo collides with the convex hull of a mesh, and the
  hull of this ring would fill the arena). Collisions use a ring of
  :data:`WALL_SEGMENTS` static boxes whose inner faces form a regular polygon
  of apothem :data:`WALL_RADIUS`, :data:`WALL_HEIGHT` high: the wall's lowest
  tier, the one the object meets on the floor. The real wall widens above
  0.04 m (see :class:`~rrc_opt.model.wall.WallProfile`); above the ring
  nothing stops a fingertip;
- contact solver options: elliptic friction cones, ``impratio`` = :data:`IMPRATIO`;
- the fingertip contacts: by default (``tip_condim`` 4, :class:`SceneOptions`) the fingertips' geoms take
  contact priority and add torsional friction to the sliding friction, as soft rubber tips have
  (:data:`TIP_TORSIONAL_FRICTION`); 6 adds rolling friction, 3 gives point contacts (sliding friction only);
- a site at each fingertip (``tip_0/_120/_240``). MuJoCo fuses the fixed tip
  link into the lower link, so the site sits on ``finger_lower_link_<n>`` at
  the tip frame's placement read from the Pinocchio model.

Quaternions: the project uses (x, y, z, w), MuJoCo (w, x, y, z); the only
conversions are :func:`quat_xyzw_to_wxyz` and :func:`quat_wxyz_to_xyzw`.

The builder, its options and the scene's accessors stay in one module (the accessors rely on what the
builder adds: the motors' order and bias terms, the object's joint, the tip sites), which is why it runs
past 400 lines.
"""

from __future__ import annotations

import logging
import math
import pathlib
import re
from dataclasses import dataclass
from functools import partial

import mujoco  # type: ignore[import-untyped]  # the MuJoCo bindings ship no type information
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import UNIT_ROUNDING, as_array, check_fields, number, optional_number, positive
from ..errors import InvalidInputError, ModelError
from ..geometry import Pose
from ..workspace import ARENA_RADIUS
from .objects import ObjectSpec, get_object
from .platform import reset_arguments
from .trifinger import FINGER_NAMES, TORQUE_LIMIT, TriFinger, package_dir, urdf_path, wall_mesh_path

__all__ = [
    "MujocoScene",
    "SceneOptions",
    "build_scene",
    "quat_xyzw_to_wxyz",
    "quat_wxyz_to_xyzw",
    "JOINT_NAMES",
    "DEFAULT_JOINT_DAMPING",
    "IMPRATIO",
    "WALL_RADIUS",
    "WALL_HEIGHT",
    "WALL_SEGMENTS",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]

JOINT_NAMES = tuple(
    f"finger_{part}_joint_{n}" for n in FINGER_NAMES for part in ("base_to_upper", "upper_to_middle", "middle_to_lower")
)
"""The 9 finger joints in the project's order (finger 0, 120, 240; upper, middle, lower)."""
DEFAULT_JOINT_DAMPING = 0.005
"""Viscous joint damping [N m s / rad] (a small value for numerical calm, not identified on the robot)."""
IMPRATIO = 100.0
"""MuJoCo's ratio of frictional to normal constraint impedance (with elliptic cones). MuJoCo's friction is soft:
an object loaded below its friction limit slides at a speed about proportional to its load over this ratio
(a cuboid on a floor tilted by 15 degrees: 0.07 mm/s at 10, 0.007 mm/s at 100), where a real contact holds
it. At 10, objects held for a minute crept by centimetres in the grasp and fell."""
WALL_RADIUS = ARENA_RADIUS
"""Inner radius [m] (polygon apothem) of the collision ring that stands for the arena wall."""
WALL_HEIGHT = 0.04
"""Height [m] of the collision ring."""
WALL_SEGMENTS = 36
"""Number of boxes in the collision ring."""
WALL_THICKNESS = 0.02
"""Radial thickness [m] of the ring's boxes."""
_URI = re.compile(r'filename="package://robot_properties_fingers/([^"]+)"')


# ------------------------------------------------------------------ quaternions
def quat_xyzw_to_wxyz(q: ArrayLike) -> Array:
    """(4,) quaternion (x, y, z, w) -> MuJoCo's (w, x, y, z)."""
    v = as_array(q, (4,), "q")
    return np.array([v[3], v[0], v[1], v[2]])


def quat_wxyz_to_xyzw(q: ArrayLike) -> Array:
    """(4,) MuJoCo quaternion (w, x, y, z) -> the project's (x, y, z, w)."""
    v = as_array(q, (4,), "q")
    return np.array([v[1], v[2], v[3], v[0]])


def _as_slice(index: Array) -> slice | Array:
    """``index`` (n,) as the equivalent slice when it is a contiguous ascending range; else unchanged."""
    start = int(index[0])
    if np.array_equal(index, np.arange(start, start + len(index))):
        return slice(start, start + len(index))
    return index


# ------------------------------------------------------------------ building
TIP_TORSIONAL_FRICTION = 0.001
"""Torsional friction of the fingertip contacts with condim 4 or 6 [m]: the largest friction torque about the
contact normal per newton of normal force. A rubber tip pressed with about 1 N touches over a patch of a few
millimetres; a Hertzian patch of radius ``a`` resists up to ``3 pi / 16 mu a N`` (about 0.59 mu a N), which
for mu = 0.5 and a = 3.4 mm is 0.001 m. MuJoCo's default (0.005 m) would mean a patch of about 17 mm."""

TIP_ROLLING_FRICTION = 0.0001
"""Rolling friction of the fingertip contacts with condim 6 [m] (MuJoCo's default; a tip hardly rolls)."""


@dataclass(frozen=True)
class SceneOptions:
    """The simulated world of an episode: what the planner and the controller assume but do not measure
    (they keep the object's nominal mass and friction; see :class:`~rrc_opt.ObjectSpec`).

    Attributes:
        friction: sliding friction coefficient of the object's contacts (None: the object's nominal).
        mass: the object's mass [kg], its inertia scaled with it (None: the nominal).
        tip_condim: MuJoCo contact dimension of the fingertip contacts: 3 (point contacts, sliding friction
            only), 4 (with torsional friction, as soft rubber tips have: the default) or 6 (also rolling
            friction). With 4 or 6 the fingertips' geoms take contact priority, so their contacts with the
            object, the floor and the wall use the object's friction and these values. Point contacts cannot
            hold a two-finger pinch against a turn about its line: with them the cuboid's level 4 dropped
            the object 0.40 times per episode over 20 seeds, with condim 4 0.05 times (README's figures);
            the planner and the controller still assume point contacts.
        tip_torsional_friction: [m], see :data:`TIP_TORSIONAL_FRICTION` (condim 4 and 6).
        tip_rolling_friction: [m], see :data:`TIP_ROLLING_FRICTION` (condim 6).
        impratio: MuJoCo's ratio of frictional to normal constraint impedance (> 0; see :data:`IMPRATIO`).
    """

    friction: float | None = None
    mass: float | None = None
    tip_condim: int = 4
    tip_torsional_friction: float = TIP_TORSIONAL_FRICTION
    tip_rolling_friction: float = TIP_ROLLING_FRICTION
    impratio: float = IMPRATIO

    def __post_init__(self) -> None:
        positive = partial(optional_number, strict=True)
        check_fields(self, "SceneOptions", friction=positive, mass=positive, tip_condim=_tip_condim,
                     tip_torsional_friction=number, tip_rolling_friction=number,
                     impratio=partial(number, strict=True))

    def build(self, obj: ObjectSpec | str) -> MujocoScene:
        """:func:`build_scene` of ``obj`` with these options."""
        return build_scene(obj, friction=self.friction, mass=self.mass, tip_condim=self.tip_condim,
                           tip_friction=(self.tip_torsional_friction, self.tip_rolling_friction),
                           impratio=self.impratio)


def _tip_condim(value: object, name: str) -> int:
    """The fingertip contacts' dimension: 3, 4 or 6."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value not in (3, 4, 6):
        raise InvalidInputError(f"{name} must be 3, 4 or 6, got {value!r}")
    return int(value)


def _mesh_files(urdf_text: str, root: pathlib.Path) -> dict[str, pathlib.Path]:
    """Map mesh file name -> absolute path, from the URDF's ``package://`` URIs."""
    files: dict[str, pathlib.Path] = {}
    for rel in set(_URI.findall(urdf_text)):
        path = root / rel
        name = path.name
        if name in files and files[name] != path:
            raise ModelError(f"mesh file name {name!r} is not unique in the URDF: {files[name]} and {path}")
        if not path.is_file():
            raise ModelError(f"mesh {rel!r} of the URDF not found at {path}")
        files[name] = path
    return files


def build_scene(
    obj: ObjectSpec | str = "cube",
    *,
    timestep: float = 0.001,
    joint_damping: float = DEFAULT_JOINT_DAMPING,
    friction: float | None = None,
    mass: float | None = None,
    tip_condim: int = 4,
    tip_friction: tuple[float, float] = (TIP_TORSIONAL_FRICTION, TIP_ROLLING_FRICTION),
    impratio: float = IMPRATIO,
) -> MujocoScene:
    """Build the MuJoCo scene (robot from the URDF, object, floor, wall).

    Args:
        obj: ``"cube"``, ``"cuboid"`` or an :class:`~rrc_opt.ObjectSpec`.
        timestep: simulation step [s] (> 0).
        joint_damping: viscous damping of each finger joint [N m s / rad], >= 0.
        friction: sliding friction coefficient of the object's contacts
            (default: ``obj.friction``).
        mass: the object's mass [kg], its inertia scaled with it (default: ``obj.mass``).
        tip_condim, tip_friction: the fingertip contacts' dimension (3, 4 or 6) and their torsional and
            rolling friction [m] (see :class:`SceneOptions`).
        impratio: MuJoCo's ratio of frictional to normal constraint impedance (> 0; see :data:`IMPRATIO`).

    Returns:
        a :class:`MujocoScene`, reset to the default joint configuration with
        the object resting at the arena centre.
    """
    spec_obj = get_object(obj)
    timestep = positive(timestep, "timestep [s]")
    joint_damping = number(joint_damping, "joint_damping [N m s/rad]")
    mu = spec_obj.friction if friction is None else positive(friction, "friction")
    scale = 1.0 if mass is None else positive(mass, "mass [kg]") / spec_obj.mass
    tip_condim = _tip_condim(tip_condim, "tip_condim")
    tip = as_array(tip_friction, (2,), "tip_friction")
    impratio = positive(impratio, "impratio")
    if np.any(tip < 0.0):
        raise InvalidInputError(f"tip_friction (torsional, rolling) must be >= 0 [m], got {tip.tolist()}")

    root = package_dir()
    text = urdf_path().read_text(encoding="utf-8")
    files = _mesh_files(text, root)
    spec = mujoco.MjSpec.from_string(text)
    spec.modelname = "trifinger_scene"
    # The URDF parser already dropped the URDF's visual geoms; keep the visual-only wall mesh added below.
    spec.compiler.discardvisual = False
    for mesh in spec.meshes:
        name = pathlib.PurePosixPath(mesh.file).name
        if name not in files:
            raise ModelError(f"mesh {mesh.name!r} ({mesh.file!r}) is not among the URDF's mesh files")
        mesh.file = str(files[name])
    spec.option.timestep = timestep
    # Grasping: elliptic friction cones with impratio 10 hold a pinched object without the slow creep of
    # MuJoCo's default soft pyramidal cones (impratio 1), under which a 3-finger grasp sagged by centimetres.
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = impratio

    for name in JOINT_NAMES:
        joint = spec.joint(name)
        if joint is None:
            raise ModelError(f"joint {name!r} not found in {urdf_path()}")
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.damping = [joint_damping, 0.0, 0.0]  # MuJoCo 4: (linear, quadratic, cubic)
        motor = spec.add_actuator(name=f"motor_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        motor.set_to_motor()
        motor.biastype = mujoco.mjtBias.mjBIAS_AFFINE  # force = ctrl + biasprm . (1, q, dq), zero until set_pd_gains
        motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        motor.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        motor.forcerange = [-TORQUE_LIMIT[0], TORQUE_LIMIT[0]]

    robot = TriFinger.load()
    for n, fid in zip(FINGER_NAMES, robot.tip_frame_ids):
        # The tip frame's placement in its parent joint frame = the lower-link body frame.
        offset = robot.model.frames[fid].placement.translation
        spec.body(f"finger_lower_link_{n}").add_site(name=f"tip_{n}", pos=offset.tolist(), size=[0.005, 0, 0])

    world = spec.worldbody
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 0.05], rgba=[0.6, 0.6, 0.6, 1])
    spec.add_mesh(name="arena_wall", file=str(wall_mesh_path()))
    world.add_geom(
        name="arena_wall", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="arena_wall",
        contype=0, conaffinity=0, rgba=[0.3, 0.3, 0.3, 1],
    )
    half_t = WALL_THICKNESS / 2.0
    # Tangential half length: the inner polygon's edge plus overlap, so neighbours meet without gaps.
    half_l = (WALL_RADIUS + WALL_THICKNESS) * np.tan(np.pi / WALL_SEGMENTS)
    for i in range(WALL_SEGMENTS):
        a = 2.0 * np.pi * i / WALL_SEGMENTS
        r = WALL_RADIUS + half_t
        world.add_geom(
            name=f"wall_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[half_t, half_l, WALL_HEIGHT / 2.0],
            pos=[r * np.cos(a), r * np.sin(a), WALL_HEIGHT / 2.0], quat=[np.cos(a / 2), 0, 0, np.sin(a / 2)],
            group=3, rgba=[0.3, 0.3, 0.8, 0.3],
        )

    body = world.add_body(name="object", pos=[0, 0, spec_obj.min_height])
    body.add_freejoint(name="object_joint")
    body.explicitinertial = True
    body.ipos = [0.0, 0.0, 0.0]  # centre of mass at the box centre (it is not zero unless set)
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.mass = spec_obj.mass * scale
    body.inertia = (np.diag(spec_obj.inertia) * scale).tolist()
    body.add_geom(
        name="object", type=mujoco.mjtGeom.mjGEOM_BOX, size=spec_obj.half_size.tolist(),
        friction=[mu, 0.005, 0.0001], priority=1, rgba=[0.8, 0.2, 0.2, 1],
    )

    if tip_condim != 3:
        for body_name in (f"finger_{part}_link_{n}" for n in FINGER_NAMES for part in ("lower", "tip")):
            for geom in spec.body(body_name).geoms:  # the lower link and the tip (fused into it when compiled)
                geom.priority = 2
                geom.condim = tip_condim
                geom.friction = [mu, float(tip[0]), float(tip[1])]

    try:
        model = spec.compile()
    except ValueError as exc:  # MuJoCo reports compile errors as ValueError
        raise ModelError(f"MuJoCo could not compile the scene: {exc}") from exc
    scene = MujocoScene(model, spec_obj)
    scene.reset(robot.default_q)
    logger.debug("built MuJoCo scene:\n%s", scene.summary())
    return scene


# ------------------------------------------------------------------ the scene
class MujocoScene:
    """A compiled TriFinger scene: model, data and typed accessors.

    Build with :func:`build_scene`. Joint vectors are (9,) in the project's
    order (:data:`JOINT_NAMES`), torques in N m, positions in m, angles in rad.

    Attributes:
        model, data: ``mujoco.MjModel`` and ``mujoco.MjData``.
        obj: the :class:`~rrc_opt.ObjectSpec` in the scene.
        qpos_adr, qvel_adr: (9,) int addresses of the finger joints in
            ``data.qpos`` / ``data.qvel``.
        actuator_ids: (9,) actuator ids of the finger motors.
        site_ids: (3,) fingertip site ids.
        torque_limit: (9,) [N m].
    """

    def __init__(self, model: mujoco.MjModel, obj: ObjectSpec) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self._scratch = mujoco.MjData(model)  # zero-velocity copy for gravity torques
        self.obj = get_object(obj)
        jids = [model.joint(n).id for n in JOINT_NAMES]
        self.qpos_adr = model.jnt_qposadr[jids].copy()
        self.qvel_adr = model.jnt_dofadr[jids].copy()
        self.actuator_ids = np.array([model.actuator(f"motor_{n}").id for n in JOINT_NAMES])
        self.site_ids = np.array([model.site(f"tip_{n}").id for n in FINGER_NAMES])
        oj = model.joint("object_joint").id
        self._obj_qadr = int(model.jnt_qposadr[oj])
        self._obj_vadr = int(model.jnt_dofadr[oj])
        self.torque_limit = TORQUE_LIMIT.copy()
        for arr in (self.qpos_adr, self.qvel_adr, self.actuator_ids, self.site_ids, self.torque_limit):
            arr.setflags(write=False)
        # Views of MjData's buffers (fixed for the life of ``data``) and slices for the fast readers: the
        # finger joints and motors are contiguous in every scene build_scene makes; index arrays otherwise.
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        self._q_index: slice | Array = _as_slice(self.qpos_adr)
        self._dq_index: slice | Array = _as_slice(self.qvel_adr)
        self._ctrl_index: slice | Array = _as_slice(self.actuator_ids)
        self._quat_xyzw = np.array([self._obj_qadr + 4, self._obj_qadr + 5, self._obj_qadr + 6, self._obj_qadr + 3])
        self._motors: Array = self._ctrl[self._ctrl_index]  # a view when the motors are contiguous
        self._motor_view = isinstance(self._ctrl_index, slice)
        self._obj_slice = slice(self._obj_qadr, self._obj_qadr + 7)

    # ------------------------------------------------------------- state
    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, object_pose: Pose | None = None) -> None:
        """Reset time, controls and state, then ``mj_forward``.

        Args:
            q: (9,) joint positions [rad].
            dq: (9,) joint velocities [rad/s] (default zero).
            object_pose: the object's pose (default: resting at the arena centre,
                z = ``obj.min_height``, identity orientation); the object starts at rest.
        """
        qa, dqa, object_pose = reset_arguments(q, dq, object_pose, self.obj)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.qpos_adr] = qa
        d.qvel[self.qvel_adr] = dqa
        a = self._obj_qadr
        d.qpos[a : a + 3] = object_pose.position
        d.qpos[a + 3 : a + 7] = quat_xyzw_to_wxyz(object_pose.orientation)
        mujoco.mj_forward(m, d)

    def set_torques(self, tau: ArrayLike) -> Array:
        """Set the joint torques (9,) [N m]; clipped to ±0.396 N m. Returns the applied torques."""
        applied = np.clip(as_array(tau, (9,), "tau"), -self.torque_limit, self.torque_limit)
        self.data.ctrl[self.actuator_ids] = applied
        return applied

    def set_torques_unchecked(self, tau: Array) -> None:
        """The motors' controls (9,) as they are, for hot loops: a finite float64 array, not checked and not
        clipped (MuJoCo clamps the motors' forces to the torque limit). With zero PD gains (the default) they
        are the joint torques [N m]; see :meth:`set_pd_gains` otherwise."""
        self._ctrl[self._ctrl_index] = tau

    def set_pd_gains(self, kp: float, kd: float) -> None:
        """Make each motor's force ``ctrl - kp q - kd dq`` [N m], clamped to the torque limit and evaluated by
        MuJoCo at every step (a joint PD law whose set point and feed-forward are folded into ``ctrl``:
        ``ctrl = tau_ff + kp q_ref + kd dq_ref``). ``kp`` [N m/rad] and ``kd`` [N m s/rad] >= 0; both zero
        (the default of a new scene) make the motors plain torque motors again. The gains belong to the
        model: every scene sharing it sees them."""
        kp = number(kp, "kp [N m/rad]")
        kd = number(kd, "kd [N m s/rad]")
        bias, g = self.model.actuator_biasprm, self.torque_gain
        bias[self.actuator_ids, 1] = -kp * g
        bias[self.actuator_ids, 2] = -kd * g

    @property
    def pd_gains(self) -> tuple[float, float]:
        """The motors' (kp, kd) of :meth:`set_pd_gains`."""
        bias, g = self.model.actuator_biasprm[self.actuator_ids], self.torque_gain
        return 0.0 - float(bias[0, 1]) / g, 0.0 - float(bias[0, 2]) / g

    def set_torque_gain(self, gain: float) -> None:
        """Make every motor give ``gain`` > 0 times the torque it is commanded, its limit included (a motor
        constant off its nominal value): the force ``ctrl - kp q - kd dq`` of :meth:`set_pd_gains`, clamped to
        the torque limit, then scaled. 1 is the nominal motor (a new scene's). The PD law keeps its set point:
        only the torque's size changes, as with a real motor's gain error. Belongs to the model."""
        gain = number(gain, "torque gain", strict=True)
        kp, kd = self.pd_gains
        m, ids = self.model, self.actuator_ids
        m.actuator_gainprm[ids, 0] = gain
        m.actuator_forcerange[ids] = np.outer(self.torque_limit, [-gain, gain])
        self.set_pd_gains(kp, kd)

    @property
    def torque_gain(self) -> float:
        """The motors' gain of :meth:`set_torque_gain`."""
        return float(self.model.actuator_gainprm[self.actuator_ids[0], 0])

    def advance(self, n: int, increment: Array | None, poses: Array) -> None:
        """``n`` >= 1 steps for a control loop (not checked): ``increment`` (9,) is added to the motors'
        controls after each step (a set point moving at a constant rate; None: held), and the object's
        ``qpos`` after each step, position (3,) and quaternion (w, x, y, z) as MuJoCo keeps it, goes to row
        ``j`` of ``poses`` (at least (n, 7), float64)."""
        m, d, qpos, s, step = self.model, self.data, self._qpos, self._obj_slice, mujoco.mj_step
        if increment is None:
            for j in range(n):
                step(m, d)
                poses[j] = qpos[s]
        elif self._motor_view:
            motors = self._motors
            for j in range(n):
                step(m, d)
                poses[j] = qpos[s]
                motors += increment
        else:
            ctrl, index = self._ctrl, self._ctrl_index
            for j in range(n):
                step(m, d)
                poses[j] = qpos[s]
                ctrl[index] += increment

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``model.opt.timestep`` seconds, holding the current torques."""
        if (n.__class__ is not int and (isinstance(n, bool) or not isinstance(n, (int, np.integer)))) or n < 1:
            raise InvalidInputError(f"n must be a positive integer, got {n!r}")
        mujoco.mj_step(self.model, self.data, int(n))

    # ------------------------------------------------------------- readings
    @property
    def timestep(self) -> float:
        """The physics step [s] (``model.opt.timestep``): one step of :meth:`advance`."""
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        """Simulated time [s] since the last reset."""
        return float(self.data.time)

    def joint_positions(self) -> Array:
        """(9,) joint positions [rad] (a copy)."""
        q: Array = self._qpos[self._q_index].copy()
        return q

    def joint_velocities(self) -> Array:
        """(9,) joint velocities [rad/s] (a copy)."""
        dq: Array = self._qvel[self._dq_index].copy()
        return dq

    def object_pose(self) -> Pose:
        """Pose of the object's centre in the world frame (orientation (x, y, z, w), renormalised)."""
        a = self._obj_qadr
        qpos = self._qpos
        p: Array = qpos[a : a + 3].copy()
        q: Array = qpos[self._quat_xyzw]
        sq = q.dot(q)
        # The checks of Pose() in two comparisons; what fails them goes through Pose() (and its errors).
        if not (abs(sq - 1.0) <= 1e-3 and math.isfinite(p.dot(p))):
            return Pose(p, q)
        n = math.sqrt(sq)  # as np.linalg.norm: the square root of the same dot product
        if abs(n - 1.0) > UNIT_ROUNDING:  # as unit_quaternion: a norm of 1 to within rounding is kept
            q /= n
        return Pose.unchecked(p, q)

    @property
    def observed_at(self) -> float:
        """When the pose :meth:`object_pose` returns was taken [s]: now (:attr:`time`)."""
        return float(self.data.time)

    def true_object_pose(self) -> Pose:
        """The same as :meth:`object_pose` (the scene observes the object exactly)."""
        return self.object_pose()

    @property
    def pose_confidence(self) -> float:
        """1: the pose is read exactly."""
        return 1.0

    def grasped(self, active: ArrayLike | None) -> None:
        """Nothing to do: the pose is read exactly."""

    def object_velocity(self) -> Array:
        """(6,) object velocity: linear [m/s] (world frame), angular [rad/s] (object frame, MuJoCo's convention)."""
        a = self._obj_vadr
        v: Array = self._qvel[a : a + 6].copy()
        return v

    def fingertip_positions(self) -> Array:
        """(3, 3) fingertip site positions [m] (rows: finger 0, 120, 240) at the current ``qpos``.

        Runs ``mj_kinematics`` first: after ``mj_step`` MuJoCo's positions
        describe the state at the start of the step, not the integrated one.
        """
        mujoco.mj_kinematics(self.model, self.data)
        tips: Array = self.data.site_xpos[self.site_ids].copy()
        return tips

    def gravity_torques(self) -> Array:
        """(9,) joint torques [N m] that hold the current ``q`` against gravity.

        MuJoCo's bias force ``qfrc_bias`` (RNE without acceleration) of the
        finger joints, evaluated on a scratch copy of the state at zero velocity.
        """
        m, s = self.model, self._scratch
        s.qpos[:] = self.data.qpos
        s.qvel[:] = 0.0
        mujoco.mj_kinematics(m, s)
        mujoco.mj_comPos(m, s)
        mujoco.mj_comVel(m, s)
        bias = np.empty(m.nv)
        mujoco.mj_rne(m, s, 0, bias)
        tau: Array = bias[self.qvel_adr]
        return tau

    def summary(self) -> str:
        """A few lines describing the scene."""
        m = self.model
        bodies = [m.body(i).name for i in range(m.nbody)]
        return "\n".join(
            [
                f"bodies ({m.nbody}): {', '.join(bodies)}",
                f"joints ({m.njnt}): 9 finger hinges + object free joint; nq={m.nq}, nv={m.nv}",
                f"actuators ({m.nu}): torque motors, forcerange ±{self.torque_limit[0]} N m, PD gains {self.pd_gains}",
                f"geoms: {m.ngeom}, meshes: {m.nmesh}; timestep {m.opt.timestep} s",
                f"object: {self.obj.name}, size {self.obj.size.tolist()} m, mass {self.obj.mass} kg, "
                f"friction {m.geom_friction[m.geom('object').id, 0]}",
            ]
        )

    def __repr__(self) -> str:
        return f"MujocoScene(obj={self.obj.name!r}, timestep={self.model.opt.timestep})"
