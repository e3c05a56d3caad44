"""Tests of rrc_opt.grasp.sampler: sampled grasps re-verified independently (tests/verify.py), the pool of
reachable contacts, the hold-force cap, the score order and the input checks."""

import itertools

import numpy as np
import pytest
from force_refs import qp_data
from scipy.optimize import linprog, minimize
from scipy.spatial.transform import Rotation
from verify import force_closure_lp, squeeze_lp, verify_grasp_at

from rrc_opt import CUBE, InvalidInputError, Pose, sample_goal, sample_initial_pose
from rrc_opt.grasp.contact_sets import pinch_holds
from rrc_opt.grasp.grasp import pinch_turn_ok
from rrc_opt.grasp.sampler import GraspOptions, GraspSampler
from rrc_opt.workspace import ARENA_RADIUS


@pytest.fixture(scope="module", params=["cube", "cuboid"])
def sampler(request, robot):
    return GraspSampler(robot, request.param)


def poses_for(obj, rng, n):
    """Initial poses on every face, near the centre and near the arena edge."""
    poses = [sample_initial_pose(obj, rng) for _ in range(n - n // 4)]
    for _ in range(n // 4):  # near the edge
        p = sample_initial_pose(obj, rng)
        xy = p.position[:2] / max(np.linalg.norm(p.position[:2]), 1e-9)
        r = ARENA_RADIUS - np.linalg.norm(obj.half_size) - rng.uniform(0.0, 0.01)
        poses.append(Pose([xy[0] * r, xy[1] * r, p.position[2]], p.orientation))
    return poses


def face_up(pose):
    """Which face of the object points up: 2 axis + (1 if its negative side)."""
    up = pose.rotation[2]
    axis = int(np.argmax(np.abs(up)))
    return 2 * axis + int(up[axis] < 0)


def contact_set(points, normals):
    """The contacts as an unordered set (the LPs below do not depend on the finger order)."""
    return tuple(sorted(zip(map(tuple, points), map(tuple, normals))))


def test_sampled_grasps_pass_independent_checks(robot, sampler):
    rng = np.random.default_rng(11)
    obj = sampler.obj
    found, partial, total, checked = 0, 0, 0, 0
    faces_up = set()
    lp = {}  # LP verdicts by contact set: the grasps of one set in another finger order pose the same LP
    for pose in poses_for(obj, rng, 120):
        total += 1
        grasps = list(itertools.islice(sampler.sample(pose, robot.default_q, rng, budget=30.0), 5))  # batch-limited
        if not grasps:
            continue
        found += 1
        faces_up.add(face_up(pose))
        for g in grasps:
            verify_grasp_at(robot, sampler.collision, g, g.q, pose)
            checked += 1
            key = contact_set(g.points[g.active], g.normals[g.active])
            if g.n_active == 3:
                if key not in lp:
                    lp[key] = force_closure_lp(g.points, g.normals, obj.friction)
                assert lp[key]
            else:
                partial += 1
                a, b = g.points[g.active]
                if key not in lp:
                    lp[key] = squeeze_lp(g.points[g.active], g.normals[g.active], obj.friction)
                assert lp[key]  # the two tips pinch
                # ... along a line through (near) the centre: the closest point of the line to the centre.
                t = np.clip(-(a @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
                assert np.linalg.norm(a + t * (b - a)) <= sampler.pinch_offset + 1e-12
    print(f"{obj.name}: grasps found for {found}/{total} poses, {checked} grasps checked, {partial} partial")
    assert found / total >= 0.9
    assert checked >= 500  # as many grasps re-verified as with 3 grasps at each of 200 poses
    assert partial > 0  # the two-finger grasps are exercised (and re-verified) too
    assert len(faces_up) == (6 if obj is CUBE else 4)


def test_reachable_pool_and_sets_agree_with_per_point_checks(robot, sampler):
    """The pool's reach flags equal per-point IK at the start and the goal (closed-form IK succeeds or not
    whatever the seed) with the tip above the floor; its pinch flags equal pinch_holds and pinch_turn_ok;
    its sets give each finger a contact it reaches, or pinch with a pinchable antipodal pair."""
    rng = np.random.default_rng(5)
    obj = sampler.obj
    zmin = sampler.tip_radius - sampler.options.floor_tolerance
    n_pinch_sets = n_verified = 0
    for case in range(3):
        start = sample_initial_pose(obj, rng)
        goal = sample_goal(4, obj, rng).pose
        if case == 2:  # lifted and turned about the vertical: every horizontal line through the centre may pinch
            turn = Rotation.from_rotvec([0.0, 0.0, 0.5]) * Rotation.from_quat(start.orientation)
            goal = Pose(start.position + [0.0, 0.0, 0.03], turn.as_quat())
        pts, outward, reached, pinch = sampler._reachable_pool(rng, (start, goal), robot.default_q)
        assert pts.shape == (2 * sampler.options.n_pool, 3)
        m = len(pts) // 2
        np.testing.assert_allclose(pts[m:], -pts[:m])
        for j in range(len(pts)):
            for k in range(3):
                ok = True
                for pose in (start, goal):
                    tip = pose.rotation @ (pts[j] + outward[j] * sampler.tip_radius) + pose.position
                    ok &= bool(robot.ik_finger(k, tip).found) and tip[2] >= zmin
                assert reached[j, k] == ok, (j, k)
            expect = pinch_holds(pts[j], -outward[j], -pts[j], outward[j], obj.friction) and pinch_turn_ok(
                pts[j] / np.linalg.norm(pts[j]), start.orientation, goal.orientation)
            assert pinch[j] == expect, j
        index = {tuple(np.round(p, 12)): j for j, p in enumerate(pts)}
        for P, N in sampler._reachable_sets(rng, (pts, outward, reached, pinch)):
            idx = [index[tuple(np.round(p, 12))] for p in P]
            np.testing.assert_allclose(N, -outward[idx])
            own = [bool(reached[idx[k], k]) for k in range(3)]
            pinches = [(a, b) for a in range(3) for b in range(a + 1, 3)
                       if own[a] and own[b] and abs(idx[a] - idx[b]) == m and pinch[idx[a]] and pinch[idx[b]]]
            assert all(own) or pinches, (own, idx)
            n_pinch_sets += bool(pinches)
        # Grasps from this source hold the object at both poses (independent checks).
        checked = 0
        for g in sampler.sample(start, robot.default_q, rng, budget=2.0, goal_pose=goal):
            if g.source != "reachable":
                continue
            verify_grasp_at(robot, sampler.collision, g, g.q, start)
            verify_grasp_at(robot, sampler.collision, g, sampler.realise(g, goal, g.q), goal)
            checked += 1
            if checked == 3:
                break
        n_verified += checked
    print(f"{obj.name}: {n_pinch_sets} pinch sets, {n_verified} grasps of the pool's sets verified")
    assert n_pinch_sets > 0 and n_verified > 0  # both kinds of set, and the grasps, are exercised


def least_norm_peak(grasp, pose, f_min=1.0):
    """Independent: the largest force of the least-norm forces that hold ``grasp``'s object at ``pose``
    against gravity (SciPy: an LP for feasibility, then SLSQP), inf when none exist."""
    act = grasp.active
    p, n = grasp.points[act], grasp.normals[act]
    w = np.r_[pose.rotation.T @ [0.0, 0.0, grasp.obj.mass * 9.81], np.zeros(3)]
    Aeq, beq, D, d = qp_data(p, n, w, f_min, mu=grasp.obj.friction)
    k = 3 * len(p)
    lp = linprog(np.zeros(k), A_ub=-D, b_ub=-d, A_eq=Aeq, b_eq=beq, bounds=[(None, None)] * k, method="highs")
    if lp.status != 0:
        return np.inf
    U, sv, _ = np.linalg.svd(Aeq, full_matrices=False)  # independent rows only (two contacts: five)
    r = int(np.sum(sv > 1e-9 * sv[0]))
    Aeq, beq = U[:, :r].T @ Aeq, U[:, :r].T @ beq
    res = minimize(lambda x: x @ x, lp.x, jac=lambda x: 2 * x, method="SLSQP",
                   constraints=[{"type": "eq", "fun": lambda x: Aeq @ x - beq, "jac": lambda x: Aeq},
                                {"type": "ineq", "fun": lambda x: D @ x - d, "jac": lambda x: D}],
                   options={"ftol": 1e-12, "maxiter": 500})
    assert res.success, res.message
    return float(np.max(np.linalg.norm(res.x.reshape(-1, 3), axis=1)))


def test_grasps_hold_the_object_within_the_force_cap(robot, sampler):
    """hold_force agrees with an independent least-norm solve; grasps that need more than the cap turn up
    without the test and never with it."""
    rng = np.random.default_rng(21)
    cap = 3.0
    free = GraspSampler(robot, sampler.obj, GraspOptions(max_hold_force=None), collision=sampler.collision)
    capped = GraspSampler(robot, sampler.obj, GraspOptions(max_hold_force=cap, defer_heavy=False),
                          collision=sampler.collision)
    n_over = n_checked = 0
    for pose in poses_for(sampler.obj, rng, 8):
        for g in itertools.islice(free.sample(pose, robot.default_q, rng, budget=5.0), 12):
            peak, ref = capped.hold_force(g, pose), least_norm_peak(g, pose)
            assert (np.isinf(peak) and np.isinf(ref)) or abs(peak - ref) < 1e-3 * max(1.0, ref), (peak, ref)
            n_over += peak > cap
            n_checked += 1
        for g in itertools.islice(capped.sample(pose, robot.default_q, rng, budget=5.0), 5):
            assert least_norm_peak(g, pose) <= cap + 1e-3
    print(f"{sampler.obj.name}: {n_over} of {n_checked} grasps found without the test need more than {cap} N")
    assert n_over > 0


def test_defer_heavy_yields_the_rejected_grasps_last(robot):
    """With ``defer_heavy`` the grasps over ``max_hold_force`` are not lost: a batch yields the same grasps
    as without the cap, those within it first (in the order the cap alone yields them), then those over it
    (in score order)."""
    pose = Pose([0.02, -0.01, CUBE.min_height])
    cap = 1.5
    opts = dict(max_batches=1, use_heuristics=True, n_random=0)
    free = list(GraspSampler(robot, CUBE, GraspOptions(max_hold_force=None, **opts)).sample(
        pose, robot.default_q, 0, budget=10.0))
    kept = list(GraspSampler(robot, CUBE, GraspOptions(max_hold_force=cap, defer_heavy=False, **opts)).sample(
        pose, robot.default_q, 0, budget=10.0))
    sampler = GraspSampler(robot, CUBE, GraspOptions(max_hold_force=cap, defer_heavy=True, **opts))
    deferred = list(sampler.sample(pose, robot.default_q, 0, budget=10.0))
    key = lambda g: (g.points.tobytes(), g.active.tobytes())  # noqa: E731
    heavy = [g for g in free if sampler.hold_force(g, pose) > cap]
    assert 0 < len(kept) < len(free) and heavy
    assert [key(g) for g in deferred] == [key(g) for g in kept] + [key(g) for g in heavy]
    assert [g.score for g in deferred[len(kept):]] == sorted(g.score for g in heavy)


def test_grasps_that_no_forces_hold_are_never_yielded(robot):
    """A pinch whose contact line lies inside the friction cones (:func:`pinch_holds`) but outside their
    inscribed pyramids has no holding forces in the distributor's problem, so the controller would apply
    none: even with ``defer_heavy`` such grasps are not yielded. Cube level 3 #0's start yields some without
    the cap; every grasp yielded with the defaults, there and on seeded starts, holds (independent LP)."""
    from rrc_opt.evaluation.problems import episode_problem

    state, _ = episode_problem("cube", 3, 0)
    rng = np.random.default_rng(5)
    poses = [state.object_pose] + poses_for(CUBE, rng, 6)
    free = GraspSampler(robot, CUBE, GraspOptions(max_hold_force=None))
    default = GraspSampler(robot, CUBE, GraspOptions(), collision=free.collision)
    assert default.options.defer_heavy
    unholdable = [g for g in free.sample(poses[0], robot.default_q, 0, budget=2.0)
                  if np.isinf(least_norm_peak(g, poses[0]))]
    assert unholdable and all(g.n_active == 2 for g in unholdable)
    for i, pose in enumerate(poses):
        grasps = list(itertools.islice(default.sample(pose, robot.default_q, i, budget=2.0), 40))
        assert grasps
        assert all(np.isfinite(least_norm_peak(g, pose)) for g in grasps)


def test_scores_ordered_within_heuristic_batch(robot, sampler):
    pose = Pose([0.0, 0.0, sampler.obj.min_height])
    grasps = list(sampler.sample(pose, robot.default_q, 0, budget=1.0))
    heur = [g.score for g in grasps if g.source == "heuristic"]
    assert heur and heur == sorted(heur)
    for g in grasps[:5]:
        np.testing.assert_allclose(g.score, np.linalg.norm(g.q - robot.default_q) + 3.0 * (3 - g.n_active))


def test_sampler_bad_input(robot, sampler):
    with pytest.raises(InvalidInputError):
        next(sampler.sample(Pose([0.3, 0.0, 0.05]), robot.default_q, 0))
    with pytest.raises(InvalidInputError):
        next(sampler.sample(Pose([0.0, 0.0, 0.05]), np.zeros(5), 0))
    with pytest.raises(InvalidInputError):
        next(sampler.sample(Pose([0.0, 0.0, 0.05]), robot.default_q, 0, budget=-1))
    for bad in ({"n_random": -2}, {"n_pool": -1}, {"n_pool": 2.5}, {"max_hold_force": 0.0},
                {"max_hold_force": float("inf")}, {"max_hold_force": True}, {"hold_normal_force": -1.0}):
        with pytest.raises(InvalidInputError):
            GraspOptions(**bad)


def test_max_hold_torque_keeps_grasps_the_motors_can_hold(robot):
    """With a cap, every grasp yielded holds the object with joint torques (gravity plus the holding forces'
    torques, those of the timing stage's holding_torques) within the cap; a tight cap rejects grasps."""
    from rrc_opt.planning.timing_stage import holding_torques

    pose = Pose([0.02, -0.01, CUBE.min_height])
    free = GraspSampler(robot, CUBE, GraspOptions(max_batches=3))
    capped = GraspSampler(robot, CUBE, GraspOptions(max_batches=3, max_hold_torque=0.3))
    all_grasps = list(free.sample(pose, robot.default_q, 0))
    kept = list(capped.sample(pose, robot.default_q, 0))
    assert 0 < len(kept) < len(all_grasps)
    finite = 0
    for g in all_grasps:
        t = free.hold_torque(g, pose, g.q)
        if not np.isfinite(t):  # no forces hold the object so: a pinch off the centre line
            assert g.n_active == 2
            continue
        finite += 1
        tau = robot.gravity_torques(g.q) + holding_torques(robot, g, pose.position[None], pose.orientation[None],
                                                           g.q[None], 1.0)[0]
        assert t == pytest.approx(float(np.max(np.abs(tau))), abs=1e-9)
    assert finite >= len(all_grasps) // 2
    for g in kept:
        assert capped.hold_torque(g, pose, g.q) <= 0.3
    with pytest.raises(InvalidInputError):
        GraspOptions(max_hold_torque=-1.0)
