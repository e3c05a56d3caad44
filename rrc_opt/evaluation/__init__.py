"""Evaluation: sweeps of seeded episodes (:mod:`.sweep`) over variants of the options (:mod:`.variants`),
their summaries (:mod:`.summary`), figures and videos.

Episode ``i`` of an (object, level) cell always gets the same problem (:mod:`.problems`).
"""

from .problems import OBJECT_IDS, episode_problem
from .summary import paired, summarise, summary_markdown, write_summary
from .sweep import ROW_FIELDS, WALL_FIELDS, EpisodeSpec, read_rows, row_key, run_episode, run_sweep, sweep_specs
from .variants import ABLATIONS, ROBUSTNESS, VARIANTS, apply_overrides, load_variants, parse_override

__all__ = ["episode_problem", "OBJECT_IDS", "EpisodeSpec", "sweep_specs", "run_episode", "run_sweep", "read_rows",
           "row_key", "ROW_FIELDS", "WALL_FIELDS", "summarise", "summary_markdown", "write_summary", "paired",
           "VARIANTS", "ABLATIONS", "ROBUSTNESS", "apply_overrides", "load_variants", "parse_override"]
