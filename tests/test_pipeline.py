"""Planned, optimised and timed trajectories re-verified on their 1 kHz samples."""

import numpy as np
import pinocchio as pin
import pytest
from test_planning import problem
from verify import collision_free

from rrc_opt import Pose, evaluate_state
from rrc_opt.planning import Plan, PlanOptions, PlanStats
from rrc_opt.planning.timing_stage import spline_drift, time_plan
from rrc_opt.traj.optimize import OptOptions
from rrc_opt.traj.timing import TimingOptions, fixed_rate_duration

# Iteration-limited optimisation, so that results do not depend on the machine's load.
OPTIONS = dict(budget=10.0, optimize=OptOptions(max_time=20.0))


def check_trajectory(robot, planner, plan, state, goal, timing: TimingOptions, against_fixed_rate: bool = True):
    traj = plan.trajectory
    s = traj.sample(1000.0)
    t, q, dq, ddq = s["t"], s["q"], s["dq"], s["ddq"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(traj.duration)
    assert np.all(np.diff(t) <= 1e-3 + 1e-12)
    # Start and end: at rest, at the path's ends.
    np.testing.assert_allclose(q[0], plan.joints[0], atol=1e-9)
    np.testing.assert_allclose(q[-1], plan.joints[-1], atol=1e-9)
    np.testing.assert_allclose(dq[[0, -1]], 0.0, atol=1e-9)
    np.testing.assert_allclose(s["positions"][0], state.object_pose.position, atol=1e-9)
    end = Pose(s["positions"][-1], s["quaternions"][-1])
    assert evaluate_state(goal, end) <= plan.tolerance + 1e-7
    # Limits within 1 %.
    assert np.all(q >= robot.lower - 1e-6) and np.all(q <= robot.upper + 1e-6)
    assert np.abs(dq).max() <= 1.01 * timing.velocity_limit
    assert np.abs(ddq).max() <= 1.01 * timing.acceleration_limit
    m, d = robot.model, robot.model.createData()
    tau = np.array([pin.rnea(m, d, a, b, c) for a, b, c in zip(q, dq, ddq)])
    assert np.abs(tau).max() <= 1.01 * (robot.torque_limit[0] - timing.torque_margin)
    # Contacts held and no collision at every sample.
    g = plan.grasp
    tips = robot.fingertip_positions_batch(q)
    allowed = [(f"tip_{n}", o) for k, n in enumerate(("0", "120", "240")) if g.active[k] for o in ("object", "floor")]
    drift = 0.0
    for k in range(len(t)):
        pose = Pose(s["positions"][k], s["quaternions"][k])
        tgt = g.tip_targets(pose)
        drift = max(drift, float(np.max(np.linalg.norm(tips[k][g.active] - tgt[g.active], axis=1))))
        ok, dist = collision_free(planner.collision, q[k], pose, allowed)
        assert ok, (k, {p: v for p, v in dist.items() if v < 0})
    assert drift <= 1e-3
    # TOPPRA is no slower than tracking the same waypoints at a fixed rate within the same limits.
    if against_fixed_rate:
        assert traj.duration <= fixed_rate_duration(plan.joints, plan.positions, robot, timing) + 1e-9
    return drift


@pytest.mark.parametrize("mode", ["opt_first", "rrt_then_opt", "rrt_only"])
@pytest.mark.parametrize("level", [3, 4])
def test_timed_trajectories_pass_checks_at_1khz(robot, planner, mode, level):
    timing = TimingOptions()
    n_checked = 0
    for seed in range(3):
        state, goal = problem(planner.obj, level, seed, robot)
        plan = planner.plan(state, goal, options=PlanOptions(seed=seed, mode=mode, timing=timing, **OPTIONS))
        assert plan.found, plan
        if mode == "rrt_only":
            assert plan.produced_by == "rrt"
        if plan.trajectory is None:
            assert plan.stats.timing_status != "ok"
            continue
        check_trajectory(robot, planner, plan, state, goal, timing)
        n_checked += 1
    assert n_checked >= 2


def test_sparse_path_is_densified_until_the_contacts_hold(robot, planner):
    """Paths thinned to every n-th waypoint stray from the contacts between waypoints once splined; the
    timing stage inserts IK-held midpoints until the 1 kHz samples keep every contact within 1 mm."""
    from rrc_opt.traj.timing import time_parametrize

    tried = 0
    for seed in range(4):
        state, goal = problem(planner.obj, 4, seed, robot)
        plan = planner.plan(state, goal, options=PlanOptions(seed=seed, mode="rrt_only", timing=None, **OPTIONS))
        if not plan.found:
            continue
        for every in (16, 32):
            keep = np.unique(np.r_[np.arange(0, len(plan.positions), every), len(plan.positions) - 1])
            sparse = Plan("success", plan.grasp, plan.positions[keep], plan.quaternions[keep], plan.joints[keep],
                          cost=plan.cost, tolerance=plan.tolerance, produced_by="opt")
            res = time_parametrize(sparse.joints, sparse.positions, sparse.quaternions, robot)
            if not res.found or spline_drift(robot, res.trajectory, plan.grasp) <= 2e-3:
                continue
            tried += 1
            stats = PlanStats()
            sparse = time_plan(robot, planner.sampler(PlanOptions().grasp), sparse, TimingOptions(), False, stats)
            assert sparse.trajectory is not None, stats
            assert stats.timing_densified >= len(keep) - 1
            assert stats.timing_drift <= 1e-3
            # (a few far-apart waypoints: the fixed-rate baseline's one-segment velocity changes do not bound it)
            check_trajectory(robot, planner, sparse, state, goal, TimingOptions(), against_fixed_rate=False)
    assert tried >= 1
