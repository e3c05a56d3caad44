"""Control: joint-space PD with fingertip forces (:mod:`.controller`), and the episode loop in MuJoCo
(:mod:`.episode`: options in :mod:`.options`, the state machine in :mod:`.runner`)."""

from .controller import ControlOptions, GraspController, ObjectReference
from .episode import EpisodeResult, plan_and_execute
from .options import EpisodeOptions

__all__ = [
    "ControlOptions", "GraspController", "ObjectReference", "EpisodeOptions", "EpisodeResult", "plan_and_execute",
]
