import numpy as np
import pytest
from conftest import SLOW_OK
from test_planning import problem

from rrc_opt import CUBE, InvalidInputError, Pose
from rrc_opt import geometry as se3
from rrc_opt.model.collision import CollisionModel
from rrc_opt.planning import PlanOptions
from rrc_opt.planning.targets import goal_targets
from rrc_opt.traj.optimize import OptOptions, TrajectoryOptimizer, resample


def test_resample_keeps_ends_and_spacing(rng):
    P = np.cumsum(rng.uniform(0, 0.01, (20, 3)), axis=0)
    q1 = np.array([0, 0, np.sin(0.5), np.cos(0.5)])
    Q = np.array([se3.slerp(np.array([0, 0, 0, 1.0]), q1, t) for t in np.linspace(0, 1, 20)])
    J = rng.normal(size=(20, 9))
    Pn, Qn, Jn = resample(P, Q, J, 16)
    np.testing.assert_allclose(Pn[[0, -1]], P[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(Jn[[0, -1]], J[[0, -1]], atol=1e-12)
    seg = np.linalg.norm(np.diff(Pn, axis=0), axis=1) / se3.POSITION_SCALE + se3.rotation_angle(Qn[:-1], Qn[1:]) / np.pi
    assert seg.max() - seg.min() < 0.15 * seg.mean()  # evenly spaced along the path (up to corner cuts)


def test_optimised_path_holds_the_grasp_and_smooths(robot, cube_planner):
    state, goal = problem(CUBE, 4, 2, robot)
    plan = cube_planner.plan(state, goal, options=PlanOptions(mode="rrt_only", timing=None))
    assert plan.found
    g = plan.grasp
    opt = cube_planner.optimizer(SLOW_OK)
    n = opt.n_knots(plan.length)
    guess = resample(plan.positions, plan.quaternions, plan.joints, n)
    target = goal_targets(goal, state.object_pose)[0]
    res = opt.solve(guess, g.points - g.normals * g.tip_radius, g.active, target, "orientation", 0.002, 0.03)
    assert res.found, res.status
    assert res.iterations > 0 and res.solve_time > 0
    # Start kept, contacts exact at every knot, unit quaternions, joint limits, end in the goal region.
    np.testing.assert_array_equal(res.joints[0], guess[2][0])
    for p, q, j in zip(res.positions, res.quaternions, res.joints):
        tips = robot.fingertip_positions(j)
        tgt = g.tip_targets(Pose(p, q))
        assert np.abs(tips[g.active] - tgt[g.active]).max() < 1e-6
        assert abs(np.linalg.norm(q) - 1) < 1e-9
    assert np.all(res.joints >= robot.lower - 1e-7) and np.all(res.joints <= robot.upper + 1e-7)
    assert np.linalg.norm(res.positions[-1] - target[0]) <= 0.002 + 1e-6
    assert se3.rotation_angle(res.quaternions[-1], target[1]) <= 0.03 + 1e-5
    # Smoother than the guess: smaller squared second differences of the joints.
    def acc(J):
        return float(np.sum(np.diff(J, 2, axis=0) ** 2))
    assert acc(res.joints) < acc(guess[2])
    assert cube_planner.verify_path(cube_planner.sampler(PlanOptions().grasp), g, res.positions, res.quaternions,
                                    res.joints, SLOW_OK.max_joint_step) == ""


def test_object_keeps_its_floor_clearance_between_floor_poses(robot, cube_planner):
    """A 90 degree tilt of the cube from the floor onto the floor: the inner knots keep the lowest corner
    floor_clearance above the floor (ramped at both ends); without it the optimum scrapes the floor."""
    from scipy.spatial.transform import Rotation

    from rrc_opt import Goal, State

    h = CUBE.min_height
    start_q = Rotation.from_euler("z", 0.3).as_quat()
    goal_q = (Rotation.from_quat(start_q) * Rotation.from_euler("x", np.pi / 2)).as_quat()  # about its own x axis
    state = State(robot.default_q, np.zeros(9), Pose([0.0, 0.0, h], start_q), CUBE)
    goal = Goal(Pose([0.0, 0.0, h], goal_q), 4, CUBE)
    plan = cube_planner.plan(state, goal, options=PlanOptions(mode="rrt_only", timing=None))
    assert plan.found and plan.cost <= 0.01
    g, target = plan.grasp, (goal.pose.position, goal.pose.orientation)
    lowest = {}
    for clearance in (SLOW_OK.floor_clearance, 0.0):
        opts = PlanOptions(optimize=OptOptions(max_time=20.0, floor_clearance=clearance))
        guess = cube_planner.straight_guess(g, state.object_pose, target, opts.optimize)
        res = cube_planner.optimizer(opts.optimize).solve(guess, g.points - g.normals * g.tip_radius, g.active,
                                                          target, "orientation", 0.002, 0.03)
        assert res.found, res.status
        n = len(res.positions)
        low = np.array([Pose(p, q).transform(CUBE.corners)[:, 2].min() for p, q in zip(res.positions, res.quaternions)])
        i = np.arange(n)
        ramp = clearance * np.minimum(1.0, np.minimum(i, n - 1 - i) / SLOW_OK.floor_ramp)
        assert np.all(low >= ramp - 1e-6)
        lowest[clearance] = low[1:-1].min()
    assert SLOW_OK.floor_clearance > 0.0
    assert lowest[SLOW_OK.floor_clearance] >= 0.3 * SLOW_OK.floor_clearance  # (ramp knots included)
    assert lowest[0.0] < 1e-3  # the least-effort path touches the floor on the way


def test_ipopt_failure_is_a_status(robot, cube_planner):
    state, goal = problem(CUBE, 3, 1, robot)
    plan = cube_planner.plan(state, goal, options=PlanOptions(mode="rrt_only", timing=None))
    g = plan.grasp
    opt = cube_planner.optimizer(SLOW_OK)
    guess = resample(plan.positions, plan.quaternions, plan.joints, opt.n_knots(plan.length))
    # A goal 30 cm away under a 0.3 rad trust region cannot be reached: IPOPT reports it, no exception.
    far = (np.array([0.15, 0.1, 0.09]), plan.quaternions[-1])
    res = opt.solve(guess, g.points - g.normals * g.tip_radius, g.active, far, "position", 1e-4, 1.0)
    assert not res.found and isinstance(res.status, str) and res.status


def test_optimizer_bad_input(robot, cube_planner):
    opt = cube_planner.optimizer(OptOptions())
    g = np.zeros((3, 3))
    goal = (np.zeros(3), np.array([0, 0, 0, 1.0]))

    def guess(n, P=None):
        return (np.zeros((n, 3)) if P is None else P), np.tile([0, 0, 0, 1.0], (n, 1)), np.zeros((n, 9))

    with pytest.raises(InvalidInputError):
        opt.solve(guess(2), g, [1, 1, 1], goal, "position", 0.01, 0.1)
    bad = np.zeros((5, 3))
    bad[2, 1] = np.nan
    with pytest.raises(InvalidInputError):
        opt.solve(guess(5, bad), g, [1, 1, 1], goal, "position", 0.01, 0.1)
    with pytest.raises(InvalidInputError):
        opt.solve(guess(5), g, [1, 1, 1], goal, "spin", 0.01, 0.1)
    for bad_opts in (dict(trust_region=0), dict(max_time=-1), dict(min_knots=2), dict(w_goal=-1),
                     dict(knot_spacing=float("inf"))):
        with pytest.raises(InvalidInputError):
            OptOptions(**bad_opts)
    with pytest.raises(InvalidInputError):
        TrajectoryOptimizer(robot, CollisionModel(robot, CUBE), options="fast")
