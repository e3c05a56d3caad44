"""Contact forces on the object: friction cones, grasp matrix, force closure, wrench distribution.

Conventions (SI units throughout):

- Contacts are frictional point contacts. ``points`` (k, 3) are contact
  positions relative to the object centre [m]; ``normals`` (k, 3) are the
  **inward** surface normals (pointing into the object, the direction in which a
  fingertip pushes). Normals are normalised here; a zero normal is an error.
- Friction is Coulomb with coefficient ``mu``, linearised by the pyramid with
  ``n_edges`` edges *inscribed* in the cone: the edges lie on the cone surface,
  so every force in the pyramid satisfies the true cone (conservative).
- A wrench is (force (3,) [N], torque (3,) [N m]) about the object centre. The
  grasp matrix and the primitive wrenches divide the torque by a length
  ``scale`` [m], so that force and torque rows have the same order of magnitude
  (centimetre lever arms otherwise make the torque rows ~30-100 times smaller
  and the problems badly conditioned).

Force closure (:func:`is_force_closure`, :func:`force_closure_margin`): with the
primitive wrenches ``w_ij = (e_ij, p_i x e_ij / scale)`` of the pyramid edges
``e_ij`` (normal component 1, :func:`friction_cone_edges`), stacked as the
columns of ``W`` (6, k * n_edges), the grasp is in force closure iff the
``w_ij`` positively span R^6, i.e. iff the origin lies in the interior of
``conv{w_ij}``. Equivalently: ``rank W = 6`` and some strictly positive
``lambda`` has ``W lambda = 0``. Two point contacts never qualify (they cannot
resist a torque about the line through them), nor can contacts on one line.

With

    t* = max t  s.t.  W lambda = 0,  sum(lambda) = 1,  lambda_ij >= t

(the largest smallest weight with which the origin is a convex combination of
all primitive wrenches, ``t* <= 1 / (k n_edges)``), closure is ``rank W = 6 and
t* > 0``. Numerically, :func:`is_force_closure` returns ``sigma_min(W) > tol
sigma_max(W) and t* > tol``, without solving the LP in almost all cases:

1. ``b = -sum_ij w_ij`` lies in the cone spanned by the columns of W iff the
   grasp is in closure: a non-negative least-squares problem (Lawson-Hanson
   active set, ~8 us). A solution ``W nu = b``, ``nu >= 0`` gives ``lambda =
   (1 + nu) / (N + sum nu) > 0``, a certificate of ``t* >= min(lambda)``. A
   residual clearly above zero means "not closure"; a certificate with
   ``min(lambda) > tol`` (and the rank test, an SVD) means "closure".
2. Anything in between is settled by solving the LP with HiGHS (~2 ms; none
   in 6000 random grasps): the origin is then within rounding of the boundary
   of the hull. This happens: two contacts squeezing each other inside both
   pyramids while the third cannot help give ``t* = 0`` exactly, and NNLS then
   "finds" b in the cone with weights ~1e16.

The margin (:func:`force_closure_margin`) is ``t* * sigma_min(W) / 2`` where
``sigma_min(W)`` is the smallest singular value of W. It is 0 when the grasp is
not in force closure, and it is a certified **lower bound on the Ferrari-Canny
epsilon**, the radius of the largest ball about the origin inside
``conv{w_ij}``: for every unit u, ``max_ij u . w_ij >= (t*/2) ||W^T u||_1 >=
(t*/2) sigma_min(W)``. On random three-finger grasps of the cube and the cuboid
(mu = 0.5) it is a median 10-13 % (at least ~5 %) of epsilon and ranks grasps
like epsilon (Spearman rank correlation 0.95-0.98); epsilon itself needs a 6-D
convex hull (qhull, ~250 us).
The margin does not depend on the order of the contacts, and it is unchanged by
a rotation of the object frame that maps every contact's pyramid onto itself
(e.g. the 24 rotations of the cube for face contacts with axis-aligned normals
and 4 edges); a general rotation turns the pyramids about the normals and
changes it slightly. It depends on ``scale`` like epsilon does: compare margins
of different grasps with the same ``scale``.

The LP for ``t*`` is solved with ProxSuite (dense, zero Hessian: ProxQP's
proximal method handles LPs without an artificial regularisation; eps_abs
1e-10, at most 200 outer iterations), one QP object per problem size (the
number ``k n_edges`` of primitive wrenches), warm-started from the feasible
point the closure test provides. Only grasps that passed the closure test
reach it, so it is always feasible and bounded; a ProxSuite failure falls back
to HiGHS. (Warm-starting from the previous grasp's solution instead, with
ProxSuite's ``WARM_START_WITH_PREVIOUS_RESULT``, makes it stall or return wrong
values on unrelated consecutive problems.)

Wrench distribution (:class:`WrenchDistributor`): minimum-norm contact forces
``min sum ||f_i||^2`` with ``G f = w`` exactly, each ``f_i`` inside the inscribed
pyramid (facet inequalities ``c_ij . f_i <= mu cos(pi / n_edges) (n_i . f_i)``)
and ``n_i . f_i >= min_normal_force``, solved with a ProxSuite dense QP built
once per number of active contacts and warm-started from the previous solution;
feasibility is settled exactly by NNLS (see the class).

The module-level QP cache of the closure margin and each distributor hold solver
state: do not share them between threads.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from proxsuite import proxqp
from scipy.optimize import nnls

from .._checks import as_array, positive
from ..errors import InvalidInputError

__all__ = [
    "friction_cone_edges",
    "grasp_matrix",
    "primitive_wrenches",
    "is_force_closure",
    "force_closure_margin",
    "WrenchDistributor",
    "ForceResult",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

_MIN_NORMAL_NORM = 1e-9
"""Normals shorter than this are treated as zero (no direction)."""
_DEFAULT_TOL = 1e-9
_EYE3 = np.eye(3)


def _load_raw_nnls():
    """scipy's compiled Lawson-Hanson NNLS without the public wrapper's checks (half the cost
    of ``scipy.optimize.nnls`` on 6 x 12 problems); None if this scipy lacks it or it answers
    differently, then the public function is used."""
    try:
        from scipy.optimize._slsqplib import nnls as raw

        x, rnorm, info = raw(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([2.0, -1.0]), 6)
        if info == 1 and np.allclose(x, [2.0, 0.0]) and abs(rnorm - 1.0) < 1e-12:
            return raw
    except Exception:
        pass
    return None


_RAW_NNLS = _load_raw_nnls()


def _nnls(W: np.ndarray, b: np.ndarray, maxiter: int):
    """(x, residual norm) of min ||W x - b|| s.t. x >= 0; RuntimeError when maxiter is reached."""
    if _RAW_NNLS is None:
        return nnls(W, b, maxiter=maxiter)
    x, rnorm, info = _RAW_NNLS(np.ascontiguousarray(W), b, maxiter)
    if info != 1:
        raise RuntimeError(f"nnls ended with code {info}")
    return x, rnorm


_STATUS_NAMES = {
    proxqp.QPSolverOutput.PROXQP_SOLVED: "solved",
    proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED: "max_iter_reached",
    proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE: "primal_infeasible",
    proxqp.QPSolverOutput.PROXQP_DUAL_INFEASIBLE: "dual_infeasible",
    proxqp.QPSolverOutput.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: "solved_closest_primal_feasible",
    proxqp.QPSolverOutput.PROXQP_NOT_RUN: "not_run",
}
_SOLVED = proxqp.QPSolverOutput.PROXQP_SOLVED


# ---------------------------------------------------------------------------
# validation and small helpers
# ---------------------------------------------------------------------------


def _n_edges(n_edges) -> int:
    if isinstance(n_edges, bool) or not isinstance(n_edges, (int, np.integer)) or n_edges < 3:
        raise InvalidInputError(f"n_edges must be an integer >= 3, got {n_edges!r}")
    return int(n_edges)


def _points(points, name: str = "points") -> np.ndarray:
    p = as_array(points, (-1, 3), name)
    if p.shape[0] < 1:
        raise InvalidInputError(f"{name} must have shape (k, 3) with k >= 1, got shape {p.shape}")
    return p


def _unit_normals(normals, k: int, name: str = "normals", rows=None) -> np.ndarray:
    """(k, 3) unit normals; ``rows`` (indices into the caller's arrays) only names the offending row."""
    return _normalise(as_array(normals, (k, 3), name), name, rows)


def _normalise(n: np.ndarray, name: str = "normals", rows=None) -> np.ndarray:
    """Rows of the finite (k, 3) array ``n`` scaled to unit length; a zero row is an error."""
    norms = np.sqrt(np.einsum("ij,ij->i", n, n))
    if min(norms.tolist()) < _MIN_NORMAL_NORM:
        i = int(np.argmin(norms))
        idx = i if rows is None else int(rows[i])
        raise InvalidInputError(
            f"{name}[{idx}] = {n[i].tolist()} is zero (norm {norms[i]:.3g}); every normal needs a direction"
        )
    return n / norms[:, None]


def _check_distinct(p: np.ndarray, name: str = "points", rows=None) -> list:
    """Raise when two rows of ``p`` are exactly the same point (``rows`` maps to the caller's
    indices); returns ``p.tolist()``."""
    pts = p.tolist()
    if len(pts) > 1 and len(set(map(tuple, pts))) < len(pts):
        seen: dict = {}
        for j, q in enumerate(map(tuple, pts)):
            if q in seen:
                i = seen[q]
                if rows is not None:
                    i, j = int(rows[i]), int(rows[j])
                raise InvalidInputError(
                    f"{name}[{i}] and {name}[{j}] are the same point {list(q)}; contact points must be distinct"
                )
            seen[q] = j
    return pts


def _default_scale(pts: list) -> float:
    """Largest distance of the points (a list of (x, y, z)) from the centre; 1 if all are 0."""
    s = math.sqrt(max(x * x + y * y + z * z for x, y, z in pts))
    return s if s > 0.0 else 1.0


# (p @ _SKEW).reshape(k, 3, 3) stacks the cross-product matrices [p_i]x, [p]x v = p x v.
_SKEW = np.zeros((3, 9))
_SKEW[2, 1], _SKEW[1, 2], _SKEW[2, 3], _SKEW[0, 5], _SKEW[1, 6], _SKEW[0, 7] = -1.0, 1.0, 1.0, -1.0, -1.0, 1.0
_SKEW.setflags(write=False)


def _skew(p: np.ndarray) -> np.ndarray:
    """(k, 3, 3) cross-product matrices of the rows of p (k, 3)."""
    return (p @ _SKEW).reshape(-1, 3, 3)


_PY_FRAMES_MAX = 16


def _frames(n: np.ndarray) -> np.ndarray:
    """(k, 3, 3) rows (n_i, t1_i, t2_i): right-handed orthonormal contact frames of unit normals (k, 3).

    Tangents by Duff et al., "Building an orthonormal basis, revisited" (JCGT 2017):
    continuous except across n_z = 0, and axis-aligned for axis-aligned normals.
    """
    if n.shape[0] <= _PY_FRAMES_MAX:
        # Plain floats beat ~20 numpy calls on a handful of contacts.
        out = []
        for x, y, z in n.tolist():
            s = math.copysign(1.0, z)
            a = -1.0 / (s + z)
            b = x * y * a
            out.append(((x, y, z), (1.0 + s * x * x * a, s * b, -s * x), (b, s + y * y * a, -y)))
        return np.array(out)
    nx, ny, nz = n[:, 0], n[:, 1], n[:, 2]
    sign = np.copysign(1.0, nz)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    F = np.empty((n.shape[0], 3, 3))
    F[:, 0] = n
    F[:, 1, 0] = 1.0 + sign * nx * nx * a
    F[:, 1, 1] = sign * b
    F[:, 1, 2] = -sign * nx
    F[:, 2, 0] = b
    F[:, 2, 1] = sign + ny * ny * a
    F[:, 2, 2] = -ny
    return F


@lru_cache(maxsize=32)
def _edge_coefficients(m: int, mu: float) -> np.ndarray:
    """(m, 3) coefficients of the edges in the contact frame: (1, mu cos th_j, mu sin th_j)."""
    th = 2.0 * np.pi * np.arange(m) / m
    cos, sin = np.cos(th), np.sin(th)
    cos[np.abs(cos) < 1e-15] = 0.0  # exact zeros at multiples of 90 degrees
    sin[np.abs(sin) < 1e-15] = 0.0
    c = np.stack((np.ones(m), mu * cos, mu * sin), axis=1)
    c.setflags(write=False)
    return c


@lru_cache(maxsize=32)
def _facet_coefficients(m: int, mu: float) -> np.ndarray:
    """(m + 1, 3) rows in the contact frame: m facet rows (-mu cos(pi/m), cos ph_j, sin ph_j) with
    ph_j = th_j + pi/m (facet j lies between edges j and j+1; row . f <= 0 inside), then the
    normal row (1, 0, 0)."""
    ph = 2.0 * np.pi * np.arange(m) / m + np.pi / m
    c = np.empty((m + 1, 3))
    c[:m, 0] = -mu * math.cos(math.pi / m)
    c[:m, 1] = np.cos(ph)
    c[:m, 2] = np.sin(ph)
    c[m] = (1.0, 0.0, 0.0)
    c.setflags(write=False)
    return c


# ---------------------------------------------------------------------------
# cones, grasp matrix, primitive wrenches
# ---------------------------------------------------------------------------


def friction_cone_edges(normals, mu: float, n_edges: int = 4) -> np.ndarray:
    """Edges of the linearised friction cones (pyramids inscribed in the Coulomb cones).

    Args:
        normals: (k, 3) inward contact normals (normalised here; must be non-zero).
        mu: friction coefficient (> 0).
        n_edges: number of pyramid edges per contact (>= 3).

    Returns:
        (k, n_edges, 3) edge vectors ``e_ij = n_i + mu (cos th_j t1_i + sin th_j t2_i)``,
        ``th_j = 2 pi j / n_edges``, with ``(t1_i, t2_i)`` a tangent basis of contact i
        (axis-aligned for axis-aligned normals). Each edge has normal component
        ``n_i . e_ij = 1`` and length ``sqrt(1 + mu^2)``: it lies on the cone
        surface, so the pyramid is inscribed in the cone. Its facets are at
        tangential distance ``mu cos(pi / n_edges)`` (per unit normal force)
        from the normal.
    """
    m = _n_edges(n_edges)
    mu = positive(mu, "mu")
    n = _normalise(as_array(normals, (-1, 3), "normals"))
    return np.matmul(_edge_coefficients(m, mu), _frames(n))


def grasp_matrix(points, scale: float) -> np.ndarray:
    """Grasp matrix with torques divided by ``scale``.

    Args:
        points: (k, 3) contact points relative to the object centre [m].
        scale: length [m] (> 0) dividing the torque rows, e.g. the largest half
            size of the object; it makes force and torque rows comparable.

    Returns:
        (6, 3k) matrix G with ``G @ f.ravel() = (sum_i f_i, sum_i p_i x f_i / scale)``
        for stacked contact forces f (k, 3) [N]: rows 0-2 the net force [N],
        rows 3-5 the net torque about the centre divided by ``scale`` [N m / m = N].
    """
    p = _points(points)
    s = positive(scale, "scale")
    return _grasp_matrix(p, s)


def _grasp_matrix(p: np.ndarray, scale: float, out: np.ndarray | None = None) -> np.ndarray:
    k = p.shape[0]
    if out is None:
        out = np.empty((6, 3 * k))
        out[:3] = np.tile(_EYE3, k)
    out[3:] = _skew(p / scale).transpose(1, 0, 2).reshape(3, 3 * k)
    return out


def primitive_wrenches(points, normals, mu: float, n_edges: int = 4, scale: float | None = None) -> np.ndarray:
    """Primitive wrenches ``w_ij = (e_ij, p_i x e_ij / scale)`` of the cone edges, as columns.

    Args:
        points: (k, 3) contact points relative to the object centre [m].
        normals: (k, 3) inward normals (normalised here).
        mu: friction coefficient (> 0).
        n_edges: pyramid edges per contact (>= 3).
        scale: torque scale [m]; default the largest ``||p_i||`` (1 m if all are 0).

    Returns:
        (6, k * n_edges) matrix W, column ``i * n_edges + j`` for edge j of contact i.
    """
    p, n, mu, m, s = _validate_grasp(points, normals, mu, n_edges, scale)
    return _primitive_wrenches(p, n, mu, m, s)


def _primitive_wrenches(p, n, mu, m, scale) -> np.ndarray:
    edges = np.matmul(_edge_coefficients(m, mu), _frames(n))  # (k, m, 3)
    torques = np.matmul(edges, _skew(p / scale).transpose(0, 2, 1))  # rows (p x e)^T
    return np.concatenate((edges, torques), axis=2).reshape(-1, 6).T


def _validate_grasp(points, normals, mu, n_edges, scale):
    p = _points(points)
    n = _unit_normals(normals, p.shape[0])
    mu = positive(mu, "mu")
    m = _n_edges(n_edges)
    pts = _check_distinct(p)
    s = _default_scale(pts) if scale is None else positive(scale, "scale")
    return p, n, mu, m, s


# ---------------------------------------------------------------------------
# force closure
# ---------------------------------------------------------------------------


_CONE_IN = 1e-9
_CONE_OUT = 1e-6
"""NNLS residuals (relative to ||b|| + sqrt(N)) below _CONE_IN count as "b in the cone", above
_CONE_OUT as "outside"; in between (or on a numerically useless certificate) HiGHS decides."""


def _closure_test(W: np.ndarray, tol: float):
    """Force-closure test of primitive wrenches W (6, N); see the module docstring.

    Returns (closed, sigma (6,) or None, t_low, lam): ``t_low`` is a proven lower bound of
    t* (exact when it comes from HiGHS) and ``lam`` a strictly positive weight vector with
    ``W lam = 0``, ``sum(lam) = 1``, ``min(lam) = t_low`` (None unless closed by the NNLS
    certificate). The SVD (rank test) runs only when the cone test passes.
    """
    N = W.shape[1]
    if N < 7:  # positive spanning of R^6 needs at least 7 vectors
        return False, None, 0.0, None
    b = -W.sum(axis=1)
    try:
        nu, rnorm = _nnls(W, b, 30 * N)
    except RuntimeError:  # Lawson-Hanson did not terminate: HiGHS decides
        logger.debug("nnls did not converge on a %d-column closure test; using HiGHS", N)
        nu = None
    lam = None
    if nu is not None:
        # Columns have norms of order 1 (normal component 1, torques / scale).
        ref = math.sqrt(float(b @ b)) + math.sqrt(N)
        if rnorm > _CONE_OUT * ref:
            return False, None, 0.0, None
        if rnorm <= _CONE_IN * ref:
            # W (1 + nu) = 0 with 1 + nu > 0: normalised, a certificate of closure with t* >= min(lam).
            lam = (1.0 + nu) / (N + float(nu.sum()))
    sigma = np.linalg.svd(W, compute_uv=False)
    if not sigma[5] > tol * sigma[0]:
        return False, sigma, 0.0, None
    if lam is not None:
        t_low = float(lam.min())
        if t_low > tol:
            return True, sigma, t_low, lam
    # Grey zone: the origin is within rounding of the boundary of conv(W) (e.g. two contacts
    # that balance each other exactly while the others cannot help, t* = 0), or NNLS failed.
    t = _lambda_min_highs(W)
    if t is not None and t > tol:
        return True, sigma, t, None
    return False, sigma, 0.0, None


def is_force_closure(points, normals, mu: float, n_edges: int = 4, tol: float = _DEFAULT_TOL) -> bool:
    """Whether point contacts with friction hold the object in force closure.

    True iff the primitive wrenches of the linearised cones positively span R^6
    (the origin is inside their convex hull), with the tolerance ``tol``: the
    6 x (k n_edges) primitive wrench matrix W must have ``sigma_min > tol *
    sigma_max`` and ``t* > tol``, where ``t*`` is the largest smallest weight of
    a convex combination of the primitive wrenches equal to zero (see the module
    docstring). The answer does not depend on the order of the contacts nor
    (beyond the rank test) on the torque scale.

    Args:
        points: (k, 3) contact points relative to the object centre, object frame
            [m]; k >= 1, pairwise distinct.
        normals: (k, 3) inward normals (normalised here; must be non-zero).
        mu: friction coefficient (> 0).
        n_edges: pyramid edges per contact (>= 3).
        tol: threshold of the rank ratio and of ``t*`` (>= 0).

    Raises:
        InvalidInputError: bad shapes, non-finite values, a zero normal,
            coincident points, ``mu <= 0``, ``n_edges < 3``, ``tol < 0``.
    """
    p, n, mu, m, s = _validate_grasp(points, normals, mu, n_edges, None)
    tol = _tol(tol)
    return _closure_test(_primitive_wrenches(p, n, mu, m, s), tol)[0]


def _tol(tol) -> float:
    try:
        t = float(tol)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"tol must be a number >= 0, got {tol!r}") from exc
    if not math.isfinite(t) or t < 0.0:
        raise InvalidInputError(f"tol must be finite and >= 0, got {tol!r}")
    return t


def force_closure_margin(points, normals, mu: float, n_edges: int = 4, scale: float | None = None) -> float:
    """Force-closure margin ``t* sigma_min(W) / 2`` (0 when not in force closure).

    ``W`` is the (6, k n_edges) matrix of primitive wrenches (torques divided by
    ``scale``), ``sigma_min(W)`` its smallest singular value and ``t*`` the
    optimum of ``max t s.t. W lambda = 0, sum(lambda) = 1, lambda >= t``. The
    value is positive exactly when :func:`is_force_closure` (default ``tol``)
    is true, and it is a lower bound on the Ferrari-Canny epsilon (the radius of
    the largest origin-centred ball inside ``conv{w_ij}``, a wrench magnitude in
    N per N of total normal force, torques divided by ``scale``). See the module
    docstring for the derivation and the invariances.

    Args:
        points: (k, 3) contact points relative to the object centre [m]; distinct.
        normals: (k, 3) inward normals (normalised here; non-zero).
        mu: friction coefficient (> 0).
        n_edges: pyramid edges per contact (>= 3).
        scale: torque scale [m] (> 0). Default: the largest ``||p_i||`` (1 m if
            all points are at the centre). Pass one fixed value, e.g.
            ``max(ObjectSpec.half_size)``, to compare grasps of one object.

    Returns:
        The margin (>= 0).
    """
    p, n, mu, m, s = _validate_grasp(points, normals, mu, n_edges, scale)
    W = _primitive_wrenches(p, n, mu, m, s)
    closed, sigma, t_low, lam = _closure_test(W, _DEFAULT_TOL)
    if not closed:
        return 0.0
    t = t_low if lam is None else _lambda_min(W, t_low, lam)  # lam None: t_low is HiGHS's t*
    return 0.5 * t * float(sigma[5])


class _LambdaMinLP:
    """ProxSuite LP for t* of W (6, N), in the form of variables mu = lambda - t:

        min 1^T mu  s.t.  (W - wbar 1^T) mu = -wbar,  0 <= mu <= 1,   t* = (1 - 1^T mu*) / N

    with wbar = W 1 / N (substitute lambda = t 1 + mu and eliminate t with sum(lambda) = 1;
    mu <= 1 holds at the optimum when t* > 0). Box constraints only, zero Hessian.
    """

    MAX_ITER = 200
    MAX_ITER_IN = 100
    EPS_ABS = 1e-10

    def __init__(self, N: int):
        self.N = N
        self.qp = None
        self.g = np.ones(N)
        self.lb = np.zeros(N)
        self.ub = np.ones(N)

    def _new(self):
        qp = proxqp.dense.QP(self.N, 6, 0, True, proxqp.dense.HessianType.Zero)
        st = qp.settings
        st.eps_abs = self.EPS_ABS
        st.eps_rel = 0.0
        st.max_iter = self.MAX_ITER
        st.max_iter_in = self.MAX_ITER_IN
        st.initial_guess = proxqp.InitialGuess.WARM_START
        st.verbose = False
        return qp

    def solve(self, W: np.ndarray, x0: np.ndarray):
        """(t or None, status name)."""
        N = self.N
        wbar = W.sum(axis=1) / N
        A = W - wbar[:, None]
        b = -wbar
        if self.qp is None:
            self.qp = self._new()
            self.qp.init(None, self.g, A, b, None, None, None, self.lb, self.ub)
        else:
            self.qp.update(A=A, b=b)
        self.qp.solve(x0, None, None)
        status = self.qp.results.info.status
        if status != _SOLVED:
            self.qp = None  # drop the solver state (penalty parameters) of a failed run
            return None, _STATUS_NAMES.get(status, str(status))
        return (1.0 - float(self.qp.results.x.sum())) / N, "solved"


_CLOSURE_LPS: dict[int, _LambdaMinLP] = {}
"""One LP per number of primitive wrenches k * n_edges (the problem size)."""


def _lambda_min(W: np.ndarray, t_low: float, lam: np.ndarray) -> float:
    """t* of W by ProxSuite, warm-started from the closure certificate ``lam`` (min(lam) = t_low)."""
    N = W.shape[1]
    lp = _CLOSURE_LPS.get(N)
    if lp is None:
        lp = _CLOSURE_LPS[N] = _LambdaMinLP(N)
    t, status = lp.solve(W, lam - t_low)
    if t is None:
        logger.debug("ProxSuite lambda-min LP (N=%d) ended with %s; using HiGHS", N, status)
        t = _lambda_min_highs(W)
        if t is None:
            t = t_low
    # t_low is a proven lower bound of t*, 1/N an upper bound.
    return min(max(t, t_low), 1.0 / N)


def _lambda_min_highs(W: np.ndarray):
    """t* by scipy's HiGHS (fallback); None when the LP is infeasible or fails."""
    from scipy.optimize import linprog

    N = W.shape[1]
    c = np.zeros(N + 1)
    c[-1] = -1.0
    A_eq = np.zeros((7, N + 1))
    A_eq[:6, :N] = W
    A_eq[6, :N] = 1.0
    b_eq = np.zeros(7)
    b_eq[6] = 1.0
    A_ub = np.hstack((-np.eye(N), np.ones((N, 1))))
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(N), A_eq=A_eq, b_eq=b_eq, bounds=[(None, None)] * (N + 1), method="highs")
    return float(res.x[-1]) if res.status == 0 else None


# ---------------------------------------------------------------------------
# wrench distribution
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ForceResult:
    """Result of :meth:`WrenchDistributor.solve`.

    Attributes:
        forces: (k, 3) contact forces on the object, world frame [N]; zeros for
            inactive contacts, and all zeros when ``found`` is False.
        found: whether forces satisfying every constraint were found.
        residual: Euclidean norm of ``(sum f_i - F, sum p_i x f_i - tau)`` for the
            returned forces (force [N] and torque [N m] parts stacked, unscaled).
        iterations: ProxSuite iterations (summed over a retry, if any; 0 when
            NNLS proved the wrench infeasible).
        solve_time: wall-clock time of the whole ``solve`` call [s].
        status: "solved" when found, else the reason: "infeasible" (no forces
            satisfy the constraints, proven by NNLS), "no_active_contacts" (and a
            non-zero wrench), "inaccurate" (the solver's answer violates the
            constraints by more than the tolerance) or ProxSuite's status of a
            problem it failed on although NNLS finds it feasible
            ("max_iter_reached", ...; possible within ``tol`` of infeasibility).
    """

    forces: np.ndarray
    found: bool
    residual: float
    iterations: int
    solve_time: float
    status: str


_CLOSE = 0.05
"""Largest change of the contact points (relative to the length scale) and of the normals for
which the last solution and penalty parameters are reused."""
_WARM_MAX_ITER = 30
_QP_DEFAULTS = proxqp.dense.QP(1, 0, 0).settings
_RHO0, _MU_EQ0, _MU_IN0 = _QP_DEFAULTS.default_rho, _QP_DEFAULTS.default_mu_eq, _QP_DEFAULTS.default_mu_in
del _QP_DEFAULTS


class _ForceQP:
    """Dense ProxSuite QP for ``ka`` active contacts, with its constant data and work buffers."""

    def __init__(self, ka: int, m: int, mu: float, f_min: float, settings: dict):
        self.ka = ka
        self.m = m
        self.f_min = f_min
        nv = 3 * ka
        self.n_in = ka * (m + 1)
        self.H = np.eye(nv)
        self.g = np.zeros(nv)
        self.l = np.tile(np.r_[np.full(m, -np.inf), f_min], ka)
        self.u = np.tile(np.r_[np.zeros(m), np.inf], ka)
        self.coef = _facet_coefficients(m, mu)
        self.edge_coef = _edge_coefficients(m, mu)
        self.A = np.empty((6, nv))
        self.A[:3] = np.tile(_EYE3, ka)
        self.C = np.zeros((self.n_in, nv))
        # Flat positions in C of the (m+1, 3) diagonal blocks, block i at rows i(m+1).., columns 3i..
        r = np.arange(self.n_in).reshape(ka, m + 1, 1)
        c = 3 * np.arange(ka).reshape(ka, 1, 1) + np.arange(3).reshape(1, 1, 3)
        self.block_index = (r * nv + c).ravel()
        # NNLS feasibility matrix: primitive wrenches on top; with f_min > 0, rows
        # sum_j beta_ij - s_i = f_min below (constant part filled here).
        if f_min > 0.0:
            self.M = np.zeros((6 + ka, ka * (m + 1)))
            for i in range(ka):
                self.M[6 + i, i * m : (i + 1) * m] = 1.0
                self.M[6 + i, ka * m + i] = -1.0
            self.rhs = np.r_[np.zeros(6), np.full(ka, f_min)]
        else:
            self.M = np.zeros((6, ka * m))
            self.rhs = np.zeros(6)
        self.settings = settings
        self.qp = None
        self.cap = None  # max_iter currently set on self.qp
        self.last = None  # (points, unit normals) of the last problem solved
        self.same = None  # (points, normals as given, scale) of the last successful solve

    def _new(self):
        qp = proxqp.dense.QP(3 * self.ka, 6, self.n_in)
        st = qp.settings
        st.eps_abs = self.settings["eps_abs"]
        st.eps_rel = 0.0
        st.max_iter = self.settings["max_iter"]
        st.max_iter_in = self.settings["max_iter_in"]
        # ProxSuite 0.8's primal-infeasibility test misfires on feasible, well-conditioned
        # force QPs (even with eps_primal_inf = 1e-14); feasibility is settled by NNLS
        # before ProxSuite runs, so the test is switched off.
        st.eps_primal_inf = 0.0
        # Without the duality-gap test, active constraints end up to ~1e-7 N off their bound.
        st.check_duality_gap = True
        st.eps_duality_gap_abs = self.settings["eps_abs"]
        st.eps_duality_gap_rel = 1e-9
        st.verbose = False
        return qp

    def constraints(self, frames: np.ndarray) -> np.ndarray:
        """(ka (m+1), 3 ka) block-diagonal inequality matrix for the contact frames (ka, 3, 3)."""
        self.C.ravel()[self.block_index] = np.matmul(self.coef, frames).ravel()
        return self.C

    def close_to_last(self, p: np.ndarray, n: np.ndarray, scale: float) -> bool:
        """Whether the contacts are close to those of the last solve (then reusing ProxSuite's
        state pays off, whatever the wrench; across different grasps it can stall)."""
        if self.qp is None or self.last is None:
            return False
        lp, ln = self.last
        return abs(p - lp).max() <= _CLOSE * scale and abs(n - ln).max() <= _CLOSE

    def solve(self, A, b, C, mode: str):
        """One ProxSuite attempt. Modes: "warm" (reuse the QP object, start from its last
        solution and penalty parameters, iterations capped: for a problem close to the
        last one), "reset" (same, with the penalty parameters reset to ProxSuite's
        defaults: for a different problem), "cold" (fresh QP object).
        Returns (x or None, ProxSuite's primal residual, status name, iterations)."""
        if mode != "cold" and self.qp is not None:
            cap = min(_WARM_MAX_ITER, self.settings["max_iter"]) if mode == "warm" else self.settings["max_iter"]
            if cap != self.cap:
                self.qp.settings.max_iter = self.cap = cap
            if mode == "warm":
                self.qp.update(A=A, b=b, C=C)
            else:
                self.qp.update(A=A, b=b, C=C, rho=_RHO0, mu_eq=_MU_EQ0, mu_in=_MU_IN0)
            self.qp.solve()
        else:
            self.qp = self._new()
            self.cap = self.settings["max_iter"]
            self.qp.settings.initial_guess = proxqp.InitialGuess.NO_INITIAL_GUESS
            self.qp.init(self.H, self.g, A, b, C, self.l, self.u)
            self.qp.solve()
            # Later solves start from this solution. (Set only after a first solve:
            # ProxSuite 0.8 segfaults warm-starting from a result it never computed.)
            self.qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        info = self.qp.results.info
        if info.status == _SOLVED:
            return self.qp.results.x, float(info.pri_res), "solved", int(info.iter)
        status = _STATUS_NAMES.get(info.status, str(info.status))
        self.qp = None  # never warm-start from a failed run
        self.last = None
        self.same = None
        return None, math.inf, status, int(info.iter)

    def remember_active_set(self) -> None:
        """Store the active inequality rows of the last ProxSuite solution: rows with a non-zero
        dual, at their upper or their lower bound."""
        z = self.qp.results.z
        cx = self.C @ self.qp.results.x
        on = np.abs(z) > 1e-10
        near_u = np.isfinite(self.u) & (np.abs(cx - np.where(np.isfinite(self.u), self.u, 0.0)) <= 1e-6)
        near_l = np.isfinite(self.l) & (np.abs(cx - np.where(np.isfinite(self.l), self.l, 0.0)) <= 1e-6)
        upper = np.flatnonzero(on & near_u)
        lower = np.flatnonzero(on & near_l & ~near_u)
        self.active = (upper, lower)
        self.kkt = None

    def active_set_solve(self, b: np.ndarray, tol: float):
        """Minimiser of |x|^2 / 2 with A x = b and the stored active rows at their bounds, or None
        unless it satisfies the KKT conditions of the full QP (then it is the optimum)."""
        if getattr(self, "active", None) is None:
            return None
        upper, lower = self.active
        act = np.concatenate([upper, lower])
        nv, ne, na = self.A.shape[1], 6, len(act)
        if self.kkt is None:
            K = np.zeros((nv + ne + na, nv + ne + na))
            K[:nv, :nv] = self.H
            K[:nv, nv : nv + ne] = self.A.T
            K[nv : nv + ne, :nv] = self.A
            Ca = self.C[act]
            K[:nv, nv + ne :] = Ca.T
            K[nv + ne :, :nv] = Ca
            try:
                self.kkt = np.linalg.inv(K)
            except np.linalg.LinAlgError:
                self.active = None
                return None
            self.kkt_rhs = np.concatenate([np.zeros(nv + ne), self.u[upper], self.l[lower]])
            self.kkt_tol = None
        if self.kkt_tol != tol:
            self.kkt_tol = tol
            self.u_tol, self.l_tol = self.u + tol, self.l - tol
            # Multiplier signs: >= 0 on upper bounds, <= 0 on lower bounds (H x + A^T y + C_a^T nu = 0).
            self.nu_sign = np.concatenate([-np.ones(len(upper)), np.ones(len(lower))])
        self.kkt_rhs[nv : nv + ne] = b
        sol = self.kkt @ self.kkt_rhs
        x = sol[:nv]
        cx = self.C @ x
        if (cx > self.u_tol).any() or (cx < self.l_tol).any() or (sol[nv + ne :] * self.nu_sign > tol).any():
            return None
        return x

    def feasible(self, p: np.ndarray, frames: np.ndarray, b: np.ndarray, scale: float, tol: float):
        """Exact feasibility test by NNLS: True, False, or None when NNLS fails.

        A force in pyramid i is ``f_i = sum_j beta_ij e_ij`` with ``beta >= 0`` and normal
        force ``sum_j beta_ij`` (edges of normal component 1); ``n_i . f_i >= f_min`` becomes
        ``sum_j beta_ij - s_i = f_min`` with ``s_i >= 0``. Feasible iff
        ``min ||M (beta, s) - (w, f_min 1)||`` over ``beta, s >= 0`` is 0 (up to ``tol``).
        """
        edges = np.matmul(self.edge_coef, frames)  # (ka, m, 3)
        torques = np.matmul(edges, _skew(p / scale).transpose(0, 2, 1))
        km = self.ka * self.m
        self.M[:3, :km] = edges.reshape(km, 3).T
        self.M[3:6, :km] = torques.reshape(km, 3).T
        self.rhs[:6] = b
        try:
            _, rnorm = _nnls(self.M, self.rhs, 50 * self.M.shape[1])
        except RuntimeError:
            return None
        return bool(rnorm <= tol * max(1.0, float(np.linalg.norm(self.rhs))))


class WrenchDistributor:
    """Minimum-norm contact forces that apply a given wrench to the object.

    Solves, for the active contacts i (forces f_i, world frame)::

        min  sum_i ||f_i||^2
        s.t. sum_i f_i = F,  sum_i p_i x f_i = tau          (exactly)
             c_ij . f_i <= mu cos(pi / n_edges) (n_i . f_i)   j = 1..n_edges
             n_i . f_i >= min_normal_force

    i.e. each force in the pyramid inscribed in its friction cone (the facets of
    :func:`friction_cone_edges`' pyramid) and pushing with at least
    ``min_normal_force``. The torque rows are divided by a length scale for
    conditioning (this does not change the solution). One ProxSuite dense QP is
    built per number of active contacts, on first use, and later solves are
    warm-started from the previous solution (a control loop's consecutive
    problems are close).

    Warm starts: when the contacts are close to those of the last solve (points
    within 5 % of the length scale, normals within 0.05 per component; the
    wrench may change freely), ProxSuite starts from the last solution and its
    penalty parameters, with at most 30 outer iterations; otherwise from the last
    solution with the penalty parameters reset (reusing them across different
    grasps makes ProxSuite stall for thousands of iterations). A failed attempt
    is retried once on a fresh QP object.

    The pyramids are built in the frame of the given points and normals, with
    tangents that depend on the normal's direction in that frame: a grasp whose
    closure was checked in the object frame can lose it (and a wrench become
    infeasible) in the world frame when it is near the edge of closure. To get
    the planner's pyramids, pass object-frame points, normals and wrench, then
    rotate the forces back.

    Feasibility is settled exactly by a non-negative least-squares problem over
    the pyramid edges (~10 us), before ProxSuite runs (or, on the warm path,
    when it fails): an infeasible wrench gives ``found=False`` with status
    "infeasible". ProxSuite runs with its primal-infeasibility test switched
    off: in ProxSuite 0.8 that test declares some feasible, well-conditioned
    force QPs infeasible, even with ``eps_primal_inf`` = 1e-14.

    Args:
        n_contacts: number of contacts (fingers) k; every solve takes k rows.
        mu: friction coefficient (> 0).
        n_edges: pyramid facets per contact (>= 3).
        min_normal_force: lower bound of every active normal force [N] (>= 0).
        length_scale: torque scale [m] (> 0); default per solve the largest
            distance of an active contact from the centre.
        eps_abs: ProxSuite absolute tolerance (> 0).
        max_iter: ProxSuite outer-iteration cap per solve attempt (inner: 100 each).
        warm_start: warm-start from the previous solution (default True).
        tol: largest constraint violation [N] or wrench residual [N, N m]
            accepted as "found" (> 0).
    """

    def __init__(
        self,
        n_contacts: int = 3,
        mu: float = 0.5,
        n_edges: int = 4,
        min_normal_force: float = 0.0,
        *,
        length_scale: float | None = None,
        eps_abs: float = 1e-9,
        max_iter: int = 200,
        warm_start: bool = True,
        tol: float = 1e-7,
    ):
        if isinstance(n_contacts, bool) or not isinstance(n_contacts, (int, np.integer)) or n_contacts < 1:
            raise InvalidInputError(f"n_contacts must be an integer >= 1, got {n_contacts!r}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
            raise InvalidInputError(f"max_iter must be an integer >= 1, got {max_iter!r}")
        f_min = float(min_normal_force) if isinstance(min_normal_force, (int, float, np.floating, np.integer)) else None
        if f_min is None or not math.isfinite(f_min) or f_min < 0.0:
            raise InvalidInputError(f"min_normal_force must be finite and >= 0 [N], got {min_normal_force!r}")
        self.n_contacts = int(n_contacts)
        self.mu = positive(mu, "mu")
        self.n_edges = _n_edges(n_edges)
        self.min_normal_force = f_min
        self.length_scale = None if length_scale is None else positive(length_scale, "length_scale")
        self.warm_start = bool(warm_start)
        self.tol = positive(tol, "tol")
        self._settings = {
            "eps_abs": positive(eps_abs, "eps_abs"),
            "max_iter": int(max_iter),
            "max_iter_in": 100,
        }
        self._qps: dict[int, _ForceQP] = {}

    def __repr__(self):
        return (
            f"WrenchDistributor(n_contacts={self.n_contacts}, mu={self.mu}, n_edges={self.n_edges}, "
            f"min_normal_force={self.min_normal_force})"
        )

    def reset(self) -> None:
        """Forget the solver state (the next solves start cold)."""
        self._qps.clear()

    def solve(self, points, normals, wrench, active=None, *, center=None) -> ForceResult:
        """Distribute ``wrench`` over the active contacts.

        Args:
            points: (k, 3) contact points in world axes [m], relative to the
                object centre (``p_i - c``), or absolute when ``center`` is given.
            normals: (k, 3) inward normals in world axes (normalised here;
                non-zero for active contacts).
            wrench: (6,) net wrench the contact forces must apply to the object,
                (force [N], torque about the centre [N m]), world axes. To hold
                the object against gravity: ``(0, 0, m g, 0, 0, 0)``.
            active: optional (k,) booleans; inactive contacts get zero force and
                their rows are ignored (apart from being finite). Default: all.
            center: optional (3,) object centre in the world [m]; given, ``points``
                are absolute positions.

        Returns:
            :class:`ForceResult`. An infeasible wrench gives ``found=False`` with the
            reason in ``status``; it never raises.

        Raises:
            InvalidInputError: bad shapes, non-finite values (a NaN wrench
                included), a zero active normal, coincident active points.
        """
        t_start = time.perf_counter()
        k = self.n_contacts
        p = as_array(points, (k, 3), "points")
        n_all = as_array(normals, (k, 3), "normals")
        w = as_array(wrench, (6,), "wrench")
        if center is not None:
            p = p - as_array(center, (3,), "center")
        if active is None:
            rows = None
            pa, na = p, n_all
        else:
            mask = np.asarray(active)
            if mask.shape != (k,) or mask.dtype.kind not in "bui":
                raise InvalidInputError(f"active must be a ({k},) boolean mask, got {active!r}")
            mask = mask.astype(bool)
            rows = np.flatnonzero(mask)
            pa, na = p[rows], n_all[rows]
        ka = pa.shape[0]
        forces = np.zeros((k, 3))
        fqp = self._qps.get(ka)
        if (
            self.warm_start
            and fqp is not None
            and fqp.qp is not None
            and fqp.same is not None
            and (fqp.same[0] == pa).all()
            and (fqp.same[1] == na).all()
        ):
            # The same contacts as the last solve (e.g. a rigid grasp given in the object frame):
            # only the wrench changes.
            return self._solve_same(fqp, w, rows, forces, t_start)
        if ka == 0:
            res = float(np.linalg.norm(w))
            ok = res <= self.tol
            status = "solved" if ok else "no_active_contacts"
            return ForceResult(forces, ok, res, 0, time.perf_counter() - t_start, status)
        na_given = na.copy()
        na = _normalise(na, "normals", rows)
        pts = _check_distinct(pa, "points", rows)
        scale = self.length_scale if self.length_scale is not None else _default_scale(pts)

        if fqp is None:
            fqp = self._qps[ka] = _ForceQP(ka, self.n_edges, self.mu, self.min_normal_force, self._settings)
        A = _grasp_matrix(pa, scale, fqp.A)
        b = w.copy()
        b[3:] /= scale
        frames = _frames(na)
        C = fqp.constraints(frames)
        mode = "cold"
        if self.warm_start and fqp.qp is not None:
            mode = "warm" if fqp.close_to_last(pa, na, scale) else "reset"
        # Feasibility first, except on the warm path (the control loop), where it is
        # checked only if ProxSuite fails.
        feasible = None if mode == "warm" else fqp.feasible(pa, frames, b, scale, self.tol)
        x, pri_res, status, iters = None, 0.0, "infeasible", 0
        if feasible is not False:
            x, pri_res, status, iters = fqp.solve(A, b, C, mode)
            if x is None and mode == "warm":
                feasible = fqp.feasible(pa, frames, b, scale, self.tol)
                if feasible is False:
                    status = "infeasible"
            if x is None and mode != "cold" and feasible is not False:
                logger.debug("force QP (%d contacts) ended with %s; retrying cold", ka, status)
                x, pri_res, status, more = fqp.solve(A, b, C, "cold")
                iters += more
        if x is None:
            if status != "infeasible":
                logger.debug("force QP (%d contacts) ended with %s although NNLS finds it feasible", ka, status)
            return ForceResult(forces, False, float(np.linalg.norm(w)), iters, time.perf_counter() - t_start, status)
        err = A @ x
        err -= b
        err[3:] *= scale
        res = math.sqrt(err @ err)
        w_norm = math.sqrt(w @ w)
        # ProxSuite's pri_res: largest equality or inequality violation (of the scaled problem).
        if pri_res > self.tol or res > self.tol * max(1.0, w_norm):
            logger.debug("force QP answer rejected: wrench residual %.3g, primal residual %.3g", res, pri_res)
            fqp.qp = None
            fqp.last = None
            fqp.same = None
            return ForceResult(forces, False, w_norm, iters, time.perf_counter() - t_start, "inaccurate")
        fa = x.reshape(ka, 3)
        fqp.last = (pa.copy(), na)
        fqp.same = (pa.copy(), na_given, scale)
        fqp.remember_active_set()
        if rows is None:
            forces[:] = fa
        else:
            forces[rows] = fa
        return ForceResult(forces, True, res, iters, time.perf_counter() - t_start, "solved")

    def _solve_same(self, fqp: _ForceQP, w: np.ndarray, rows, forces: np.ndarray, t_start: float) -> ForceResult:
        """Solve when only the wrench changed since the last successful solve (A and C are kept).

        First the active set of the last solution is tried: the equality-constrained QP on that
        set is one linear solve with a cached KKT factor, and its answer is the optimum exactly
        when it satisfies the KKT conditions (primal feasibility and multiplier signs), which are
        checked. Otherwise ProxSuite runs warm-started from the last solution.
        """
        scale = fqp.same[2]
        b = w.copy()
        b[3:] /= scale
        x, iters = fqp.active_set_solve(b, self.tol), 0
        if x is None:
            qp = fqp.qp
            cap = min(_WARM_MAX_ITER, self._settings["max_iter"])
            if cap != fqp.cap:
                qp.settings.max_iter = fqp.cap = cap
            qp.update(b=b)
            qp.solve()
            info = qp.results.info
            iters = int(info.iter)
            if info.status == _SOLVED and float(info.pri_res) <= self.tol:
                x = qp.results.x
                fqp.remember_active_set()
        res = math.inf
        if x is not None:
            err = fqp.A @ x - b
            err[3:] *= scale
            res = math.sqrt(err @ err)
        if x is None or res > self.tol * max(1.0, math.sqrt(w @ w)):
            # Take the full path (feasibility test, retries) from a fresh state.
            fqp.same = None
            pa, na = fqp.last
            points = np.zeros((self.n_contacts, 3))
            normals = np.zeros((self.n_contacts, 3))
            normals[:, 2] = 1.0
            idx = slice(None) if rows is None else rows
            points[idx], normals[idx] = pa, na
            active = None if rows is None else np.isin(np.arange(self.n_contacts), rows)
            return self.solve(points, normals, w, active)
        fa = x.reshape(-1, 3)
        if rows is None:
            forces[:] = fa
        else:
            forces[rows] = fa
        return ForceResult(forces, True, res, iters, time.perf_counter() - t_start, "solved")
