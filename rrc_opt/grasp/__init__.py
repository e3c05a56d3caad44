"""Grasps: friction cones, force closure and wrench distribution.

- :mod:`.cones`: friction pyramids, grasp matrix, primitive wrenches;
- :mod:`.closure`: the force-closure test and the closure margin;
- :mod:`.distribution`: the minimum-norm contact forces for a wrench.
"""

from .closure import force_closure_margin, is_force_closure
from .cones import friction_cone_edges, grasp_matrix, primitive_wrenches
from .distribution import ForceResult, ForceStatus, WrenchDistributor

__all__ = [
    "friction_cone_edges",
    "grasp_matrix",
    "primitive_wrenches",
    "is_force_closure",
    "force_closure_margin",
    "WrenchDistributor",
    "ForceResult",
    "ForceStatus",
]
