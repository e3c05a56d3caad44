"""Force closure of frictional point contacts: the closure test and the closure margin.

Conventions (points, inward normals, pyramids, torque scale) are those of
:mod:`.cones`. With the primitive wrenches ``w_ij = (e_ij, p_i x e_ij / scale)``
of the pyramid edges ``e_ij`` (normal component 1, :func:`.friction_cone_edges`),
stacked as the columns of ``W`` (6, k * n_edges), the grasp is in force closure
iff the ``w_ij`` positively span R^6, i.e. iff the origin lies in the interior of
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
   active set, ``scipy.optimize.nnls``). A solution ``W nu = b``, ``nu >= 0``
   gives ``lambda = (1 + nu) / (N + sum nu) > 0``, a certificate of ``t* >=
   min(lambda)``. A residual clearly above zero means "not closure"; a
   certificate with ``min(lambda) > tol`` (and the rank test, an SVD) means
   "closure".
2. Anything in between is settled by solving the LP (rare: 13 in 100000 random
   three- and four-contact grasps of the cube and the cuboid, half of them with
   contacts on the edges, all with ``t* = 0``): the origin is then within
   rounding of the boundary of the hull. This happens: two contacts squeezing
   each other inside both pyramids while the third cannot help give ``t* = 0``
   exactly, and NNLS then "finds" b in the cone with weights ~1e16.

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

The LP for ``t*`` is solved through qpsolvers with ProxQP (dense, zero Hessian:
ProxQP's proximal method handles LPs without an artificial regularisation;
eps_abs 1e-10 with the duality-gap test, at most 200 outer iterations) in the
variables ``mu = lambda - t`` (see :func:`_lp_t`). For the margin it is
warm-started from the feasible point the closure test provides; only grasps
that passed the closure test reach it, so it is always feasible and bounded. A
failed warm-started run is repeated from ProxQP's own initial guess, and if
that fails too the certificate's ``min(lambda)`` (a proven lower bound of
``t*``) is used. The LP of step 2 starts from ProxQP's initial guess; a run that
does not converge counts as "not closure". (ProxQP converges on the ``t* = 0``
cases above, but can stall on grasps constructed to have ``0 < t* <~ 10 tol``,
on the very edge of closure: they then count as not in closure.)
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qpsolvers import Problem, solve_problem
from scipy.optimize import nnls

from .._checks import number
from .cones import _primitive_wrenches, _validate_grasp

__all__ = ["is_force_closure", "force_closure_margin"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]

_DEFAULT_TOL = 1e-9
_CONE_IN = 1e-9
_CONE_OUT = 1e-6
"""NNLS residuals (relative to ||b|| + sqrt(N)) below _CONE_IN count as "b in the cone", above
_CONE_OUT as "outside"; in between (or on a numerically useless certificate) the LP decides."""

_LP_EPS = 1e-10
"""ProxQP's absolute tolerance on the residuals and on the duality gap of the t* LP."""
_LP_MAX_ITER = 200


class _ClosureTest(NamedTuple):
    """Outcome of :func:`_closure_test`."""

    closed: bool
    sigma: Array | None
    """(6,) singular values of W; None when the cone test already failed."""
    t_low: float
    """A proven lower bound of t* (the LP's optimum when it comes from the LP); 0 unless closed."""
    lam: Array | None
    """(N,) weights with ``W lam = 0``, ``sum(lam) = 1``, ``min(lam) = t_low``; None unless closed by
    the NNLS certificate."""


def _closure_test(W: Array, tol: float) -> _ClosureTest:
    """Force-closure test of primitive wrenches W (6, N); see the module docstring.

    The SVD (rank test) runs only when the cone test passes.
    """
    N = W.shape[1]
    if N < 7:  # positive spanning of R^6 needs at least 7 vectors
        return _ClosureTest(False, None, 0.0, None)
    b = -W.sum(axis=1)
    nu: Array | None
    try:
        nu, rnorm = nnls(W, b, maxiter=30 * N)
    except RuntimeError:  # Lawson-Hanson did not terminate: the LP decides
        logger.debug("nnls did not converge on a %d-column closure test; solving the LP", N)
        nu = None
    lam = None
    if nu is not None:
        # Columns have norms of order 1 (normal component 1, torques / scale).
        ref = math.sqrt(float(b @ b)) + math.sqrt(N)
        if rnorm > _CONE_OUT * ref:
            return _ClosureTest(False, None, 0.0, None)
        if rnorm <= _CONE_IN * ref:
            # W (1 + nu) = 0 with 1 + nu > 0: normalised, a certificate of closure with t* >= min(lam).
            lam = (1.0 + nu) / (N + float(nu.sum()))
    sigma = cast(Array, np.linalg.svd(W, compute_uv=False))
    if not sigma[5] > tol * sigma[0]:
        return _ClosureTest(False, sigma, 0.0, None)
    if lam is not None:
        t_low = float(lam.min())
        if t_low > tol:
            return _ClosureTest(True, sigma, t_low, lam)
    # Grey zone: the origin is within rounding of the boundary of conv(W) (e.g. two contacts
    # that balance each other exactly while the others cannot help, t* = 0), or NNLS failed.
    t = _lp_t(W, None)
    if t is not None and t > tol:
        return _ClosureTest(True, sigma, t, None)
    return _ClosureTest(False, sigma, 0.0, None)


def is_force_closure(
    points: ArrayLike, normals: ArrayLike, mu: float, n_edges: int = 4, tol: float = _DEFAULT_TOL
) -> bool:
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
        n_edges: pyramid edges per contact, 3 to :data:`~rrc_opt.grasp.cones.MAX_EDGES`.
        tol: threshold of the rank ratio and of ``t*`` (>= 0).

    Raises:
        InvalidInputError: bad shapes, non-finite values, a zero normal,
            coincident points, ``mu <= 0``, ``n_edges`` outside [3, 64], ``tol < 0``.
    """
    p, n, mu, m, s = _validate_grasp(points, normals, mu, n_edges, None)
    t = number(tol, "tol")
    return _closure_test(_primitive_wrenches(p, n, mu, m, s), t).closed


def force_closure_margin(
    points: ArrayLike, normals: ArrayLike, mu: float, n_edges: int = 4, scale: float | None = None
) -> float:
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
        n_edges: pyramid edges per contact, 3 to :data:`~rrc_opt.grasp.cones.MAX_EDGES`.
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
    assert sigma is not None  # closed implies the rank test ran
    t = t_low if lam is None else _lambda_min(W, t_low, lam)  # lam None: t_low is the LP's t*
    return 0.5 * t * float(sigma[5])


def _lp_t(W: Array, x0: Array | None) -> float | None:
    """t* of W (6, N) by ProxQP through qpsolvers, or None when ProxQP does not report it solved.

    The LP in the variables ``mu = lambda - t``::

        min 1^T mu  s.t.  (W - wbar 1^T) mu = -wbar,  0 <= mu <= 1,   t* = (1 - 1^T mu*) / N

    with ``wbar = W 1 / N`` (substitute ``lambda = t 1 + mu`` and eliminate t with
    ``sum(lambda) = 1``; ``mu <= 1`` holds at the optimum when ``t* > 0``, and with
    ``t* <= 0`` the bounded LP's optimum is ``<= t*`` too, so ``t > tol`` decides
    closure either way). Box constraints only, zero Hessian. ``x0`` (N,) warm-starts it.
    """
    N: int = W.shape[1]
    wbar = W.sum(axis=1) / N
    problem = Problem(np.zeros((N, N)), np.ones(N), None, None, W - wbar[:, None], -wbar, np.zeros(N), np.ones(N))
    solution = solve_problem(
        problem,
        "proxqp",
        initvals=x0,
        backend="dense",
        eps_abs=_LP_EPS,
        eps_rel=0.0,
        max_iter=_LP_MAX_ITER,
        check_duality_gap=True,
        eps_duality_gap_abs=_LP_EPS,
        eps_duality_gap_rel=0.0,
    )
    if not solution.found or solution.x is None:
        logger.debug("ProxQP t* LP (N=%d) ended with %s", N, solution.extras["info"].status)
        return None
    return (1.0 - float(solution.x.sum())) / N


def _lambda_min(W: Array, t_low: float, lam: Array) -> float:
    """t* of W, warm-started from the closure certificate ``lam`` (N,) with ``min(lam) = t_low``."""
    N: int = W.shape[1]
    t = _lp_t(W, lam - t_low)
    if t is None:
        t = _lp_t(W, None)
        if t is None:
            t = t_low
    # t_low is a proven lower bound of t*, 1/N an upper bound.
    return min(max(t, t_low), 1.0 / N)
