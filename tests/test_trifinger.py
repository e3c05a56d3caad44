import numpy as np
import pinocchio as pin
import pytest

from rrc_opt import InvalidInputError
from rrc_opt.model.trifinger import DEFAULT_Q


def random_q(robot, rng, n):
    return rng.uniform(robot.lower, robot.upper, size=(n, 9))


def test_limits_and_default(robot):
    np.testing.assert_allclose(robot.lower, np.tile([-0.33, 0.0, -2.7], 3))
    np.testing.assert_allclose(robot.upper, np.tile([1.0, 1.57, 0.0], 3))
    np.testing.assert_allclose(robot.torque_limit, 0.396)
    np.testing.assert_allclose(robot.velocity_limit, 10.0)
    assert robot.within_limits(DEFAULT_Q)
    assert np.all(robot.fingertip_positions(DEFAULT_Q)[:, 2] > 0.05)
    # At q = 0 the tips are below the floor (a known property of the model).
    np.testing.assert_allclose(robot.fingertip_positions(np.zeros(9))[:, 2], -0.03, atol=1e-9)


def test_fingertip_positions_match_pinocchio_frames(robot, rng):
    m = robot.model
    d = m.createData()
    for q in random_q(robot, rng, 50):
        pin.framesForwardKinematics(m, d, q)
        ref = np.array([d.oMf[f].translation for f in robot.tip_frame_ids])
        np.testing.assert_allclose(robot.fingertip_positions(q), ref, atol=1e-12)


def test_batched_fk_matches_single(robot, rng):
    Q = random_q(robot, rng, 200)
    P = robot.fingertip_positions_batch(Q)
    assert P.shape == (200, 3, 3)
    for q, p in zip(Q, P):
        np.testing.assert_allclose(p, robot.fingertip_positions(q), atol=1e-12)


def test_jacobians_match_finite_differences(robot, rng):
    eps = 1e-6
    for q in random_q(robot, rng, 30):
        J = robot.fingertip_jacobians(q)
        assert J.shape == (3, 3, 9)
        num = np.empty((3, 3, 9))
        for i in range(9):
            dq = np.zeros(9)
            dq[i] = eps
            num[:, :, i] = (robot.fingertip_positions(q + dq) - robot.fingertip_positions(q - dq)) / (2 * eps)
        np.testing.assert_allclose(J, num, atol=1e-8)
        # Each fingertip depends only on its own finger's joints.
        for k in range(3):
            mask = np.ones(9, bool)
            mask[3 * k : 3 * k + 3] = False
            assert np.all(J[k][:, mask] == 0)


def test_gravity_is_gradient_of_potential_energy(robot, rng):
    eps = 1e-6
    m = robot.model
    d = m.createData()

    def V(q):
        return pin.computePotentialEnergy(m, d, q)

    for q in random_q(robot, rng, 20):
        g = robot.gravity_torques(q)
        num = np.array([(V(q + eps * e) - V(q - eps * e)) / (2 * eps) for e in np.eye(9)])
        np.testing.assert_allclose(g, num, atol=1e-7)
        np.testing.assert_allclose(robot.inverse_dynamics(q, np.zeros(9), np.zeros(9)), g, atol=1e-12)


def test_ik_round_trip_on_reachable_targets(robot):
    rng = np.random.default_rng(0)
    Q = random_q(robot, rng, 1000)
    P = robot.fingertip_positions_batch(Q)
    worst = 0.0
    for q, p in zip(Q, P):
        for k in range(3):
            seed = np.clip(q[3 * k : 3 * k + 3] + rng.normal(0, 0.2, 3), robot.lower[:3], robot.upper[:3])
            res = robot.ik_finger(k, p[k], seed=seed)
            assert res.found, (k, p[k], res)
            assert np.all(res.q >= robot.lower[:3]) and np.all(res.q <= robot.upper[:3])
            fk = robot.fingertip_positions_batch(np.tile(res.q, 3)[None])[0, k]
            worst = max(worst, np.linalg.norm(fk - p[k]))
    assert worst < 1e-5


def test_ik_seeded_by_neighbour_returns_that_branch(robot, rng):
    # Continuity along a path: a seed equal to the generating configuration returns it.
    Q = random_q(robot, rng, 300)
    P = robot.fingertip_positions_batch(Q)
    for q, p in zip(Q, P):
        res = robot.ik_finger(1, p[1], seed=q[3:6])
        np.testing.assert_allclose(res.q, q[3:6], atol=1e-6)


def test_ik_unreachable_targets_fail_explicitly(robot):
    rng = np.random.default_rng(1)
    # Random targets in a box around the workspace: some reachable, some not.
    targets = rng.uniform([-0.3, -0.3, -0.1], [0.3, 0.3, 0.4], size=(1000, 3))
    q, ok, err = robot.ik_finger_batch(0, targets)
    rate = 1.0 - ok.mean()
    print(f"IK failure rate on random box targets (finger 0): {rate:.3f}")
    assert 0.0 < rate < 1.0
    # Reported successes are real (within limits, FK matches); reported failures really miss or need
    # out-of-limit joints.
    fk = robot.fingertip_positions_batch(np.hstack([q, q, q]))[:, 0]
    np.testing.assert_array_less(np.linalg.norm(fk[ok] - targets[ok], axis=1), 1e-6)
    assert np.all(q >= robot.lower[:3] - 1e-12) and np.all(q <= robot.upper[:3] + 1e-12)
    np.testing.assert_allclose(err, np.linalg.norm(fk - targets, axis=1), atol=1e-12)
    assert np.all(err[~ok] > 1e-6)
    # Far outside the workspace: always a failure with its error.
    far = robot.ik_finger(2, [1.0, 1.0, 1.0])
    assert not far.found and far.error > 0.5


def test_ik_batch_matches_scalar(robot, rng):
    targets = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 0.25], size=(300, 3))
    seeds = random_q(robot, rng, 300)[:, :3]
    qb, okb, errb = robot.ik_finger_batch(0, targets, seeds)
    for t, s, q, ok, e in zip(targets, seeds, qb, okb, errb):
        r = robot.ik_finger(0, t, seed=s)
        assert r.found == ok
        assert r.error == pytest.approx(e, abs=1e-12)
        if ok:
            np.testing.assert_allclose(r.q, q, atol=1e-9)


def test_full_hand_ik(robot, rng):
    q = random_q(robot, rng, 1)[0]
    tips = robot.fingertip_positions(q)
    res = robot.ik(tips, seed=q)
    assert res.found and res.error < 1e-9
    # Inactive fingers keep their seed.
    seed = robot.default_q.copy()
    res = robot.ik(tips, seed=seed, active=[True, False, True])
    np.testing.assert_allclose(res.q[3:6], seed[3:6])
    np.testing.assert_allclose(robot.fingertip_positions(res.q)[[0, 2]], tips[[0, 2]], atol=1e-9)


@pytest.mark.parametrize(
    "call",
    [
        lambda r: r.fingertip_positions(np.zeros(8)),
        lambda r: r.fingertip_positions(np.full(9, np.nan)),
        lambda r: r.fingertip_jacobians([0.0] * 10),
        lambda r: r.gravity_torques(np.full(9, np.inf)),
        lambda r: r.ik_finger(3, [0.0, 0.0, 0.1]),
        lambda r: r.ik_finger(0, [0.0, np.nan, 0.1]),
        lambda r: r.ik_finger(0, [0.0, 0.1]),
        lambda r: r.ik(np.zeros((2, 3))),
        lambda r: r.ik_finger_batch(0, np.zeros((4, 2))),
        lambda r: r.fingertip_positions_batch(np.zeros((3, 8))),
    ],
)
def test_bad_input(robot, call):
    with pytest.raises(InvalidInputError):
        call(robot)


def test_unchecked_dynamics_and_jacobians_are_the_checked_ones(robot, rng):
    out = np.empty((3, 3, 9))
    for _ in range(20):
        q = robot.default_q + rng.normal(scale=0.3, size=9)
        dq, ddq = rng.normal(size=9), rng.normal(size=9)
        np.testing.assert_array_equal(robot.inverse_dynamics_unchecked(q, dq, ddq), robot.inverse_dynamics(q, dq, ddq))
        J = robot.fingertip_jacobians(q)
        np.testing.assert_array_equal(robot.fingertip_jacobians_unchecked(q), J)
        assert robot.fingertip_jacobians_unchecked(q, out) is out
        np.testing.assert_array_equal(out, J)
