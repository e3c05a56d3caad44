"""Robot, object and scene models: Pinocchio kinematics, Coal collision, MuJoCo simulation."""

from .collision import CollisionModel
from .objects import CUBE, CUBOID, ObjectSpec, get_object
from .trifinger import IKResult, TriFinger

__all__ = ["TriFinger", "IKResult", "CollisionModel", "ObjectSpec", "CUBE", "CUBOID", "get_object"]
