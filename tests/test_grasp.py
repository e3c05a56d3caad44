"""Tests of rrc_opt.grasp.grasp: the Grasp type, its fingertip targets, contacts from fingertips and the
two-finger turn test."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rrc_opt import CUBE, CUBOID, InvalidInputError, Pose
from rrc_opt.grasp.grasp import MAX_PINCH_SPIN, Grasp, contacts_from_fingertips, pinch_turn_check, pinch_turn_ok
from rrc_opt.grasp.sampler import GraspSampler

OBJECTS = pytest.mark.parametrize("obj", [CUBE, CUBOID], ids=["cube", "cuboid"])


def random_grasp(obj, rng, active=(True, True, True), tip_radius=0.01):
    pts, outward, _ = obj.sample_surface(3, rng, 0.003)
    return Grasp(pts, -outward, np.array(active), obj, tip_radius)


def random_pose(rng):
    return Pose(rng.uniform([-0.1, -0.1, 0.03], [0.1, 0.1, 0.1]), Rotation.random(random_state=rng).as_quat())


# ------------------------------------------------------------------ validation
def test_grasp_is_validated_and_read_only():
    pts, nrm = np.zeros((3, 3)), np.array([[2.0, 0, 0], [0, -3.0, 0], [0, 0, 0.5]])
    g = Grasp(pts, nrm, [True, True, False], "cube", 0.012, q=np.zeros(9), score=1.5, source="test")
    assert g.obj is CUBE and g.tip_radius == 0.012 and g.score == 1.5 and g.source == "test"
    np.testing.assert_allclose(g.normals[:2], [[1, 0, 0], [0, -1, 0]])  # active normals are made unit
    np.testing.assert_array_equal(g.normals[2], [0, 0, 0.5])  # an inactive row is left as given
    assert g.n_active == 2 and g.fingers.tolist() == [0, 1] and g.active.dtype == bool
    nrm[0, 0] = 7.0  # the grasp holds copies
    assert g.normals[0, 0] == 1.0
    for arr in (g.points, g.normals, g.active, g.q):
        with pytest.raises(ValueError):
            arr[0] = 1
    with pytest.raises(AttributeError):
        g.score = 2.0
    r = g.with_q(np.ones(9))
    np.testing.assert_array_equal(r.q, np.ones(9))
    np.testing.assert_array_equal(r.points, g.points)
    assert (r.score, r.source, r.tip_radius, r.obj) == (g.score, g.source, g.tip_radius, g.obj)
    assert "fingers=[0, 1]" in repr(g)


@pytest.mark.parametrize("kwargs, message", [
    ({"points": np.zeros((2, 3))}, "points must have shape"),
    ({"normals": np.full((3, 3), np.nan)}, "normals must be finite"),
    ({"active": [True, True]}, r"active must have shape \(3,\)"),
    ({"active": [False, False, False]}, "at least one active finger"),
    ({"normals": np.zeros((3, 3))}, "non-zero"),
    ({"obj": "sphere"}, "unknown object"),
    ({"tip_radius": 0.0}, "tip_radius"),
    ({"tip_radius": -0.01}, "tip_radius"),
    ({"q": np.zeros(8)}, "q must have shape"),
    ({"q": np.full(9, np.inf)}, "q must be finite"),
])
def test_grasp_rejects_bad_input(kwargs, message):
    args = {"points": np.zeros((3, 3)), "normals": np.eye(3), "active": [True, True, True], "obj": "cube"}
    args.update(kwargs)
    with pytest.raises(InvalidInputError, match=message):
        Grasp(**args)


# ------------------------------------------------------------------ targets move with the pose
@OBJECTS
def test_tip_targets_move_with_the_pose(obj):
    rng = np.random.default_rng(1)
    for _ in range(50):
        g = random_grasp(obj, rng)
        pose = random_pose(rng)
        R = Rotation.from_quat(pose.orientation)
        contact = R.apply(np.array(g.points)) + pose.position
        inward = R.apply(np.array(g.normals))
        np.testing.assert_allclose(g.contact_points_world(pose), contact, atol=1e-15)
        np.testing.assert_allclose(g.normals_world(pose), inward, atol=1e-15)
        tips = g.tip_targets(pose)
        # The tip centre lies on the outward normal, one tip radius from the contact ...
        np.testing.assert_allclose(tips, contact - g.tip_radius * inward, atol=1e-15)
        # ... the sphere touches the face: its centre is one radius from the box (independent distance).
        local = R.inv().apply(tips - pose.position)
        gap = np.linalg.norm(np.maximum(np.abs(local) - obj.half_size, 0.0), axis=1)
        np.testing.assert_allclose(gap, g.tip_radius, atol=1e-12)
        # Moving the object by a transform moves the targets by it.
        move = random_pose(rng)
        np.testing.assert_allclose(g.tip_targets(move.compose(pose)), move.transform(tips), atol=1e-15)
        # At the identity pose the targets are object-frame points.
        np.testing.assert_allclose(g.tip_targets(Pose.identity()), g.points - g.tip_radius * g.normals, atol=0)


# ------------------------------------------------------------------ contacts from fingertips
@OBJECTS
def test_contacts_from_fingertips_inverts_tip_targets(obj):
    rng = np.random.default_rng(2)
    for _ in range(100):
        active = rng.uniform(size=3) < 0.7
        active[rng.integers(3)] = True
        g = random_grasp(obj, rng, active)
        pose = random_pose(rng)
        back = contacts_from_fingertips(g.tip_targets(pose), pose, obj, g.tip_radius, g.active)
        assert back.source == "fingertips" and back.obj is obj and back.tip_radius == g.tip_radius
        np.testing.assert_array_equal(back.active, g.active)
        np.testing.assert_allclose(back.points, g.points, atol=1e-12)
        np.testing.assert_allclose(back.normals, g.normals, atol=0)
    full = contacts_from_fingertips(g.tip_targets(pose), pose, obj.name, g.tip_radius)
    assert full.active.all()


@OBJECTS
def test_contacts_from_fingertips_of_sampled_grasps(robot, obj):
    """The fingertips of a sampled grasp, from forward kinematics, give back its contacts."""
    sampler = GraspSampler(robot, obj)
    pose = Pose([0.0, 0.0, obj.min_height])
    g = next(sampler.sample(pose, robot.default_q, 0))
    tips = robot.fingertip_positions(g.q)
    back = contacts_from_fingertips(tips, pose, obj, sampler.tip_radius, g.active)
    np.testing.assert_allclose(back.points[g.active], g.points[g.active], atol=1e-9)
    np.testing.assert_allclose(back.normals[g.active], g.normals[g.active], atol=1e-12)


def test_contacts_from_fingertips_projects_on_the_nearest_face():
    pose = Pose([0.0, 0.0, 0.0325])
    tips = np.array([[0.05, 0.01, 0.04], [-0.01, -0.045, 0.03], [0.0, 0.0, 0.08]])
    g = contacts_from_fingertips(tips, pose, CUBE, 0.01)
    np.testing.assert_allclose(g.points, [[0.0325, 0.01, 0.0075], [-0.01, -0.0325, -0.0025], [0.0, 0.0, 0.0325]])
    np.testing.assert_allclose(g.normals, [[-1, 0, 0], [0, 1, 0], [0, 0, -1]])
    with pytest.raises(InvalidInputError):
        contacts_from_fingertips(np.zeros((2, 3)), pose, CUBE, 0.01)


# ------------------------------------------------------------------ two-finger turns
def spin_cosine(line, q0, q1):
    """Independent: |cos| of the angle between the world axis of the turn from q0 to q1 (SciPy) and the
    line (object frame) at q0."""
    r0, r1 = Rotation.from_quat(q0), Rotation.from_quat(q1)
    w = (r1 * r0.inv()).as_rotvec()
    if np.linalg.norm(w) < 1e-12:
        return 0.0
    return abs(w @ r0.apply(line)) / np.linalg.norm(w)


def test_pinch_turn_ok_against_the_rotation_axis():
    rng = np.random.default_rng(3)
    results = []
    for _ in range(500):
        line = rng.normal(size=3)
        line /= np.linalg.norm(line)
        q0 = Rotation.random(random_state=rng).as_quat()
        # A turn about a random axis, or about one near perpendicular to the line (in the world at q0).
        if rng.uniform() < 0.5:
            axis = rng.normal(size=3)
        else:
            d = Rotation.from_quat(q0).apply(line)
            axis = np.cross(d, rng.normal(size=3)) + rng.normal(scale=0.1) * d
        q1 = (Rotation.from_rotvec(rng.uniform(0.01, 3.0) * axis / np.linalg.norm(axis)) * Rotation.from_quat(q0))
        c = spin_cosine(line, q0, q1.as_quat())
        for max_spin in (MAX_PINCH_SPIN, 0.3):
            if abs(c - max_spin) > 1e-9:
                assert pinch_turn_ok(line, q0, q1.as_quat(), max_spin) == (c <= max_spin), (c, max_spin)
        results.append(pinch_turn_ok(line, q0, q1.as_quat()))
        # Either sign of either quaternion: the same turn.
        assert pinch_turn_ok(line, -q0, q1.as_quat()) == results[-1] == pinch_turn_ok(line, q0, -q1.as_quat())
    assert 0.1 < np.mean(results) < 0.9
    q = Rotation.random(random_state=rng).as_quat()
    assert pinch_turn_ok([1.0, 0.0, 0.0], q, q)  # no turn
    # A turn about the line itself is what two contacts cannot drive.
    q1 = (Rotation.from_rotvec(0.5 * Rotation.from_quat(q).apply([1.0, 0, 0])) * Rotation.from_quat(q)).as_quat()
    assert not pinch_turn_ok([1.0, 0.0, 0.0], q, q1)


def test_pinch_turn_check_for_two_finger_grasps_only():
    rng = np.random.default_rng(4)
    pts = np.array([[0.0325, 0.0, 0.0], [-0.0325, 0.0, 0.0], [0.0, 0.0325, 0.0]])
    nrm = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]])
    assert pinch_turn_check(Grasp(pts, nrm, [True, True, True], CUBE)) is None
    assert pinch_turn_check(Grasp(pts, nrm, [True, False, False], CUBE)) is None
    check = pinch_turn_check(Grasp(pts, nrm, [True, True, False], CUBE))
    for _ in range(100):
        q0, q1 = Rotation.random(2, random_state=rng).as_quat()
        assert check(q0, q1) == pinch_turn_ok([-1.0, 0.0, 0.0], q0, q1)
        assert check(q0, q1) == (spin_cosine([1.0, 0, 0], q0, q1) <= MAX_PINCH_SPIN)
    strict = pinch_turn_check(Grasp(pts, nrm, [False, True, True], CUBE), max_spin=0.0)
    line = (pts[2] - pts[1]) / np.linalg.norm(pts[2] - pts[1])
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    about_z = Rotation.from_rotvec([0.0, 0.0, 0.4]).as_quat()  # perpendicular to the line, in the xy plane
    assert strict(q0, about_z) and not strict(q0, Rotation.from_rotvec(0.4 * line).as_quat())
    assert math.isclose(spin_cosine(line, q0, about_z), 0.0, abs_tol=1e-12)
