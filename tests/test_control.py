"""Tests of the controller (torques, fingertip forces against MuJoCo's contact forces) and of the episode loop."""

import dataclasses

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rrc_opt import CUBE, CUBOID, InvalidInputError, Pose, State, sample_goal, sample_initial_pose
from rrc_opt.control import ControlOptions, EpisodeOptions, GraspController, plan_and_execute
from rrc_opt.control.controller import GRAVITY, ObjectReference
from rrc_opt.control.episode import orientation_correction
from rrc_opt.geometry import rotation_error
from rrc_opt.grasp.sampler import GraspSampler
from rrc_opt.model.collision import CollisionModel
from rrc_opt.model.mujoco_scene import build_scene
from rrc_opt.planning import PlanOptions
from rrc_opt.traj.optimize import OptOptions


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
        k = 1.0 if peak < ctrl.options.max_tip_force - 1e-9 else peak / np.linalg.norm(ctrl.distributor_forces, axis=1).max()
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
        new.distributor.solve = lambda p, n, w, active=None: wrenches.append(w) or solve(p, n, w, active=active)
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


def test_orientation_correction_turns_the_object_onto_the_goal():
    rng = np.random.default_rng(7)
    for obj in (CUBE, CUBOID):
        for _ in range(10):
            pose = Pose([0.0, 0.0, 0.05], Rotation.random(random_state=rng).as_quat())
            goal = sample_goal(4, obj, rng)
            turned = Rotation.from_rotvec(orientation_correction(pose, goal)) * Rotation.from_quat(pose.orientation)
            if obj.long_axis_cost:  # the long axis onto the goal's, by the smallest turn
                y, y_goal = turned.apply([0, 1.0, 0]), goal.pose.rotation[:, 1]
                np.testing.assert_allclose(y, y_goal, atol=1e-9)
                angle = np.linalg.norm(orientation_correction(pose, goal))
                assert angle == pytest.approx(np.arccos(np.clip(pose.rotation[:, 1] @ y_goal, -1, 1)))
            else:
                np.testing.assert_allclose(turned.as_matrix(), goal.pose.rotation, atol=1e-9)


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


def test_episode_options_are_checked():
    for bad in (dict(duration=0.0), dict(drop_distance=-1.0), dict(tip_gain=1.5), dict(max_plans=0),
                dict(centre_radius=-0.1), dict(plan="fast"), dict(max_preliminary=1.5),
                dict(tip_rotation_gain=-0.1), dict(tip_rotation_gain=True), dict(tip_max_rotation=-1.0)):
        with pytest.raises(InvalidInputError):
            EpisodeOptions(**bad)


def test_plan_and_execute_rejects_bad_input(robot):
    state = State(robot.default_q, np.zeros(9), Pose([0, 0, CUBE.min_height]), CUBE)
    goal = sample_goal(2, CUBE, 0)
    with pytest.raises(InvalidInputError):
        plan_and_execute(state, "goal")
    with pytest.raises(InvalidInputError):
        plan_and_execute(state, sample_goal(2, CUBOID, 0))
    with pytest.raises(InvalidInputError):
        plan_and_execute(state, goal, sim=build_scene("cuboid"))
    with pytest.raises(InvalidInputError):
        plan_and_execute(state, goal, options=PlanOptions())


# Iteration- and node-limited planning, no planning time on the simulated clock: the same episode each run.
_DETERMINISTIC = dict(plan=PlanOptions(budget=30.0, optimize=OptOptions(max_time=20.0)), count_planning_time=False)


@pytest.mark.parametrize("seed", [0, 1])
def test_cube_level_2_episode_lifts_the_cube_to_the_goal(robot, scene, seed):
    rng = np.random.default_rng(seed)
    start = sample_initial_pose(CUBE, rng)
    goal = sample_goal(2, CUBE, rng)
    state = State(robot.default_q, np.zeros(9), start, CUBE)
    res = plan_and_execute(state, goal, options=EpisodeOptions(duration=12.0, **_DETERMINISTIC), sim=scene)
    assert res.steps == 12000
    assert res.final_cost < 0.01  # the cube is held within ~2 mm of the goal at the end
    assert res.events[-1][1] == "episode over"
    times = [t for t, _ in res.events]
    assert times == sorted(times)
    assert any(text == "trajectory done; holding" for _, text in res.events)
    far = np.hypot(*start.position[:2]) > EpisodeOptions().centre_radius
    assert any(text == "moving the object to the centre" for _, text in res.events) == far
    # The reward is minus the summed per-step cost: its mean lies within the costs sampled every 10 ms.
    trace = res.cost_trace
    assert trace.shape == (1200, 2)
    assert trace[:, 1].min() - 1e-9 <= res.mean_cost <= trace[:, 1].max() + 1e-9
    assert res.reward == pytest.approx(-10.0 * trace[:, 1].sum(), rel=0.02)
    assert res.reward > -0.5 * 12000 * trace[0, 1]  # better than holding the start pose for the episode


def test_cube_level_2_episode_with_object_pose_feedback(robot, scene):
    """The feedback path of the episode (object references along the trajectory and while holding) runs
    end to end and still brings the cube to the goal."""
    rng = np.random.default_rng(0)
    start = sample_initial_pose(CUBE, rng)
    goal = sample_goal(2, CUBE, rng)
    control = ControlOptions(kp_pos=20.0, kd_pos=0.5, kp_rot=0.05, kd_rot=0.002)
    res = plan_and_execute(State(robot.default_q, np.zeros(9), start, CUBE), goal,
                           options=EpisodeOptions(duration=12.0, control=control, **_DETERMINISTIC), sim=scene)
    assert res.final_cost < 0.01 and res.drops == 0
    assert any(text == "trajectory done; holding" for _, text in res.events)


def test_command_line_runs_an_episode(capsys):
    from rrc_opt.cli import main

    assert main(["run", "--level", "1", "--duration", "2", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "result: reward" in out and "plan 1:" in out and "episode over" in out
    assert main(["run", "--duration", "-1"]) == 2


def test_cube_level_1_episode_carries_places_and_lets_go(robot, scene):
    rng = np.random.default_rng(0)
    start = sample_initial_pose(CUBE, rng)
    goal = sample_goal(1, CUBE, rng)
    state = State(robot.default_q, np.zeros(9), start, CUBE)
    res = plan_and_execute(state, goal, options=EpisodeOptions(duration=10.0, **_DETERMINISTIC), sim=scene)
    assert "placed at the goal; waiting" in [text for _, text in res.events]
    assert res.final_cost < 0.02  # resting on the floor within ~8 mm of the goal
    assert abs(res.final_pose.position[2] - CUBE.min_height) < 1e-3
    m, d = scene.model, scene.data
    obj = m.geom("object").id
    fingers = {m.body(f"finger_lower_link_{n}").id for n in ("0", "120", "240")}
    touching = [i for i in range(d.ncon) if obj in (d.contact[i].geom1, d.contact[i].geom2)
                and {m.geom_bodyid[d.contact[i].geom1], m.geom_bodyid[d.contact[i].geom2]} & fingers]
    assert not touching  # released: no finger touches the cube


def test_cube_regrasp_episode_sets_down_at_the_via_pose_and_goes_on(robot, scene):
    # Every first plan regrasps ("always"): the cube is carried to the via pose, set down, released, and
    # the next plan (from where it lies, no regrasp) lifts it to the goal.
    rng = np.random.default_rng(4)
    goal = sample_goal(2, CUBE, rng)
    start = Pose([0.01, -0.01, CUBE.min_height], Rotation.from_euler("z", 0.3).as_quat())
    state = State(robot.default_q, np.zeros(9), start, CUBE)
    opts = EpisodeOptions(duration=14.0, plan=dataclasses.replace(_DETERMINISTIC["plan"], regrasp="always"),
                          count_planning_time=False)
    res = plan_and_execute(state, goal, options=opts, sim=scene)
    texts = [text for _, text in res.events]
    assert "set down for a regrasp" in texts and "trajectory done; holding" in texts
    first, second = res.plans[0], res.plans[1]
    assert first.then is not None and second.then is None
    # The second plan starts where the cube was set down: at the via pose, resting on the floor.
    p = second.positions[0]
    assert np.linalg.norm(p[:2] - first.via.position[:2]) < 0.01
    assert abs(p[2] - CUBE.min_height) < 2e-3
    assert res.final_cost < 0.01


def test_plans_from_outside_the_workspace_do_not_use_up_the_plans(robot, scene):
    """The cube starts above the height limit (outside the workspace): that plan fails as start_infeasible
    and does not count; once the cube has fallen to the floor, the one plan allowed is made."""
    rng = np.random.default_rng(0)
    start = sample_initial_pose(CUBE, rng)
    start = Pose(start.position + [0.0, 0.0, 0.12], start.orientation)
    goal = sample_goal(1, CUBE, rng)
    opts = EpisodeOptions(duration=4.0, max_plans=1, **_DETERMINISTIC)
    res = plan_and_execute(State(robot.default_q, np.zeros(9), start, CUBE), goal, options=opts, sim=scene)
    statuses = [p.status for p in res.plans]
    assert statuses[0] == "start_infeasible" and len(statuses) >= 2
    assert statuses[-1] != "start_infeasible" and statuses.count("start_infeasible") == len(statuses) - 1
    assert any("outside the workspace" in text for _, text in res.events)


def test_cube_level_4_episode_aligns_in_tilts_and_turns(robot, scene):
    """A start whose down face is not the goal's: the align steps (alignment_steps) tilt the cube over onto
    the goal's down face one plan at a time, at the centre, before the plan to the goal."""
    from rrc_opt.planning.alignment import alignment_steps, resting_orientation

    rng = np.random.default_rng(4)
    start = sample_initial_pose(CUBE, rng)
    goal = sample_goal(4, CUBE, rng)
    steps = alignment_steps(start.orientation, goal.pose.orientation, CUBE)
    down = lambda q: np.round(Rotation.from_quat(q).inv().apply([0, 0, -1]))  # noqa: E731
    target = resting_orientation(goal.pose.orientation, CUBE)
    assert len(steps) >= 2 and not np.all(down(start.orientation) == down(target))
    res = plan_and_execute(State(robot.default_q, np.zeros(9), start, CUBE), goal,
                           options=EpisodeOptions(duration=20.0, **_DETERMINISTIC), sim=scene)
    texts = [text for _, text in res.events]
    to_go = [int(t.split("(")[1].split()[0]) for t in texts if t.startswith("aligning")]
    assert to_go[0] == len(steps) and to_go == sorted(to_go, reverse=True) and len(to_go) >= 2
    # The first plan to the goal itself starts from the cube resting on the goal's down face, at the centre.
    first = res.plans[len(to_go)]
    assert np.all(down(first.quaternions[0]) == down(target))
    assert np.hypot(*first.positions[0][:2]) < 0.03 and abs(first.positions[0][2] - CUBE.min_height) < 2e-3
    assert "trajectory done; holding" in texts
