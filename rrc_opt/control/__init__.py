"""Control: joint-space PD with fingertip forces, and the episode loop in MuJoCo."""

from .controller import ControlOptions, GraspController, ObjectReference
from .episode import EpisodeOptions, EpisodeResult, plan_and_execute

__all__ = [
    "ControlOptions", "GraspController", "ObjectReference", "EpisodeOptions", "EpisodeResult", "plan_and_execute",
]
