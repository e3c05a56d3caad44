"""Friction cones of point contacts, the grasp matrix and the primitive wrenches.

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

The pyramid of contact i lives in its contact frame (rows ``n_i, t1_i, t2_i``,
:func:`_frames`, right-handed and axis-aligned for axis-aligned normals). Its
edges are ``e_ij = n_i + mu (cos th_j t1_i + sin th_j t2_i)`` with ``th_j = 2 pi
j / n_edges`` (normal component 1, on the cone surface; coefficients
:func:`_edge_coefficients`). Facet j lies between edges j and j+1, at angle
``ph_j = th_j + pi / n_edges``, and bounds the tangential force along ``c_ij =
cos ph_j t1_i + sin ph_j t2_i`` by ``c_ij . f <= mu cos(pi / n_edges) (n_i . f)``
(coefficients :func:`_facet_coefficients`). The primitive wrench of edge
``e_ij`` is ``w_ij = (e_ij, p_i x e_ij / scale)``.

The helpers with a leading underscore are the unchecked kernels and the input
checks that :mod:`.closure` and :mod:`.distribution` share.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, integer, positive
from ..errors import InvalidInputError

__all__ = ["friction_cone_edges", "grasp_matrix", "primitive_wrenches", "MAX_EDGES"]

Array = NDArray[np.float64]
Rows = NDArray[np.intp]
"""Indices of the given rows in the caller's arrays (only used to name an offending row)."""

_MIN_NORMAL_NORM = 1e-9
"""Normals shorter than this are treated as zero (no direction)."""
_EYE3 = np.eye(3)


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------


MAX_EDGES = 64
"""Most pyramid edges per contact (the planner uses 4; beyond a few dozen the pyramid is the cone)."""


def _n_edges(n_edges: object) -> int:
    """``n_edges`` as an int; InvalidInputError unless an integer in [3, :data:`MAX_EDGES`]."""
    return integer(n_edges, "n_edges", low=3, high=MAX_EDGES)


def _points(points: ArrayLike, name: str = "points") -> Array:
    """(k, 3) finite points with k >= 1."""
    p: Array = as_array(points, (-1, 3), name)
    if p.shape[0] < 1:
        raise InvalidInputError(f"{name} must have shape (k, 3) with k >= 1, got shape {p.shape}")
    return p


def _unit_normals(normals: ArrayLike, k: int, name: str = "normals", rows: Rows | None = None) -> Array:
    """(k, 3) unit normals; ``rows`` (indices into the caller's arrays) only names the offending row."""
    return _normalise(as_array(normals, (k, 3), name), name, rows)


def _normalise(n: Array, name: str = "normals", rows: Rows | None = None) -> Array:
    """Rows of the finite (k, 3) array ``n`` scaled to unit length; a zero row is an error."""
    norms = np.sqrt(np.einsum("ij,ij->i", n, n))
    if min(norms.tolist()) < _MIN_NORMAL_NORM:
        i = int(np.argmin(norms))
        idx = i if rows is None else int(rows[i])
        raise InvalidInputError(
            f"{name}[{idx}] = {n[i].tolist()} is zero (norm {norms[i]:.3g}); every normal needs a direction"
        )
    out: Array = n / norms[:, None]
    return out


def _check_distinct(p: Array, name: str = "points", rows: Rows | None = None) -> list[list[float]]:
    """Raise when two rows of ``p`` are exactly the same point (``rows`` maps to the caller's
    indices); returns ``p.tolist()``."""
    pts: list[list[float]] = p.tolist()
    if len(pts) > 1 and len(set(map(tuple, pts))) < len(pts):
        seen: dict[tuple[float, ...], int] = {}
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


def _default_scale(pts: list[list[float]]) -> float:
    """Largest distance [m] of the points (a list of (x, y, z)) from the centre; 1 if all are 0."""
    s = math.sqrt(max(x * x + y * y + z * z for x, y, z in pts))
    return s if s > 0.0 else 1.0


def _validate_grasp(
    points: ArrayLike, normals: ArrayLike, mu: float, n_edges: int, scale: float | None
) -> tuple[Array, Array, float, int, float]:
    """Checked ``(points (k, 3), unit normals (k, 3), mu, n_edges, scale)`` of a grasp: distinct
    finite points, non-zero normals, ``mu > 0``, ``n_edges >= 3``, ``scale > 0`` (default
    :func:`_default_scale`)."""
    p = _points(points)
    n = _unit_normals(normals, p.shape[0])
    mu = positive(mu, "mu")
    m = _n_edges(n_edges)
    pts = _check_distinct(p)
    s = _default_scale(pts) if scale is None else positive(scale, "scale")
    return p, n, mu, m, s


# ---------------------------------------------------------------------------
# contact frames and pyramid coefficients
# ---------------------------------------------------------------------------


# (p @ _SKEW).reshape(k, 3, 3) stacks the cross-product matrices [p_i]x, [p]x v = p x v.
_SKEW = np.zeros((3, 9))
_SKEW[2, 1], _SKEW[1, 2], _SKEW[2, 3], _SKEW[0, 5], _SKEW[1, 6], _SKEW[0, 7] = -1.0, 1.0, 1.0, -1.0, -1.0, 1.0
_SKEW.setflags(write=False)


def _skew(p: Array) -> Array:
    """(k, 3, 3) cross-product matrices of the rows of p (k, 3)."""
    out: Array = (p @ _SKEW).reshape(-1, 3, 3)
    return out


_PY_FRAMES_MAX = 16


def _frames(n: Array) -> Array:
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
def _edge_coefficients(m: int, mu: float) -> Array:
    """(m, 3) coefficients of the edges in the contact frame: (1, mu cos th_j, mu sin th_j) (read-only)."""
    th = 2.0 * np.pi * np.arange(m) / m
    cos, sin = np.cos(th), np.sin(th)
    cos[np.abs(cos) < 1e-15] = 0.0  # exact zeros at multiples of 90 degrees
    sin[np.abs(sin) < 1e-15] = 0.0
    c = np.stack((np.ones(m), mu * cos, mu * sin), axis=1)
    c.setflags(write=False)
    return c


@lru_cache(maxsize=32)
def _facet_coefficients(m: int, mu: float) -> Array:
    """(m + 1, 3) rows in the contact frame (read-only): m facet rows (-mu cos(pi/m), cos ph_j, sin ph_j)
    with ph_j = th_j + pi/m (facet j lies between edges j and j+1; row . f <= 0 inside), then the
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


def friction_cone_edges(normals: ArrayLike, mu: float, n_edges: int = 4) -> Array:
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
    edges: Array = np.matmul(_edge_coefficients(m, mu), _frames(n))
    return edges


def grasp_matrix(points: ArrayLike, scale: float) -> Array:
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


def _grasp_matrix(p: Array, scale: float, out: Array | None = None) -> Array:
    """Unchecked :func:`grasp_matrix` of points p (k, 3); ``out`` (6, 3k), if given, must already hold
    the force rows (``np.tile(eye(3), k)``) and gets the torque rows."""
    k = p.shape[0]
    if out is None:
        out = np.empty((6, 3 * k))
        out[:3] = np.tile(_EYE3, k)
    out[3:] = _skew(p / scale).transpose(1, 0, 2).reshape(3, 3 * k)
    return out


def primitive_wrenches(
    points: ArrayLike, normals: ArrayLike, mu: float, n_edges: int = 4, scale: float | None = None
) -> Array:
    """Primitive wrenches ``w_ij = (e_ij, p_i x e_ij / scale)`` of the cone edges, as columns.

    Args:
        points: (k, 3) contact points relative to the object centre [m].
        normals: (k, 3) inward normals (normalised here).
        mu: friction coefficient (> 0).
        n_edges: pyramid edges per contact, 3 to :data:`MAX_EDGES`.
        scale: torque scale [m]; default the largest ``||p_i||`` (1 m if all are 0).

    Returns:
        (6, k * n_edges) matrix W, column ``i * n_edges + j`` for edge j of contact i.
    """
    p, n, mu, m, s = _validate_grasp(points, normals, mu, n_edges, scale)
    return _primitive_wrenches(p, n, mu, m, s)


def _primitive_wrenches(p: Array, n: Array, mu: float, m: int, scale: float) -> Array:
    """Unchecked :func:`primitive_wrenches` of points p (k, 3) and unit normals n (k, 3)."""
    edges = np.matmul(_edge_coefficients(m, mu), _frames(n))  # (k, m, 3)
    torques = np.matmul(edges, _skew(p / scale).transpose(0, 2, 1))  # rows (p x e)^T
    W: Array = np.concatenate((edges, torques), axis=2).reshape(-1, 6).T
    return W
