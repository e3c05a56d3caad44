"""Control: joint-space PD with fingertip forces, and the episode loop in MuJoCo."""

from .controller import ControlOptions, GraspController
from .episode import EpisodeOptions, EpisodeResult, plan_and_execute

__all__ = ["ControlOptions", "GraspController", "EpisodeOptions", "EpisodeResult", "plan_and_execute"]
