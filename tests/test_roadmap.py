"""The roadmap over object poses: built, saved, loaded and used; its paths verified independently; stale and
corrupt files refused and rebuilt."""

import dataclasses
import json

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from test_planning import _OPTIONS, check_path

from rrc_opt import Goal, InvalidInputError, Pose, State, evaluate_state
from rrc_opt.errors import RoadmapError
from rrc_opt.planning import Planner, PlanOptions, Roadmap, RoadmapOptions, build_roadmap, roadmap_for
from rrc_opt.planning.roadmap import ROADMAP_VERSION

SMALL = RoadmapOptions(nodes=25, rest_yaws=4, rest_ring=0.0, neighbours=12, connect_radius=0.1)
"""A roadmap small enough to build in seconds: 24 cube grasps (6 faces x 4 turns), about 30 nodes each."""


@pytest.fixture(scope="module")
def small(cube_planner):
    return build_roadmap(cube_planner, SMALL)


@pytest.fixture
def planner_with(small, robot):
    planner = Planner("cube", robot, roadmap=small)
    yield planner
    planner.use_roadmap(None)


def test_a_built_roadmap_is_consistent(small, robot, cube_planner):
    assert small.n_grasps == 24 and small.n_nodes > 24 * 10
    # Every node holds its grasp: the tips on the contacts, the joints within their limits.
    grasps = small.grasps(cube_planner.obj, cube_planner.collision.tip_radius)
    for i in range(0, small.n_nodes, 7):
        g = grasps[small.grasp[i]]
        pose = Pose(small.positions[i], small.quaternions[i])
        tips = robot.fingertip_positions(small.joints[i])
        np.testing.assert_allclose(tips[g.active], g.tip_targets(pose)[g.active], atol=1e-5)
        assert np.all(small.joints[i] >= robot.lower - 1e-9) and np.all(small.joints[i] <= robot.upper + 1e-9)
    # Rest nodes rest on the floor; regrasps join two grasps at one rest pose.
    rest = small.rest >= 0
    low = np.array([Pose(p, q).transform(cube_planner.obj.corners)[:, 2].min()
                    for p, q in zip(small.positions[rest], small.quaternions[rest])])
    np.testing.assert_allclose(low, 0.0, atol=1e-9)
    a, b = small.regrasps()
    assert len(a) > 0
    assert np.all(small.rest[a] == small.rest[b]) and np.all(small.grasp[a] != small.grasp[b])
    np.testing.assert_allclose(small.positions[a], small.positions[b])
    # Edges join nodes of one grasp, no longer than max_edge.
    e = small.edges
    assert np.all(small.grasp[e[:, 0]] == small.grasp[e[:, 1]])
    assert np.all(small.lengths <= SMALL.max_edge + 1e-12)


def _chain(plan):
    parts = [plan]
    while parts[-1].follow_up is not None:
        parts.append(parts[-1].follow_up)
    return parts


def _verify_chain(robot, planner, plan, state, goal, options):
    """Every part of a roadmap plan verified independently; each but the last ends resting on the floor at its
    set-down pose, and the next starts there."""
    for part in _chain(plan):
        _OPTIONS[id(part)] = options
        if part.follow_up is None:
            check_path(robot, planner, part, state, goal, part.cost, part.tolerance, 4)
            return len(_chain(plan))
        down = part.set_down_pose
        assert down.transform(planner.obj.corners)[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_allclose(part.positions[-1], down.position, atol=1e-12)
        here = Goal(down, 4, planner.obj)
        check_path(robot, planner, part, state, here, evaluate_state(here, down), 1e-7, 4)
        state = State(state.q, np.zeros(9), down, planner.obj)
    raise AssertionError("unreachable")


def _through_regrasps(rm, planner):
    """The rest node from which the most lifted nodes are reached only through regrasps, and those nodes."""
    n = rm.n_nodes
    a, b = rm.regrasps()
    rows = np.r_[rm.edges[:, 0], rm.edges[:, 1], a]
    cols = np.r_[rm.edges[:, 1], rm.edges[:, 0], b]
    w = np.r_[rm.lengths, rm.lengths, np.full(len(a), 1000.0)]  # count the regrasps on the way
    rested = np.flatnonzero(rm.rest >= 0)
    d = dijkstra(coo_matrix((w + 1e-12, (rows, cols)), shape=(n, n)).tocsr(), indices=rested)
    lifted = (rm.rest < 0) & (rm.positions[:, 2] > planner.obj.min_height + 0.005)
    far = (d > 1000.0) & np.isfinite(d) & lifted  # reached from that rest node through a regrasp at least
    best = int(np.argmax(far.sum(axis=1)))
    start_node, far = int(rested[best]), np.flatnonzero(far[best])
    assert len(far) >= 5
    return start_node, far


def test_roadmap_plans_pass_independent_verification(small, planner_with, robot):
    """Goals at roadmap nodes that the graph reaches from a rest pose only through regrasps: the planner's
    roadmap plan, part by part, passes the independent path verification, and ends at the goal."""
    rm, planner = small, planner_with
    options = PlanOptions(seed=0, mode="rrt_only", timing=None, regrasp="never")
    start_node, far = _through_regrasps(rm, planner)
    start = Pose(rm.positions[start_node], rm.quaternions[start_node])
    state = State(robot.default_q, np.zeros(9), start, planner.obj)
    found, chained = 0, 0
    for node in np.random.default_rng(0).choice(far, min(len(far), 10), replace=False):
        goal = Goal(Pose(rm.positions[node], rm.quaternions[node]), 4, planner.obj)
        plan = planner.plan(state, goal, options=options)
        if plan.found and plan.stats.roadmap_segments:
            found += 1
            parts = _verify_chain(robot, planner, plan, state, goal, options)
            assert parts == plan.stats.roadmap_segments
            assert all(p.produced_by == "roadmap" for p in _chain(plan))
            chained += parts >= 2
            assert plan.cost <= options.tolerance_min
    assert found >= 8 and chained >= 2


def test_a_saved_roadmap_loads_equal_and_plans_the_same(small, planner_with, robot, tmp_path):
    path = small.save(tmp_path / "cube.npz")
    loaded = Roadmap.load(path, small.fingerprint)
    for name in ("points", "normals", "active", "grasp", "positions", "quaternions", "joints", "rest", "edges",
                 "lengths"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(small, name))
    assert loaded.options == small.options and loaded.obj == "cube"
    node = int(np.flatnonzero((small.rest < 0) & (small.positions[:, 2] > planner_with.obj.min_height + 0.005))[0])
    start_node = int(np.flatnonzero(small.rest >= 0)[0])
    state = State(robot.default_q, np.zeros(9), Pose(small.positions[start_node], small.quaternions[start_node]),
                  planner_with.obj)
    goal = Goal(Pose(small.positions[node], small.quaternions[node]), 4, planner_with.obj)
    options = PlanOptions(seed=0, mode="rrt_only", timing=None)
    a = planner_with.plan(state, goal, options=options)
    planner_with.use_roadmap(loaded)
    b = planner_with.plan(state, goal, options=options)
    assert a.status == b.status and a.stats.roadmap_segments == b.stats.roadmap_segments
    np.testing.assert_array_equal(a.joints, b.joints)


def _corrupt(path, how):
    if how == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif how == "not a roadmap":
        path.write_text("{}")
    else:  # the arrays do not fit together: an edge to a node that is not there
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["edges"] = arrays["edges"].copy()
        arrays["edges"][0, 1] = len(arrays["grasp"]) + 5
        with open(path, "wb") as f:
            np.savez(f, **arrays)


def _restamp(path, **meta):
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    m = json.loads(str(arrays["meta"]))
    m.update(meta)
    arrays["meta"] = np.array(json.dumps(m))
    with open(path, "wb") as f:
        np.savez(f, **arrays)


@pytest.mark.parametrize("how", ["truncated", "not a roadmap", "inconsistent"])
def test_a_corrupt_roadmap_file_is_refused(small, tmp_path, how):
    path = small.save(tmp_path / "cube.npz")
    _corrupt(path, how)
    with pytest.raises(RoadmapError, match=r"cube\.npz"):
        Roadmap.load(path)


def test_a_stale_roadmap_file_is_refused(small, tmp_path):
    path = small.save(tmp_path / "cube.npz")
    _restamp(path, version=ROADMAP_VERSION + 1)
    with pytest.raises(RoadmapError, match="format version"):
        Roadmap.load(path)
    path = small.save(tmp_path / "cube.npz")
    _restamp(path, fingerprint="0" * 64)
    with pytest.raises(RoadmapError, match="other models or options"):
        Roadmap.load(path, small.fingerprint)
    Roadmap.load(path)  # (without a fingerprint to compare it to, the file itself is sound)
    with pytest.raises(RoadmapError, match="no roadmap file"):
        Roadmap.load(tmp_path / "missing.npz")


@pytest.mark.parametrize("how", ["stale", "truncated"])
def test_roadmap_for_rebuilds_a_refused_file_and_never_uses_it(small, cube_planner, tmp_path, how, caplog):
    options = RoadmapOptions(nodes=3, rest_yaws=1, rest_ring=0.0, neighbours=2, grasps_per_rest=1)
    path = tmp_path / "cube.npz"
    built = roadmap_for(cube_planner, path, options)
    assert path.exists() and built.n_grasps == 6
    again = roadmap_for(cube_planner, path, options)  # a sound file is loaded, not built again
    np.testing.assert_array_equal(again.joints, built.joints)
    # ... also with other query options, which it then takes.
    queried = roadmap_for(cube_planner, path, dataclasses.replace(options, connect=2, shortcuts=0), build=False)
    assert queried is not None and queried.options.connect == 2 and queried.options.shortcuts == 0
    np.testing.assert_array_equal(queried.joints, built.joints)
    if how == "stale":  # a roadmap of other options under this file's name
        small.save(path)
    else:
        _corrupt(path, how)
    with caplog.at_level("WARNING", logger="rrc_opt.planning.roadmap"):
        assert roadmap_for(cube_planner, path, options, build=False) is None
        rebuilt = roadmap_for(cube_planner, path, options)
    assert "building it again" in caplog.text
    assert rebuilt.fingerprint == built.fingerprint and rebuilt.n_nodes == built.n_nodes
    np.testing.assert_array_equal(rebuilt.joints, built.joints)  # (the same seeded build)
    assert Roadmap.load(path, built.fingerprint).n_nodes == built.n_nodes  # and saved in its place


def test_bad_roadmap_input_is_refused(small, cube_planner):
    with pytest.raises(InvalidInputError, match="nodes"):
        RoadmapOptions(nodes=-1)
    with pytest.raises(InvalidInputError, match="max_edge"):
        RoadmapOptions(max_edge=0.0)
    with pytest.raises(InvalidInputError, match="regrasp_cost"):
        RoadmapOptions(regrasp_cost=float("nan"))
    cuboid = Planner("cuboid", cube_planner.robot)
    with pytest.raises(InvalidInputError, match="roadmap of the cube"):
        cuboid.use_roadmap(small)
    with pytest.raises(InvalidInputError, match="roadmap"):
        cuboid.use_roadmap("cube.npz")
    with pytest.raises(InvalidInputError, match="Planner"):
        build_roadmap("cube")
    with pytest.raises(InvalidInputError, match="roadmap"):
        PlanOptions(roadmap="yes")


def test_the_command_line_checks_a_roadmap_file(small, tmp_path, capsys):
    from rrc_opt.cli import main

    assert main(["roadmap", "check", "--out", str(tmp_path / "none.npz")]) == 1
    assert "no roadmap file" in capsys.readouterr().err
    small.save(tmp_path / "small.npz")  # built with other options than the defaults the command checks for
    assert main(["roadmap", "check", "--out", str(tmp_path / "small.npz")]) == 1
    assert "other models or options" in capsys.readouterr().err
    assert main(["roadmap", "check", "--nodes", "-3"]) == 2
    assert "nodes" in capsys.readouterr().err


def test_an_episode_with_the_roadmap_needs_one_and_leaves_the_planner_as_it_was(small, robot, monkeypatch, tmp_path):
    from rrc_opt.control import EpisodeOptions, plan_and_execute
    from rrc_opt.control import episode as episode_module
    from rrc_opt.evaluation.problems import episode_problem
    from rrc_opt.model.mujoco_scene import build_scene
    from rrc_opt.planning import planner_for

    state, goal = episode_problem("cube", 4, 0)
    scene = build_scene("cube")
    monkeypatch.setenv("RRC_OPT_CACHE", str(tmp_path))  # an empty cache
    with pytest.raises(InvalidInputError, match="rrc-opt roadmap build --object cube"):
        plan_and_execute(state, goal, options=EpisodeOptions(duration=1.0, roadmap=True), platform=scene)
    assert planner_for("cube").roadmap is None
    # With a roadmap (the small one), from a rest pose to a pose it reaches through regrasps only.
    monkeypatch.setattr(episode_module, "roadmap_for", lambda planner, build: small)
    start_node, far = _through_regrasps(small, planner_for("cube"))
    start = Pose(small.positions[start_node], small.quaternions[start_node])
    goal = Goal(Pose(small.positions[far[0]], small.quaternions[far[0]]), 4, goal.obj)
    options = EpisodeOptions(duration=3.0, roadmap=True, align_tolerance=None, stop_at="grasped")
    res = plan_and_execute(State(robot.default_q, np.zeros(9), start, goal.obj), goal, options=options,
                           platform=scene)
    assert planner_for("cube").roadmap is None  # the process-wide planner as it was
    assert res.status == "ok" and res.plans[0].stats.roadmap_segments >= 1
    assert any(e == "grasped" for _, e in res.events)
