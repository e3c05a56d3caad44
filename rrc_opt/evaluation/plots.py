"""Figures of a sweep, drawn by matplotlib on its Agg canvas (no display) and written as PNG files:

- ``rewards.png``: the reward of every episode, one box per variant (the episodes as dots over it), one
  panel per (object, level) cell of ``episodes.jsonl`` (:func:`plot_rewards`);
- ``cost.png``: the per-step RRC cost over simulated time (log scale, the 0.02 line of
  :data:`~rrc_opt.control.runner.REACH_COST`, drops marked) of the first episodes of one cell and variant
  (:func:`plot_costs`);
- ``trajectory.png``: for the first of those episodes, the object's position (x, y, z) over time against the
  goal's, and its orientation error (the orientation part of the level-4 cost,
  :func:`~rrc_opt.task.orientation_error`; at levels 1-3 the cost ignores it) (:func:`plot_trajectory`).

``episodes.jsonl`` holds one row per episode, no traces: the episodes of ``cost.png`` and
``trajectory.png`` are run again from their rows (:func:`spec_of_row`, :func:`trace_episode`; episodes are
deterministic, so a re-run gives the row's reward when it runs as long and on the same base seed, which the
rows do not record). :func:`plot_sweep` makes all three.
"""

from __future__ import annotations

import logging
import math
import pathlib
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..control.episode import EpisodeResult, plan_and_execute
from ..control.runner import REACH_COST
from ..errors import InvalidInputError, MissingDependencyError
from ..task import orientation_error
from .problems import episode_problem
from .recording import Recording, record_episode
from .sweep import EpisodeSpec, read_rows

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["REWARDS_PNG", "COST_PNG", "TRAJECTORY_PNG", "plot_rewards", "trace_episode", "spec_of_row",
           "cell_specs", "plot_costs", "plot_trajectory", "plot_sweep"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Row = dict[str, Any]

REWARDS_PNG = "rewards.png"
COST_PNG = "cost.png"
TRAJECTORY_PNG = "trajectory.png"
COST_FLOOR = 1e-4
"""Costs below this are drawn at it (the cost axis is logarithmic)."""
TRACE_INTERVAL = 0.01
"""Interval [s] of simulated time at which the object's pose is kept for ``trajectory.png``."""


def _figure(rows: int, cols: int, width: float, height: float) -> tuple[Figure, Any]:
    """A figure on matplotlib's Agg canvas (no pyplot, no display) and its (rows, cols) array of axes."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise MissingDependencyError("plots need matplotlib: pip install 'matplotlib>=3.7'") from exc
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def _save(fig: Figure, path: str | pathlib.Path) -> pathlib.Path:
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=100)
    logger.debug("wrote %s", p)
    return p


def _variants(rows: Sequence[Row]) -> list[str]:
    """The variants of ``rows``: ``default`` first, then by name."""
    return sorted({r["variant"] for r in rows}, key=lambda v: (v != "default", v))


def _cells(rows: Sequence[Row]) -> list[tuple[str, int]]:
    return sorted({(r["object"], int(r["level"])) for r in rows})


def plot_rewards(rows: Sequence[Row], path: str | pathlib.Path) -> pathlib.Path:
    """``rewards.png``: per (object, level) cell a panel of the rewards of its episodes without error, one box
    per variant (median, quartiles, whiskers to 1.5 IQR) with the episodes as dots; a variant's label counts
    its episodes and errors. Returns the path."""
    if not rows:
        raise InvalidInputError("no rows to plot: the sweep folder's episodes.jsonl is empty or missing")
    objects = sorted({r["object"] for r in rows})
    levels = sorted({int(r["level"]) for r in rows})
    variants = _variants(rows)
    fig, axes = _figure(len(objects), len(levels), 1.2 + max(2.6, 0.75 * len(variants)) * len(levels),
                        0.6 + 2.9 * len(objects))
    present = set(_cells(rows))
    for i, obj in enumerate(objects):
        for j, level in enumerate(levels):
            ax = axes[i, j]
            if (obj, level) not in present:
                ax.set_axis_off()
                continue
            cell = [r for r in rows if r["object"] == obj and int(r["level"]) == level]
            labels = []
            for k, v in enumerate(variants):
                mine = [r for r in cell if r["variant"] == v]
                rewards = np.array([r["reward"] for r in mine if r["reward"] is not None], dtype=float)
                errors = len(mine) - len(rewards)
                labels.append(f"{v}\n{len(rewards)} ep." + (f", {errors} err." if errors else ""))
                if len(rewards):
                    ax.boxplot(rewards, positions=[k], widths=0.6, showfliers=False,
                               medianprops={"color": "C1"})
                    ax.plot(k + np.linspace(-0.15, 0.15, len(rewards)) if len(rewards) > 1 else [k], rewards,
                            "o", ms=3, color="C0", alpha=0.6)
            ax.set_xticks(range(len(variants)), labels, fontsize=7)
            ax.set_xlim(-0.6, len(variants) - 0.4)
            ax.set_title(f"{obj}, level {level}", fontsize=9)
            ax.tick_params(axis="y", labelsize=7)
            if j == 0:
                ax.set_ylabel("reward", fontsize=8)
    fig.suptitle("episode rewards per variant (higher is better)", fontsize=10)
    return _save(fig, path)


def spec_of_row(row: Mapping[str, Any], base_seed: int = 0, duration: float | None = None) -> EpisodeSpec:
    """The :class:`~rrc_opt.evaluation.EpisodeSpec` of a row of ``episodes.jsonl``: its object, level, seed,
    variant and overrides (``options``), its start distribution, its duration unless ``duration`` [s] is given,
    and ``base_seed`` (rows do not record it)."""
    try:
        overrides = tuple(sorted(dict(row["options"] or {}).items()))
        return EpisodeSpec(str(row["object"]), int(row["level"]), int(row["seed"]), str(row["variant"]), overrides,
                           float(row["duration"] if duration is None else duration), int(base_seed),
                           row.get("starts") or "standard")
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInputError(f"not a row of episodes.jsonl: {dict(row)!r} ({exc})") from exc


def trace_episode(spec: EpisodeSpec) -> EpisodeResult:
    """Run the episode ``spec`` as the sweep runs it and return its whole result (the cost trace, every
    10 ms, and the events included)."""
    state, goal = episode_problem(spec.obj, spec.level, spec.index, spec.base_seed, spec.starts)
    options = spec.options()
    return plan_and_execute(state, goal, options=options, platform=options.scene.build(spec.obj))


def cell_specs(rows: Sequence[Row], obj: str | None = None, level: int | None = None, variant: str | None = None,
               n: int = 3, base_seed: int = 0, duration: float | None = None) -> list[tuple[EpisodeSpec, Row]]:
    """The ``n`` first episodes (lowest seeds, without error) of a cell and variant of ``rows``, as specs to
    re-run (:func:`spec_of_row`) with their rows. Defaults: the first (object, level) cell in sorted order,
    the variant ``default`` if it ran there (else the first by name)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InvalidInputError(f"the number of episodes to trace must be an integer >= 1, got {n!r}")
    cells = [c for c in _cells(rows) if (obj is None or c[0] == obj) and (level is None or c[1] == level)]
    if not cells:
        raise InvalidInputError(f"no episodes of object {obj!r} at level {level!r}; the rows hold {_cells(rows)}")
    o, lv = cells[0]
    cell = [r for r in rows if r["object"] == o and int(r["level"]) == lv]
    names = _variants(cell)
    v = variant if variant is not None else names[0]
    chosen = sorted((r for r in cell if r["variant"] == v and r["reward"] is not None), key=lambda r: int(r["seed"]))
    if not chosen:
        raise InvalidInputError(f"no episodes without error of variant {v!r} in ({o}, level {lv}); "
                                f"variants there: {names}")
    return [(spec_of_row(r, base_seed, duration), r) for r in chosen[:n]]


def plot_costs(traces: Sequence[tuple[EpisodeSpec, EpisodeResult]], path: str | pathlib.Path) -> pathlib.Path:
    """``cost.png``: the per-step cost over simulated time of each traced episode (log scale; costs below
    :data:`COST_FLOOR` drawn at it), the 0.02 line, and an x where the object was dropped."""
    if not traces:
        raise InvalidInputError("no traced episodes to plot")
    fig, axes = _figure(1, 1, 7.0, 3.6)
    ax = axes[0, 0]
    for k, (spec, res) in enumerate(traces):
        t, c = res.cost_trace[:, 0], np.maximum(res.cost_trace[:, 1], COST_FLOOR)
        ax.plot(t, c, lw=1.0, color=f"C{k % 10}", label=f"episode {spec.index}: reward {res.reward:.0f}")
        drops = [e for e, text in res.events if text.startswith("object dropped")]
        if drops and len(t):
            ax.plot(drops, np.interp(drops, t, c), "x", color=f"C{k % 10}", ms=6)
    ax.axhline(REACH_COST, color="k", ls="--", lw=0.8, label=f"{REACH_COST:g} (at the goal)")
    ax.set_yscale("log")
    ax.set_xlabel("simulated time [s]")
    ax.set_ylabel("per-step cost")
    spec = traces[0][0]
    ax.set_title(f"{spec.obj}, level {spec.level}, variant {spec.variant} (x: drop)", fontsize=9)
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_trajectory(recording: Recording, path: str | pathlib.Path) -> pathlib.Path:
    """``trajectory.png``: the object's position (x, y, z) over time (solid) against the goal's (dashed),
    and its orientation error against the goal (angle / pi, degrees on the right axis)."""
    t, pos, quats, goal = recording.times, recording.object_positions, recording.object_orientations, recording.goal
    fig, axes = _figure(2, 1, 7.0, 5.0)
    top, bottom = axes[0, 0], axes[1, 0]
    for k, name in enumerate("xyz"):
        top.plot(t, pos[:, k], color=f"C{k}", lw=1.0, label=name)
        top.axhline(float(goal.pose.position[k]), color=f"C{k}", ls="--", lw=0.8)
    top.set_ylabel("object position [m]")
    top.legend(fontsize=7, ncol=3, title="solid: object, dashed: goal", title_fontsize=7)
    s = recording.spec
    top.set_title(f"{s.obj}, level {s.level}, episode {s.index}, variant {s.variant}: "
                  f"reward {recording.result.reward:.0f}", fontsize=9)
    err = np.array([orientation_error(goal, q) for q in quats])
    bottom.plot(t, err, color="C3", lw=1.0)
    bottom.set_ylim(0.0, 1.0)
    bottom.set_ylabel("orientation error (angle / π)")
    bottom.secondary_yaxis("right", functions=(lambda e: e * 180.0, lambda d: d / 180.0)).set_ylabel("[deg]")
    bottom.set_xlabel("simulated time [s]")
    if goal.level < 4:
        bottom.set_title("not part of the cost below level 4", fontsize=8)
    top.sharex(bottom)
    return _save(fig, path)


def plot_sweep(folder: str | pathlib.Path, out: str | pathlib.Path | None = None, *, obj: str | None = None,
               level: int | None = None, variant: str | None = None, traces: int = 3, base_seed: int = 0,
               duration: float | None = None, prefix: str = "") -> list[pathlib.Path]:
    """Draw a sweep's figures from ``folder/episodes.jsonl`` into ``out`` (default: ``folder``), named
    ``prefix`` + ``rewards.png``, ``cost.png``, ``trajectory.png`` (see the module docstring).

    Args:
        obj, level, variant: the cell and variant whose first ``traces`` episodes are run again for
            ``cost.png`` and ``trajectory.png`` (defaults: :func:`cell_specs`); ``traces`` 0 draws only
            ``rewards.png``.
        base_seed: the sweep's base seed (rows do not record it). duration: re-run the episodes this long [s]
            (default: as long as they ran).

    Returns:
        The paths written.
    """
    if isinstance(traces, bool) or not isinstance(traces, int) or traces < 0:
        raise InvalidInputError(f"traces must be an integer >= 0, got {traces!r}")
    rows = read_rows(pathlib.Path(folder) / "episodes.jsonl")
    if not rows:
        raise InvalidInputError(f"{folder} holds no episodes (no {pathlib.Path(folder) / 'episodes.jsonl'})")
    dest = pathlib.Path(folder if out is None else out)
    written = [plot_rewards(rows, dest / f"{prefix}{REWARDS_PNG}")]
    if traces == 0:
        return written
    runs: list[tuple[EpisodeSpec, EpisodeResult]] = []
    recording: Recording | None = None
    for k, (spec, row) in enumerate(cell_specs(rows, obj, level, variant, traces, base_seed, duration)):
        logger.info("running episode %d of %s, level %d, variant %s again (%g s)", spec.index, spec.obj,
                    spec.level, spec.variant, spec.duration)
        if k == 0:
            recording = record_episode(spec, TRACE_INTERVAL)
            result = recording.result
        else:
            result = trace_episode(spec)
        if math.isclose(spec.duration, float(row["duration"])) and not math.isclose(
                result.reward, float(row["reward"]), rel_tol=1e-9, abs_tol=1e-6):
            logger.warning("the re-run of episode %d gave the reward %.3f, its row %.3f (another base seed, or "
                           "another version of the code?)", spec.index, result.reward, float(row["reward"]))
        runs.append((spec, result))
    written.append(plot_costs(runs, dest / f"{prefix}{COST_PNG}"))
    if recording is not None:
        written.append(plot_trajectory(recording, dest / f"{prefix}{TRAJECTORY_PNG}"))
    return written
