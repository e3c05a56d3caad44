"""The arena wall as a profile: the smallest inner radius of the wall at each height.

The package's wall mesh (``high_table_boundary.stl``: inner radius 0.195 m at the floor, widening in
steps to 0.28 m at its top at 0.175 m) bounds the free space from outside, which no convex shape
expresses. :class:`WallProfile` reads it as tiers "inner radius versus height", sampled from the mesh's
triangles, and bounds in closed form how far a capsule reaches into it (:meth:`WallProfile.penetration`,
the collision model's wall test). Lengths in metres; the wall's axis is the world z axis.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import coal
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .trifinger import wall_mesh_path

__all__ = ["WallProfile", "sample_triangles"]

Array = NDArray[np.float64]


class WallProfile:
    """The arena wall as a lower bound on its inner radius at each height.

    ``heights`` (m,) ascending and ``radii`` (m,): for ``heights[i] <= z <
    heights[i+1]`` (or up to ``top`` for the last tier) no wall material lies
    at a radius below ``radii[i]``. Built from the mesh's triangles (``vertices`` (n, 3) [m],
    ``triangles`` (t, 3) vertex indices), sampled on
    a grid no coarser than ``spacing`` [m]: each height bin takes the smallest
    radius of the samples in it and in its neighbours, less ``spacing``. Tiers
    whose radius exceeds the tier below by less than ``merge`` [m] are merged
    into it, keeping the smaller radius.
    """

    def __init__(self, vertices: ArrayLike, triangles: ArrayLike, spacing: float = 0.002, merge: float = 0.005) -> None:
        P = sample_triangles(np.asarray(vertices, dtype=float), np.asarray(triangles, dtype=int), spacing)
        r = np.hypot(P[:, 0], P[:, 1])
        self.top = float(P[:, 2].max())
        edges = np.arange(0.0, self.top + spacing, spacing)
        idx = np.clip(np.searchsorted(edges, P[:, 2], side="right") - 1, 0, len(edges) - 1)
        rmin = np.full(len(edges), np.inf)
        np.minimum.at(rmin, idx, r)
        padded = np.concatenate([[np.inf], rmin, [np.inf]])
        rmin = np.minimum(rmin, np.minimum(padded[:-2], padded[2:])) - spacing
        heights, radii = [float(edges[0])], [float(rmin[0])]
        for h, rad in zip(edges[1:], rmin[1:]):
            if rad < radii[-1] or rad - radii[-1] >= merge:
                heights.append(float(h))
                radii.append(float(rad))
        self.heights: list[float] = heights
        self.radii: list[float] = radii
        self.r_min = min(radii)
        # A line r = cone_offset + cone_slope z that lies below every tier (over its whole height).
        z = np.array(heights)
        rr = np.array(radii)
        upper = np.append(z[1:], self.top)
        k = max(float(np.polyfit(z, rr, 1)[0]), 0.0) if len(z) > 1 else 0.0
        self.cone_slope = k
        self.cone_offset = float(np.min(rr - k * upper))
        self.cone_gain = math.sqrt(1.0 + k * k)  # perpendicular offset of a radius in the (r, z) plane

    @classmethod
    def load(cls) -> WallProfile:
        """The profile of the installed package's wall mesh (built once per process)."""
        return _wall_profile()

    def radius_at(self, z: float) -> float:
        """Inner radius [m] at height ``z`` [m] (``inf`` above the top, the bottom radius below the floor)."""
        if z > self.top:
            return math.inf
        return self.radii[max(bisect.bisect_right(self.heights, z) - 1, 0)]

    def penetration(self, p0: Sequence[float], p1: Sequence[float], radius: float) -> float:
        """A bound [m] on how far a capsule (segment ``p0``-``p1`` (3,), ``radius``) reaches into the wall;
        <= 0 means clear (never clear when the capsule touches the wall).

        The wall is bounded from inside by ``max(r_min, cone(z))``: ``r_min`` the
        narrowest tier, ``cone`` a line ``r = r_c + k z`` below every tier (the
        wall widens upwards). In a meridian half-plane (radius, height) both are
        half-planes, and the radius along a segment is convex, so the largest
        reach past each lies at an end of the segment (clipped to the wall's
        height); the smaller of the two reaches bounds the reach past their
        maximum. Two closed-form evaluations, no loop.
        """
        x0, y0, z0 = p0
        x1, y1, z1 = p1
        top = self.top + radius
        if min(z0, z1) > top:
            return -math.inf
        if max(z0, z1) > top:  # clip the segment to the wall's height
            t = (top - z0) / (z1 - z0)
            xc, yc, zc = x0 + t * (x1 - x0), y0 + t * (y1 - y0), top
            if z0 > top:
                x0, y0, z0 = xc, yc, zc
            else:
                x1, y1, z1 = xc, yc, zc
        r0, r1 = math.hypot(x0, y0), math.hypot(x1, y1)
        cyl = max(r0, r1) + radius - self.r_min
        if cyl <= 0.0:
            return cyl
        k, rc, g = self.cone_slope, self.cone_offset, self.cone_gain
        cone = max(r0 - rc - k * z0, r1 - rc - k * z1) + radius * g
        return min(cyl, cone)


def sample_triangles(V: Array, T: NDArray[np.int_], spacing: float) -> Array:
    """Points (m, 3) on every triangle on a barycentric grid whose steps are at most ``spacing`` [m], the
    vertices ``V`` (n, 3) [m] first; ``T`` (t, 3) are the triangles' vertex indices."""
    A, B, C = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    edges = np.stack([np.linalg.norm(B - A, axis=1), np.linalg.norm(C - B, axis=1), np.linalg.norm(A - C, axis=1)])
    longest = np.max(edges, axis=0)
    n = np.maximum(1, np.ceil(longest / spacing).astype(int))
    out = [V]
    for k in np.unique(n):
        sel = n == k
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        u, v = i[keep] / k, j[keep] / k
        a, b, c = A[sel], B[sel], C[sel]
        pts = a[:, None] + u[None, :, None] * (b - a)[:, None] + v[None, :, None] * (c - a)[:, None]
        out.append(pts.reshape(-1, 3))
    return np.concatenate(out)


_WALL_CACHE: dict[str, WallProfile] = {}


def _wall_profile() -> WallProfile:
    if "w" not in _WALL_CACHE:
        mesh = coal.MeshLoader().load(str(wall_mesh_path()))
        tris = np.array([[mesh.tri_indices(i)[j] for j in range(3)] for i in range(mesh.num_tris)])
        _WALL_CACHE["w"] = WallProfile(np.asarray(mesh.vertices()), tris)
    return _WALL_CACHE["w"]
