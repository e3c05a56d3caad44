"""Tests of rrc_opt.model.collision: the capsule model of the fingers, its pairs and queries, and the wall test."""

import numpy as np
import pinocchio as pin
import pytest

from rrc_opt import CUBE, CUBOID, InvalidInputError, Pose
from rrc_opt.model.collision import LINKS, WALL_LINKS, Capsule, CollisionModel, link_meshes


@pytest.fixture(scope="module")
def cm(robot):
    return CollisionModel(robot, "cube")


def world_capsule(cm, gd, name):
    """The capsule of geometry ``name`` in the world frame, from the query's placements."""
    gid = cm.names.index(name)
    M = gd.oMg[gid]
    geom = cm.geom_model.geometryObjects[gid].geometry
    axis = M.rotation[:, 2] * geom.halfLength
    return Capsule(M.translation - axis, M.translation + axis, geom.radius)


def test_capsules_contain_link_meshes_in_link_frame(robot, cm):
    meshes = link_meshes(robot)
    for link in LINKS:
        d = cm.capsules[link].distance(meshes[link])
        # Contained with the stated margin to spare.
        assert d.max() <= -cm.margin + 1e-12, link


def test_capsules_contain_mesh_vertices_in_world(robot, cm, rng):
    """Transform the URDF mesh vertices with Pinocchio and check them against the placed capsules."""
    meshes = link_meshes(robot)
    m = robot.model
    d = m.createData()
    gd = pin.GeometryData(cm.geom_model)
    for q in rng.uniform(robot.lower, robot.upper, size=(30, 9)):
        pin.forwardKinematics(m, d, q)
        pin.updateGeometryPlacements(m, d, cm.geom_model, gd)
        for fname in ("0", "120", "240"):
            for link in LINKS:
                gid = cm.names.index(f"{link}_{fname}")
                jid = cm.geom_model.geometryObjects[gid].parentJoint
                V = meshes[link][rng.choice(len(meshes[link]), 200, replace=False)]
                Vw = V @ d.oMi[jid].rotation.T + d.oMi[jid].translation
                assert world_capsule(cm, gd, f"{link}_{fname}").distance(Vw).max() <= 1e-9


def test_default_configuration_is_free(robot, cm):
    assert not cm.in_collision(robot.default_q, Pose([0, 0, 0.0325]))
    assert cm.colliding_pairs(robot.default_q, Pose([0, 0, 0.0325])) == []


def test_tips_below_floor_collide(cm):
    pairs = cm.colliding_pairs(np.zeros(9))
    for f in ("0", "120", "240"):
        assert (f"tip_{f}", "floor") in pairs
    assert cm.in_collision(np.zeros(9))


def test_in_collision_agrees_with_distances(robot, cm, rng):
    pose = Pose([0.0, 0.0, 0.0325])
    n_coll = 0
    for q in rng.uniform(robot.lower, robot.upper, size=(400, 9)):
        coll = cm.in_collision(q, pose)
        pairs = cm.colliding_pairs(q, pose)
        dist = cm.distances(q, pose)
        assert coll == bool(pairs)
        neg = {p for p, v in dist.items() if v < 0}
        # Coal's boolean and distance queries agree away from grazing contact.
        clear = {p for p, v in dist.items() if abs(v) > 1e-6}
        assert {p for p in pairs if p in clear} == {p for p in neg if p in clear}
        n_coll += coll
    assert 0 < n_coll < 400


def test_deep_penetration_found_whatever_the_last_query(robot):
    """A finger's lower link through the cube (2.7 cm deep) is in collision also after other queries: GJK
    does not start from a stale separating direction (with that start it found no collision here)."""
    cm = CollisionModel(robot, "cube")
    pose = Pose([0.12464432815562974, -0.03260296656907002, 0.0325],
                [0.6816226908464054, -0.18812364902719061, 0.18812364902719067, -0.6816226908464055])
    q = np.array([0.0, 0.9, -1.7, 0.6031237397705613, 0.8614753413329312, -1.101034690365064,
                  0.7094340062684061, 0.14939621933822034, -1.0403235230603056])
    allowed = CollisionModel.tip_contacts([1, 2]) | CollisionModel.tips_on_floor([1, 2])
    d = cm.distances(q, pose, allowed=allowed)
    assert d[("lower_120", "object")] < -0.02
    q_before = np.array([0.27104105449554255, 0.9282036893282624, -1.9230497748061426, 0.32660612689303553,
                         0.7241575936327295, -1.0349761533240494, 0.4065485512067854, 0.08664354687670642,
                         -1.088091026034649])
    pose_before = Pose([0.1354612398493459, -0.0283097841189432, 0.03960745418079843], pose.orientation)
    cm.in_collision(q_before, pose_before, allowed=allowed)  # (one of many queries that misled GJK's start)
    assert cm.in_collision(q, pose, allowed=allowed)
    assert ("lower_120", "object") in cm.colliding_pairs(q, pose, allowed=allowed)
    rng = np.random.default_rng(0)
    for _ in range(300):  # queries near it, then it again
        cm.in_collision(q + rng.normal(0.0, 0.3, 9), Pose(pose.position + rng.normal(0.0, 0.02, 3), pose.orientation),
                        allowed=allowed)
        assert cm.in_collision(q, pose, allowed=allowed)


def test_tip_contact_allowed(robot, cm):
    # Put fingertip 0's sphere against the cube's +x face from outside: the tip touches, nothing else.
    q = robot.default_q
    tip = robot.fingertip_positions(q)[0]
    pose = Pose(tip - np.array([0.0325 + cm.tip_radius - 0.002, 0.0, 0.0]))
    pairs = cm.colliding_pairs(q, pose)
    assert ("tip_0", "object") in pairs
    allowed = CollisionModel.tip_contacts([0])
    assert ("tip_0", "object") not in cm.colliding_pairs(q, pose, allowed=allowed)
    assert cm.in_collision(q, pose, allowed=allowed) == bool(cm.colliding_pairs(q, pose, allowed=allowed))


def test_tip_radius(cm):
    assert cm.tip_radius == pytest.approx(0.01, abs=1e-4)


def test_upper_and_middle_links_never_reach_wall(robot, cm, rng):
    """Supports checking only the lower and tip links against the wall."""
    assert set(WALL_LINKS) == {"lower", "tip"}
    m = robot.model
    d = m.createData()
    gd = pin.GeometryData(cm.geom_model)
    for q in rng.uniform(robot.lower, robot.upper, size=(3000, 9)):
        pin.forwardKinematics(m, d, q)
        pin.updateGeometryPlacements(m, d, cm.geom_model, gd)
        for f in ("0", "120", "240"):
            for link in ("upper", "middle"):
                cap = world_capsule(cm, gd, f"{link}_{f}")
                assert cm.wall.penetration(tuple(cap.a), tuple(cap.b), cap.radius) < 0


def test_cuboid_model_and_bad_input(robot):
    cm2 = CollisionModel(robot, CUBOID)
    np.testing.assert_allclose(cm2.geom_model.geometryObjects[cm2.object_id].geometry.halfSide, CUBOID.half_size)
    with pytest.raises(InvalidInputError):
        cm2.in_collision(robot.default_q, allowed=[("tip_0", "nothing")])
    with pytest.raises(InvalidInputError):
        cm2.in_collision(np.zeros(4))
    with pytest.raises(InvalidInputError):
        CollisionModel(robot, CUBE, margin=-0.01)


def test_collisions_agree_with_coal_queries_pair_by_pair(robot, cm, rng):
    """What Coal finds pair by pair on the model's placed geometry, and against the wall's own mesh, the model
    reports too (at the wall it is conservative: its profile lies inside the mesh)."""
    from verify import NEAR, collision_free

    pose = Pose([0.02, -0.01, 0.05], [0.0, 0.0, 0.3826834, 0.9238795])
    n_wall = n_pairs = 0
    for q in rng.uniform(robot.lower, robot.upper, size=(300, 9)):
        ok, ref = collision_free(cm, q, pose, [])
        dist = cm.distances(q, pose)
        for pair, d in ref.items():
            if pair in dist and pair[1] != "wall":
                assert dist[pair] >= d - 1e-9, pair  # equal where near, ref a lower bound where far
                if d <= NEAR:
                    assert dist[pair] == pytest.approx(d, abs=1e-9), pair
                n_pairs += d < 0
            elif pair[1] == "wall" and d < -1e-9:
                assert dist[pair] < 0, pair
                n_wall += 1
        assert ok or cm.in_collision(q, pose)
    assert n_wall > 20 and n_pairs > 20


def test_in_collision_without_the_wall_is_the_pairs_alone(robot, cm, rng):
    """``wall=False`` leaves out the wall test and nothing else: on random configurations it is True exactly
    where a checked pair collides, and differs from the full test exactly where only the wall is crossed."""
    pose = Pose([0.02, -0.01, 0.05], [0.0, 0.0, 0.3826834, 0.9238795])
    only_wall = 0
    for q in rng.uniform(robot.lower, robot.upper, size=(300, 9)):
        pairs = [p for p in cm.colliding_pairs(q, pose) if p[1] != "wall"]
        walls = [p for p in cm.colliding_pairs(q, pose) if p[1] == "wall"]
        assert cm.in_collision(q, pose, wall=False) == bool(pairs)
        assert cm.in_collision(q, pose) == bool(pairs or walls)
        only_wall += bool(walls) and not pairs
    assert only_wall > 0
