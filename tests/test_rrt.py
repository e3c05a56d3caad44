"""RRT over object poses: options, the pose and edge checks, the three searches and shortcutting.

The problem is synthetic and independent of the robot: free space with a spherical obstacle in
position space, and joints that are a fixed smooth function of the pose, so every returned path
can be re-checked exactly (segments against the sphere, joints against that function).
"""

import math

import numpy as np
import pytest

from rrc_opt import InvalidInputError
from rrc_opt.traj.rrt import PLANNERS, PoseChecker, RRTOptions, plan_rrt, shortcut

SCALE = 0.39  # [m] of position equivalent to a rotation of pi in the pose distance
CENTRE, RADIUS = np.array([0.05, 0.0, 0.05]), 0.025  # the obstacle [m]
MARGIN = 0.002  # poses are refused within RADIUS + MARGIN: segments between checked poses then clear RADIUS
START = (np.array([0.0, 0.0, 0.05]), np.array([0.0, 0.0, 0.0, 1.0]))
TOLERANCE = 0.02


def yaw(a):
    return np.array([0.0, 0.0, math.sin(a / 2), math.cos(a / 2)])


GOAL = (np.array([0.1, 0.0, 0.05]), yaw(0.3))


def matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def joints_of(p, q):
    """(9,) joints of a pose: 3 p and the first two columns of the rotation matrix (smooth, sign-free)."""
    R = matrix(np.asarray(q) / np.linalg.norm(q))
    return np.concatenate([3.0 * np.asarray(p), R[:, 0], R[:, 1]])


def realise(p, q, seed):
    if np.linalg.norm(p - CENTRE) < RADIUS + MARGIN:
        return None
    return joints_of(p, q)


def angle(q1, q2):
    """Rotation angle [rad] between unit quaternions: that of conj(q1) q2, accurate near 0."""
    x1, y1, z1, w1 = -q1[0], -q1[1], -q1[2], q1[3]
    x2, y2, z2, w2 = q2
    r = np.array([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                  w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                  w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                  w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2])
    return 2.0 * math.atan2(float(np.linalg.norm(r[:3])), abs(float(r[3])))


def pose_distance(p1, q1, p2, q2):
    return float(np.linalg.norm(np.subtract(p1, p2))) / SCALE + angle(q1, q2) / math.pi


def cost(p, q):
    return pose_distance(p, q, *GOAL)


def sample(rng):
    return rng.uniform([-0.03, -0.06, 0.02], [0.13, 0.06, 0.08]), yaw(rng.uniform(-0.5, 0.8))


def length(P, Q):
    return sum(pose_distance(P[i], Q[i], P[i + 1], Q[i + 1]) for i in range(len(P) - 1))


def segment_clearance(a, b):
    """Distance [m] from the obstacle's centre to the segment from a to b."""
    d = b - a
    t = 0.0 if not d.any() else float(np.clip(np.dot(CENTRE - a, d) / np.dot(d, d), 0.0, 1.0))
    return float(np.linalg.norm(a + t * d - CENTRE))


def check_path(P, Q, J, options):
    """Every pose held (joints of the pose, outside the obstacle), every segment clear of it, joint steps
    within the bound."""
    assert P.shape[1:] == (3,) and Q.shape == (len(P), 4) and J.shape == (len(P), 9)
    np.testing.assert_allclose(np.linalg.norm(Q, axis=1), 1.0, atol=1e-12)
    for k in range(len(P)):
        assert np.linalg.norm(P[k] - CENTRE) >= RADIUS + MARGIN
        np.testing.assert_allclose(J[k], joints_of(P[k], Q[k]), rtol=0, atol=1e-12)
    for k in range(len(P) - 1):
        assert segment_clearance(P[k], P[k + 1]) >= RADIUS
        assert np.abs(J[k + 1] - J[k]).max() <= options.max_joint_step


def checker(options, **kwargs):
    return PoseChecker(realise, options.max_joint_step, options.edge_resolution, **kwargs)


def search(planner, seed=0, **kwargs):
    options = RRTOptions(planner=planner, budget=1e6, **kwargs)  # node limits only, no wall time
    ch = checker(options)
    res = plan_rrt(ch, (*START, joints_of(*START)), GOAL, cost, TOLERANCE, sample, np.random.default_rng(seed),
                   options, goal_joints=joints_of(*GOAL))
    return res, ch, options


# ---------------------------------------------------------------------------- options
def test_option_defaults():
    o = RRTOptions()
    assert o.planner in PLANNERS and 0.0 <= o.goal_bias <= 1.0 and o.max_nodes >= 1 and o.n_shortcuts >= 0
    with pytest.raises(AttributeError):
        o.budget = 1.0  # frozen
    assert RRTOptions(goal_bias=0.0).goal_bias == 0.0 and RRTOptions(goal_bias=1).goal_bias == 1
    assert RRTOptions(n_shortcuts=0, max_nodes=np.int64(5)).max_nodes == 5


@pytest.mark.parametrize("kwargs", [
    dict(planner="prm"), dict(planner=None),
    dict(step_position=0.0), dict(step_position=-0.01), dict(step_position=math.nan), dict(step_position="0.01"),
    dict(step_rotation=0.0), dict(step_rotation=math.inf),
    dict(edge_resolution=0.0), dict(edge_resolution=-1.0),
    dict(max_joint_step=0.0), dict(max_joint_step=None),
    dict(budget=0.0), dict(budget=math.nan), dict(budget=-1.0),
    dict(goal_bias=-0.1), dict(goal_bias=1.5), dict(goal_bias=math.nan), dict(goal_bias="0.5"),
    dict(max_nodes=0), dict(max_nodes=-3), dict(max_nodes=2.5), dict(max_nodes=100.0), dict(max_nodes="100"),
    dict(n_shortcuts=-1), dict(n_shortcuts=1.5), dict(n_shortcuts=None),
])
def test_bad_options_raise(kwargs):
    with pytest.raises(InvalidInputError):
        RRTOptions(**kwargs)


# ---------------------------------------------------------------------------- pose and edge checks
class Recorder:
    """A realise function recording its calls; ``refuse`` maps a call number to a refusal."""

    def __init__(self, step=None, refuse=()):
        self.calls, self.step, self.refuse = [], step, set(refuse)

    def __call__(self, p, q, seed):
        self.calls.append((p.copy(), q.copy(), seed.copy()))
        if len(self.calls) - 1 in self.refuse:
            return None
        return seed + self.step if self.step is not None else joints_of(p, q)


@pytest.mark.parametrize("resolution", [0.01, 0.007, 0.05])
def test_edge_checked_at_the_edge_resolution(resolution):
    p0, q0, p1, q1 = np.zeros(3), yaw(0.0), np.array([0.03, -0.02, 0.01]), yaw(0.4)
    rec = Recorder()
    ch = PoseChecker(rec, 0.2, resolution)
    P, Q, J = ch.edge(p0, q0, joints_of(p0, q0), p1, q1)
    d = pose_distance(p0, q0, p1, q1)
    m = len(rec.calls)
    assert ch.checks == m and P.shape == (m, 3) and Q.shape == (m, 4) and J.shape == (m, 9)
    # As few poses as keep the spacing within the resolution, evenly spaced along the segment.
    assert d / m <= resolution * (1 + 1e-9) and d / (m - 1) > resolution
    poses = [(p0, q0)] + [(c[0], c[1]) for c in rec.calls]
    gaps = [pose_distance(*poses[k], *poses[k + 1]) for k in range(m)]
    np.testing.assert_allclose(gaps, d / m, rtol=1e-6)
    np.testing.assert_allclose(P[-1], p1, atol=1e-15)
    assert angle(Q[-1], q1) < 1e-7
    np.testing.assert_allclose(P, [c[0] for c in rec.calls], atol=0)
    # Joint continuity: each pose is seeded by the joints found at the one before.
    np.testing.assert_array_equal(rec.calls[0][2], joints_of(p0, q0))
    for k in range(1, m):
        np.testing.assert_array_equal(rec.calls[k][2], J[k - 1])


def test_zero_length_edge_checks_its_end():
    rec = Recorder()
    ch = PoseChecker(rec, 0.2, 0.01)
    P, Q, J = ch.edge(START[0], START[1], joints_of(*START), START[0], START[1])
    assert len(rec.calls) == 1 and ch.checks == 1 and P.shape == (1, 3)
    np.testing.assert_array_equal(P[0], START[0])
    assert angle(Q[0], START[1]) == 0.0
    np.testing.assert_allclose(J[0], joints_of(*START), atol=1e-15)


def test_joint_step_bound():
    seed = np.zeros(9)
    assert PoseChecker(Recorder(step=0.19), 0.2, 0.01).pose(START[0], START[1], seed) is not None
    assert PoseChecker(Recorder(step=-0.21), 0.2, 0.01).pose(START[0], START[1], seed) is None
    ch = PoseChecker(Recorder(step=0.21), 0.2, 0.01)
    assert ch.edge(START[0], START[1], seed, GOAL[0], GOAL[1]) is None
    assert ch.checks == 1  # the edge stops at its first infeasible pose
    ch = PoseChecker(Recorder(step=0.05), 0.2, 0.01)  # 0.05 per pose: allowed, accumulating along the edge
    P, _, J = ch.edge(START[0], START[1], seed, GOAL[0], GOAL[1])
    np.testing.assert_allclose(J[-1], 0.05 * len(P), rtol=1e-12)


def test_infeasible_pose_inside_an_edge():
    rec = Recorder(refuse={3})
    ch = PoseChecker(rec, 0.2, 0.01)
    assert ch.edge(START[0], START[1], joints_of(*START), GOAL[0], GOAL[1]) is None
    assert len(rec.calls) == 4 and ch.checks == 4


def test_motion_check_is_honoured():
    asked = []

    def motion_ok(qa, qb):
        asked.append((qa.copy(), qb.copy()))
        return verdict

    for verdict in (False, True):
        asked.clear()
        rec = Recorder()
        ch = PoseChecker(rec, 0.2, 0.01, motion_ok=motion_ok)
        e = ch.edge(START[0], START[1], joints_of(*START), GOAL[0], GOAL[1])
        assert len(asked) == 1  # once per edge, between its end orientations
        np.testing.assert_array_equal(asked[0][0], START[1])
        np.testing.assert_array_equal(asked[0][1], GOAL[1])
        if verdict:
            assert e is not None and len(rec.calls) == len(e[0])
        else:
            assert e is None and rec.calls == []


# ---------------------------------------------------------------------------- searches
@pytest.mark.parametrize("planner", PLANNERS)
def test_search_reaches_the_goal_region_with_valid_edges(planner):
    res, ch, options = search(planner)
    assert res.found
    P, Q, J = res.positions, res.quaternions, res.joints
    np.testing.assert_array_equal(P[0], START[0])
    np.testing.assert_array_equal(Q[0], START[1])
    assert cost(P[-1], Q[-1]) <= TOLERANCE and res.cost == pytest.approx(cost(P[-1], Q[-1]), abs=1e-9)
    check_path(P, Q, J, options)
    # Consecutive nodes are at most one step apart.
    for k in range(len(P) - 1):
        assert np.linalg.norm(P[k + 1] - P[k]) <= options.step_position * (1 + 1e-9)
        assert angle(Q[k], Q[k + 1]) <= options.step_rotation * (1 + 1e-6)
    # The straight line is blocked: the path goes around the obstacle.
    assert length(P, Q) > pose_distance(*START, *GOAL) + 0.01
    assert 1 <= res.nodes <= options.max_nodes and res.iterations >= 1
    assert res.checks == ch.checks > 0 and res.time >= 0.0


@pytest.mark.parametrize("planner", PLANNERS)
def test_search_is_deterministic_for_a_seed(planner):
    a, ca, _ = search(planner, seed=5)
    b, cb, _ = search(planner, seed=5)
    for x, y in ((a.positions, b.positions), (a.quaternions, b.quaternions), (a.joints, b.joints)):
        np.testing.assert_array_equal(x, y)
    assert (a.found, a.cost, a.nodes, a.checks, a.iterations) == (b.found, b.cost, b.nodes, b.checks, b.iterations)
    assert ca.checks == cb.checks


def test_birrt_without_goal_joints_runs_as_rrt_connect():
    options = RRTOptions(planner="birrt", budget=1e6)
    runs = []
    for opts in (options, RRTOptions(planner="rrt_connect", budget=1e6)):
        res = plan_rrt(checker(opts), (*START, joints_of(*START)), GOAL, cost, TOLERANCE, sample,
                       np.random.default_rng(2), opts)
        runs.append(res)
    np.testing.assert_array_equal(runs[0].positions, runs[1].positions)
    assert (runs[0].nodes, runs[0].checks) == (runs[1].nodes, runs[1].checks)


def caged_realise(p, q, seed):
    """Refuses a spherical shell around the goal: its region cannot be reached from outside."""
    r = np.linalg.norm(p - GOAL[0])
    return None if 0.015 < r < 0.03 else joints_of(p, q)


@pytest.mark.parametrize("planner", PLANNERS)
@pytest.mark.parametrize("max_nodes", [1, 2, 40])
def test_node_budget_is_honoured(planner, max_nodes):
    options = RRTOptions(planner=planner, budget=1e6, max_nodes=max_nodes)
    ch = PoseChecker(caged_realise, options.max_joint_step, options.edge_resolution)
    res = plan_rrt(ch, (*START, joints_of(*START)), GOAL, cost, TOLERANCE, sample, np.random.default_rng(0), options,
                   goal_joints=joints_of(*GOAL))
    assert not res.found and res.cost > TOLERANCE
    assert 1 <= res.nodes <= max_nodes
    if planner != "birrt":  # one tree: the node limit is what stopped the search
        assert res.nodes == max_nodes
    # Not found: the path leads to the node nearest the goal, and it is valid.
    assert res.cost == pytest.approx(cost(res.positions[-1], res.quaternions[-1]), abs=1e-12)
    for k in range(len(res.positions)):
        np.testing.assert_allclose(res.joints[k], joints_of(res.positions[k], res.quaternions[k]), atol=1e-12)


@pytest.mark.parametrize("planner", PLANNERS)
def test_past_deadline_stops_at_once(planner):
    options = RRTOptions(planner=planner, budget=1e6)
    ch = checker(options)
    res = plan_rrt(ch, (*START, joints_of(*START)), GOAL, cost, TOLERANCE, sample, np.random.default_rng(0), options,
                   deadline=-math.inf, goal_joints=joints_of(*GOAL))
    assert not res.found and res.iterations == 0 and res.nodes == 1 and res.checks == 0
    np.testing.assert_array_equal(res.positions, START[0][None])


@pytest.mark.parametrize("planner", PLANNERS)
def test_start_in_the_goal_region(planner):
    options = RRTOptions(planner=planner, budget=1e6)
    near = (GOAL[0] + [0.001, 0.0, 0.0], GOAL[1])
    res = plan_rrt(checker(options), (*near, joints_of(*near)), GOAL, cost, TOLERANCE, sample,
                   np.random.default_rng(0), options, goal_joints=joints_of(*GOAL))
    assert res.found and len(res.positions) == 1 and res.iterations == 0 and res.checks == 0
    assert res.cost == pytest.approx(0.001 / SCALE, rel=1e-9)


# ---------------------------------------------------------------------------- shortcutting
def assert_shortcut_valid(old, new, options):
    (P, Q, J), (Pn, Qn, Jn) = old, new
    np.testing.assert_array_equal(Pn[0], P[0])
    np.testing.assert_array_equal(Qn[0], Q[0])
    np.testing.assert_array_equal(Jn[0], J[0])
    # The end pose is kept (up to the rounding of an edge interpolated to its end).
    np.testing.assert_allclose(Pn[-1], P[-1], rtol=0, atol=1e-15)
    assert angle(Qn[-1], Q[-1]) < 1e-12
    np.testing.assert_allclose(Jn[-1], J[-1], rtol=0, atol=1e-12)
    assert length(Pn, Qn) <= length(P, Q) + 1e-12
    check_path(Pn, Qn, Jn, options)
    # Every step is a step of the old path or a checked step of a new edge (within the edge resolution).
    def old_step(a, b):
        i = np.flatnonzero(np.abs(P[:-1] - a).max(axis=1) < 1e-12)
        return any(np.abs(P[k + 1] - b).max() < 1e-12 for k in i)

    for k in range(len(Pn) - 1):
        if not old_step(Pn[k], Pn[k + 1]):
            assert pose_distance(Pn[k], Qn[k], Pn[k + 1], Qn[k + 1]) <= options.edge_resolution * (1 + 1e-9)


@pytest.mark.parametrize("planner", PLANNERS)
def test_shortcut_never_lengthens_and_keeps_the_path_valid(planner):
    res, ch, options = search(planner, seed=1)
    old = (res.positions, res.quaternions, res.joints)
    for seed in range(3):
        new = shortcut(ch, *old, 30, np.random.default_rng(seed))
        assert_shortcut_valid(old, new, options)
        assert cost(new[0][-1], new[1][-1]) <= TOLERANCE


def test_shortcut_removes_a_detour():
    """A path out and back along a U in free space: shortcuts make it strictly shorter, valid, same ends."""
    options = RRTOptions()
    s = np.linspace(0.0, 1.0, 31)
    P = np.stack([0.1 * s, 0.04 * np.sin(np.pi * s), np.full_like(s, 0.1)], axis=1)  # the obstacle is far
    Q = np.array([yaw(0.2 * v) for v in s])
    J = np.array([joints_of(p, q) for p, q in zip(P, Q)])
    ch = checker(options)
    new = shortcut(ch, P, Q, J, 50, np.random.default_rng(0))
    assert_shortcut_valid((P, Q, J), new, options)
    assert length(new[0], new[1]) < 0.9 * length(P, Q)
    again = shortcut(checker(options), P, Q, J, 50, np.random.default_rng(0))
    for x, y in zip(new, again):
        np.testing.assert_array_equal(x, y)  # deterministic for a seed
    # No attempts, or every edge refused: the path is unchanged.
    for ch, n in ((checker(options), 0), (checker(options, motion_ok=lambda a, b: False), 50)):
        same = shortcut(ch, P, Q, J, n, np.random.default_rng(0))
        for x, y in zip(same, (P, Q, J)):
            np.testing.assert_array_equal(x, y)
