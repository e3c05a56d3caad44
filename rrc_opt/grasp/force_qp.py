"""The force QP of :class:`.WrenchDistributor` for a fixed number of active contacts.

:class:`ForceQP` holds, for ``ka`` active contacts, the constant data of the QP
(Hessian, bounds, pyramid coefficients), its work buffers and a ProxSuite dense
QP object that later solves warm-start from. It offers the ways of solving one
problem (see :mod:`.distribution` for the QP itself):

- :meth:`ForceQP.solve`: one ProxSuite attempt, warm (last solution and
  penalty parameters, iterations capped), reset (penalty parameters reset) or
  cold (a fresh QP object);
- :meth:`ForceQP.resolve`: a warm ProxSuite solve when only the wrench changed;
- :meth:`ForceQP.active_set_solve`: the equality-constrained QP on the active
  set of the last solution, one solve with the LU factor of its KKT matrix
  (factorised once per active set), accepted only when it satisfies the KKT
  conditions of the full QP;
- :meth:`ForceQP.feasible`: the exact feasibility test by NNLS over the
  pyramid edges.

The QP runs on ProxSuite's own dense QP object, not through qpsolvers: the
object is kept and warm-started across control steps (an update and a solve,
~20 us a control step), where qpsolvers builds a new problem on every call.

Solver state: do not share a :class:`ForceQP` between threads.
"""

from __future__ import annotations

import math
from typing import Any, Literal, TypedDict

import numpy as np
from numpy.typing import NDArray
from proxsuite import proxqp
from scipy.linalg.lapack import dgetrf, dgetrs
from scipy.optimize import nnls

from .cones import _EYE3, Rows, _edge_coefficients, _facet_coefficients, _skew

__all__ = ["ForceQP", "ForceStatus", "Mode", "Settings"]

Array = NDArray[np.float64]

ForceStatus = Literal[
    "solved",
    "infeasible",
    "no_active_contacts",
    "inaccurate",
    "max_iter_reached",
    "primal_infeasible",
    "dual_infeasible",
    "solved_closest_primal_feasible",
    "not_run",
]
"""Outcome of :meth:`.distribution.WrenchDistributor.solve` (see :class:`.distribution.ForceResult`)."""

Mode = Literal["warm", "reset", "cold"]
"""Start of a ProxSuite attempt (see :meth:`ForceQP.solve`)."""


class Settings(TypedDict):
    """ProxSuite settings of the force QP."""

    eps_abs: float
    max_iter: int
    max_iter_in: int


_STATUS_NAMES: dict[Any, ForceStatus] = {
    proxqp.QPSolverOutput.PROXQP_SOLVED: "solved",
    proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED: "max_iter_reached",
    proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE: "primal_infeasible",
    proxqp.QPSolverOutput.PROXQP_DUAL_INFEASIBLE: "dual_infeasible",
    proxqp.QPSolverOutput.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: "solved_closest_primal_feasible",
    proxqp.QPSolverOutput.PROXQP_NOT_RUN: "not_run",
}
_SOLVED = proxqp.QPSolverOutput.PROXQP_SOLVED

_CLOSE = 0.05
"""Largest change of the contact points (relative to the length scale) and of the normals for
which the last solution and penalty parameters are reused."""
_WARM_MAX_ITER = 30
_QP_DEFAULTS = proxqp.dense.QP(1, 0, 0).settings
_RHO0, _MU_EQ0, _MU_IN0 = _QP_DEFAULTS.default_rho, _QP_DEFAULTS.default_mu_eq, _QP_DEFAULTS.default_mu_in
del _QP_DEFAULTS


class ForceQP:
    """Dense ProxSuite QP for ``ka`` active contacts, with its constant data and work buffers."""

    def __init__(self, ka: int, m: int, mu: float, f_min: float, settings: Settings):
        self.ka = ka
        self.m = m
        self.f_min = f_min
        nv = 3 * ka
        self.n_in = ka * (m + 1)
        self.H = np.eye(nv)
        self.g = np.zeros(nv)
        self.l: Array = np.tile(np.r_[np.full(m, -np.inf), f_min], ka)
        self.u: Array = np.tile(np.r_[np.zeros(m), np.inf], ka)
        self.facet_rows = [r for r in range(self.n_in) if r % (m + 1) < m]
        self.normal_rows = list(range(m, self.n_in, m + 1))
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
        self.qp: Any = None  # proxqp.dense.QP (untyped) or None
        self.cap: int | None = None  # max_iter currently set on self.qp
        self.last: tuple[Array, Array] | None = None  # (points, unit normals) of the last problem solved
        self.same: tuple[Array, Array, float] | None = None  # (points, normals as given, scale), last success
        self.active: tuple[Rows, Rows] | None = None  # active upper and lower rows of the last solution
        self.kkt: tuple[Array, NDArray[np.int32]] | None = None  # LU factor and pivots of the KKT matrix
        self.kkt_rhs = np.zeros(0)
        # Wrench rows of the KKT systems: all six, or for two contacts the five independent ones (a pinch
        # cannot twist the object about the line through its contacts: one row depends on the others).
        self.eq_rows: NDArray[np.intp] | None = None
        self.kkt_tol: float | None = None
        self.u_tol, self.l_tol, self.nu_sign = self.u, self.l, np.zeros(0)
        self.u_tol_list: list[float] = []  # the same as plain floats
        self.l_tol_list: list[float] = []
        self.nu_sign_list: list[float] = []

    def _new(self) -> Any:
        # ProxSuite, not qpsolvers: this QP object is kept and warm-started across steps; qpsolvers rebuilds per call.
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

    def constraints(self, frames: Array) -> Array:
        """(ka (m+1), 3 ka) block-diagonal inequality matrix for the contact frames (ka, 3, 3)."""
        self.C.ravel()[self.block_index] = np.matmul(self.coef, frames).ravel()
        return self.C

    def violation(self, x: Array) -> float:
        """Largest violation [N] of the inequality rows ``l <= C x <= u`` by the forces x (3 ka,): facet
        rows ``C_r x <= 0``, normal rows ``C_r x >= f_min``; 0 when all hold."""
        cx: list[float] = (self.C @ x).tolist()  # plain floats: ~2 us against ~8 us for numpy reductions on 15 rows
        facets = max(cx[r] for r in self.facet_rows)
        normals = self.f_min - min(cx[r] for r in self.normal_rows)
        return max(0.0, facets, normals)

    def close_to_last(self, p: Array, n: Array, scale: float) -> bool:
        """Whether the contacts are close to those of the last solve (then reusing ProxSuite's
        state pays off, whatever the wrench; across different grasps it can stall)."""
        if self.qp is None or self.last is None:
            return False
        lp, ln = self.last
        return bool(abs(p - lp).max() <= _CLOSE * scale and abs(n - ln).max() <= _CLOSE)

    def solve(self, A: Array, b: Array, C: Array, mode: Mode) -> tuple[Array | None, float, ForceStatus, int]:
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
        status = _STATUS_NAMES[info.status]
        self.qp = None  # never warm-start from a failed run
        self.last = None
        self.same = None
        return None, math.inf, status, int(info.iter)

    def resolve(self, b: Array, tol: float) -> tuple[Array | None, int]:
        """ProxSuite solve warm-started from the last solution, for a new right-hand side b (6,) of
        the wrench rows (A and C unchanged, iterations capped). Returns (x (3 ka,) or None unless
        solved with a primal residual <= tol, iterations)."""
        qp = self.qp
        if qp is None:  # the last answer was exact (:meth:`exact_solve`): no ProxSuite state to start from
            return None, 0
        cap = min(_WARM_MAX_ITER, self.settings["max_iter"])
        if cap != self.cap:
            qp.settings.max_iter = self.cap = cap
        qp.update(b=b)
        qp.solve()
        info = qp.results.info
        if info.status == _SOLVED and float(info.pri_res) <= tol:
            self.remember_active_set()
            polished = self.active_set_solve(b, tol)  # exact on the new active set (see WrenchDistributor)
            return (qp.results.x if polished is None else polished), int(info.iter)
        return None, int(info.iter)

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

    def set_contacts(self, p: Array, scale: float) -> None:
        """Note the active contact points p (ka, 3) [m] of the grasp matrix just built (``scale``: its torque
        scale [m]): with two contacts, the wrench row the other five determine is left out of the KKT systems.
        The left null vector of the two-contact grasp matrix is ``((p1 x d) / scale, d)`` with ``d`` along
        ``p2 - p1`` (force rows, scaled torque rows); the torque row of its largest component goes."""
        self.kkt = None
        if self.ka != 2:
            self.eq_rows = None
            return
        d = p[1] - p[0]
        y = np.concatenate([np.cross(p[0], d) / scale, d])
        drop = int(np.argmax(np.abs(y)))
        self.eq_rows = np.array([r for r in range(6) if r != drop], dtype=np.intp)

    def exact_solve(self, b: Array, tol: float) -> Array | None:
        """The optimum for the wrench rows' right-hand side b (6,) by :meth:`active_set_solve` from a fixed
        start, every normal force at its least value (where a distribution that holds the object mostly
        ends), or None when that does not settle within ``2 n_in`` corrections (or the start's KKT matrix
        is singular, as with fewer than three contacts). The answer, when found, is the QP's unique optimum
        to the last bit whatever the process; ProxSuite state is not touched (``qp`` is dropped: it belongs
        to another problem)."""
        self.qp = None
        # With two contacts the normal rows and the five wrench rows would be 7 equations in 6 unknowns.
        start = self.normal_rows if self.eq_rows is None else []
        self.active = (np.zeros(0, dtype=np.intp), np.asarray(start, dtype=np.intp))
        self.kkt = None
        return self.active_set_solve(b, tol, rounds=2 * self.n_in)

    def active_set_solve(self, b: Array, tol: float, rounds: int = 6) -> Array | None:
        """Minimiser of |x|^2 / 2 with A x = b and the active rows at their bounds, or None unless it satisfies
        the KKT conditions of the full QP (then it is the optimum).

        Starts from the stored active set (of the last solution); while the answer breaks a condition, the
        set is corrected by one row (the multiplier of the wrong sign dropped, else the most violated row
        added) and solved again, at most ``rounds`` times: a few steps of a primal-dual active-set method.
        Each set's KKT matrix is factorised once (LAPACK's LU), so the answer is the same to the bit in every
        process, unlike an iterative solver's."""
        if self.active is None:
            return None
        for _ in range(rounds + 1):
            sol = self._kkt_solve(b, tol)
            if sol is None:
                return None
            x, nu = sol
            cx = self.C @ x
            if self._kkt_holds(cx.tolist(), nu.tolist(), tol):
                return x
            wrong = nu * self.nu_sign
            upper, lower = self.active
            over, under = cx - self.u_tol, self.l_tol - cx
            if (wrong > tol).any():  # a bound that pulls: let it go
                k = int(np.argmax(wrong))
                upper = np.delete(upper, k) if k < len(upper) else upper
                lower = np.delete(lower, k - len(self.active[0])) if k >= len(self.active[0]) else lower
            elif over.max() >= under.max():  # the most violated row onto its bound
                upper = np.sort(np.append(upper, int(np.argmax(over))))
            else:
                lower = np.sort(np.append(lower, int(np.argmax(under))))
            self.active = (upper, lower)
            self.kkt = None
        return None

    def _kkt_holds(self, cx: list[float], nu: list[float], tol: float) -> bool:
        """Whether ``C x`` (as floats) lies within the bounds widened by ``tol`` and the active rows'
        multipliers ``nu`` have their signs (to ``tol``): the test ``not ((cx - u_tol > 0).any() or (l_tol -
        cx > 0).any() or (nu * nu_sign > tol).any())`` in plain floats (15 rows: a few numpy calls cost more)."""
        for c, u, l in zip(cx, self.u_tol_list, self.l_tol_list):
            if c - u > 0.0 or l - c > 0.0:
                return False
        return all(not v * sign > tol for v, sign in zip(nu, self.nu_sign_list))

    def _kkt_solve(self, b: Array, tol: float) -> tuple[Array, Array] | None:
        """(x (3 ka,), multipliers of the active rows) of the equality-constrained QP on the stored active
        set, or None when its KKT matrix is singular (the active rows and A are linearly dependent)."""
        assert self.active is not None
        upper, lower = self.active
        rows = self.eq_rows
        nv, ne = self.A.shape[1], 6 if rows is None else len(rows)
        if self.kkt is None:
            Ae = self.A if rows is None else self.A[rows]
            act = np.concatenate([upper, lower])
            na = len(act)
            K = np.zeros((nv + ne + na, nv + ne + na))
            K[:nv, :nv] = self.H
            K[:nv, nv : nv + ne] = Ae.T
            K[nv : nv + ne, :nv] = Ae
            Ca = self.C[act]
            K[:nv, nv + ne :] = Ca.T
            K[nv + ne :, :nv] = Ca
            # LAPACK's LU (getrf) once per active set; getrs per wrench (what scipy.linalg.lu_solve
            # calls, without its argument checks: ~1 us instead of ~9 us on these 20 x 20 systems).
            lu, piv, info = dgetrf(K)
            if info != 0:  # a zero pivot
                self.active = None
                return None
            self.kkt = (lu, piv)
            self.kkt_rhs = np.concatenate([np.zeros(nv + ne), self.u[upper], self.l[lower]])
            self.kkt_tol = None
        if self.kkt_tol != tol:
            self.kkt_tol = tol
            self.u_tol, self.l_tol = self.u + tol, self.l - tol
            # Multiplier signs: >= 0 on upper bounds, <= 0 on lower bounds (H x + A^T y + C_a^T nu = 0).
            self.nu_sign = np.concatenate([-np.ones(len(upper)), np.ones(len(lower))])
            self.u_tol_list, self.l_tol_list = self.u_tol.tolist(), self.l_tol.tolist()
            self.nu_sign_list = self.nu_sign.tolist()
        self.kkt_rhs[nv : nv + ne] = b if rows is None else b[rows]
        sol: Array = dgetrs(*self.kkt, self.kkt_rhs)[0]
        return sol[:nv], sol[nv + ne :]

    def feasible(self, p: Array, frames: Array, b: Array, scale: float, tol: float) -> bool | None:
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
            _, rnorm = nnls(self.M, self.rhs, maxiter=50 * self.M.shape[1])
        except RuntimeError:
            return None
        return bool(rnorm <= tol * max(1.0, float(np.linalg.norm(self.rhs))))
