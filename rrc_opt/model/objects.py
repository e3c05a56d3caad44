"""Rigid box objects of the task: the cube and the cuboid.

All quantities are in the object frame: origin at the centre of the box, axes
along its edges. Lengths in metres, mass in kilograms.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, flag, instance, integer, number, positive
from ..errors import InvalidInputError

__all__ = ["ObjectSpec", "CUBE", "CUBOID", "get_object"]

Array = NDArray[np.float64]

# The six faces, in the order +x, -x, +y, -y, +z, -z.
_FACE_NORMALS: Array = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float
)


@dataclass(frozen=True)
class ObjectSpec:
    """A solid box of uniform density.

    Attributes:
        name: identifier used in goal files and error messages.
        size: (3,) full edge lengths along the object's x, y, z axes [m].
        mass: [kg].
        friction: Coulomb coefficient between fingertip and object (> 0).
        long_axis_cost: the level-4 cost compares only the object's y (long) axis
            with the goal's, so rotation about it is free (the RRC cuboid rule).
    """

    name: str
    size: Array
    mass: float
    friction: float = 0.5
    long_axis_cost: bool = False
    half_size: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InvalidInputError(f"name must be a non-empty string, got {self.name!r}")
        object.__setattr__(self, "long_axis_cost", flag(self.long_axis_cost, "long_axis_cost"))
        size = as_array(self.size, (3,), "size")
        if np.any(size <= 0):
            raise InvalidInputError(f"size must be > 0 on every axis, got {size.tolist()}")
        size.setflags(write=False)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "mass", positive(self.mass, "mass"))
        object.__setattr__(self, "friction", positive(self.friction, "friction"))
        half = size / 2.0
        half.setflags(write=False)
        object.__setattr__(self, "half_size", half)

    def __hash__(self) -> int:
        return hash((self.name, tuple(self.size), self.mass, self.friction, self.long_axis_cost))

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, ObjectSpec)
            and self.name == other.name
            and np.array_equal(self.size, other.size)
            and self.mass == other.mass
            and self.friction == other.friction
            and self.long_axis_cost == other.long_axis_cost
        )

    @property
    def inertia(self) -> Array:
        """(3, 3) rotational inertia about the centre [kg m^2]."""
        x, y, z = self.size
        out: Array = np.diag([y * y + z * z, x * x + z * z, x * x + y * y]) * (self.mass / 12.0)
        return out

    @property
    def face_normals(self) -> Array:
        """(6, 3) outward unit normals of the faces +x, -x, +y, -y, +z, -z."""
        out: Array = _FACE_NORMALS.copy()
        return out

    @property
    def face_centers(self) -> Array:
        """(6, 3) centres of the faces [m], in the order of :attr:`face_normals`."""
        out: Array = _FACE_NORMALS * self.half_size
        return out

    @property
    def corners(self) -> Array:
        """(8, 3) corner points [m]."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        out: Array = signs * self.half_size
        return out

    @property
    def min_height(self) -> float:
        """Lowest centre height when the object rests on its largest face [m]."""
        return float(np.min(self.half_size))

    def sample_surface(
        self, n: int, rng: np.random.Generator, margin: float = 0.0
    ) -> tuple[Array, Array, NDArray[np.intp]]:
        """Sample points uniformly on the faces, at least ``margin`` from every edge.

        Args:
            n: number of points.
            rng: the random generator to draw from.
            margin: distance to keep from the face edges [m]; must leave room on
                some face.

        Returns:
            (points (n, 3), outward normals (n, 3), face indices (n,)).
        """
        instance(rng, "rng", np.random.Generator)
        n = integer(n, "n")
        margin = number(margin, "margin [m]")
        axes = np.argmax(np.abs(_FACE_NORMALS), axis=1)
        tangents = [[a for a in range(3) if a != ax] for ax in axes]
        extents = np.array([[self.size[t] - 2 * margin for t in tang] for tang in tangents])
        if np.all(np.any(extents <= 0, axis=1)):
            raise InvalidInputError(
                f"margin {margin} leaves no room on any face of {self.name} (half sizes {self.half_size.tolist()})"
            )
        area = np.where(np.all(extents > 0, axis=1), extents[:, 0] * extents[:, 1], 0.0)
        faces = rng.choice(6, size=n, p=area / area.sum())
        return self.sample_on_faces(faces, rng, margin)

    def sample_on_faces(
        self, faces: ArrayLike, rng: np.random.Generator, margin: float = 0.0
    ) -> tuple[Array, Array, NDArray[np.intp]]:
        """One uniform point on each of the given faces (indices (n,) in the order +x, -x, +y, -y, +z, -z),
        at least ``margin`` [m] from the edges (points on a face with no room are at its centre).

        Returns:
            (points (n, 3), outward normals (n, 3), face indices (n,)).
        """
        f = np.asarray(faces, dtype=int)
        if f.ndim != 1 or np.any((f < 0) | (f > 5)):
            raise InvalidInputError(f"faces must be indices 0-5, got {f!r}")
        n = len(f)
        axes = np.argmax(np.abs(_FACE_NORMALS), axis=1)
        tangents = [[a for a in range(3) if a != ax] for ax in axes]
        extents = np.maximum(np.array([[self.size[t] - 2 * margin for t in tang] for tang in tangents]), 0.0)
        uv = rng.uniform(-0.5, 0.5, size=(n, 2)) * extents[f]
        points: Array = _FACE_NORMALS[f] * self.half_size
        for k in range(2):
            idx = np.array([tangents[i][k] for i in f], dtype=int)
            points[np.arange(n), idx] = uv[:, k]
        return points, _FACE_NORMALS[f].copy(), f

    def project_to_surface(self, points: ArrayLike) -> tuple[Array, Array]:
        """Project object-frame points onto the nearest face.

        Args:
            points: (k, 3) points in the object frame [m].

        Returns:
            (projected points (k, 3) on the surface, outward normals (k, 3)).
        """
        p = as_array(points, (-1, 3), "points")
        # Signed distance to each face plane, positive outside.
        d = p @ _FACE_NORMALS.T - np.repeat(self.half_size, 2)
        face = np.argmax(d, axis=1)
        normals = _FACE_NORMALS[face]
        axis = np.argmax(np.abs(normals), axis=1)
        proj = np.clip(p, -self.half_size, self.half_size)
        proj[np.arange(len(p)), axis] = normals[np.arange(len(p)), axis] * self.half_size[axis]
        return proj, normals.copy()


CUBE = ObjectSpec("cube", np.array([0.065, 0.065, 0.065]), 0.094)
"""The RRC 2020 cube: 6.5 cm edge, 94 g."""

CUBOID = ObjectSpec("cuboid", np.array([0.02, 0.08, 0.02]), 0.016, long_axis_cost=True)
"""The RRC 2020 cuboid: 2 x 8 x 2 cm, long axis along the object's y axis, 16 g."""

_OBJECTS = {"cube": CUBE, "cuboid": CUBOID}


def get_object(obj: ObjectSpec | str) -> ObjectSpec:
    """Return the :class:`ObjectSpec` for ``obj`` (a spec or one of the names ``"cube"``, ``"cuboid"``)."""
    if isinstance(obj, ObjectSpec):
        return obj
    if isinstance(obj, str) and obj in _OBJECTS:
        return _OBJECTS[obj]
    raise InvalidInputError(f"unknown object {obj!r}; valid objects are {sorted(_OBJECTS)} or an ObjectSpec")
