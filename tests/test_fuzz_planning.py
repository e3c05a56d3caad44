"""Property-based tests of the planning and episode entry points: Planner, Planner.plan, plan,
plan_and_execute and the planned trajectory's samples.

Each test feeds 1000 generated argument sets; almost all have a bad argument (see fuzz_inputs), so that they
are rejected before any solver runs, and the valid ones carry small budgets and durations. A call either
raises InvalidInputError naming a bad argument or returns a result of the documented type within its
budget: a plan's time on its planning clock (the work clock: deterministic, whatever the machine's load)
exceeds its budget by at most the last unit of work started (PLAN_MARGIN), an episode runs its duration's
steps and no more, and both return within a generous wall-clock bound (a hang check).
"""

import math
import time

import fuzz_inputs as fz
import numpy as np
import pytest
from fuzz_inputs import FUZZ, OBJ, Arg, calls, check_call, either, values
from hypothesis import given

import rrc_opt
from rrc_opt import CUBOID, State, TriFinger, sample_goal, sample_initial_pose
from rrc_opt.clock import WorkClock
from rrc_opt.control.episode import EpisodeResult
from rrc_opt.control.options import EpisodeOptions
from rrc_opt.model.mujoco_scene import MujocoScene, build_scene
from rrc_opt.planning import MODES, REGRASP, STATUSES, Plan, Planner, PlanOptions, planner_for
from rrc_opt.traj.optimize import OptOptions
from rrc_opt.traj.rrt import PLANNERS, RRTOptions
from rrc_opt.traj.timing import TimingOptions

ROBOT = TriFinger.load()
PLAN_MARGIN = 0.02
"""How far [s] a plan's work time may exceed its budget: the last unit of work it started (a batch of grasp
candidates, an RRT step, a shortcut attempt), a few milliseconds on the work clock with the default grasp
options."""
WALL_LIMIT = 30.0
"""Wall-clock bound [s] of one call with a valid budget or duration (a hang check, generous for loaded CI
machines)."""


def _state(rng, obj="cube"):
    """A valid start: joints within the limits (or the default), at rest or moving, the object resting on the
    floor (or, rarely, outside the workspace: a valid input that plans to ``start_infeasible``)."""
    q = ROBOT.default_q if rng.random() < 0.5 else np.array([rng.uniform(lo, hi) for lo, hi in zip(
        ROBOT.lower, ROBOT.upper)])
    dq = np.zeros(9) if rng.random() < 0.7 else np.array([rng.uniform(-1, 1) for _ in range(9)])
    pose = sample_initial_pose(obj, rng.randrange(2**32))
    if rng.random() < 0.1:
        pose = rrc_opt.Pose(pose.position + [0.0, 0.0, rng.choice([-0.05, 0.2])], pose.orientation)
    return State(q, dq, pose, obj)


STATES = Arg(_state, either(fz.JUNK, fz.NOT_A_POSE, lambda rng: _state(rng, "cuboid")))
GOALS = Arg(lambda rng: sample_goal(rng.randint(1, 4), "cube", rng.randrange(2**32)),
            either(fz.JUNK, fz.NOT_A_POSE, lambda rng: sample_goal(rng.randint(1, 4), CUBOID, rng.randrange(9)),
                   lambda rng: sample_goal(1, "cube", rng.randrange(9)).to_dict()))


TIMINGS = (None, TimingOptions(grid_points=50), TimingOptions(profile="smooth"))


def _plan_options(rng):
    """Valid options with a budget of at most 0.05 s (below OptOptions.max_time: no optimisation runs)."""
    return PlanOptions(budget=rng.uniform(1e-3, 0.05), mode=rng.choice(MODES), regrasp=rng.choice(REGRASP),
                       seed=rng.randrange(2**31), max_attempts=rng.randint(1, 10),
                       rrt=RRTOptions(planner=rng.choice(PLANNERS), budget=rng.uniform(1e-3, 0.1)),
                       timing=rng.choice(TIMINGS))


PLAN_OPTIONS = Arg(_plan_options,
                   values([0, 1.0, "fast", {"budget": 0.1}, RRTOptions(), EpisodeOptions(), True]))
CLOCKS = Arg(lambda rng: None if rng.random() < 0.5 else WorkClock(),
             values([0, 1.0, "work", "wall", object(), True, time.perf_counter]))


def matched(args):
    """``args`` with a state and a goal of the same object marked good (for the cuboid, they are bad for the
    cube's planner and scene, not for the entry points that take the object from the goal)."""
    (state, _), (goal, _) = args["state"], args["goal"]
    if isinstance(state, State) and isinstance(goal, rrc_opt.Goal) and state.obj == goal.obj:
        return {**args, "state": (state, False), "goal": (goal, False)}
    return args


def check_plan(plan, options, started):
    """A returned plan has a status and kept its budget on its work clock."""
    wall = time.perf_counter() - started
    assert isinstance(plan, Plan) and plan.status in STATUSES
    assert plan.stats.work_time <= options.budget + PLAN_MARGIN, (plan, plan.stats.work_time, options.budget)
    assert wall <= WALL_LIMIT
    if plan.found:
        assert len(plan.positions) == len(plan.joints) >= 1


@pytest.fixture(scope="module")
def planner():
    return planner_for("cube")


@FUZZ
@given(args=calls({"state": STATES, "goal": GOALS, "options": PLAN_OPTIONS}, {"clock": CLOCKS}, valid_every=40))
def test_planner_plan(args, planner):
    started = time.perf_counter()
    failed, plan = check_call(planner.plan, args, positional=["state", "goal"])
    if not failed:
        check_plan(plan, args["options"][0], started)


@FUZZ
@given(args=calls({"state": STATES, "goal": GOALS, "options": PLAN_OPTIONS}, valid_every=40))
def test_plan(args):
    started = time.perf_counter()
    args = matched(args)
    failed, plan = check_call(rrc_opt.plan, args, positional=["state", "goal"])
    if not failed:
        check_plan(plan, args["options"][0], started)


@FUZZ
@given(args=calls({"obj": fz.OBJECTS}, {"robot": fz.optional(fz.instance_of(values([ROBOT])))}, valid_every=10))
def test_planner(args):
    failed, planner = check_call(Planner, args, aliases=OBJ)
    assert failed or isinstance(planner, Planner)


@pytest.fixture(scope="module")
def scene():
    return build_scene("cube")


PLATFORMS = Arg(values([None, "mujoco"]),  # (the PyBullet platform: see test_pybullet.py)
                values([*(v for v in fz.JUNK_VALUES if v is not None), "MuJoCo", "bullet", build_scene(CUBOID),
                        planner_for]))


def _episode_options(rng):
    """Valid options of a short episode (at most 30 steps) with a small planning budget."""
    plan = PlanOptions(budget=rng.uniform(1e-3, 0.05), mode="rrt_only", seed=rng.randrange(2**31),
                       rrt=RRTOptions(budget=0.02), regrasp=rng.choice(REGRASP), timing=rng.choice(TIMINGS[1:]))
    return EpisodeOptions(duration=rng.uniform(1e-3, 0.03), plan=plan, control_period=rng.choice([0.001, 0.005]),
                          count_planning_time=rng.random() < 0.5, direct_first=rng.random() < 0.5)


EPISODE_OPTIONS = Arg(_episode_options, values([0, 1.0, "short", {"duration": 1.0}, PlanOptions(),
                                                                 True]))


@FUZZ
@given(args=calls({"state": STATES, "goal": GOALS, "options": EPISODE_OPTIONS}, {"platform": PLATFORMS},
                  valid_every=40))
def test_plan_and_execute(args, scene):
    if "platform" not in args:  # the cube's scene, reset by the call (one is built for None or a name)
        args["platform"] = (scene, False)
    args = matched(args)
    state, platform = args["state"][0], args["platform"][0]
    if isinstance(state, State) and isinstance(platform, MujocoScene) and platform.obj != state.obj:  # the other's
        args["platform"] = (platform, True)
    started = time.perf_counter()
    failed, result = check_call(rrc_opt.plan_and_execute, args, positional=["state", "goal"])
    if not failed:
        options = args["options"][0]
        assert isinstance(result, EpisodeResult) and np.isfinite(result.reward) and result.reward <= 0.0
        assert result.steps == int(round(options.duration / scene.model.opt.timestep))
        assert time.perf_counter() - started <= WALL_LIMIT


@pytest.fixture(scope="module")
def trajectory(planner):
    for seed in range(20):
        state = State(ROBOT.default_q, np.zeros(9), sample_initial_pose("cube", seed), "cube")
        plan = planner.plan(state, sample_goal(2, "cube", seed), options=PlanOptions(budget=0.3, mode="rrt_only"))
        if plan.trajectory is not None:
            return plan.trajectory
    raise AssertionError("no timed plan")


@FUZZ
@given(args=calls({}, {"rate": fz.number(0.0, 2000.0, low_open=True, cap=1e9)}))
def test_trajectory_sample(args, trajectory):
    failed, samples = check_call(trajectory.sample, args)
    if not failed:
        m = len(samples["t"])
        assert samples["q"].shape == (m, 9) and samples["quaternions"].shape == (m, 4)
        assert samples["t"][-1] == trajectory.duration and np.all(np.isfinite(samples["ddq"]))


NOT_TIMES = [None, True, "", "x", b"1", object(), 1j, {"a": 1}, np.array(["a"]), math.nan, np.float64(math.nan),
             [0.1, math.nan], [[0.1]], np.zeros((2, 2)), np.ones(3, bool), np.ones(3, complex), [[0.1], [0.1, 0.2]]]
TIMES = Arg(either(fz.floats_in(-1.0, 10.0), fz.array((5,), -1.0, 10.0), values([math.inf, -math.inf])),
            values(NOT_TIMES))


@FUZZ
@given(args=calls({"t": TIMES}))
def test_trajectory_at(args, trajectory):
    """q, dq, ddq and object_pose at the generated times (outside [0, duration] clamped)."""
    shape = () if args["t"][1] else np.shape(args["t"][0])
    for method in ("q", "dq", "ddq"):
        failed, q = check_call(getattr(trajectory, method), args, positional=["t"])
        assert failed or (q.shape == (*shape, 9) and np.all(np.isfinite(q)))
    failed, pose = check_call(trajectory.object_pose, args, positional=["t"])
    if not failed:
        assert pose[0].shape == (*shape, 3) and pose[1].shape == (*shape, 4) and np.all(np.isfinite(pose[0]))


@FUZZ
@given(args=calls({"options": Arg(lambda rng: PlanOptions(optimize=OptOptions(min_knots=3, max_knots=rng.choice(
    [3, 4])), clock=rng.choice(["work", "wall"])), values([0, "default", RRTOptions(), {"budget": 1.0}, True]))}))
def test_planner_prepare(args, planner):
    """Planner.prepare with the tiny problems of 3 or 4 knots (built once, then found built; the defaults, of 16
    to 64 knots, take seconds: the README's tour builds them)."""
    failed, out = check_call(planner.prepare, args)
    assert failed or out is None
