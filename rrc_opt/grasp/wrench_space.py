"""The grasp wrench space: every wrench on the object that the active fingertips of a grasp can apply.

With contact forces in their (inscribed) friction pyramids and a cap on each fingertip's force, the forces
of contact ``i`` form the polytope ``F_i = conv{0, c e_i1, ..., c e_im}``: the pyramid's edges ``e_ij``
(normal component 1, :func:`~rrc_opt.grasp.cones.friction_cone_edges`) scaled to the normal force ``c``
at which an edge force reaches the cap (``c = max_force / sqrt(1 + mu^2)``, so every force in ``F_i`` is
at most ``max_force``). The grasp's wrench space is their image under the grasp matrix, the Minkowski sum
``W = G_1 F_1 + ... + G_k F_k`` in R^6 (force [N], torque about the object's centre [N m], object frame),
built once per grasp as the convex hull of the sums of the vertices (Qhull, through SciPy) and kept in
H-form: ``W = {w : A w <= b, E w = 0}``. The rows ``E`` span the wrenches no contact force reaches (e.g. the
torque about the line through two contacts); they are empty for a grasp whose forces span R^6.

Motor torque limits are not part of ``W``: they depend on the fingers' configuration, and the planner charges
them separately (the holding torques of the timing stage, :mod:`rrc_opt.planning.timing_stage`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError

from .._checks import as_array, positive
from ..errors import InvalidInputError
from .cones import _n_edges, _primitive_wrenches, _validate_grasp

__all__ = ["GraspWrenchSpace", "required_wrenches"]

Array = NDArray[np.float64]

_RANK_TOL = 1e-9
"""Relative singular value below which a wrench direction counts as unreachable."""
_OFF_TOL = 1e-12
"""Distance [N] (scaled space) off the reachable subspace that counts as on it (rounding)."""


@dataclass(frozen=True, eq=False)
class GraspWrenchSpace:
    """A grasp's wrench space in H-form (see the module docstring).

    Attributes:
        A: (f, 6) facet normals; b: (f,) offsets: inside means ``A w <= b`` (units: ``A`` rows are unit
            vectors in the scaled wrench space (force, torque / scale), so ``b - A w`` is a distance there [N]).
        E: (e, 6) unreachable directions (orthonormal rows, scaled space); inside means ``E w = 0``.
        scale: torque scale [m] (torques are divided by it before ``A`` and ``E`` apply).
        vertices: (v, 6) the hull's points (scaled space).
    """

    A: Array
    b: Array
    E: Array
    scale: float
    vertices: Array

    @classmethod
    def build(cls, points: ArrayLike, normals: ArrayLike, mu: float, max_force: float, n_edges: int = 4,
              active: ArrayLike | None = None, scale: float | None = None) -> GraspWrenchSpace:
        """The wrench space of contacts at ``points`` (k, 3) [m] (object frame, about its centre) with inward
        ``normals`` (k, 3), friction ``mu``, a cap of ``max_force`` [N] per fingertip, ``n_edges`` pyramid
        edges; ``active``: (k,) which contacts push (default: all); ``scale``: torque scale [m] (default:
        the largest distance of an active contact from the centre)."""
        pts = as_array(points, (-1, 3), "points")
        act = np.ones(len(pts), bool) if active is None else np.asarray(active, dtype=bool).reshape(-1)
        if act.shape != (len(pts),) or not act.any():
            raise InvalidInputError(f"active must be a ({len(pts)},) mask with an active contact, got {active!r}")
        cap = positive(max_force, "max_force [N]")
        m = _n_edges(n_edges)
        p, n, mu_, m, s = _validate_grasp(pts[act], as_array(normals, (len(pts), 3), "normals")[act], mu, m, scale)
        W = _primitive_wrenches(p, n, mu_, m, s)  # (6, k m): columns contact by contact, normal component 1
        c = cap / math.sqrt(1.0 + mu_ * mu_)
        per = [np.hstack([np.zeros((6, 1)), c * W[:, i * m : (i + 1) * m]]).T for i in range(len(p))]
        V = np.array([sum(choice) for choice in product(*per)])  # (m + 1)^k sums of vertices
        # The reachable subspace: the span of the vertices (the origin is one of them).
        U, sv, _ = np.linalg.svd(V.T, full_matrices=True)
        r = int(np.sum(sv > _RANK_TOL * sv[0]))
        basis, rest = U[:, :r], U[:, r:]
        try:
            hull = ConvexHull(V @ basis)
        except QhullError as exc:  # pragma: no cover - r >= 1 points in general position
            raise InvalidInputError(f"the wrench space of these contacts is degenerate: {exc}") from exc
        eq = hull.equations  # (f, r + 1): normal . x + offset <= 0 inside
        A = eq[:, :r] @ basis.T
        b = -eq[:, r]
        return cls(A, b, rest.T.copy(), s, V)

    def _scaled(self, wrench: ArrayLike) -> Array:
        w = as_array(wrench, (-1, 6), "wrench") if np.ndim(wrench) == 2 else as_array(wrench, (6,), "wrench")
        out = np.array(w, dtype=float, copy=True)
        out[..., 3:] /= self.scale
        return out

    def margin(self, wrench: ArrayLike) -> Array:
        """Signed distance [N] (scaled wrench space) of ``wrench`` (6,) or (m, 6) inside the space: the least
        ``b - A w`` over the facets; for a wrench off the reachable subspace (``E w != 0``), minus its distance
        from it. Negative outside."""
        w = self._scaled(wrench)
        inside = np.min(self.b - w @ self.A.T, axis=-1)
        if not len(self.E):
            return np.asarray(inside, dtype=float)
        off = np.linalg.norm(w @ self.E.T, axis=-1)
        return np.asarray(np.where(off > _OFF_TOL, -off, inside), dtype=float)

    def contains(self, wrench: ArrayLike, tol: float = 1e-9) -> Array:
        """Whether ``wrench`` (6,) or (m, 6) (force [N], torque [N m], object frame) lies in the space, to
        ``tol`` [N]."""
        return np.asarray(self.margin(wrench) >= -tol)


def required_wrenches(mass: float, inertia: ArrayLike, positions: ArrayLike, quaternions: ArrayLike,
                      dt: float, gravity: ArrayLike = (0.0, 0.0, -9.81)) -> Array:
    """(m, 6) wrenches (force [N], torque about the centre [N m], object frame) the fingertips must apply for
    the object to follow the uniformly sampled motion (positions (m, 3) [m], quaternions (m, 4), period
    ``dt`` [s]): ``m (a - g)`` and ``I alpha + omega x I omega``, velocities and accelerations by central
    differences (one-sided at the ends)."""
    from ..geometry import quat_to_matrix, rotation_error

    P = as_array(positions, (-1, 3), "positions")
    Q = as_array(quaternions, (len(P), 4), "quaternions")
    I_o = as_array(inertia, (3, 3), "inertia")
    h = positive(dt, "dt [s]")
    if len(P) < 3:
        raise InvalidInputError(f"need at least 3 samples, got {len(P)}")
    acc = np.gradient(np.gradient(P, h, axis=0), h, axis=0)
    # Angular velocity (world frame) between consecutive samples, then its derivative.
    w_mid = np.array([rotation_error(Q[i + 1], Q[i]) for i in range(len(Q) - 1)]) / h
    omega = np.vstack([w_mid[:1], 0.5 * (w_mid[1:] + w_mid[:-1]), w_mid[-1:]])
    alpha = np.gradient(omega, h, axis=0)
    out = np.empty((len(P), 6))
    g = as_array(gravity, (3,), "gravity")
    for i in range(len(P)):
        R = quat_to_matrix(Q[i])
        wo, ao = R.T @ omega[i], R.T @ alpha[i]
        out[i, :3] = R.T @ (mass * (acc[i] - g))
        out[i, 3:] = I_o @ ao + np.cross(wo, I_o @ wo)
    return out
