"""The observation model: camera frames at their rate and delay, noise within its bounds and from its seed, the
pose filter's folding, outlier rejection, averaging, floor projection and grasp frame, and episodes through it."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rrc_opt import InvalidInputError, Pose
from rrc_opt.control import EpisodeOptions, plan_and_execute
from rrc_opt.evaluation import episode_problem
from rrc_opt.geometry import quat_to_matrix, rotation_angle
from rrc_opt.model.mujoco_scene import build_scene
from rrc_opt.model.objects import CUBE, CUBOID
from rrc_opt.model.observation import (
    PROFILES,
    FilterOptions,
    ObservationModel,
    ObservedPlatform,
    PoseFilter,
    observation_model,
    symmetry_rotations,
)
from rrc_opt.planning import PlanOptions


@pytest.mark.parametrize(("obj", "count"), [(CUBE, 24), (CUBOID, 8)])
def test_symmetries_map_the_box_onto_itself(obj, count):
    S = symmetry_rotations(obj)
    assert len(S) == count and np.allclose(S[0], np.eye(3))
    corners = np.array(list(itertools.product(*[(-h, h) for h in obj.half_size])))
    key = {tuple(np.round(c, 9)) for c in corners}
    for R in S:
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
        assert {tuple(np.round(c, 9)) for c in corners @ R.T} == key
    assert len({tuple(np.round(R, 6).ravel()) for R in S}) == count  # all different


def _air_pose(rng):
    return Pose([0.01, -0.02, 0.08], Rotation.random(random_state=rng).as_quat())


def test_frames_of_a_still_pose_are_averaged_to_their_mean():
    """Frames near a still pose (in the air: no floor) are averaged: the estimate is their running mean."""
    rng = np.random.default_rng(0)
    truth = _air_pose(rng)
    f = PoseFilter(CUBE, FilterOptions(max_average=1000))
    f.reset(truth, 0.0)
    R0 = quat_to_matrix(truth.orientation)
    P = truth.position + rng.uniform(-0.001, 0.001, (40, 3))
    for i, p in enumerate(P):
        f.update(p, Rotation.from_rotvec(rng.uniform(-0.1, 0.1, 3)).as_matrix() @ R0, 0.1 * (i + 1), 1.0)
    mean = (truth.position + P.sum(axis=0)) / (len(P) + 1)  # the reset pose counts as the first frame
    assert np.allclose(f.position, mean, atol=1e-12)
    assert f.t == pytest.approx(4.0) and f.confidence == 1.0
    assert float(rotation_angle(f.pose.orientation, truth.orientation)) < 0.05  # 40 frames of ±0.1 rad


@pytest.mark.parametrize("obj", [CUBE, CUBOID])
def test_symmetric_flips_are_folded_back(obj):
    """Every frame reported as a random symmetric equivalent: the estimate keeps the true orientation."""
    rng = np.random.default_rng(1)
    truth = _air_pose(rng)
    R0 = quat_to_matrix(truth.orientation)
    S = symmetry_rotations(obj)
    f = PoseFilter(obj)
    f.reset(truth, 0.0)
    for i in range(30):
        R = Rotation.from_rotvec(rng.uniform(-0.05, 0.05, 3)).as_matrix() @ R0 @ S[rng.integers(len(S))]
        f.update(truth.position, R, 0.1 * (i + 1), 1.0)
        assert float(rotation_angle(f.pose.orientation, truth.orientation)) < 0.06


def test_an_outlier_waits_for_a_second_frame():
    rng = np.random.default_rng(2)
    truth = _air_pose(rng)
    R0 = quat_to_matrix(truth.orientation)
    f = PoseFilter(CUBE)
    f.reset(truth, 0.0)
    far = truth.position + [0.05, 0.0, 0.0]
    f.update(far, R0, 0.1, 1.0)
    assert np.allclose(f.position, truth.position) and f.confidence == pytest.approx(0.9)
    f.update(truth.position, R0, 0.2, 1.0)  # back: the outlier is forgotten
    f.update(far, R0, 0.3, 1.0)
    assert np.allclose(f.position, truth.position)
    f.update(far + 0.001, R0, 0.4, 1.0)  # a second frame agrees: the object did move
    assert np.allclose(f.position, far + 0.001) and f.t == pytest.approx(0.4)


def test_low_confidence_frames_are_ignored_and_decay_the_confidence():
    f = PoseFilter(CUBE)
    truth = Pose([0.0, 0.0, 0.1])
    f.reset(truth, 0.0)
    for i in range(3):
        f.update([0.0, 0.0, 0.0], np.eye(3), 0.1 * (i + 1), 0.5)
    assert np.allclose(f.position, truth.position) and f.confidence == pytest.approx(0.9**3) and f.t == 0.0


@pytest.mark.parametrize("obj", [CUBE, CUBOID])
def test_a_resting_estimate_is_put_on_the_floor(obj):
    f = PoseFilter(obj)
    tilt = Rotation.from_rotvec([0.05, -0.03, 0.4])  # yaw kept, tilt removed
    f.reset(Pose([0.02, 0.01, float(obj.half_size[2]) + 0.002], tilt.as_quat()), 0.0)
    f.update(f.position, f.rotation, 0.1, 1.0)
    R = f.rotation
    assert f.position[2] == pytest.approx(obj.half_size[2], abs=1e-12)
    assert abs(abs(R[2, 2]) - 1.0) < 1e-12  # the object's z axis vertical: lying on a face


def test_a_held_estimate_moves_with_the_fingertips():
    """In a frame fixed to the fingertips, frames taken while the hand moved average as if it had not."""
    rng = np.random.default_rng(3)
    truth = _air_pose(rng)
    f = PoseFilter(CUBE)
    f.reset(truth, 0.0)
    f.set_frame((np.zeros(3), np.eye(3)), held=True)
    assert f.held and np.allclose(f.world()[0], truth.position)
    R_rel, p_rel = quat_to_matrix(truth.orientation), truth.position.copy()
    for i in range(10):
        o = rng.uniform(-0.05, 0.05, 3)
        F = Rotation.random(random_state=rng).as_matrix()
        f.frame = (o, F)  # the hand moved, the object with it
        f.update(o + F @ p_rel, F @ R_rel, 0.1 * (i + 1), 1.0, frame=(o, F))
        p, R = f.world()
        assert np.allclose(p, o + F @ p_rel, atol=1e-9) and np.allclose(R, F @ R_rel, atol=1e-9)


def test_a_held_object_creeping_in_the_grasp_is_followed_without_lag():
    """An object sinking in the grasp at a steady 0.3 mm/s, seen at 10 Hz with ±1 mm noise for 20 s, over 20
    seeds: the line through the held frames ends on the truth on average (its own spread per axis is about
    0.58 mm * sqrt(4 / 50) = 0.16 mm), where the mean, an exponential average of gain 1/50 once 50 frames are
    in, settles 49 frames of creep, 0.3 mm/s * 4.9 s = 1.47 mm, above it (98 % of that after 20 s: four of
    its time constants). Without noise the line is exact."""
    truth = _air_pose(np.random.default_rng(5))
    R0 = quat_to_matrix(truth.orientation)
    v = np.array([0.0, 0.0, -0.0003])  # [m/s] in the fingertips' frame (the world's here)

    def final_error(trend, rng):
        f = PoseFilter(CUBE, FilterOptions(trend_frames=trend))
        f.reset(truth, 0.0)
        f.set_frame((np.zeros(3), np.eye(3)), held=True)
        for i in range(1, 201):
            noise = np.zeros(3) if rng is None else rng.uniform(-0.001, 0.001, 3)
            f.update(truth.position + v * 0.1 * i + noise, R0, 0.1 * i, 1.0)
        return f.position - (truth.position + v * 20.0)

    line = np.array([final_error(10, np.random.default_rng(s)) for s in range(20)])
    mean = np.array([final_error(0, np.random.default_rng(s)) for s in range(20)])
    assert np.all(np.abs(line.mean(axis=0)) < 0.00012)  # 3.3 standard errors of 0.036 mm
    assert np.all(line.std(axis=0) < 0.0003)
    assert 0.0013 < mean.mean(axis=0)[2] < 0.00147 + 0.00012
    assert np.allclose(final_error(10, None), 0.0, atol=1e-12)
    assert 0.0013 < final_error(0, None)[2] < 0.00147

def _record(platform, steps, k=5):
    """Advance ``platform`` by ``steps`` in blocks of ``k`` with zero torques and no gains; the true poses per
    step and the (estimate, observed_at) after each block."""
    platform.set_pd_gains(0.0, 0.0)
    platform.set_torques_unchecked(np.zeros(9))
    rows = np.empty((steps, 7))
    seen = []
    for s in range(0, steps, k):
        platform.advance(k, None, rows[s:])
        seen.append((s + k, platform.object_pose(), platform.observed_at))
    return rows, seen


def test_frames_come_at_the_camera_rate_and_delay():
    """No noise and the filter taking every frame as it is: the pose seen is the true pose of the newest frame
    whose delay is over: frames every 100 steps, seen 90 steps later."""
    exact_frames = FilterOptions(moving_gain=1.0, max_average=1, jump_position=10.0, jump_angle=4.0,
                                 floor_height=0.0, floor_tilt=0.0)
    model = ObservationModel(camera_rate=10.0, camera_delay=0.09, filter=exact_frames)
    sim = ObservedPlatform(build_scene("cube"), model, seed=0)
    q = np.tile([0.0, 0.9, -1.7], 3)
    sim.reset(q, None, Pose([0.0, 0.0, 0.1]))  # it falls
    rows, seen = _record(sim, 600)
    for step, pose, at in seen:
        newest = max((c for c in range(100, step + 1, 100) if c + 90 <= step), default=0)  # 0: the reset pose
        assert at == pytest.approx(newest * 0.001)
        if newest:
            assert np.array_equal(pose.position, rows[newest - 1, :3])


def test_noise_is_within_its_bounds_and_from_its_seed():
    """Frames of the cube profile (misses aside) are within ±1 mm per axis and within √3·0.1 rad; the same seed
    gives the same frames, another seed others."""
    model = dataclasses.replace(PROFILES["cube"], filter=FilterOptions(moving_gain=1.0, max_average=1,
                                                                       floor_height=0.0, floor_tilt=0.0))
    q = np.tile([0.0, 0.9, -1.7], 3)

    def run(seed):
        sim = ObservedPlatform(build_scene("cube"), model, seed=seed)
        sim.reset(q, None, Pose([0.0, 0.0, CUBE.min_height]))
        rows, seen = _record(sim, 3000)
        return sim, rows, seen

    sim, rows, seen = run(7)
    errors, angles = [], []
    for _, pose, at in seen:
        k = int(round(at * 1000))
        if k and k % 100 == 0:
            true = rows[k - 1]
            errors.append(pose.position - true[:3])
            angles.append(float(rotation_angle(pose.orientation, np.r_[true[4:7], true[3]])))
    errors = np.array(errors)
    assert len(errors) > 100 and np.abs(errors).max() <= 0.001 + 1e-12 and max(angles) <= np.sqrt(3) * 0.1 + 1e-9
    assert np.abs(errors).max() > 0.0005  # it is there
    q1 = [s[1].position for s in seen]
    assert all(np.array_equal(a, b) for a, b in zip(q1, [s[1].position for s in run(7)[2]]))
    assert not all(np.array_equal(a, b) for a, b in zip(q1, [s[1].position for s in run(8)[2]]))
    assert not np.array_equal(sim.joint_positions(), sim.inner.joint_positions())


def test_bad_models_are_refused():
    for bad in (dict(camera_rate=-1.0), dict(miss_probability=1.5), dict(position_noise=float("nan")),
                dict(orientation_noise=4.0), dict(noise_in_pd="yes"), dict(filter=3)):
        with pytest.raises(InvalidInputError):
            ObservationModel(**bad)
    for bad in (dict(max_average=0), dict(moving_gain=0.0), dict(min_confidence=2.0)):
        with pytest.raises(InvalidInputError):
            FilterOptions(**bad)
    with pytest.raises(InvalidInputError):
        observation_model("blurry")
    with pytest.raises(InvalidInputError):
        observation_model("tracker")
    assert observation_model("tracker", CUBOID) is PROFILES["cuboid"]
    with pytest.raises(InvalidInputError):
        EpisodeOptions(observation="blurry")
    with pytest.raises(InvalidInputError):
        ObservedPlatform(object(), "cube")


def test_an_episode_through_the_tracker_profile_is_deterministic():
    state, goal = episode_problem("cube", 2, 0)
    options = EpisodeOptions(duration=3.0, plan=PlanOptions(seed=0), observation="tracker")
    a = plan_and_execute(state, goal, options=options)
    b = plan_and_execute(state, goal, options=options)
    assert a.reward == b.reward and a.events == b.events
    c = plan_and_execute(state, goal, options=dataclasses.replace(options, noise_seed=5))
    assert c.reward != a.reward  # other noise
    assert any(text == "grasped" for _, text in a.events)
