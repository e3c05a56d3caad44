"""Exceptions raised by rrc_opt.

Every error raised for bad input derives from :class:`RrcOptError` and from the
matching built-in (``ValueError``), so callers can catch either.
"""

from __future__ import annotations

__all__ = ["RrcOptError", "InvalidInputError", "ModelError", "MissingDependencyError", "RoadmapError"]


class RrcOptError(Exception):
    """Base class of all rrc_opt errors."""


class InvalidInputError(RrcOptError, ValueError):
    """An argument has the wrong shape, a non-finite value or lies outside its valid range.

    The message names the argument, the bad value and the valid range.
    """


class ModelError(RrcOptError, RuntimeError):
    """The robot description could not be loaded or does not have the expected structure."""


class MissingDependencyError(RrcOptError, RuntimeError):
    """Something optional cannot be done here: a system library (OpenGL for rendering) or an optional Python
    package (matplotlib, imageio, Pillow, Ray) is missing. The message names what to install."""


class RoadmapError(RrcOptError, ValueError):
    """A roadmap file is refused: missing, unreadable, of another format version, built from other models or
    options, or inconsistent. The message names the file and the reason."""
