import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from verify import box_distance, collision_free, tips_pinocchio

from rrc_opt import CUBE, CUBOID, Goal, InvalidInputError, Pose, State, evaluate_state, sample_goal
from rrc_opt import geometry as se3
from rrc_opt.grasp.grasp import MAX_PINCH_SPIN, Grasp, pinch_turn_check
from rrc_opt.grasp.sampler import GraspOptions
from rrc_opt.planning import Plan, PlanOptions, PlanStats
from rrc_opt.planning.alignment import resting_orientation
from rrc_opt.planning.timing_stage import time_plan
from rrc_opt.task import goal_cost as goal_cost_function
from rrc_opt.traj.optimize import OptOptions
from rrc_opt.traj.rrt import PLANNERS, RRTOptions
from rrc_opt.traj.timing import TimingOptions
from rrc_opt.workspace import ARENA_RADIUS


def problem(obj, level, seed, robot):
    """A seeded problem: the object near the centre, on the floor, aligned with the goal for level 4."""
    rng = np.random.default_rng(seed)
    goal = sample_goal(level, obj, rng)
    xy = rng.uniform(-0.02, 0.02, 2)
    if level == 4:
        q = resting_orientation(goal.pose.orientation, obj)
    else:
        q = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi)).as_quat()
    start = Pose([xy[0], xy[1], obj.min_height], q)
    return State(robot.default_q, np.zeros(9), start, obj), goal


def verify_path(robot, planner, plan, state, goal, substeps=4):
    """Independent re-verification of a returned path (nodes and edges at a finer resolution); for a
    regrasp plan, of both its paths, the second from the via pose on the floor."""
    if plan.follow_up is not None:
        info = plan.stats.regrasp
        via = plan.set_down_pose
        corners = via.transform(planner.obj.corners)
        assert abs(corners[:, 2].min()) < 1e-9  # resting on the floor
        np.testing.assert_allclose(plan.positions[-1][:2], via.position[:2], atol=1e-12)
        assert se3.rotation_angle(plan.quaternions[-1], via.orientation) < 1e-9
        first_goal = Goal(Pose(info.first_goal, state.object_pose.orientation), 3, planner.obj)
        check_path(robot, planner, plan, state, first_goal, info.first_cost, info.first_tolerance, substeps)
        assert plan.cost == plan.follow_up.cost and plan.tolerance == plan.follow_up.tolerance
        _OPTIONS[id(plan.follow_up)] = _OPTIONS[id(plan)]
        follow = State(state.q, np.zeros(9), via, planner.obj)
        return verify_path(robot, planner, plan.follow_up, follow, goal, substeps)
    return check_path(robot, planner, plan, state, goal, plan.cost, plan.tolerance, substeps)


def check_path(robot, planner, plan, state, goal, plan_cost, tolerance, substeps):
    obj = planner.obj
    g = plan.grasp
    P, Q, J = plan.positions, plan.quaternions, plan.joints
    assert len(P) == len(Q) == len(J) >= 1
    np.testing.assert_allclose(P[0], state.object_pose.position, atol=1e-12)
    assert se3.rotation_angle(Q[0], state.object_pose.orientation) < 1e-9
    np.testing.assert_allclose(J[0], g.q)
    cost = evaluate_state(goal, Pose(P[-1], Q[-1]))
    assert cost == pytest.approx(plan_cost, abs=1e-7)  # acos near 1 amplifies round-off
    assert cost <= tolerance + 1e-7
    o = planner_options(plan)
    max_step = o.rrt.max_joint_step if plan.produced_by in ("rrt", "roadmap") else o.optimize.max_joint_step
    assert np.all(np.abs(np.diff(J, axis=0)) <= max_step + 1e-12)
    allowed = [(f"tip_{n}", o) for k, n in enumerate(("0", "120", "240")) if g.active[k] for o in ("object", "floor")]
    worst_drift = 0.0
    for i in range(len(P)):
        ts = [0.0] if i == len(P) - 1 else np.arange(substeps) / substeps
        for t in ts:
            j = J[i] if t == 0 else (1 - t) * J[i] + t * J[i + 1]
            if t == 0:
                p, q = P[i], Q[i]
            else:
                Pi, Qi = se3.interpolate(P[i], Q[i], P[i + 1], Q[i + 1], [t])
                p, q = Pi[0], Qi[0]
            pose = Pose(p, q)
            assert np.all(j >= robot.lower - 1e-9) and np.all(j <= robot.upper + 1e-9)
            corners = pose.transform(obj.corners)
            # At knots on or above the floor; between them within the interpolation's chord error.
            assert corners[:, 2].min() >= (-1e-6 if t == 0 else -1e-3)
            assert np.hypot(corners[:, 0], corners[:, 1]).max() <= ARENA_RADIUS + 1e-9
            tips = tips_pinocchio(robot, j)
            targets = g.tip_targets(pose)
            drift = np.linalg.norm(tips[g.active] - targets[g.active], axis=1).max()
            if t == 0:
                assert drift < 1e-6  # nodes hold the grasp exactly
                d = box_distance(tips[g.active], p, q, obj.half_size)
                np.testing.assert_allclose(d, g.tip_radius, atol=1e-6)
            worst_drift = max(worst_drift, drift)
            ok, dist = collision_free(planner.collision, j, pose, allowed)
            if t == 0:
                assert ok, {k: v for k, v in dist.items() if v < 0}
            else:
                # Between nodes the joints are interpolated linearly: a small drift, still no real collision.
                assert min(dist.values()) > -1e-3
    assert worst_drift < 1e-3
    if g.n_active == 2:  # two point contacts cannot turn the object about their line
        a, b = g.points[g.active]
        line = (b - a) / np.linalg.norm(b - a)
        R = Rotation.from_quat(Q)
        for i in range(len(Q) - 1):
            w = (R[i + 1] * R[i].inv()).as_rotvec()
            assert abs(w @ R[i].apply(line)) <= MAX_PINCH_SPIN * np.linalg.norm(w) + 1e-9
    return worst_drift


_OPTIONS = {}


def planner_options(plan):
    return _OPTIONS[id(plan)]


@pytest.mark.parametrize("mode", ["rrt_only", "opt_first"])
@pytest.mark.parametrize("level", [2, 3, 4])
def test_paths_pass_independent_verification(robot, planner, level, mode):
    opts = PlanOptions(budget=5.0, seed=3, mode=mode)
    found = 0
    for seed in range(6):
        state, goal = problem(planner.obj, level, seed, robot)
        plan = planner.plan(state, goal, options=opts)
        _OPTIONS[id(plan)] = opts
        assert plan.status in ("success", "goal_not_reached", "budget_exceeded")
        if plan.found:
            found += 1
            verify_path(robot, planner, plan, state, goal)
            straight = se3.distance(plan.positions[0], plan.quaternions[0], plan.positions[-1], plan.quaternions[-1])
            assert plan.length >= straight - 1e-9
            if mode == "rrt_only":
                assert plan.produced_by == "rrt" and len(plan.raw_positions) == len(plan.positions)
            else:
                assert plan.produced_by in ("opt", "rrt+opt", "rrt")
                stats = plan.stats if plan.follow_up is None else plan.stats.regrasp.first  # a regrasp: its first plan
                assert len(stats.opt_status) >= 1
    assert found >= 5


@pytest.mark.parametrize("variant", PLANNERS)
def test_every_planner_variant_passes_independent_verification(robot, planner, variant):
    opts = PlanOptions(budget=5.0, seed=4, mode="rrt_only", timing=None, rrt=RRTOptions(planner=variant))
    found = 0
    for seed in range(6):
        state, goal = problem(planner.obj, 4, seed, robot)
        plan = planner.plan(state, goal, options=opts)
        _OPTIONS[id(plan)] = opts
        if plan.found:
            found += 1
            verify_path(robot, planner, plan, state, goal)
    assert found >= 5


def test_regrasp_plans_pass_independent_verification(robot, planner):
    # Forced regrasps: each plan carries the object to a via pose on the floor, between the start and the
    # goal, then plans from there with a second grasp; both paths are verified.
    opts = PlanOptions(budget=5.0, seed=2, mode="rrt_only", regrasp="always")
    found = 0
    for seed in range(4):
        state, goal = problem(planner.obj, 4, seed, robot)
        plan = planner.plan(state, goal, options=opts)
        _OPTIONS[id(plan)] = opts
        if plan.found and plan.follow_up is not None:
            found += 1
            verify_path(robot, planner, plan, state, goal)
            f = plan.stats.regrasp.fraction
            assert f in opts.via_fractions
            expected = state.object_pose.position[:2] + f * (goal.pose.position[:2] - state.object_pose.position[:2])
            # The first plan ends inside its goal region around the via point (position cost <= tolerance).
            reach = 2 * ARENA_RADIUS * 2 * opts.tolerance_max
            assert np.linalg.norm(plan.set_down_pose.position[:2] - expected) <= reach
            assert plan.follow_up.trajectory is not None and plan.trajectory is not None
            assert plan.stats.time_total >= plan.stats.regrasp.follow_up.time_total
    assert found >= 3


def test_same_seed_same_plan(robot, planner):
    state, goal = problem(planner.obj, 4, 1, robot)
    # Limits by iterations and nodes, not by time, so that the machine's load cannot change the result.
    opts = PlanOptions(budget=20.0, seed=5, rrt=RRTOptions(budget=10.0), optimize=OptOptions(max_time=20.0))
    a = planner.plan(state, goal, options=opts)
    b = planner.plan(state, goal, options=opts)
    assert a.status == b.status
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.joints, b.joints)
    c = planner.plan(state, goal, options=PlanOptions(budget=20.0, seed=6, rrt=RRTOptions(budget=10.0),
                                                      optimize=OptOptions(max_time=20.0)))
    assert c.status in ("success", "goal_not_reached", "budget_exceeded")


def test_unreachable_goal_fails_within_budget(robot, cube_planner):
    # Turning the cube half a turn about the vertical while lifting it: beyond the reach of one grasp (the
    # fingers' base joints span 1.33 rad, and the cube's cost has no symmetry), with a goal region far
    # too small to settle for less.
    planner = cube_planner
    state = State(robot.default_q, np.zeros(9), Pose([0.0, 0.0, CUBE.min_height]), CUBE)
    goal = Goal(Pose([0.0, 0.0, 0.07], Rotation.from_euler("z", np.pi).as_quat()), 4, CUBE)
    opts = PlanOptions(budget=0.3, tolerance_min=1e-6, tolerance_max=1e-6)
    plan = planner.plan(state, goal, options=opts)
    assert not plan.found
    assert plan.status in ("budget_exceeded", "goal_not_reached")
    assert plan.cost > 0.1
    # The budget runs on the work clock: the loop stops at it, to within the last unit of work it started.
    assert 0.3 <= plan.stats.work_time < 0.3 + 0.01


def test_no_grasp_is_a_status(robot, planner):
    state, goal = problem(planner.obj, 3, 0, robot)
    opts = PlanOptions(budget=0.3, grasp=GraspOptions(use_heuristics=False, n_random=0, max_batches=1))
    plan = planner.plan(state, goal, options=opts)
    assert plan.status == "no_feasible_grasp" and not plan.found and plan.grasp is None


def test_start_in_the_goal_region_is_a_status_and_a_still_path_is_not_timed(robot, planner):
    obj = planner.obj
    pose = Pose([0.01, -0.02, obj.min_height])
    state = State(robot.default_q, np.zeros(9), pose, obj)
    plan = planner.plan(state, Goal(Pose([0.01, -0.02 + 0.005, obj.min_height]), 1, obj), options=PlanOptions())
    assert plan.status == "at_goal" and not plan.found and plan.grasp is None
    assert 0.0 < plan.cost <= plan.tolerance == PlanOptions().tolerance_min
    np.testing.assert_array_equal(plan.positions, [pose.position])
    # A found path that does not move (its start inside a grown goal region) gets no trajectory.
    grasp = next(planner.sampler(GraspOptions()).sample(pose, robot.default_q, 0))
    still = Plan("success", grasp, pose.position[None], pose.orientation[None], grasp.q[None], produced_by="rrt")
    stats = PlanStats()
    still = time_plan(robot, planner.sampler(GraspOptions()), still, TimingOptions(), False, stats)
    assert stats.timing_status == "no_motion" and still.trajectory is None


def test_pinch_turn_check_against_rotation_vectors():
    # Independent formulation: the world rotation vector w of R1 R0^T and the line R0 (b - a); the turn is
    # allowed when |w . line| <= MAX_PINCH_SPIN |w|.
    rng = np.random.default_rng(3)
    points = np.array([[0.0325, 0.01, 0.0], [-0.0325, -0.01, 0.0], [0.0, 0.0, 0.0325]])
    grasp = Grasp(points, -np.sign(points) * (np.abs(points) == 0.0325), [True, True, False], CUBE)
    ok = pinch_turn_check(grasp)
    assert pinch_turn_check(Grasp(points, grasp.normals, [True, True, True], CUBE)) is None
    line = (points[1] - points[0]) / np.linalg.norm(points[1] - points[0])
    agree = 0
    for _ in range(500):
        R0 = Rotation.random(random_state=rng)
        d = R0.apply(line)
        if rng.random() < 0.5:  # axes near the boundary too
            perp = np.cross(d, rng.normal(size=3))
            perp /= np.linalg.norm(perp)
            c = rng.uniform(0.0, 0.2)
            axis = c * d + np.sqrt(1 - c * c) * perp
        else:
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
        w = axis * rng.uniform(0.01, 3.0)
        R1 = Rotation.from_rotvec(w) * R0
        expected = abs(w @ d) <= MAX_PINCH_SPIN * np.linalg.norm(w)
        agree += ok(R0.as_quat(), R1.as_quat()) == expected
    assert agree == 500
    R0 = Rotation.random(random_state=rng)
    about_line = Rotation.from_rotvec(0.5 * R0.apply(line)) * R0
    assert not ok(R0.as_quat(), about_line.as_quat())
    assert ok(R0.as_quat(), R0.as_quat())


def test_start_infeasible_is_a_status(robot, planner):
    obj = planner.obj
    state = State(robot.default_q, np.zeros(9), Pose([0.0, 0.0, obj.min_height - 0.01]), obj)
    plan = planner.plan(state, sample_goal(3, obj, 0), options=PlanOptions())
    assert plan.status == "start_infeasible" and not plan.found
    assert f"lowest corner z = {-0.01:.4f} m" in plan.stats.start_violation


def test_goal_cost_function_equals_evaluate_state(planner):
    rng = np.random.default_rng(2)
    for level in (1, 2, 3, 4):
        goal = sample_goal(level, planner.obj, rng)
        cost = goal_cost_function(goal)
        for _ in range(100):
            p = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1])
            q = Rotation.random(random_state=rng).as_quat()
            assert cost(p, q) == pytest.approx(evaluate_state(goal, Pose(p, q)), abs=1e-12)


def test_options_validation():
    for bad in (dict(budget=0), dict(max_attempts=0), dict(tolerance_min=0.5, tolerance_max=0.1), dict(grasp_share=0),
                dict(regrasp="sometimes"), dict(via_fractions=(0.0,)), dict(via_fractions=[0.5]), dict(via_lift=-0.01)):
        with pytest.raises(InvalidInputError):
            PlanOptions(**bad)
    for bad in (dict(planner="prm"), dict(step_position=-1), dict(goal_bias=2), dict(max_nodes=0),
                dict(budget=float("nan"))):
        with pytest.raises(InvalidInputError):
            RRTOptions(**bad)
    t = PlanOptions()
    assert t.tolerance(0) == pytest.approx(0.01) and t.tolerance(9) == pytest.approx(0.73)


def test_plan_rejects_wrong_object(robot, cube_planner):
    p = cube_planner
    state = State(robot.default_q, np.zeros(9), Pose([0, 0, 0.01]), CUBOID)
    with pytest.raises(InvalidInputError):
        p.plan(state, sample_goal(1, CUBOID, 0))


@pytest.mark.parametrize("beyond, ok", [(0.0015, True), (0.003, False)])
def test_start_touching_the_wall_is_moved_in_by_a_little(robot, planner, beyond, ok):
    """A measured start whose farthest corner lies up to START_SINK_TOLERANCE beyond the arena radius (the
    simulated wall is a polygon) is planned from the object moved in by that much; farther out, the start
    is infeasible."""
    from rrc_opt.workspace import START_SINK_TOLERANCE

    obj = planner.obj
    h = obj.half_size
    assert (beyond < START_SINK_TOLERANCE) == ok
    # Resting, long side along y, at +x: the corners (x + h0, +-h1) lie at the arena radius plus `beyond`.
    x = np.sqrt((ARENA_RADIUS + beyond) ** 2 - h[1] ** 2) - h[0]
    start = Pose([x, 0.0, obj.min_height], Rotation.from_euler("x", 0.0).as_quat())
    if obj.long_axis_cost:
        start = Pose([x, 0.0, obj.min_height], Rotation.from_euler("y", np.pi / 2).as_quat())  # on a long face
    corners = start.transform(obj.corners)
    assert np.hypot(corners[:, 0], corners[:, 1]).max() == pytest.approx(ARENA_RADIUS + beyond, abs=1e-9)
    goal = Goal(Pose([x - 0.05, 0.0, 0.05], start.orientation), 2, obj)
    plan = planner.plan(State(robot.default_q, np.zeros(9), start, obj), goal,
                        options=PlanOptions(mode="rrt_only", timing=None))
    if not ok:
        assert plan.status == "start_infeasible" and "corner radius" in plan.stats.start_violation
        return
    assert plan.status != "start_infeasible"
    if obj.long_axis_cost:  # (no grasp reaches the cuboid lying along the wall: the start check is what counts)
        return
    assert plan.found
    first = Pose(plan.positions[0], plan.quaternions[0])
    c = first.transform(obj.corners)
    assert np.hypot(c[:, 0], c[:, 1]).max() <= ARENA_RADIUS + 1e-9
    assert np.linalg.norm(first.position - start.position) <= 1.5 * beyond


def test_a_standing_cuboid_is_planned_to_lie_at_a_goal_lower_than_its_centre():
    """Levels 1-3 keep the start orientation, except where the object would reach below the floor at the
    goal: a cuboid standing on an end (centre 4 cm up) and a goal on the floor (1 cm) get the resting
    orientation nearest the start's, lying on a long face."""
    from rrc_opt.planning.targets import goal_targets
    from rrc_opt.workspace import in_workspace

    standing = Pose([0.0, 0.0, 0.04], Rotation.from_euler("xz", [np.pi / 2, 0.4]).as_quat())
    assert abs(standing.rotation[2, 1]) > 1 - 1e-9  # the long axis vertical
    for level, z in ((1, CUBOID.min_height), (3, 0.03), (3, 0.07)):
        goal = Goal(Pose([0.03, -0.02, z]), level, CUBOID)
        (p, q), = goal_targets(goal, standing)
        np.testing.assert_array_equal(p, goal.pose.position)
        R = Rotation.from_quat(q).as_matrix()
        assert in_workspace(CUBOID.corners, p, R)
        if z - CUBOID.half_size[1] < 0:  # lying: the long axis horizontal, the nearest such orientation
            assert abs(R[2, 1]) < 1e-9
            assert se3.rotation_angle(q, standing.orientation) == pytest.approx(np.pi / 2, abs=1e-9)
        else:  # standing fits: kept
            assert se3.rotation_angle(q, standing.orientation) < 1e-12

