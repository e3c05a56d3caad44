"""Capsules that bound the finger links: the URDF's collision meshes and the capsule fitted to each.

A capsule is a segment swept by a ball. :func:`fit_capsule` takes the principal axis of a mesh's vertices
and the smallest radius about it, then the shortest segment whose capsule still holds every vertex;
:func:`link_meshes` reads the vertices of each finger link's collision mesh from the URDF (the three
fingers share their meshes). Lengths in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ..errors import ModelError
from .trifinger import TriFinger, package_dir, urdf_path

__all__ = ["Capsule", "fit_capsule", "link_meshes", "LINKS"]

Array = NDArray[np.float64]

LINKS = ("upper", "middle", "lower", "tip")
"""Finger links, base to tip."""


@dataclass(frozen=True)
class Capsule:
    """A capsule in a link frame: the segment ``a``-``b`` (3,) [m] swept by a ball of ``radius`` [m]."""

    a: Array
    b: Array
    radius: float

    def distance(self, points: Array) -> Array:
        """Signed distance (n,) [m] of (n, 3) points to the capsule surface (negative inside)."""
        ab = self.b - self.a
        L2 = float(ab @ ab)
        t = np.zeros(len(points)) if L2 == 0 else np.clip((points - self.a) @ ab / L2, 0.0, 1.0)
        out: Array = np.linalg.norm(points - (self.a + t[:, None] * ab), axis=1) - self.radius
        return out


def fit_capsule(vertices: ArrayLike) -> Capsule:
    """Smallest-radius capsule along the principal axis of (n, 3) ``vertices`` [m] that contains them all.

    The axis is the direction of largest variance, through the centre of the
    vertices' bounding rectangle across it; the radius is the largest distance of
    a vertex from that axis, and the segment is the shortest one whose capsule
    still covers every vertex.
    """
    V = np.asarray(vertices, dtype=float)
    c = V.mean(axis=0)
    _, _, Wt = np.linalg.svd(V - c, full_matrices=False)
    u, e1, e2 = Wt[0], Wt[1], Wt[2]
    P = (V - c) @ np.stack([e1, e2], axis=1)
    mid = (P.min(axis=0) + P.max(axis=0)) / 2.0
    centre = c + mid[0] * e1 + mid[1] * e2
    t = (V - centre) @ u
    d = np.linalg.norm((V - centre) - np.outer(t, u), axis=1)
    r = float(d.max())
    reach = np.sqrt(np.maximum(r * r - d * d, 0.0))
    lo, hi = float(np.max(t - reach)), float(np.min(t + reach))
    # The segment [ta, tb] must satisfy ta <= t + reach and tb >= t - reach for every vertex.
    ta, tb = hi, lo
    if ta > tb:
        ta = tb = (ta + tb) / 2.0
        r = float(np.max(np.linalg.norm(V - (centre + ta * u), axis=1)))
    return Capsule(centre + ta * u, centre + tb * u, r)


def link_meshes(robot: TriFinger) -> dict[str, Array]:
    """Vertices (n, 3) [m] of the URDF collision mesh of each link of finger 0, in the link's joint frame.

    Keys are :data:`LINKS`. The three fingers share their meshes.
    """
    return {k: v.copy() for k, v in _link_meshes(robot).items()}


_MESH_CACHE: dict[str, dict[str, Array]] = {}


def _link_meshes(robot: TriFinger) -> dict[str, Array]:
    # The meshes come from the one URDF: load them once per process.
    if "v" in _MESH_CACHE:
        return _MESH_CACHE["v"]
    gm = pin.buildGeomFromUrdf(
        robot.model, str(urdf_path()), pin.GeometryType.COLLISION, package_dirs=[str(package_dir().parent)]
    )
    out: dict[str, Array] = {}
    for go in gm.geometryObjects:
        for link in LINKS:
            if go.name.startswith(f"finger_{link}_link_0"):
                V = np.asarray(go.geometry.vertices(), dtype=float)
                M = go.placement  # mesh frame in the parent joint frame
                out[link] = V @ M.rotation.T + M.translation
    if set(out) != set(LINKS):
        raise ModelError(f"collision meshes missing for links {sorted(set(LINKS) - set(out))}")
    _MESH_CACHE["v"] = out
    return out
