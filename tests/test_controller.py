"""The grasp controller: PD + inverse dynamics + fingertip forces, checked against MuJoCo's contact forces
and against the wrench the forces must give the object."""

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rrc_opt import CUBE, CUBOID, InvalidInputError, Pose
from rrc_opt.control import ControlOptions, GraspController
from rrc_opt.control.controller import GRAVITY, ObjectReference
from rrc_opt.geometry import rotation_error
from rrc_opt.grasp.sampler import GraspSampler
from rrc_opt.model.collision import CollisionModel
from rrc_opt.model.mujoco_scene import build_scene


@pytest.fixture(scope="module")
def scene():
    return build_scene("cube")


def test_gravity_compensation_and_pd_hold_still(robot, scene):
    ctrl = GraspController(robot, CUBE.mass, CUBE.friction)
    q0 = robot.default_q + 0.1
    scene.reset(q0, object_pose=Pose([0.0, 0.0, CUBE.min_height]))
    for _ in range(1000):
        scene.set_torques(ctrl.torques(scene.joint_positions(), scene.joint_velocities(), q0))
        scene.step()
    assert np.abs(scene.joint_positions() - q0).max() < 1e-3
    assert np.abs(scene.joint_velocities()).max() < 1e-3


def test_commanded_tip_force_is_the_contact_force_in_mujoco(robot, scene):
    """Finger 0 pushes down on the floor with J^T f (no stiffness): at rest MuJoCo's floor contact force on
    that finger equals -f (Pinocchio's Jacobian, the torque map and the sign convention agree with MuJoCo)."""
    r = CollisionModel(robot, "cube").tip_radius
    q = robot.default_q.copy()
    q[:3] = robot.ik_finger(0, [0.05, 0.08, r + 0.002], seed=q[:3]).q
    scene.reset(q, object_pose=Pose([-0.1, -0.05, CUBE.min_height]))
    ctrl = GraspController(robot, CUBE.mass, CUBE.friction, ControlOptions(kp=0.0, kd=0.05))
    f = np.array([0.0, 0.0, -1.5])  # the force the tip applies to the floor [N]
    for _ in range(1500):
        qm = scene.joint_positions()
        J = robot.fingertip_jacobians(qm)
        tau = ctrl.torques(qm, scene.joint_velocities(), qm) + J[0].T @ f
        tau[3:] = ctrl.torques(qm, scene.joint_velocities(), robot.default_q)[3:]
        scene.set_torques(tau)
        scene.step()
    m, d = scene.model, scene.data
    floor = m.geom("floor").id
    lower0 = m.body("finger_lower_link_0").id
    total = np.zeros(3)
    for i in range(d.ncon):
        c = d.contact[i]
        if floor in (c.geom1, c.geom2) and lower0 in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]):
            w = np.zeros(6)
            mujoco.mj_contactForce(m, d, i, w)
            fw = c.frame.reshape(3, 3).T @ w[:3]  # on geom2, from geom1
            total += fw if m.geom_bodyid[c.geom2] == lower0 else -fw
    assert np.linalg.norm(total + f) < 0.02 * np.linalg.norm(f)  # the floor pushes back with -f


@pytest.mark.parametrize("obj", [CUBE, CUBOID])
def test_tip_forces_give_the_object_its_wrench_in_the_world_frame(robot, obj):
    """Sum of forces m (a - g), no torque about the centre, each force inside its friction cone and pushing,
    for grasps at random object orientations (the distribution runs in the object frame)."""
    rng = np.random.default_rng(3)
    sampler = GraspSampler(robot, obj)
    ctrl = GraspController(robot, obj.mass, obj.friction, ControlOptions(max_tip_force=1e3))
    checked = 0
    for _ in range(20):
        pose = Pose([0.0, 0.0, 0.06], Rotation.random(random_state=rng).as_quat())
        grasp = next((g for g in sampler.sample(pose, robot.default_q, rng, budget=1.0) if g.n_active == 3), None)
        if grasp is None:
            continue
        a = rng.normal(size=3)
        f = ctrl.tip_forces(grasp, pose, a)
        if not np.any(f):
            continue
        checked += 1
        R = pose.rotation
        # Scaled down uniformly when the largest force would exceed the cap (near-singular grasps).
        peak = np.linalg.norm(f, axis=1).max()
        uncapped = np.linalg.norm(ctrl.distributor_forces, axis=1).max()
        k = 1.0 if peak < ctrl.options.max_tip_force - 1e-9 else peak / uncapped
        np.testing.assert_allclose(f.sum(axis=0), k * obj.mass * (a - GRAVITY), atol=1e-6)
        np.testing.assert_allclose(np.cross(grasp.points @ R.T, f).sum(axis=0), 0.0, atol=1e-7)
        n = grasp.normals @ R.T
        fn = np.sum(f * n, axis=1)
        ft = np.linalg.norm(f - fn[:, None] * n, axis=1)
        assert np.all(fn >= k * ctrl.options.min_normal_force - 1e-6)
        assert np.all(ft <= obj.friction * fn + 1e-6)
    assert checked >= 10


def test_rotation_error_is_the_log_map_of_r_ref_r_transposed():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q_ref, q = Rotation.random(2, random_state=rng).as_quat()
        R_ref, R = Rotation.from_quat(q_ref).as_matrix(), Rotation.from_quat(q).as_matrix()
        expected = Rotation.from_matrix(R_ref @ R.T).as_rotvec()
        np.testing.assert_allclose(rotation_error(q_ref, q), expected, atol=1e-9)
        np.testing.assert_allclose(rotation_error(q_ref, -q), expected, atol=1e-9)  # either sign of q
    np.testing.assert_allclose(rotation_error([0, 0, 0, 1.0], [0, 0, 0, 1.0]), 0.0)
    small = Rotation.from_rotvec([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(rotation_error(small.as_quat(), [0, 0, 0, 1.0]), [1e-9, -2e-9, 3e-9], atol=1e-15)


_GAINS = dict(kp_pos=30.0, kd_pos=0.7, kp_rot=0.03, kd_rot=0.001)


def _random_reference(rng, pose):
    """A reference near ``pose`` (a few mm and degrees off) with random velocities, and a measured velocity."""
    turn = Rotation.from_rotvec(rng.normal(scale=0.05, size=3))
    ref = ObjectReference(Pose(pose.position + rng.normal(scale=0.004, size=3),
                               (turn * Rotation.from_quat(pose.orientation)).as_quat()),
                          rng.normal(scale=0.05, size=6), rng.normal(size=3))
    return ref, rng.normal(scale=0.05, size=6)


def test_feedback_wrench_is_the_pd_law(robot):
    rng = np.random.default_rng(1)
    ctrl = GraspController(robot, CUBE.mass, CUBE.friction, ControlOptions(**_GAINS))
    g = _GAINS
    for _ in range(20):
        pose = Pose(rng.normal(scale=0.05, size=3), Rotation.random(random_state=rng).as_quat())
        ref, v = _random_reference(rng, pose)
        w_ff, w_fb = ctrl.wrench(pose, None, v, ref)
        R_err = ref.pose.rotation @ pose.rotation.T
        np.testing.assert_allclose(w_ff, np.r_[CUBE.mass * (ref.acceleration - GRAVITY), 0, 0, 0])
        np.testing.assert_allclose(w_fb[:3], g["kp_pos"] * (ref.pose.position - pose.position)
                                   + g["kd_pos"] * (ref.velocity[:3] - v[:3]), atol=1e-12)
        np.testing.assert_allclose(w_fb[3:], g["kp_rot"] * Rotation.from_matrix(R_err).as_rotvec()
                                   + g["kd_rot"] * (ref.velocity[3:] - v[3:]), atol=1e-12)
    # No reference: the feed-forward wrench alone, with the given acceleration.
    w_ff, w_fb = ctrl.wrench(pose, [0.0, 1.0, 0.0])
    np.testing.assert_allclose(w_ff, np.r_[CUBE.mass * (np.array([0, 1.0, 0]) - GRAVITY), 0, 0, 0])
    assert not w_fb.any()


def _three_finger_grasps(robot, obj, rng, n):
    sampler = GraspSampler(robot, obj)
    for _ in range(n):
        pose = Pose([0.0, 0.0, 0.06], Rotation.random(random_state=rng).as_quat())
        grasp = next((g for g in sampler.sample(pose, robot.default_q, rng, budget=1.0) if g.n_active == 3), None)
        if grasp is not None:
            yield pose, grasp


def _check_applied(f, grasp, pose, wrench, obj, f_min):
    """f applies ``wrench`` (world frame, torque about the centre), each force in its pyramid."""
    R = pose.rotation
    np.testing.assert_allclose(f.sum(axis=0), wrench[:3], atol=1e-6)
    np.testing.assert_allclose(np.cross(grasp.points @ R.T, f).sum(axis=0), wrench[3:], atol=1e-7)
    n = grasp.normals @ R.T
    fn = np.sum(f * n, axis=1)
    ft = np.linalg.norm(f - fn[:, None] * n, axis=1)
    assert np.all(fn >= f_min - 1e-6)
    assert np.all(ft <= obj.friction * fn + 1e-6)


@pytest.mark.parametrize("obj", [CUBE, CUBOID])
def test_tip_forces_apply_the_feedback_wrench(robot, obj):
    """With the feedback on, the forces apply m (a - g) plus the PD wrench (force and torque), inside the
    friction cones; when the full wrench cannot be given, a stated share of the feedback is."""
    rng = np.random.default_rng(4)
    ctrl = GraspController(robot, obj.mass, obj.friction, ControlOptions(max_tip_force=1e3, **_GAINS))
    full = 0
    for pose, grasp in _three_finger_grasps(robot, obj, rng, 20):
        ref, v = _random_reference(rng, pose)
        f = ctrl.tip_forces(grasp, pose, None, v, ref)
        if not np.any(f):
            continue
        w_ff, w_fb = ctrl.wrench(pose, None, v, ref)
        assert ctrl.feedback_scale in (1.0, 0.5, 0.25, 0.0)
        _check_applied(f, grasp, pose, w_ff + ctrl.feedback_scale * w_fb, obj, ctrl.options.min_normal_force)
        assert np.linalg.norm(w_fb[3:]) > 0.0
        full += ctrl.feedback_scale == 1.0
    assert full >= 5


def test_infeasible_feedback_falls_back_to_the_feed_forward_wrench(robot):
    rng = np.random.default_rng(5)
    ctrl = GraspController(robot, CUBE.mass, CUBE.friction, ControlOptions(max_tip_force=1e3, kp_rot=1e3))
    ff_only = GraspController(robot, CUBE.mass, CUBE.friction, ControlOptions(max_tip_force=1e3))
    checked = 0
    for pose, grasp in _three_finger_grasps(robot, CUBE, rng, 10):
        ref = ObjectReference(Pose(pose.position, (Rotation.from_rotvec([0.3, 0.0, 0.0])
                                                   * Rotation.from_quat(pose.orientation)).as_quat()))
        f = ctrl.tip_forces(grasp, pose, None, np.zeros(6), ref)  # 300 N m asked for: never feasible
        f0 = ff_only.tip_forces(grasp, pose)
        if not np.any(f0):
            continue
        checked += 1
        assert ctrl.feedback_scale == 0.0
        np.testing.assert_allclose(f, f0, atol=1e-6)
    assert checked >= 3


def test_zero_gains_give_the_feed_forward_forces_and_torques(robot):
    """With the gains at zero, a reference and a velocity change nothing: one distribution of the same
    wrench, the same forces and torques as without them (to rounding: ProxSuite itself repeats a solve
    only to ~1e-15 N)."""
    rng = np.random.default_rng(6)
    for pose, grasp in _three_finger_grasps(robot, CUBE, rng, 5):
        a = rng.normal(size=3)
        ref, v = _random_reference(rng, pose)
        ref = ObjectReference(ref.pose, ref.velocity, a)
        old = GraspController(robot, CUBE.mass, CUBE.friction)
        new = GraspController(robot, CUBE.mass, CUBE.friction)
        wrenches = []
        solve = new.distributor.solve
        def recording(p, n, w, active=None, wrenches=wrenches, solve=solve):
            wrenches.append(w)
            return solve(p, n, w, active=active)

        new.distributor.solve = recording
        q = grasp.q + rng.normal(scale=0.01, size=9)
        dq = rng.normal(scale=0.1, size=9)
        t_old = old.torques(q, dq, grasp.q, grasp=grasp, object_pose=pose, object_acceleration=a)
        t_new = new.torques(q, dq, grasp.q, grasp=grasp, object_pose=pose, object_velocity=v, reference=ref)
        assert len(wrenches) == 1
        R = pose.rotation
        np.testing.assert_array_equal(wrenches[0], np.r_[R.T @ (CUBE.mass * (a - GRAVITY)), 0.0, 0.0, 0.0])
        np.testing.assert_allclose(t_new, t_old, rtol=0, atol=1e-12)
        np.testing.assert_allclose(new.last_forces, old.last_forces, rtol=0, atol=1e-12)
        assert new.feedback_scale == 0.0


def test_tip_forces_are_capped(robot):
    sampler = GraspSampler(robot, "cube")
    pose = Pose([0.0, 0.0, 0.06])
    grasp = next(g for g in sampler.sample(pose, robot.default_q, 0) if g.n_active == 3)
    ctrl = GraspController(robot, CUBE.mass, CUBE.friction, ControlOptions(max_tip_force=0.5, min_normal_force=2.0))
    f = ctrl.tip_forces(grasp, pose)
    assert np.linalg.norm(f, axis=1).max() == pytest.approx(0.5)


def test_control_options_and_inputs_are_checked(robot):
    for bad in (dict(kp=-1.0), dict(kd=float("nan")), dict(min_normal_force=-0.1), dict(friction=0.0),
                dict(max_tip_force=float("inf")), dict(kp_pos=-1.0), dict(kd_pos=float("nan")), dict(kp_rot="1"),
                dict(kd_rot=-0.1)):
        with pytest.raises(InvalidInputError):
            ControlOptions(**bad)
    with pytest.raises(InvalidInputError):
        GraspController(robot, 0.0, 0.5)
    ctrl = GraspController(robot, CUBE.mass, CUBE.friction)
    with pytest.raises(InvalidInputError):
        ctrl.torques(np.zeros(8), np.zeros(9), np.zeros(9))
    grasp = next(GraspSampler(robot, "cube").sample(Pose([0, 0, 0.0325]), robot.default_q, 0))
    with pytest.raises(InvalidInputError):
        ctrl.torques(robot.default_q, np.zeros(9), robot.default_q, grasp=grasp)  # no object pose
    with pytest.raises(InvalidInputError):
        ObjectReference([0.0, 0.0, 0.05])
    with pytest.raises(InvalidInputError):
        ObjectReference(Pose([0.0, 0.0, 0.05]), velocity=np.zeros(3))


def test_unchecked_torques_are_the_checked_ones(robot):
    """Step after step on one grasp (the same-contacts path of the distribution), with and without a grasp,
    ramped forces and an acceleration: the loop's entry point gives the numbers of the checked one."""
    rng = np.random.default_rng(7)
    pose, grasp = next(_three_finger_grasps(robot, CUBE, rng, 5))
    checked = GraspController(robot, CUBE.mass, CUBE.friction)
    fast = GraspController(robot, CUBE.mass, CUBE.friction)
    for i in range(60):
        q = grasp.q + rng.normal(scale=0.01, size=9)
        dq, dq_ref, ddq_ref = rng.normal(scale=0.1, size=(3, 9))
        turned = Pose(pose.position, (Rotation.from_rotvec(rng.normal(scale=0.01, size=3))
                                      * Rotation.from_quat(pose.orientation)).as_quat())
        args = dict(grasp=None if i % 20 == 19 else grasp, object_pose=turned, force_scale=min(1.0, i / 10),
                    object_acceleration=rng.normal(size=3) if i % 3 else None)
        ref = checked.torques(q, dq, grasp.q, dq_ref, ddq_ref if i % 2 else None, **args)
        got = fast.torques_unchecked(q, dq, grasp.q, dq_ref, ddq_ref if i % 2 else None, **args)
        np.testing.assert_array_equal(got, ref)
        np.testing.assert_array_equal(fast.last_forces, checked.last_forces)


def test_feedforward_and_joint_pd_make_the_torques(robot):
    """torques_unchecked = clip(feedforward_unchecked + kp (q_ref - q) + kd (dq_ref - dq)): the split the
    episode loop uses when MuJoCo runs the joint PD."""
    rng = np.random.default_rng(8)
    pose, grasp = next(_three_finger_grasps(robot, CUBE, rng, 5))
    options = ControlOptions(kp=3.0, kd=0.02)
    ctrl = GraspController(robot, CUBE.mass, CUBE.friction, options)
    twin = GraspController(robot, CUBE.mass, CUBE.friction, options)
    for i in range(30):
        q = grasp.q + rng.normal(scale=0.01, size=9)
        dq, dq_ref, ddq_ref = rng.normal(scale=0.1, size=(3, 9))
        g = None if i % 5 == 4 else grasp
        tau = ctrl.torques_unchecked(q, dq, grasp.q, dq_ref, ddq_ref, g, pose, None, 0.5 + (i % 2) / 2)
        ff = twin.feedforward_unchecked(q, dq_ref, ddq_ref, g, pose, None, 0.5 + (i % 2) / 2)
        pd = ff + options.kp * (grasp.q - q) + options.kd * (dq_ref - dq)
        np.testing.assert_allclose(tau, np.clip(pd, -0.396, 0.396), rtol=0, atol=1e-15)
        id_only = robot.inverse_dynamics(q, dq_ref, ddq_ref)
        if g is None:
            np.testing.assert_array_equal(ff, id_only)
        else:  # the fingertip forces' torques, by the checked Jacobians
            J = robot.fingertip_jacobians(q)
            f = twin.last_forces * (0.5 + (i % 2) / 2)
            np.testing.assert_allclose(ff - id_only, sum(J[k].T @ f[k] for k in grasp.fingers), atol=1e-12)
