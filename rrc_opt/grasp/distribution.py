"""Wrench distribution: the minimum-norm contact forces that apply a given wrench to the object.

Conventions (points, inward normals, pyramids, torque scale) are those of
:mod:`.cones`. For the active contacts i (forces f_i [N], in the frame of the
given points and normals), :class:`WrenchDistributor` solves the QP::

    min  sum_i ||f_i||^2
    s.t. sum_i f_i = F,  sum_i p_i x f_i = tau               (exactly)
         c_ij . f_i <= mu cos(pi / n_edges) (n_i . f_i)     j = 1..n_edges
         n_i . f_i >= min_normal_force

i.e. each force inside the pyramid inscribed in its friction cone (``c_ij`` the
unit tangent towards facet j) and pushing with at least ``min_normal_force``,
with the torque rows divided by a length scale for conditioning (this does not
change the solution).

Feasibility is settled exactly by a non-negative least-squares problem over
the pyramid edges (``scipy.optimize.nnls``): a force in pyramid i is ``f_i =
sum_j beta_ij e_ij`` with ``beta >= 0`` and normal force ``sum_j beta_ij``.

The QP is solved with ProxSuite's dense ProxQP, one QP object per number of
active contacts, warm-started from the previous solution (a control loop's
consecutive problems are close). When only the wrench changes (a rigid grasp
given in the object frame), the active set of the last solution is tried
first: the equality-constrained QP on that set is one solve with the LU factor
of its KKT matrix, computed once per active set, and its answer is accepted
when it satisfies the KKT conditions of the full QP.

A distributor holds solver state: do not share one between threads.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, as_mask, flag, integer, number, optional_number, positive
from .cones import Rows, _check_distinct, _default_scale, _frames, _grasp_matrix, _n_edges, _normalise
from .force_qp import ForceQP, ForceStatus, Mode, Settings

__all__ = ["WrenchDistributor", "ForceResult", "ForceStatus"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]


_Key = tuple[tuple[int, ...], bytes, bytes, bytes]
"""What identifies a solve's contacts byte for byte: the points' shape, the points, normals and active mask."""


def _contacts_key(points: Array, normals: Array, mask: NDArray[np.generic]) -> _Key:
    """The :data:`_Key` of checked contacts (``mask`` as given, read as booleans)."""
    return (points.shape, points.tobytes(), normals.tobytes(), mask.astype(bool).tobytes())


@dataclass(frozen=True)
class ForceResult:
    """Result of :meth:`WrenchDistributor.solve`.

    Attributes:
        forces: (k, 3) contact forces on the object, in the frame of the given
            points [N]; zeros for inactive contacts, and all zeros when ``found``
            is False.
        found: whether forces satisfying every constraint were found (within the
            distributor's ``tol``: see ``residual`` and ``violation``).
        residual: Euclidean norm of ``(sum f_i - F, sum p_i x f_i - tau)`` for the
            returned forces (force [N] and torque [N m] parts stacked, unscaled):
            ``||wrench||`` when ``found`` is False.
        iterations: ProxSuite iterations (summed over a retry, if any; 0 when
            NNLS proved the wrench infeasible or the last active set solved it).
        solve_time: wall-clock time of the whole ``solve`` call [s].
        status: "solved" when found, else the reason: "infeasible" (no forces
            satisfy the constraints, proven by NNLS), "no_active_contacts" (and a
            non-zero wrench), "inaccurate" (the solver's answer violates the
            constraints by more than the tolerance) or ProxSuite's status of a
            problem it failed on although NNLS finds it feasible
            ("max_iter_reached", ...; possible within ``tol`` of infeasibility).
        violation: largest violation [N] of the inequalities by the returned
            forces, over the active contacts: ``c_ij . f_i - mu cos(pi / n_edges)
            (n_i . f_i)`` (friction pyramid facets) and ``min_normal_force - n_i .
            f_i``; 0 when all hold. For the zero forces of a failure it is
            ``min_normal_force`` (0 without active contacts).
    """

    forces: Array
    found: bool
    residual: float
    iterations: int
    solve_time: float
    status: ForceStatus
    violation: float


class WrenchDistributor:
    """Minimum-norm contact forces that apply a given wrench to the object (the QP of the module
    docstring).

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

    Feasibility is settled by NNLS (~10 us) before ProxSuite runs (or, on the
    warm path, when it fails): an infeasible wrench gives ``found=False`` with
    status "infeasible". ProxSuite runs with its primal-infeasibility test
    switched off: in ProxSuite 0.8 that test declares some feasible,
    well-conditioned force QPs infeasible, even with ``eps_primal_inf`` = 1e-14.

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
        self.n_contacts = integer(n_contacts, "n_contacts", low=1)
        self.mu = positive(mu, "mu")
        self.n_edges = _n_edges(n_edges)
        self.min_normal_force = number(min_normal_force, "min_normal_force [N]")
        self.length_scale = optional_number(length_scale, "length_scale [m]", strict=True)
        self.warm_start = flag(warm_start, "warm_start")
        self.tol = positive(tol, "tol")
        self._settings: Settings = {
            "eps_abs": positive(eps_abs, "eps_abs"),
            "max_iter": integer(max_iter, "max_iter", low=1),
            "max_iter_in": 100,
        }
        self._qps: dict[int, ForceQP] = {}
        # The contacts of the last solve that (re)used its QP's same-contacts state, as the key of
        # :func:`_contacts_key`, with that QP, its ``same`` record and the active rows (see solve_unchecked).
        self._fast: tuple[_Key, ForceQP, tuple[Array, Array, float], Rows] | None = None

    def __repr__(self) -> str:
        return (
            f"WrenchDistributor(n_contacts={self.n_contacts}, mu={self.mu}, n_edges={self.n_edges}, "
            f"min_normal_force={self.min_normal_force})"
        )

    def reset(self) -> None:
        """Forget the solver state (the next solves start cold)."""
        self._qps.clear()
        self._fast = None

    def solve(
        self,
        points: ArrayLike,
        normals: ArrayLike,
        wrench: ArrayLike,
        active: ArrayLike | None = None,
        *,
        center: ArrayLike | None = None,
    ) -> ForceResult:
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
        p: Array = as_array(points, (k, 3), "points")
        n_all: Array = as_array(normals, (k, 3), "normals")
        w: Array = as_array(wrench, (6,), "wrench")
        if center is not None:
            p = p - as_array(center, (3,), "center")
        rows: Rows | None
        if active is None:
            rows = None
            pa, na = p, n_all
        else:
            mask = as_mask(active, k, "active")
            rows = np.flatnonzero(mask)
            pa, na = p[rows], n_all[rows]
        ka = pa.shape[0]
        fqp = self._qps.get(ka)
        if (
            self.warm_start
            and fqp is not None
            and fqp.same is not None
            and (fqp.same[0] == pa).all()
            and (fqp.same[1] == na).all()
        ):
            # The same contacts as the last solve (e.g. a rigid grasp given in the object frame):
            # only the wrench changes.
            if center is None and rows is not None:
                self._fast = (_contacts_key(p, n_all, mask), fqp, fqp.same, rows)
            return self._solve_same(fqp, fqp.same[2], w, rows, t_start)
        if ka == 0:
            res = float(np.linalg.norm(w))
            ok = res <= self.tol
            status: ForceStatus = "solved" if ok else "no_active_contacts"
            return ForceResult(np.zeros((k, 3)), ok, res, 0, time.perf_counter() - t_start, status, 0.0)
        na_given = na.copy()
        na = _normalise(na, "normals", rows)
        pts = _check_distinct(pa, "points", rows)
        scale = self.length_scale if self.length_scale is not None else _default_scale(pts)

        if fqp is None:
            fqp = self._qps[ka] = ForceQP(ka, self.n_edges, self.mu, self.min_normal_force, self._settings)
        A = _grasp_matrix(pa, scale, fqp.A)
        fqp.set_contacts(pa, scale)
        b = w.copy()
        b[3:] /= scale
        frames = _frames(na)
        C = fqp.constraints(frames)
        mode: Mode = "cold"
        if self.warm_start and fqp.qp is not None:
            mode = "warm" if fqp.close_to_last(pa, na, scale) else "reset"
        # Feasibility first, except on the warm path (the control loop), where it is
        # checked only if ProxSuite fails.
        feasible = None if mode == "warm" else fqp.feasible(pa, frames, b, scale, self.tol)
        x: Array | None = None
        pri_res, status, iters = 0.0, "infeasible", 0
        exact = False
        if feasible is not False and mode != "warm":
            # New contacts: the exact active-set answer first (the same to the bit in every process).
            x = fqp.exact_solve(b, self.tol)
            exact = x is not None
            if exact:
                status = "solved"
        if feasible is not False and x is None:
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
            return self._failed(float(np.linalg.norm(w)), iters, t_start, status)
        # Polish: the exact optimum on ProxSuite's active set (one LU solve), where it satisfies the KKT
        # conditions. More accurate than the iterative answer, and the same to the bit in every process
        # (ProxSuite's vectorised kernels round differently with the heap's alignment).
        if not exact:
            fqp.remember_active_set()
            polished = fqp.active_set_solve(b, self.tol)
            if polished is not None:
                x = polished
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
            return self._failed(w_norm, iters, t_start, "inaccurate")
        fqp.last = (pa.copy(), na)
        fqp.same = (pa.copy(), na_given, scale)
        if center is None and rows is not None:
            self._fast = (_contacts_key(p, n_all, mask), fqp, fqp.same, rows)
        return self._found(fqp, x, rows, res, iters, t_start)

    def solve_unchecked(self, points: Array, normals: Array, wrench: Array, active: NDArray[np.bool_]) -> Array | None:
        """The forces of ``solve(points, normals, wrench, active).forces``, or None where it is not found,
        for a control loop: no checks and no :class:`ForceResult`.

        ``points`` and ``normals`` (k, 3) float64, ``wrench`` a finite (6,) float64 array and ``active`` a
        (k,) bool array (a :class:`~rrc_opt.grasp.Grasp`'s arrays and a wrench the caller computed). When the
        contacts are those of the last solve, byte for byte, the wrench goes straight to the same-contacts
        solve of :meth:`solve` (the same numbers, without its checks and comparisons); otherwise this is
        :meth:`solve`.
        """
        fast = self._fast
        if fast is not None and self.warm_start:
            key, fqp, same, rows = fast
            if (
                fqp.same is same
                and key == (points.shape, points.tobytes(), normals.tobytes(), active.tobytes())
            ):
                found = self._same_solution(fqp, same[2], wrench)
                if found is None:
                    res = self._same_fallback(fqp, wrench, rows)
                    return res.forces if res.found else None
                if len(rows) == self.n_contacts:  # every contact active: the rows in order
                    forces: Array = found[0].reshape(-1, 3).copy()
                    return forces
                forces = np.zeros((self.n_contacts, 3))
                forces[rows] = found[0].reshape(-1, 3)
                return forces
        res = self.solve(points, normals, wrench, active)
        return res.forces if res.found else None

    def _solve_same(self, fqp: ForceQP, scale: float, w: Array, rows: Rows | None, t_start: float) -> ForceResult:
        """Solve when only the wrench changed since the last successful solve (A and C are kept).

        First the active set of the last solution is tried: the equality-constrained QP on that
        set is one linear solve with a cached KKT factor, and its answer is the optimum exactly
        when it satisfies the KKT conditions (primal feasibility and multiplier signs), which are
        checked. Otherwise ProxSuite runs warm-started from the last solution.
        """
        found = self._same_solution(fqp, scale, w)
        if found is None:
            return self._same_fallback(fqp, w, rows)
        x, res, iters = found
        return self._found(fqp, x, rows, res, iters, t_start)

    def _same_solution(self, fqp: ForceQP, scale: float, w: Array) -> tuple[Array, float, int] | None:
        """(x (3 ka,), wrench residual, iterations) of the same-contacts solve of :meth:`_solve_same`, or
        None when neither the active set nor the warm ProxSuite solve gives the wrench within ``tol``."""
        b = w.copy()
        b[3:] /= scale
        x, iters = fqp.active_set_solve(b, self.tol), 0
        if x is None:
            x, iters = fqp.resolve(b, self.tol)
        if x is None:
            return None
        err = fqp.A @ x - b
        err[3:] *= scale
        res = math.sqrt(err @ err)
        if res > self.tol * max(1.0, math.sqrt(w @ w)):
            return None
        return x, res, iters

    def _same_fallback(self, fqp: ForceQP, w: Array, rows: Rows | None) -> ForceResult:
        """The full path (feasibility test, retries) from a fresh state, for the contacts of the last solve."""
        fqp.same = None
        assert fqp.last is not None  # set together with fqp.same
        pa, na = fqp.last
        points = np.zeros((self.n_contacts, 3))
        normals = np.zeros((self.n_contacts, 3))
        normals[:, 2] = 1.0
        idx = slice(None) if rows is None else rows
        points[idx], normals[idx] = pa, na
        active = None if rows is None else np.isin(np.arange(self.n_contacts), rows)
        return self.solve(points, normals, w, active)

    def _found(
        self, fqp: ForceQP, x: Array, rows: Rows | None, residual: float, iters: int, t_start: float
    ) -> ForceResult:
        """Result for the solution x (3 ka,) of the active contacts ``rows`` (None: all)."""
        violation = fqp.violation(x)
        forces = np.zeros((self.n_contacts, 3))
        if rows is None:
            forces[:] = x.reshape(-1, 3)
        else:
            forces[rows] = x.reshape(-1, 3)
        return ForceResult(forces, True, residual, iters, time.perf_counter() - t_start, "solved", violation)

    def _failed(self, w_norm: float, iters: int, t_start: float, status: ForceStatus) -> ForceResult:
        """Result of a failure with active contacts: zero forces, which fall short of the minimum
        normal force by ``min_normal_force``."""
        forces = np.zeros((self.n_contacts, 3))
        return ForceResult(forces, False, w_norm, iters, time.perf_counter() - t_start, status, self.min_normal_force)
