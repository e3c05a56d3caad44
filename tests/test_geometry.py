"""Tests of rrc_opt.geometry: the unit-quaternion group, its exp/log maps, rotations against SciPy, poses and
the pose distance, on seeded random samples."""

import copy
import itertools
import math
import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rrc_opt import InvalidInputError, Pose
from rrc_opt.geometry import (
    POSITION_SCALE,
    axis_quat,
    distance,
    distances_to,
    interpolate,
    matrix_to_quat,
    path_length,
    quat_conjugate,
    quat_exp,
    quat_log,
    quat_multiply,
    quat_to_matrix,
    random_quaternions,
    rotation_angle,
    rotation_error,
    segment_lengths,
    slerp,
    yaw_quat,
)

SEEDS = [0, 1, 2]
N = 200
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def quats(rng, n=N):
    return Rotation.random(n, random_state=rng).as_quat()


def same_rotation(a, b, atol=1e-12):
    """Quaternions (..., 4) equal up to sign (q and -q are the same rotation)."""
    a, b = np.asarray(a), np.asarray(b)
    return np.all(np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1)) <= atol)


def rotvecs(rng, n=N, max_angle=math.pi):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * rng.uniform(0.0, max_angle, size=(n, 1))


# ------------------------------------------------------------------ the group
@pytest.mark.parametrize("seed", SEEDS)
def test_product_is_associative(seed):
    rng = np.random.default_rng(seed)
    a, b, c = quats(rng), quats(rng), quats(rng)
    np.testing.assert_allclose(quat_multiply(quat_multiply(a, b), c), quat_multiply(a, quat_multiply(b, c)), atol=1e-14)


@pytest.mark.parametrize("seed", SEEDS)
def test_product_composes_rotations_as_scipy(seed):
    """a * b is the rotation b first, then a: SciPy's Rotation product, and the matrix product."""
    rng = np.random.default_rng(seed)
    a, b = quats(rng), quats(rng)
    ab = quat_multiply(a, b)
    ref = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
    assert same_rotation(ab, ref, atol=1e-14)
    for i in range(0, N, 20):
        np.testing.assert_allclose(quat_to_matrix(ab[i]), quat_to_matrix(a[i]) @ quat_to_matrix(b[i]), atol=1e-14)
    # Broadcast: one quaternion against many equals row by row.
    np.testing.assert_allclose(quat_multiply(a[0], b), np.array([quat_multiply(a[0], x) for x in b]), atol=0)


@pytest.mark.parametrize("seed", SEEDS)
def test_identity(seed):
    q = quats(np.random.default_rng(seed))
    np.testing.assert_allclose(quat_multiply(q, IDENTITY), q, atol=0)
    np.testing.assert_allclose(quat_multiply(IDENTITY, q), q, atol=0)


@pytest.mark.parametrize("seed", SEEDS)
def test_inverse(seed):
    """q * conj(q) = conj(q) * q = identity, and conj is SciPy's inverse."""
    q = quats(np.random.default_rng(seed))
    e = np.broadcast_to(IDENTITY, q.shape)
    np.testing.assert_allclose(quat_multiply(q, quat_conjugate(q)), e, atol=1e-15)
    np.testing.assert_allclose(quat_multiply(quat_conjugate(q), q), e, atol=1e-15)
    assert same_rotation(quat_conjugate(q), Rotation.from_quat(q).inv().as_quat(), atol=1e-15)
    # The conjugate is a new array.
    before = q.copy()
    quat_conjugate(q)[:] = 0.0
    np.testing.assert_array_equal(q, before)


# ------------------------------------------------------------------ exp and log
@pytest.mark.parametrize("seed", SEEDS)
def test_exp_against_scipy(seed):
    v = rotvecs(np.random.default_rng(seed))
    np.testing.assert_allclose(quat_exp(v), Rotation.from_rotvec(v).as_quat(), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(quat_exp(v), axis=1), 1.0, atol=1e-15)


@pytest.mark.parametrize("seed", SEEDS)
def test_log_exp_round_trips(seed):
    rng = np.random.default_rng(seed)
    v = rotvecs(rng)
    np.testing.assert_allclose(quat_log(quat_exp(v)), v, atol=1e-13)
    q = quats(rng)
    assert same_rotation(quat_exp(quat_log(q)), q, atol=1e-15)
    # log takes the shorter way round: q and -q have one log, of norm <= pi, as SciPy's rotation vector.
    np.testing.assert_allclose(quat_log(-q), quat_log(q), atol=0)
    assert np.all(np.linalg.norm(quat_log(q), axis=1) <= math.pi + 1e-15)
    np.testing.assert_allclose(quat_log(q), Rotation.from_quat(q).as_rotvec(), atol=1e-13)


@pytest.mark.parametrize("angle", [0.0, 1e-300, 1e-12, 1e-9, 1e-8, 2e-8, 1e-6, 1e-3])
def test_exp_log_near_zero(angle):
    """Relative accuracy of both maps for tiny angles (a series near 0, no division by the angle)."""
    rng = np.random.default_rng(3)
    axis = rng.normal(size=(20, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    v = angle * axis
    q = quat_exp(v)
    k = math.sin(angle / 2) / angle if angle > 0 else 0.5
    np.testing.assert_allclose(q[:, :3], k * v, rtol=1e-14, atol=0)  # sin(a/2) / a, 1/2 at 0
    np.testing.assert_allclose(q[:, 3], math.cos(angle / 2), rtol=1e-15)
    np.testing.assert_allclose(quat_log(q), v, rtol=1e-12, atol=0)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(quat_log(q)))


@pytest.mark.parametrize("gap", [1e-3, 1e-6, 1e-9, 0.0])
def test_exp_log_near_pi(gap):
    """Near a half turn: exp agrees with SciPy and log recovers the vector (at pi itself, up to its sign)."""
    rng = np.random.default_rng(4)
    axis = rng.normal(size=(20, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    v = (math.pi - gap) * axis
    q = quat_exp(v)
    np.testing.assert_allclose(q, Rotation.from_rotvec(v).as_quat(), atol=1e-15)
    back = quat_log(q)
    if gap > 0:
        np.testing.assert_allclose(back, v, atol=1e-12)
    else:
        np.testing.assert_allclose(np.abs(back), np.abs(v), atol=1e-12)
    # Just beyond pi, log returns the shorter turn the other way.
    beyond = quat_log(quat_exp((math.pi + 1e-3) * axis))
    np.testing.assert_allclose(beyond, -(math.pi - 1e-3) * axis, atol=1e-12)


# ------------------------------------------------------------------ rotation error and angle
@pytest.mark.parametrize("seed", SEEDS)
def test_rotation_error_against_scipy(seed):
    rng = np.random.default_rng(seed)
    a, b = quats(rng), quats(rng)
    for qr, q in zip(a, b):
        ref = (Rotation.from_quat(qr) * Rotation.from_quat(q).inv()).as_rotvec()
        e = rotation_error(qr, q)
        np.testing.assert_allclose(e, ref, atol=1e-12)
        np.testing.assert_allclose(rotation_error(-qr, q), e, atol=1e-15)  # either sign of either quaternion
        np.testing.assert_allclose(rotation_error(qr, -q), e, atol=1e-15)
        # The fast path equals log(q_ref * conj(q)).
        np.testing.assert_allclose(e, quat_log(quat_multiply(qr, quat_conjugate(q))), atol=1e-14)
        # It is the turn that takes q to q_ref (in the world frame).
        assert same_rotation(quat_multiply(quat_exp(e), q), qr, atol=1e-13)


def test_rotation_error_at_zero_and_small_angles():
    rng = np.random.default_rng(5)
    for q in quats(rng, 20):
        np.testing.assert_allclose(rotation_error(q, q), np.zeros(3), atol=1e-15)
        np.testing.assert_allclose(rotation_error(-q, q), np.zeros(3), atol=1e-15)
        w = 1e-9 * rng.normal(size=3)
        np.testing.assert_allclose(rotation_error(quat_multiply(quat_exp(w), q), q), w, rtol=1e-6, atol=1e-15)


@pytest.mark.parametrize("seed", SEEDS)
def test_rotation_angle_against_scipy(seed):
    rng = np.random.default_rng(seed)
    a, b = quats(rng), quats(rng)
    ref = (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()
    got = rotation_angle(a, b)
    assert got.shape == (N,)
    np.testing.assert_allclose(got, ref, atol=1e-12)
    np.testing.assert_allclose(rotation_angle(b, a), got, atol=0)  # symmetric
    np.testing.assert_allclose(rotation_angle(a, -b), got, atol=0)  # either sign
    assert np.all((got >= 0) & (got <= math.pi))
    # Broadcast: one quaternion against many.
    np.testing.assert_allclose(rotation_angle(a[0], b), [rotation_angle(a[0], x) for x in b], atol=0)
    assert np.ndim(rotation_angle(a[0], b[0])) == 0


def test_rotation_angle_of_equal_opposite_and_near_quaternions():
    rng = np.random.default_rng(6)
    for q in quats(rng, 20):
        assert rotation_angle(q, q) == 0.0
        assert rotation_angle(q, -q) == 0.0
        for angle in (1e-12, 1e-9, 1e-6, math.pi - 1e-6):
            axis = rng.normal(size=3)
            p = quat_multiply(q, axis_quat(axis / np.linalg.norm(axis), angle))
            # Accurate to a few ulp of the angle itself (2 acos(|a . b|) would give 0 or ~1e-8 here).
            assert rotation_angle(q, p) == pytest.approx(angle, rel=1e-6 if angle < 1 else 1e-9)


# ------------------------------------------------------------------ slerp
@pytest.mark.parametrize("seed", SEEDS)
def test_slerp_end_points_and_constant_speed(seed):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 11)
    for q1, q2 in zip(quats(rng, 30), quats(rng, 30)):
        path = slerp(q1, q2, t)
        assert path.shape == (11, 4)
        np.testing.assert_allclose(path[0], q1, atol=1e-15)
        assert same_rotation(path[-1], q2, atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(path, axis=1), 1.0, atol=1e-15)
        total = rotation_angle(q1, q2)
        # Constant angular speed along the shorter arc: every step turns by the same angle, and the
        # angle from the start grows linearly.
        steps = rotation_angle(path[:-1], path[1:])
        np.testing.assert_allclose(steps, total / 10, atol=1e-12)
        np.testing.assert_allclose(rotation_angle(q1, path), t * total, atol=1e-12)
        # The path stays on one great circle: the axis of every step is the same.
        axes = np.array([rotation_error(b, a) for a, b in itertools.pairwise(path)])
        np.testing.assert_allclose(axes, np.broadcast_to(axes[0], axes.shape), atol=1e-12)


def test_slerp_of_near_and_equal_quaternions_and_row_by_row():
    rng = np.random.default_rng(7)
    q = quats(rng, 10)
    near = quat_multiply(q, quat_exp(1e-9 * rng.normal(size=(10, 3))))
    mid = slerp(q, near, np.full(10, 0.5))  # row by row
    assert mid.shape == (10, 4)
    np.testing.assert_allclose(np.linalg.norm(mid, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(rotation_angle(q, mid), 0.5 * rotation_angle(q, near), rtol=1e-5, atol=1e-18)
    np.testing.assert_allclose(slerp(q[0], q[0], [0.0, 0.3, 1.0]), np.tile(q[0], (3, 1)), atol=1e-15)
    np.testing.assert_allclose(slerp(q[0], -q[0], [0.3]), q[0][None], atol=1e-15)  # the same rotation


# ------------------------------------------------------------------ matrices and axis rotations
@pytest.mark.parametrize("seed", SEEDS)
def test_matrix_conversions_against_scipy(seed):
    rng = np.random.default_rng(seed)
    q = quats(rng)
    R = Rotation.from_quat(q).as_matrix()
    for qi, Ri in zip(q, R):
        M = quat_to_matrix(qi)
        np.testing.assert_allclose(M, Ri, atol=1e-15)
        np.testing.assert_allclose(M @ M.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(M) == pytest.approx(1.0, abs=1e-14)
    back = matrix_to_quat(R)
    assert back.shape == (N, 4)
    assert same_rotation(back, q, atol=1e-15)
    assert same_rotation(matrix_to_quat(R[0]), q[0], atol=1e-15)


def test_axis_and_yaw_quaternions_against_scipy():
    rng = np.random.default_rng(8)
    angles = rng.uniform(-2 * math.pi, 2 * math.pi, size=50)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    np.testing.assert_allclose(axis_quat(axis, angles), Rotation.from_rotvec(np.outer(angles, axis)).as_quat(),
                               atol=1e-15)
    np.testing.assert_allclose(yaw_quat(angles), Rotation.from_euler("z", angles[:, None]).as_quat(), atol=1e-15)
    assert yaw_quat(0.3).shape == (4,)


def test_random_quaternions_are_unit_uniform_and_seeded():
    q = random_quaternions(np.random.default_rng(9), 20000)
    assert q.shape == (20000, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    # Uniform over the rotations: w is distributed with density (2 / pi) sqrt(1 - w^2), E[|w|] = 4 / (3 pi).
    assert np.mean(np.abs(q[:, 3])) == pytest.approx(4 / (3 * math.pi), abs=0.01)
    np.testing.assert_array_equal(random_quaternions(np.random.default_rng(9), 5), q[:5])


# ------------------------------------------------------------------ poses
def random_pose(rng):
    return Pose(rng.uniform(-0.2, 0.2, 3), Rotation.random(random_state=rng).as_quat())


@pytest.mark.parametrize("seed", SEEDS)
def test_pose_compose_inverse_and_matrix_agree(seed):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        A, B, C = random_pose(rng), random_pose(rng), random_pose(rng)
        MA, MB = A.matrix(), B.matrix()
        np.testing.assert_allclose(MA[:3, :3], Rotation.from_quat(A.orientation).as_matrix(), atol=1e-15)
        np.testing.assert_array_equal(MA[3], [0, 0, 0, 1])
        np.testing.assert_allclose(A.compose(B).matrix(), MA @ MB, atol=1e-15)
        np.testing.assert_allclose(A.inverse().matrix(), np.linalg.inv(MA), atol=1e-14)
        I = A.compose(A.inverse())
        np.testing.assert_allclose(I.position, 0.0, atol=1e-15)
        assert same_rotation(I.orientation, IDENTITY, atol=1e-15)
        np.testing.assert_allclose(A.compose(B).compose(C).matrix(), A.compose(B.compose(C)).matrix(), atol=1e-15)
        np.testing.assert_allclose(A.compose(Pose.identity()).matrix(), MA, atol=1e-16)
        pts = rng.normal(size=(5, 3))
        np.testing.assert_allclose(A.transform(pts), (MA @ np.c_[pts, np.ones(5)].T).T[:, :3], atol=1e-15)
        np.testing.assert_allclose(A.transform(pts[0]), A.transform(pts)[0], atol=0)
        back = Pose.from_matrix(MA)
        np.testing.assert_allclose(back.position, A.position, atol=0)
        assert same_rotation(back.orientation, A.orientation, atol=1e-15)


def test_pose_is_immutable_and_copies_its_inputs():
    p, q = np.array([0.1, 0.0, 0.05]), np.array([0.0, 0.0, 0.0, 2.0]) / 2.0
    pose = Pose(p, q)
    p[0], q[3] = 5.0, 0.0  # the caller's arrays are not the pose's
    np.testing.assert_array_equal(pose.position, [0.1, 0.0, 0.05])
    np.testing.assert_array_equal(pose.orientation, IDENTITY)
    for name, value in (("position", np.zeros(3)), ("orientation", IDENTITY), ("extra", 1)):
        with pytest.raises(AttributeError):
            setattr(pose, name, value)
    for arr in (pose.position, pose.orientation, pose.rotation):
        with pytest.raises(ValueError):
            arr[0] = 1.0
    assert pose.rotation is pose.rotation  # computed once
    # A quaternion off unit norm by less than 1e-3 is renormalised.
    assert np.linalg.norm(Pose(p, [0.0, 0.0, 0.0, 1.0005]).orientation) == pytest.approx(1.0, abs=1e-15)


def test_pose_pickle_copy_equality_and_hash():
    pose = random_pose(np.random.default_rng(10))
    assert pose.rotation.shape == (3, 3)  # (the cached matrix is not part of the pickled state)
    for other in (pickle.loads(pickle.dumps(pose)), copy.copy(pose), copy.deepcopy(pose)):
        assert other == pose and hash(other) == hash(pose) and other is not pose
        np.testing.assert_array_equal(other.rotation, pose.rotation)
        with pytest.raises(ValueError):
            other.position[0] = 1.0
    assert Pose(pose.position + [1e-12, 0, 0], pose.orientation) != pose
    assert pose != (pose.position, pose.orientation)
    assert len({pose, pickle.loads(pickle.dumps(pose))}) == 1
    assert "Pose(position=" in repr(pose)


@pytest.mark.parametrize("bad", [
    ([0.0, 0.0], IDENTITY), ([0.0, np.nan, 0.0], IDENTITY), ([0, 0, 0], [0, 0, 0, 0]), ([0, 0, 0], [0, 0, 0, 1.01]),
    ([0, 0, 0], [0, 0, 1]), ("abc", IDENTITY), ([0, 0, 0], [0, 0, 0, np.inf]),
])
def test_pose_rejects_bad_input(bad):
    with pytest.raises(InvalidInputError):
        Pose(*bad)


# ------------------------------------------------------------------ pose distance
def reference_distance(p1, q1, p2, q2):
    """|dp| / 0.39 m + angle / pi, the angle from SciPy."""
    angle = (Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude()
    return np.linalg.norm(np.subtract(p1, p2)) / 0.39 + angle / math.pi


@pytest.mark.parametrize("seed", SEEDS)
def test_distance_is_a_metric_matching_its_definition(seed):
    rng = np.random.default_rng(seed)
    assert POSITION_SCALE == 0.39
    poses = [random_pose(rng) for _ in range(60)]
    for a, b, c in zip(poses[0::3], poses[1::3], poses[2::3]):
        dab = distance(a.position, a.orientation, b.position, b.orientation)
        assert isinstance(dab, float)
        assert dab == pytest.approx(reference_distance(a.position, a.orientation, b.position, b.orientation), abs=1e-12)
        assert dab == distance(b.position, b.orientation, a.position, a.orientation)
        assert distance(a.position, a.orientation, a.position, -a.orientation) == 0.0
        dbc = distance(b.position, b.orientation, c.position, c.orientation)
        dac = distance(a.position, a.orientation, c.position, c.orientation)
        assert dac <= dab + dbc + 1e-12  # the triangle inequality
    P = np.array([p.position for p in poses])
    Q = np.array([p.orientation for p in poses])
    ref = [distance(x.position, x.orientation, poses[0].position, poses[0].orientation) for x in poses]
    np.testing.assert_allclose(distances_to(P, Q, P[0], Q[0]), ref, atol=1e-15)


@pytest.mark.parametrize("seed", SEEDS)
def test_interpolate_segment_lengths_and_path_length_agree(seed):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        a, b = random_pose(rng), random_pose(rng)
        d = distance(a.position, a.orientation, b.position, b.orientation)
        t = np.sort(np.r_[0.0, rng.uniform(size=8), 1.0])
        P, Q = interpolate(a.position, a.orientation, b.position, b.orientation, t)
        assert P.shape == (10, 3) and Q.shape == (10, 4)
        np.testing.assert_allclose(P[0], a.position, atol=0)
        np.testing.assert_allclose(P[-1], b.position, atol=1e-16)
        np.testing.assert_allclose(Q, slerp(a.orientation, b.orientation, t), atol=0)
        # Position along a line, rotation at constant speed: the distance from the start grows linearly with t,
        # and the interpolated path is as long as the segment.
        from_start = [distance(a.position, a.orientation, p, q) for p, q in zip(P, Q)]
        np.testing.assert_allclose(from_start, t * d, atol=1e-12)
        seg = segment_lengths(P, Q)
        assert seg.shape == (9,)
        ref = [distance(P[i], Q[i], P[i + 1], Q[i + 1]) for i in range(9)]
        np.testing.assert_allclose(seg, ref, atol=1e-15)
        np.testing.assert_allclose(seg, np.diff(t) * d, atol=1e-12)
        assert path_length(P, Q) == pytest.approx(float(np.sum(ref)), abs=1e-15)
        assert path_length(P, Q) == pytest.approx(d, abs=1e-12)
        P1, Q1 = interpolate(a.position, a.orientation, b.position, b.orientation, 0.25)  # a scalar fraction
        assert P1.shape == (1, 3) and Q1.shape == (1, 4)
    assert path_length(P[:1], Q[:1]) == 0.0
    assert path_length(P[:0], Q[:0]) == 0.0


def test_unchecked_pose_takes_its_arrays_as_they_are():
    """``Pose.unchecked`` of a checked pose's values: equal to it, holding (and freezing) the very arrays given."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        checked = random_pose(rng)
        p, q = checked.position.copy(), checked.orientation.copy()
        pose = Pose.unchecked(p, q)
        assert pose == checked and hash(pose) == hash(checked)
        assert pose.position is p and pose.orientation is q
        np.testing.assert_array_equal(pose.rotation, checked.rotation)
        np.testing.assert_allclose(pose.rotation, Rotation.from_quat(q).as_matrix(), atol=1e-15)
        for arr in (pose.position, pose.orientation, pose.rotation):
            with pytest.raises(ValueError):
                arr[0] = 1.0
        with pytest.raises(AttributeError):
            pose.position = np.zeros(3)
        assert pickle.loads(pickle.dumps(pose)) == checked
