"""The grasp wrench space against an independent LP on the contact forces, and the wrenches a motion needs."""

import math

import numpy as np
import pytest
from scipy.optimize import linprog

from rrc_opt import CUBE, InvalidInputError
from rrc_opt.geometry import quat_exp
from rrc_opt.grasp.cones import friction_cone_edges
from rrc_opt.grasp.wrench_space import GraspWrenchSpace, required_wrenches


def reachable_by_lp(points, normals, mu, cap, w, n_edges=4):
    """Some forces f_i = sum_j beta_ij e_ij with beta >= 0 and sum_j beta_ij <= cap / sqrt(1 + mu^2) give
    the wrench w (force, torque about the centre): a feasibility LP (HiGHS)."""
    E = friction_cone_edges(normals, mu, n_edges)  # (k, m, 3)
    cols = [np.concatenate([e, np.cross(p, e)]) for p, es in zip(points, E) for e in es]
    Aeq = np.array(cols).T
    k, m = E.shape[0], E.shape[1]
    Aub = np.kron(np.eye(k), np.ones((1, m)))
    c = cap / math.sqrt(1 + mu * mu)
    res = linprog(np.zeros(k * m), A_ub=Aub, b_ub=np.full(k, c), A_eq=Aeq, b_eq=w, bounds=(0, None),
                  method="highs")
    return res.status == 0


def three_contacts(rng):
    h = CUBE.half_size
    faces = rng.choice(6, size=3, replace=False)
    pts, nrm = [], []
    for f in faces:
        axis, sign = f // 2, 1 - 2 * (f % 2)
        p = rng.uniform(-0.7, 0.7, 3) * h
        p[axis] = sign * h[axis]
        n = np.zeros(3)
        n[axis] = -sign
        pts.append(p)
        nrm.append(n)
    return np.array(pts), np.array(nrm)


@pytest.mark.parametrize("seed", range(4))
def test_inside_iff_some_capped_cone_forces_give_the_wrench(seed):
    rng = np.random.default_rng(seed)
    pts, nrm = three_contacts(rng)
    gws = GraspWrenchSpace.build(pts, nrm, 0.5, 3.0)
    agree = 0
    for _ in range(60):
        # Wrenches near the boundary: random directions at random radii about the origin.
        u = rng.normal(size=6)
        u[3:] *= 0.02
        w = u * rng.uniform(0.1, 3.0)
        margin = float(gws.margin(w))
        if abs(margin) < 1e-6:
            continue  # on the boundary to rounding
        assert (margin > 0) == reachable_by_lp(pts, nrm, 0.5, 3.0, w), (w, margin)
        agree += 1
    assert agree >= 50
    # The weight of the cube, from any direction, is within reach of three well-placed contacts or not by LP.
    for axis in np.eye(3):
        w = np.r_[CUBE.mass * 9.81 * axis, 0, 0, 0]
        assert bool(gws.contains(w)) == reachable_by_lp(pts, nrm, 0.5, 3.0, w)


def test_two_contacts_cannot_turn_the_object_about_their_line():
    """Two antipodal contacts: no torque about the line through them, and the space says so (E rows)."""
    pts = np.array([[CUBE.half_size[0], 0.0, 0.0], [-CUBE.half_size[0], 0.0, 0.0]])
    nrm = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    gws = GraspWrenchSpace.build(pts, nrm, 0.5, 3.0)
    assert len(gws.E) >= 1
    assert not gws.contains([0, 0, 0, 1e-3, 0, 0])  # about the line (x)
    assert gws.contains([0, 0, 0.5, 0, 0, 0])  # lifting
    assert reachable_by_lp(pts, nrm, 0.5, 3.0, np.array([0, 0, 0.5, 0, 0, 0]))
    assert not reachable_by_lp(pts, nrm, 0.5, 3.0, np.array([0, 0, 0, 1e-3, 0, 0]))


def test_inactive_contacts_add_nothing_and_bad_input_raises():
    rng = np.random.default_rng(9)
    pts, nrm = three_contacts(rng)
    full = GraspWrenchSpace.build(pts, nrm, 0.5, 3.0)
    pinch = GraspWrenchSpace.build(pts, nrm, 0.5, 3.0, active=[True, True, False])
    ws = rng.normal(size=(200, 6)) * np.r_[1, 1, 1, 0.02, 0.02, 0.02]
    assert np.all(full.contains(ws) | ~pinch.contains(ws))  # the pinch's space lies inside the full one
    for bad in (dict(max_force=0.0), dict(mu=-1.0), dict(active=[False, False, False])):
        kw = dict(points=pts, normals=nrm, mu=0.5, max_force=3.0) | bad
        with pytest.raises(InvalidInputError):
            GraspWrenchSpace.build(**kw)


def test_required_wrenches_of_a_known_motion():
    """At rest: the weight; constant linear acceleration a: m (a - g); constant spin about a principal axis at
    angular acceleration alpha: I alpha (no gyroscopic torque about a principal axis)."""
    dt, n = 1e-3, 200
    t = np.arange(n) * dt
    I = np.diag(CUBE.inertia) if np.ndim(CUBE.inertia) == 1 else CUBE.inertia
    still = required_wrenches(CUBE.mass, I, np.zeros((n, 3)), np.tile([0, 0, 0, 1.0], (n, 1)), dt)
    np.testing.assert_allclose(still, np.tile([0, 0, CUBE.mass * 9.81, 0, 0, 0], (n, 1)), atol=1e-12)
    a = np.array([1.0, -0.5, 2.0])
    P = 0.5 * t[:, None] ** 2 * a
    lin = required_wrenches(CUBE.mass, I, P, np.tile([0, 0, 0, 1.0], (n, 1)), dt)
    np.testing.assert_allclose(lin[2:-2, :3], np.broadcast_to(CUBE.mass * (a + [0, 0, 9.81]), (n - 4, 3)), rtol=1e-6)
    alpha = 3.0
    Q = quat_exp(np.outer(0.5 * alpha * t**2, [0, 0, 1.0]))
    spin = required_wrenches(CUBE.mass, I, np.zeros((n, 3)), Q, dt)
    np.testing.assert_allclose(spin[5:-5, 5], np.full(n - 10, I[2, 2] * alpha), rtol=1e-3)
    np.testing.assert_allclose(spin[5:-5, 3:5], 0.0, atol=1e-10)
