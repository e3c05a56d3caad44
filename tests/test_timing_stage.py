"""The planning loop's timing stage: holding torques charged to the torque limits."""

import numpy as np
from scipy.optimize import minimize

from rrc_opt import CUBE, Pose
from rrc_opt.grasp.sampler import GraspSampler
from rrc_opt.planning.timing_stage import holding_torques

G = 9.81


def _fd_jacobians(robot, q, h=1e-6):
    """(3 fingers, 3, 9) fingertip Jacobians by central differences of the forward kinematics."""
    J = np.empty((3, 3, 9))
    for j in range(9):
        dq = np.zeros(9)
        dq[j] = h
        J[:, :, j] = (robot.fingertip_positions(q + dq) - robot.fingertip_positions(q - dq)) / (2 * h)
    return J


def _least_norm(p, n, mu, f_min, weight):
    """Least squared norm of forces (k, 3) in circular friction cones of coefficient ``mu`` with normal force
    >= f_min, holding the object still against ``weight`` (SLSQP)."""
    cons = [{"type": "eq", "fun": lambda x: x.reshape(-1, 3).sum(axis=0) - weight},
            {"type": "eq", "fun": lambda x: np.cross(p, x.reshape(-1, 3)).sum(axis=0)}]
    for i, ni in enumerate(n):
        cons.append({"type": "ineq", "fun": lambda x, i=i, ni=ni: x[3 * i: 3 * i + 3] @ ni - f_min})
        cons.append({"type": "ineq", "fun": lambda x, i=i, ni=ni: (mu * (x[3 * i: 3 * i + 3] @ ni)) ** 2
                     - np.sum((x[3 * i: 3 * i + 3] - (x[3 * i: 3 * i + 3] @ ni) * ni) ** 2)})
    # SLSQP may stop on a line search from one start (the squared cone constraint is flat at its axis): the
    # normals alone, then with a share of the weight on each contact.
    for start in (n * 2.0, n * 2.0 + weight / len(n), n * 4.0 + weight / len(n)):
        res = minimize(lambda x: x @ x, start.ravel(), jac=lambda x: 2 * x, constraints=cons, method="SLSQP",
                       options={"ftol": 1e-14, "maxiter": 500})
        if res.success:
            return float(res.x @ res.x)
    raise AssertionError(res.message)


def test_holding_torques_are_those_of_least_norm_holding_forces(robot):
    """The forces recovered from the torques (through finite-difference Jacobians, finger by finger) hold the
    object still, push with at least the normal force, lie in the friction cone, and their squared norm lies
    between the least norms over the cones that circumscribe (mu) and inscribe (mu cos 45 deg) the pyramid."""
    sampler = GraspSampler(robot, CUBE)
    rng = np.random.default_rng(5)
    mu, f_min = CUBE.friction, 1.0
    weight = np.array([0.0, 0.0, CUBE.mass * G])
    checked = 0
    for _ in range(8):
        pose = Pose([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), 0.06])
        grasp = next((g for g in sampler.sample(pose, robot.default_q, rng, budget=1.0) if g.n_active == 3), None)
        if grasp is None:
            continue
        tau = holding_torques(robot, grasp, pose.position[None], pose.orientation[None], grasp.q[None], f_min)[0]
        J = _fd_jacobians(robot, grasp.q)
        f = np.array([np.linalg.solve(J[k][:, 3 * k: 3 * k + 3].T, tau[3 * k: 3 * k + 3]) for k in range(3)])
        p, n = grasp.points @ pose.rotation.T, grasp.normals @ pose.rotation.T
        np.testing.assert_allclose(f.sum(axis=0), weight, atol=1e-6)
        np.testing.assert_allclose(np.cross(p, f).sum(axis=0), 0.0, atol=1e-7)
        fn = np.einsum("ij,ij->i", f, n)
        assert np.all(fn >= f_min - 1e-6)
        assert np.all(np.linalg.norm(f - fn[:, None] * n, axis=1) <= mu * fn + 1e-6)
        low, high = _least_norm(p, n, mu, f_min, weight), _least_norm(p, n, mu * np.cos(np.pi / 4), f_min, weight)
        assert low - 1e-6 <= float(np.sum(f * f)) <= high + 1e-6
        checked += 1
    assert checked >= 4


def test_timed_trajectories_keep_the_required_wrench_in_the_wrench_space(robot, cube_planner):
    """With the wrench constraint (a cap of 3 N and a margin of 0.1 N), the wrench the object's timed motion
    needs, at 1 kHz samples, lies in the grasp's wrench space less the margin (to the discretisation: the
    acceleration of the timed spline steps at the grid points), on grasps that hold the object at rest with
    more than that margin; and the constraint never speeds the motion up."""
    import dataclasses

    from conftest import SLOW_OK
    from test_planning import problem

    from rrc_opt.grasp import GraspWrenchSpace, required_wrenches
    from rrc_opt.planning import PlanOptions
    from rrc_opt.planning.result import PlanStats
    from rrc_opt.planning.timing_stage import time_plan
    from rrc_opt.traj.timing import TimingOptions

    base = TimingOptions(object_acceleration_limit=20.0, velocity_limit=6.0, acceleration_limit=80.0)
    tight = dataclasses.replace(base, wrench_force_cap=3.0, wrench_margin=0.1)
    checked = 0
    for seed in range(8):
        state, goal = problem(cube_planner.obj, 4, seed, robot)
        plan = cube_planner.plan(state, goal, options=PlanOptions(seed=seed, mode="rrt_only", timing=None,
                                                                  optimize=SLOW_OK, regrasp="never"))
        if not plan.found or plan.grasp.n_active != 3:
            continue
        g = plan.grasp
        gws = GraspWrenchSpace.build(g.points, g.normals, CUBE.friction, 3.0, active=g.active)
        weight = state.object_pose.rotation.T @ [0.0, 0.0, CUBE.mass * 9.81]
        if float(gws.margin(np.r_[weight, 0.0, 0.0, 0.0])) < 0.2:
            continue
        sampler = cube_planner.sampler(PlanOptions().grasp)
        free = time_plan(robot, sampler, plan, base, False, PlanStats())
        held = time_plan(robot, sampler, plan, tight, False, PlanStats())
        if free.trajectory is None or held.trajectory is None:
            continue
        S = held.trajectory.sample(1000.0)
        w = required_wrenches(CUBE.mass, CUBE.inertia, S["positions"], S["quaternions"], 1e-3)
        assert np.all(gws.margin(w[2:-2]) >= 0.1 - 0.02)
        assert held.trajectory.duration >= free.trajectory.duration - 1e-9
        checked += 1
    assert checked >= 1
