"""Grasps: friction cones, force closure and wrench distribution.

- :mod:`.cones`: friction pyramids, grasp matrix, primitive wrenches;
- :mod:`.closure`: the force-closure test and the closure margin;
- :mod:`.distribution`: the minimum-norm contact forces for a wrench;
- :mod:`.wrench_space`: every wrench a grasp's fingertips can apply, and the wrenches a motion needs.
"""

from .closure import force_closure_margin, is_force_closure
from .cones import friction_cone_edges, grasp_matrix, primitive_wrenches
from .distribution import ForceResult, ForceStatus, WrenchDistributor
from .wrench_space import GraspWrenchSpace, required_wrenches

__all__ = [
    "friction_cone_edges",
    "grasp_matrix",
    "primitive_wrenches",
    "is_force_closure",
    "force_closure_margin",
    "WrenchDistributor",
    "ForceResult",
    "ForceStatus",
    "GraspWrenchSpace",
    "required_wrenches",
]
