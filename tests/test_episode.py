"""The episode loop: plan, approach, grasp, track, hold, re-plan; move-to-centre, align and regrasp, in
MuJoCo at 1 kHz."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rrc_opt import CUBE, CUBOID, InvalidInputError, Pose, State, evaluate_state, sample_goal, sample_initial_pose
from rrc_opt.control import ControlOptions, EpisodeOptions, plan_and_execute
from rrc_opt.control.episode import orientation_correction
from rrc_opt.model.mujoco_scene import SceneOptions, build_scene
from rrc_opt.planning import PlanOptions
from rrc_opt.traj.optimize import OptOptions


@pytest.fixture(scope="module")
def scene():
    return build_scene("cube")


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


def test_tilt_correction_turns_the_object_level_and_keeps_its_turn_about_the_vertical():
    """The turn brings the object axis nearest the vertical exactly onto it, about a horizontal axis (so no
    turn about the vertical), by the angle between them; a level pose needs none."""
    from rrc_opt.control.runner import tilt_correction

    rng = np.random.default_rng(11)
    for _ in range(50):
        pose = Pose([0.0, 0.0, 0.05], Rotation.random(random_state=rng).as_quat())
        rotvec = tilt_correction(pose)
        assert rotvec[2] == 0.0
        turned = (Rotation.from_rotvec(rotvec) * Rotation.from_quat(pose.orientation)).as_matrix()
        assert np.max(np.abs(turned[2])) == pytest.approx(1.0, abs=1e-12)  # an axis vertical: level
        k = int(np.argmax(np.abs(pose.rotation[2])))
        assert np.linalg.norm(rotvec) == pytest.approx(np.arccos(abs(pose.rotation[2, k])), abs=1e-12)
        assert np.linalg.norm(rotvec) <= np.arccos(1 / np.sqrt(3)) + 1e-12  # never past the nearest axis
    yaw = Rotation.from_euler("xz", [np.pi / 2, 0.7])  # on a side face, turned about the vertical
    assert np.linalg.norm(tilt_correction(Pose([0.0, 0.0, 0.05], yaw.as_quat()))) < 1e-12


def test_a_cube_carried_tilted_is_levelled_before_it_is_set_down():
    """Cube level 1 #2, carried 15 mm above the floor: the cube turns by about 19 degrees in the grasp on the way
    to the goal. Lowered so, it lands on an edge and falls flat 8 mm from the goal; levelled first
    (``place_level``), it ends within 1 mm. (Carried 3 mm above the floor, the default, it sets down 1-2 mm
    from the goal either way.)"""
    from rrc_opt.evaluation.problems import episode_problem

    state, goal = episode_problem("cube", 1, 2)
    opts = EpisodeOptions(duration=4.0, plan=PlanOptions(seed=2), carry_height=0.015)
    errors = {}
    for level in (True, False):
        res = plan_and_execute(state, goal, options=dataclasses.replace(opts, place_level=level))
        assert "placed at the goal; waiting" in [e for _, e in res.events]
        errors[level] = float(np.linalg.norm(res.final_pose.position - goal.pose.position))
    assert errors[True] < 1e-3 < 5e-3 < errors[False], errors


def test_episode_options_are_checked():
    for bad in (dict(duration=0.0), dict(drop_distance=-1.0), dict(tip_gain=1.5), dict(max_plans=0),
                dict(centre_radius=-0.1), dict(plan="fast"), dict(max_preliminary=1.5),
                dict(tip_rotation_gain=-0.1), dict(tip_rotation_gain=True), dict(tip_max_rotation=-1.0),
                dict(direct_first="cube"), dict(direct_first=("sphere",)), dict(direct_first=1),
                dict(control_period=0.0), dict(contact_settle=-0.1), dict(motion_timing="fast"),
                dict(scene="cube"), dict(direct_tolerance=-0.01)):
        with pytest.raises(InvalidInputError):
            EpisodeOptions(**bad)
    assert EpisodeOptions().goes_direct("cube") and EpisodeOptions().goes_direct("cuboid")
    assert not EpisodeOptions(direct_first=("cube",)).goes_direct("cuboid")
    assert not EpisodeOptions(direct_first=()).goes_direct("cube")
    assert EpisodeOptions().free_motion("cube") is not None and EpisodeOptions().free_motion("cuboid") is not None
    assert EpisodeOptions(timed_moves=("cube",)).free_motion("cuboid") is None
    assert EpisodeOptions(timed_moves=True, motion_timing=None).free_motion("cube") is None
    with pytest.raises(InvalidInputError):
        EpisodeOptions(timed_moves=("cube", 3))


def test_plan_and_execute_rejects_bad_input(robot):
    state = State(robot.default_q, np.zeros(9), Pose([0, 0, CUBE.min_height]), CUBE)
    goal = sample_goal(2, CUBE, 0)
    with pytest.raises(InvalidInputError):
        plan_and_execute(state, "goal")
    with pytest.raises(InvalidInputError):
        plan_and_execute(state, sample_goal(2, CUBOID, 0))
    with pytest.raises(InvalidInputError):
        plan_and_execute(state, goal, platform=build_scene("cuboid"))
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
    res = plan_and_execute(state, goal, options=EpisodeOptions(duration=12.0, **_DETERMINISTIC), platform=scene)
    assert res.steps == 12000
    assert res.final_cost < 0.01  # the cube is held within ~2 mm of the goal at the end
    assert res.events[-1][1] == "episode over"
    times = [t for t, _ in res.events]
    assert times == sorted(times)
    assert any(text == "trajectory done; holding" for _, text in res.events)
    # Straight to the goal first; to the centre first only when that plan was not usable (and only from
    # a start beyond centre_radius).
    far = np.hypot(*start.position[:2]) > EpisodeOptions().centre_radius
    before_grasp = [text for _, text in res.events[: [text for _, text in res.events].index("grasped")]]
    direct = res.plans[0].found and res.plans[0].cost <= EpisodeOptions().direct_tolerance
    assert ("moving the object to the centre" in before_grasp) == (far and not direct)
    # The reward is minus the summed per-step cost: its mean lies within the costs sampled every 10 ms.
    trace = res.cost_trace
    assert trace.shape == (1200, 2)
    assert trace[:, 1].min() - 1e-9 <= res.mean_cost <= trace[:, 1].max() + 1e-9
    assert res.reward == pytest.approx(-10.0 * trace[:, 1].sum(), rel=0.02)
    assert res.reward > -0.5 * 12000 * trace[0, 1]  # better than holding the start pose for the episode
    # The goal is reached: the first step within 0.02 lies where the 10 ms trace first comes within it.
    assert res.reach_time is not None
    first = trace[np.argmax(trace[:, 1] <= 0.02), 0]
    assert first - 0.01 - 1e-9 <= res.reach_time <= first + 1e-9


def test_cube_level_2_episode_with_object_pose_feedback(robot, scene):
    """The feedback path of the episode (object references along the trajectory and while holding) runs
    end to end and still brings the cube to the goal."""
    rng = np.random.default_rng(0)
    start = sample_initial_pose(CUBE, rng)
    goal = sample_goal(2, CUBE, rng)
    control = ControlOptions(kp_pos=20.0, kd_pos=0.5, kp_rot=0.05, kd_rot=0.002)
    res = plan_and_execute(State(robot.default_q, np.zeros(9), start, CUBE), goal,
                           options=EpisodeOptions(duration=8.0, control=control, **_DETERMINISTIC), platform=scene)
    assert res.final_cost < 0.01 and res.drops == 0
    assert any(text == "trajectory done; holding" for _, text in res.events)


def test_cube_level_1_episode_carries_places_and_lets_go(robot, scene):
    rng = np.random.default_rng(0)
    start = sample_initial_pose(CUBE, rng)
    goal = sample_goal(1, CUBE, rng)
    state = State(robot.default_q, np.zeros(9), start, CUBE)
    opts = EpisodeOptions(duration=10.0, stop_at="placed at the goal", **_DETERMINISTIC)
    res = plan_and_execute(state, goal, options=opts, platform=scene)
    assert res.events[-2][1] == "placed at the goal; waiting" and res.steps < 10000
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
    opts = EpisodeOptions(duration=8.0, plan=dataclasses.replace(_DETERMINISTIC["plan"], regrasp="always"),
                          count_planning_time=False)
    res = plan_and_execute(state, goal, options=opts, platform=scene)
    texts = [text for _, text in res.events]
    assert "set down for a regrasp" in texts and "trajectory done; holding" in texts
    first, second = res.plans[0], res.plans[1]
    assert first.follow_up is not None and second.follow_up is None
    # The second plan starts where the cube was set down: at the via pose, resting on the floor.
    p = second.positions[0]
    assert np.linalg.norm(p[:2] - first.set_down_pose.position[:2]) < 0.01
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
    res = plan_and_execute(State(robot.default_q, np.zeros(9), start, CUBE), goal, options=opts, platform=scene)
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
    state = State(robot.default_q, np.zeros(9), start, CUBE)
    # Straight to the goal first: here that plan does not end near it, so the align steps come next.
    probe = plan_and_execute(state, goal, options=EpisodeOptions(duration=20.0, stop_at="aligning"), platform=scene)
    assert len(probe.plans) == 1 and probe.events[-2][1].startswith("aligning")
    assert not (probe.plans[0].found and probe.plans[0].cost <= EpisodeOptions().direct_tolerance)
    assert probe.steps == round(1000 * probe.plans[0].stats.work_time)  # the robot waited for that plan alone
    assert probe.planning_time == pytest.approx(probe.plans[0].stats.work_time)
    res = plan_and_execute(state, goal, platform=scene, options=EpisodeOptions(
        duration=20.0, stop_at="trajectory done", direct_first=False, **_DETERMINISTIC))
    texts = [text for _, text in res.events]
    to_go = [int(t.split("(")[1].split()[0]) for t in texts if t.startswith("aligning")]
    assert to_go[0] == len(steps) and to_go == sorted(to_go, reverse=True) and len(to_go) >= 2
    # The first plan to the goal itself starts from the cube resting on the goal's down face, at the centre.
    first = res.plans[len(to_go)]
    assert np.all(down(first.quaternions[0]) == down(target))
    assert np.hypot(*first.positions[0][:2]) < 0.03 and abs(first.positions[0][2] - CUBE.min_height) < 2e-3
    assert "trajectory done; holding" in texts



def test_reward_is_the_cost_summed_over_every_step():
    """The episode's reward, summed per control period from the scene's buffer, is minus the RRC cost of
    the object's pose after each of the 1 kHz steps, as an independent recording of every step gives it;
    and the first step within 0.02 is the reach time."""
    from rrc_opt.evaluation import EpisodeSpec
    from rrc_opt.evaluation.recording import record_episode

    spec = EpisodeSpec("cube", 1, 0, duration=3.0)  # reaches its goal at about 2.2 s
    rec = record_episode(spec, interval=0.001)
    steps = rec.result.steps
    assert steps == 3000 and len(rec.times) == steps + 1  # the start, then every step
    costs = [evaluate_state(rec.goal, Pose(p, q)) for p, q in zip(rec.object_positions[1:],
                                                                     rec.object_orientations[1:])]
    assert rec.result.reward == pytest.approx(-float(np.sum(costs)), rel=1e-9)
    within = np.flatnonzero(np.array(costs) <= 0.02)
    assert len(within) and rec.result.reach_time == pytest.approx((within[0] + 1) * 0.001)


def test_free_moves_are_timed_within_the_limits(robot, scene, cube_planner):
    """A move of the fingers alone takes the duration its timing law gives (joint speed and the torque
    limits of FREE_MOTION), not a fixed time; the joints end where it was going; without motion_timing it
    takes the fixed duration."""
    from rrc_opt.control.options import FREE_MOTION
    from rrc_opt.control.runner import EpisodeRunner
    from rrc_opt.task import Goal
    from rrc_opt.traj.timing import time_parametrize

    goal = Goal(Pose([0.0, 0.0, 0.05]), 2, CUBE)
    q0 = robot.default_q
    q1 = q0 + np.r_[0.3, -0.2, 0.3, 0.0, 0.0, 0.0, -0.2, 0.1, 0.2]
    timed = time_parametrize(np.stack([q0, q1]), np.zeros((2, 3)), np.tile([0.0, 0, 0, 1], (2, 1)), robot,
                             FREE_MOTION).trajectory
    assert timed is not None
    peak = np.abs(timed.sample(1000.0)["dq"]).max()
    assert peak <= 10.0 + 1e-6
    for options, steps in ((EpisodeOptions(), len(timed.sample(1000.0)["t"])),  # a step per 1 kHz sample
                           (EpisodeOptions(motion_timing=None), 400)):
        scene.reset(q0)
        runner = EpisodeRunner(scene, goal, options, cube_planner)
        scene.set_pd_gains(options.control.kp, options.control.kd)
        runner.free_move([q0, q1], 0.4)
        assert runner.steps == steps
        runner.hold(q1, 0.3)
        np.testing.assert_allclose(scene.joint_positions(), q1, atol=0.02)
    scene.set_pd_gains(0.0, 0.0)
    assert timed.duration < 0.4  # faster than the fixed move here


def test_a_free_move_through_a_repeated_via_point_is_timed_leg_by_leg(robot, scene, cube_planner, monkeypatch):
    """A via point that repeats the one before (an IK solution unchanged to rounding) is no leg of its own: a
    move timed leg by leg (as where one spline would swing out into the wall) goes through the others, and
    the joints end at the last (cube level 3 #0: such a leg was timed alone and raised)."""
    from rrc_opt.control.runner import EpisodeRunner
    from rrc_opt.task import Goal

    goal = Goal(Pose([0.0, 0.0, 0.05]), 2, CUBE)
    q0 = robot.default_q
    q1 = q0 + np.r_[0.2, -0.1, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    q2 = q1 + np.r_[0.0, 0.0, 0.0, 0.2, 0.1, -0.1, 0.0, 0.0, 0.0]
    scene.reset(q0)
    runner = EpisodeRunner(scene, goal, EpisodeOptions(), cube_planner)
    monkeypatch.setattr(runner, "swings_out", lambda Q, Sq: True)
    path = runner.free_path([q0, q1, q1 + 1e-9, q2], 0.4)
    assert path.samples is not None
    legs = [runner.timed(np.stack(leg), runner.o.motion_timing)[0] for leg in ((q0, q1), (q1, q2))]
    assert len(path.samples[0]) == len(legs[0]) + len(legs[1]) - 1  # two legs, from rest to rest
    np.testing.assert_allclose(path.samples[0][-1], q2, atol=1e-9)
    assert len(runner.free_path([q0, q0 + 1e-9], 0.4).samples[0]) == 0  # no move at all


@pytest.mark.parametrize("in_one", [False, True])
@pytest.mark.parametrize("obj, level, index", [("cube", 4, 0), ("cuboid", 2, 5), ("cube", 2, 3)])
def test_the_approach_reaches_the_contacts_without_moving_the_object(robot, obj, level, index, in_one):
    """No finger sweeps through the object on its way to a grasp (cube level 4 #0: the fingers cross the arena
    to a cube far from the centre; a straight move in joint space pushed it 21 mm into the wall), and no tip
    is held back by the floor on its way in to a contact lower than its sphere's radius (cuboid level 2 #5:
    a tip stopped 30 mm short, and the other pushed the cuboid 10 mm against it). When the forces are on,
    the object lies where the plan found it and every active fingertip is at its contact."""
    from rrc_opt.evaluation.problems import episode_problem

    state, goal = episode_problem(obj, level, index)
    scene = build_scene(obj)
    options = EpisodeOptions(duration=10.0, stop_at="grasped", approach_in_one=in_one)
    res = plan_and_execute(state, goal, options=options, platform=scene)
    assert "grasped" in [e for _, e in res.events]
    plan = res.plans[-1]
    assert plan.grasp is not None
    start = plan.poses[0]
    assert np.linalg.norm(res.final_pose.position - start.position) < 0.003
    tips = robot.fingertip_positions(scene.joint_positions())
    err = np.linalg.norm(tips - plan.grasp.tip_targets(start), axis=1)[plan.grasp.active]
    assert err.max() < 0.004, err


def test_an_approach_in_one_move_is_quicker():
    """Through the pre-grasp points in to the contacts without stopping there (``approach_in_one``), cube level
    2 #3 is grasped sooner than with a stop there; the forces come on at the same contacts."""
    from rrc_opt.evaluation.problems import episode_problem

    state, goal = episode_problem("cube", 2, 3)
    runs = [plan_and_execute(state, goal, options=EpisodeOptions(duration=3.0, stop_at="grasped", approach_in_one=one))
            for one in (False, True)]
    t_stop, t_one = (next(t for t, e in r.events if e == "grasped") for r in runs)
    assert t_one < t_stop - 0.05
    assert np.array_equal(runs[0].plans[-1].grasp.points, runs[1].plans[-1].grasp.points)


def test_an_approach_made_while_planning_is_not_made_again(robot, monkeypatch):
    """Cube level 2 #1: the fingers go over the cube and in to its contacts while the plan is made; pressing on
    it, the measured tips end more than 2 mm from where the move went, and the approach went up, over and in
    once more (0.61 s). It goes on from the reference the first move ended at: no second move, the forces
    ramp up at once, and every active tip is at its contact when they are on."""
    from rrc_opt.control.runner import EpisodeRunner
    from rrc_opt.evaluation.problems import episode_problem

    moves = []
    run_free = EpisodeRunner.run_free

    def recorded(self, path, steps=None):
        t = self.steps * self.dt
        out = run_free(self, path, steps)
        moves.append((t, self.steps * self.dt))
        return out

    monkeypatch.setattr(EpisodeRunner, "run_free", recorded)
    state, goal = episode_problem("cube", 2, 1)
    scene = build_scene("cube")
    options = EpisodeOptions(duration=3.0, stop_at="grasped", plan=PlanOptions(seed=1))  # the runner's episode
    res = plan_and_execute(state, goal, options=options, platform=scene)
    grasped = next(t for t, e in res.events if e == "grasped")
    assert len(moves) == 1 and moves[0][1] < grasped  # one move, made while planning
    assert grasped == pytest.approx(moves[0][1] + options.contact_settle + options.grasp_ramp, abs=2e-3)
    plan = res.plans[-1]
    tips = robot.fingertip_positions(scene.joint_positions())
    err = np.linalg.norm(tips - plan.grasp.tip_targets(plan.poses[0]), axis=1)[plan.grasp.active]
    assert err.max() < 0.004, err


def test_an_object_held_in_the_goal_region_is_not_let_go(robot):
    """Cube level 4 #0 is held at its goal from about 10 s. The tips' adjustments of a fraction of a millimetre
    are not followed by the object, and the pose the reference holds it at moves on without it; at 26.45 s it
    lay 3 cm from that pose with the object itself at the goal (cost 0.0006), and the loop let go of it. No drop
    is counted while the object is in the goal region, and it is still there at the end."""
    from rrc_opt.control.runner import REACH_COST
    from rrc_opt.evaluation.problems import episode_problem

    state, goal = episode_problem("cube", 4, 0)
    res = plan_and_execute(state, goal, options=EpisodeOptions(duration=28.0, plan=PlanOptions(seed=0)),
                           platform=build_scene("cube"))
    t, cost = res.cost_trace[:, 0], res.cost_trace[:, 1]
    held_from = max(s for s, e in res.events if e.startswith("trajectory done"))
    assert held_from < 20.0
    for s, e in res.events:
        if e.startswith("object dropped"):
            assert cost[np.searchsorted(t, s) - 1] > REACH_COST, (s, e)
    assert res.final_cost <= REACH_COST
    assert np.all(cost[t > held_from + 5.0] <= REACH_COST)


def test_a_plan_made_during_a_release_is_charged_what_is_left_of_its_time():
    """Cube level 4 #10 aligns in steps, releasing the cube at the centre between them. The plan after a
    release is made from the state as the forces went off and runs while the fingers go home: the robot then
    waits only for the planning time left after the release, and the planning time charged over the episode
    is that of every plan less what ran during the releases."""
    import re

    from rrc_opt.evaluation.problems import episode_problem

    state, goal = episode_problem("cube", 4, 10)
    res = plan_and_execute(state, goal, options=EpisodeOptions(duration=4.0, plan=PlanOptions(seed=10)),
                           platform=build_scene("cube"))
    waits, ahead = [], 0
    for t, e in res.events:
        m = re.match(r"plan \d+: .*, (\d+) ms(?: \((\d+) ms after the release\))?$", e)
        if m is None:
            continue
        work = int(m.group(1)) / 1e3
        if m.group(2) is None:
            waits.append(work)
            continue
        ahead += 1
        released = [s for s, f in res.events if s <= t and f.startswith("at the centre; releasing")][-1]
        took = t - released  # the release, from the forces going off to the plan
        assert took > 0.2  # the forces ramp down, the tips back off and go up
        assert int(m.group(2)) / 1e3 == pytest.approx(max(0.0, work - took), abs=1.5e-3)
        waits.append(int(m.group(2)) / 1e3)
    assert ahead >= 1
    assert res.planning_time == pytest.approx(sum(waits), abs=2e-3 * len(waits))
    assert res.planning_time < sum(p.stats.work_time for p in res.plans) - 0.2


def test_the_fingers_start_towards_the_first_grasp_while_the_plan_is_made(scene):
    """Cube level 1 #10: the first plan tries one grasp, picked a few ms into its 0.3 s of planning. With
    ``approach_while_planning`` the fingers set off towards that grasp then: the same plan is carried out,
    grasped earlier by the planning time after the pick, and the approach no longer goes up and down again
    from the pre-grasp points; without it, they wait for the whole plan where they are."""
    from rrc_opt.evaluation.problems import episode_problem

    state, goal = episode_problem("cube", 1, 10)
    runs = [plan_and_execute(state, goal, options=EpisodeOptions(duration=3.0, stop_at="grasped",
                                                                 approach_while_planning=on), platform=scene)
            for on in (False, True)]
    before, after = runs
    stats = before.plans[0].stats
    assert stats.grasps_tried == 1 and stats.first_grasp is before.plans[0].grasp
    assert 0.0 < stats.first_grasp_time < 0.05 < stats.work_time
    assert after.plans[0].cost == before.plans[0].cost
    assert np.array_equal(after.plans[0].grasp.points, before.plans[0].grasp.points)
    t_before, t_after = (next(t for t, e in r.events if e == "grasped") for r in runs)
    # Within a control period (5 ms) and a step, as each wait rounds to them.
    assert t_before - t_after == pytest.approx(stats.work_time - stats.first_grasp_time, abs=6e-3)
    # The charged planning time is the plan's, whether the fingers wait or move meanwhile.
    assert after.planning_time == pytest.approx(before.planning_time, abs=1e-9)
    # Grasped, the cube is held where it lay in both.
    for r in runs:
        assert np.linalg.norm(r.final_pose.position - state.object_pose.position) < 2e-3


def test_a_timed_approach_does_not_swing_out_into_the_wall():
    """Cuboid level 1 #13 lies radially at 15 cm from the centre; one contact is on its outer end. One timed
    spline through the approach's via points swings that finger out to the wall (its tip came to rest on the
    wall's top, 55 mm from its contact, and the cuboid was lifted by the other finger alone). Timed leg by
    leg, every active tip reaches its contact."""
    from rrc_opt.evaluation.problems import episode_problem

    state, goal = episode_problem("cuboid", 1, 13)
    scene = build_scene("cuboid")
    res = plan_and_execute(state, goal, options=EpisodeOptions(duration=3.0, stop_at="grasped", timed_moves=True),
                           platform=scene)
    plan = res.plans[-1]
    g, pose = plan.grasp, plan.poses[0]
    contacts = (g.points - g.normals * g.tip_radius) @ pose.rotation.T + pose.position
    gaps = np.linalg.norm(scene.fingertip_positions() - contacts, axis=1)[g.active]
    assert len(gaps) >= 2 and np.all(gaps < 3e-3), gaps


def test_a_hold_away_from_the_goal_that_comes_no_nearer_is_given_up():
    """Cube level 4 #12: its last align step's plan ends with the cube at its goal, and in the
    grasp it sags and turns away from it. With ``retry_cost`` the loop lets go once the cost has not fallen
    for ``stall_time`` while the cost over the time left is worth another try; that is not counted as a drop.
    Without, the cube is held there."""
    from rrc_opt.control.options import FREE_MOTION
    from rrc_opt.evaluation.problems import episode_problem

    state, goal = episode_problem("cube", 4, 12)
    # The options the case was traced with: fingers home between steps, smooth free moves, no moves while planning.
    smooth = dataclasses.replace(FREE_MOTION, profile="smooth")
    opts = EpisodeOptions(duration=120.0, plan=PlanOptions(seed=12), retry_cost=5.0, home_between_steps=True,
                          approach_while_planning=False, motion_timing=smooth, stop_at="held away from the goal",
                          contact_settle=0.05, grasp_ramp=0.1, direct_first=("cube",), approach_in_one=False,
                          scene=SceneOptions(tip_condim=3))
    res = plan_and_execute(state, goal, options=opts)
    t_stop, text = res.events[-2]  # the last is "episode over"
    assert text.startswith("held away from the goal")
    t_hold = [t for t, e in res.events if e == "trajectory done; holding"][-1]
    assert t_stop - t_hold >= opts.stall_time - 1e-9
    tr = res.cost_trace
    during = tr[(tr[:, 0] > t_hold) & (tr[:, 0] <= t_stop)]
    last = during[during[:, 0] > t_stop - opts.stall_time, 1]
    assert last.min() > 0.02 and last[-1] * (opts.duration - t_stop) > opts.retry_cost
    assert last.min() >= during[during[:, 0] <= t_stop - opts.stall_time, 1].min() - 0.005 - 1e-3
    drops_before = sum(e == "object dropped; releasing" for _, e in res.events)
    assert res.drops == drops_before
    held = plan_and_execute(state, goal, options=dataclasses.replace(opts, retry_cost=None, duration=t_stop + 3.0))
    assert not any(e.startswith("held away") for _, e in held.events)
    assert held.steps == int(round((t_stop + 3.0) * 1000))


@pytest.mark.parametrize("obj,level,index", [("cube", 4, 0), ("cube", 4, 3), ("cuboid", 3, 1)])
def test_the_robot_never_stands_still_for_a_plan_longer_than_the_bound(obj, level, index):
    """Every stretch the robot stands still waiting for a plan is recorded (without
    ``approach_while_planning`` they add up to the planning time charged) and none is longer than
    ``max_plan_wait``; each begins at a plan's event and lasts no longer than that plan's time."""
    from rrc_opt.control.episode import max_plan_wait
    from rrc_opt.evaluation.problems import episode_problem

    state, goal = episode_problem(obj, level, index)
    sim = build_scene(obj)
    for awp in (True, False):
        options = EpisodeOptions(duration=12.0, approach_while_planning=awp, plan=PlanOptions(seed=index))
        res = plan_and_execute(state, goal, options=options, platform=sim)
        bound = max_plan_wait(options)
        plan_events = [t for t, e in res.events if e.startswith("plan ")]
        assert len(res.plans) >= 2 and len(res.plan_waits) >= 1
        for t, d in res.plan_waits:
            assert 0.0 < d <= bound
            k = max(i for i, te in enumerate(plan_events) if te <= t + 1e-9)  # the plan it waits for
            assert d <= res.plans[k].stats.work_time + 1e-9
        total = sum(d for _, d in res.plan_waits)
        if awp:
            assert total <= res.planning_time + 1e-9
        else:  # (each wait rounds to a step)
            assert total == pytest.approx(res.planning_time, abs=1e-3 * len(res.plans))
