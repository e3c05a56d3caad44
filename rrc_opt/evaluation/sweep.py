"""The sweep runner: objects x levels x episodes x variants, in a process pool or as Ray tasks.

Each finished episode is appended at once as one JSON line to ``OUT/episodes.jsonl`` (:data:`ROW_FIELDS`);
an episode that raises is recorded with its error and the sweep goes on; an interrupted sweep keeps what
finished, and ``resume=True`` skips the episodes already there. Episodes are deterministic (planning time
runs on the work clock, :mod:`rrc_opt.clock`), so the rows do not depend on the backend, the number of
jobs or the order, except for their wall times.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import logging
import multiprocessing
import os
import pathlib
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ..control.episode import plan_and_execute
from ..control.options import EpisodeOptions
from ..errors import InvalidInputError
from ..model.mujoco_scene import SceneOptions
from ..model.objects import get_object
from ..model.platform import Platform, make_platform
from ..planning import PlanOptions, planner_for
from ..task import evaluate_state
from .bounds import lower_bound
from .problems import OBJECT_IDS, STARTS, Starts, episode_problem
from .variants import apply_overrides

__all__ = ["EpisodeSpec", "ROW_FIELDS", "WALL_FIELDS", "Backend", "sweep_specs", "run_episode", "run_sweep",
           "read_rows", "row_key"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Backend = Literal["process", "ray"]
Row = dict[str, Any]

ROW_FIELDS = ("object", "level", "seed", "variant", "options", "duration", "reward", "final_cost", "initial_cost",
              "reach_time", "drops", "plans", "steps", "planning_time", "reward_bound", "wall_planning",
              "wall_simulation", "wall_total", "status", "error", "starts", "gave_up")
"""The fields of an episode's row. ``seed`` is the episode's index in its cell; ``options`` its variant's overrides;
``reach_time`` the first simulated time [s] at which the cost was at most 0.02 (null: never); ``planning_time``
the simulated time [s] charged for planning; ``reward_bound`` the reward no motion within the limits can beat
(:func:`~rrc_opt.evaluation.bounds.lower_bound`); ``wall_*`` wall times [s]; ``starts`` the start
distribution; ``gave_up`` whether the loop stopped trying before the end (its plans used up while the object was
away from the goal); ``status`` ``"ok"``, ``"loop_error"`` (the loop failed mid-episode and held still to the end:
the reward counts, ``error`` holds the exception) or ``"error"`` (the episode raised: no reward, ``error`` holds
the exception)."""
WALL_FIELDS = ("wall_planning", "wall_simulation", "wall_total")
"""The fields that depend on the machine (everything else depends only on the episode)."""


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode of a sweep.

    Attributes:
        obj: ``"cube"`` or ``"cuboid"``. level: 1-4. index: the episode's index in its cell (its seed).
        variant: the variant's name; overrides: its overrides as ``(path, value)`` pairs.
        duration: episode length [s] of simulated time. base_seed: the seed of the problem sequence.
        starts: the start distribution (:data:`~rrc_opt.evaluation.problems.STARTS`).
    """

    obj: str
    level: int
    index: int
    variant: str = "default"
    overrides: tuple[tuple[str, Any], ...] = ()
    duration: float = 120.0
    base_seed: int = 0
    starts: Starts = "standard"

    def options(self) -> EpisodeOptions:
        """The episode's options: the defaults with the plan seed set to the index, then the overrides."""
        base = EpisodeOptions(duration=self.duration, plan=PlanOptions(seed=self.index))
        return apply_overrides(base, dict(self.overrides))


def sweep_specs(objects: Sequence[str], levels: Sequence[int], episodes: int,
                variants: Mapping[str, Mapping[str, Any]], duration: float = 120.0, base_seed: int = 0,
                first: int = 0, starts: Starts = "standard") -> list[EpisodeSpec]:
    """Every episode of the sweep, checked: objects x levels x episode indices ``first .. first + episodes - 1``
    x variants (name -> overrides). Bad objects, levels, counts or overrides raise here, before any episode
    runs."""
    for o in objects:
        if o not in OBJECT_IDS:
            raise InvalidInputError(f"object must be one of {tuple(OBJECT_IDS)}, got {o!r}")
    for lv in levels:
        if isinstance(lv, bool) or lv not in (1, 2, 3, 4):
            raise InvalidInputError(f"level must be one of (1, 2, 3, 4), got {lv!r}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise InvalidInputError(f"episodes must be an integer >= 1, got {episodes!r}")
    if not variants:
        raise InvalidInputError("at least one variant is needed")
    if starts not in STARTS:
        raise InvalidInputError(f"starts must be one of {STARTS}, got {starts!r}")
    specs = [EpisodeSpec(o, int(lv), i, name, tuple(sorted(ov.items())), float(duration), base_seed, starts)
             for o in objects for lv in levels for name, ov in variants.items() for i in range(first, first + episodes)]
    for spec in {(s.variant, json.dumps(s.overrides, sort_keys=True)): s for s in specs}.values():
        spec.options()  # raises on a bad override
    return specs


def row_key(row: Mapping[str, Any]) -> tuple[Any, ...]:
    """What identifies an episode: object, level, seed, variant and its options, duration and starts."""
    return (row["object"], row["level"], row["seed"], row["variant"], json.dumps(row["options"], sort_keys=True),
            row.get("duration"), row.get("starts") or "standard")


def _spec_key(spec: EpisodeSpec) -> tuple[Any, ...]:
    return row_key({"object": spec.obj, "level": spec.level, "seed": spec.index, "variant": spec.variant,
                    "options": dict(spec.overrides), "duration": spec.duration, "starts": spec.starts})


_SCENES: dict[tuple[str, SceneOptions, str], Platform] = {}
"""The scenes of this process, per object and scene options (built once, reset per episode)."""


def platform_for(obj: str, options: EpisodeOptions) -> Platform:
    """The platform the episodes of ``obj`` with ``options`` run on in this process (built once per object,
    world options and platform, and reset by each episode)."""
    key = (obj, options.scene, options.platform)
    scene = _SCENES.get(key)
    if scene is None:
        scene = _SCENES[key] = (options.scene.build(obj) if options.platform == "mujoco"
                                else make_platform(options.platform, get_object(obj)))
    return scene


def run_episode(spec: EpisodeSpec) -> Row:
    """Run one episode and return its row (:data:`ROW_FIELDS`); never raises: an episode that fails is a
    row with ``status`` ``"error"``."""
    t0 = time.perf_counter()
    row: Row = {"object": spec.obj, "level": spec.level, "seed": spec.index, "variant": spec.variant,
                "options": dict(spec.overrides), "duration": spec.duration, "starts": spec.starts}
    try:
        state, goal = episode_problem(spec.obj, spec.level, spec.index, spec.base_seed, spec.starts)
        options = spec.options()
        scene = platform_for(spec.obj, options)
        res = plan_and_execute(state, goal, options=options, platform=scene)
        tips = planner_for(spec.obj).robot.fingertip_positions(state.q)
        bound = lower_bound(state, goal, tips, options.duration, timing=options.plan.timing)
        row.update(reward=res.reward, reward_bound=bound.reward, final_cost=res.final_cost,
                   initial_cost=evaluate_state(goal, state.object_pose), reach_time=res.reach_time, drops=res.drops,
                   plans=len(res.plans), steps=res.steps,
                   planning_time=res.planning_time, wall_planning=res.wall_time["planning"],
                   wall_simulation=res.wall_time["simulation"],
                   gave_up=res.gave_up_at is not None, status="ok" if res.status == "ok" else "loop_error",
                   error=None if res.status == "ok" else res.status.partition(": ")[2])
    except Exception as exc:  # the sweep records what went wrong and goes on
        logger.exception("episode %s failed", spec)
        row.update(reward=None, reward_bound=None, final_cost=None, initial_cost=None, reach_time=None, drops=None,
                   plans=None, steps=None, planning_time=None, wall_planning=None, wall_simulation=None, status="error",
                   error=f"{type(exc).__name__}: {exc}")
    row["wall_total"] = time.perf_counter() - t0
    return {k: row.get(k) for k in ROW_FIELDS}


def read_rows(path: str | pathlib.Path) -> list[Row]:
    """The rows of an ``episodes.jsonl`` (a torn last line, from a run that was killed, is skipped)."""
    p = pathlib.Path(path)
    if not p.is_file():
        return []
    rows = []
    for line in p.read_text(encoding="utf-8").splitlines():
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                logger.warning("skipping a malformed line of %s", p)
    return rows


def _single_thread_env() -> None:
    """One BLAS/OpenMP thread per worker (the episodes' linear algebra is small; threads only contend)."""
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")


def _pool(specs: list[EpisodeSpec], jobs: int) -> Iterator[Row]:
    _single_thread_env()
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that holds MuJoCo, CasADi and threads
    pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx)
    try:
        futures = [pool.submit(run_episode, s) for s in specs]
        for f in cf.as_completed(futures):
            yield f.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _ray(specs: list[EpisodeSpec], jobs: int, address: str | None) -> Iterator[Row]:
    try:
        import ray
    except ImportError as exc:
        raise InvalidInputError("the ray backend needs Ray: pip install 'rrc_opt[ray]'") from exc
    _single_thread_env()
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=1)(run_episode)
    pending = [task.remote(s) for s in specs]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


def run_sweep(specs: Iterable[EpisodeSpec], out: str | pathlib.Path, *, jobs: int | None = None,
              backend: Backend = "process", ray_address: str | None = None, resume: bool = False,
              on_row: Callable[[Row], None] | None = None) -> list[Row]:
    """Run the episodes of ``specs``, appending each row to ``out/episodes.jsonl`` as it finishes.

    Args:
        specs: the episodes (:func:`sweep_specs`).
        out: the output folder (created). Without ``resume`` its ``episodes.jsonl`` must not hold rows yet.
        jobs: worker processes (default: all cores); 1 runs the episodes in this process.
        backend: ``"process"`` (a local process pool) or ``"ray"`` (Ray tasks: a local Ray with ``jobs``
            CPUs, or the cluster at ``ray_address``).
        resume: skip the episodes whose rows are there already.
        on_row: called with each new row (e.g. to show progress).

    Returns:
        All rows of ``episodes.jsonl`` after the run (earlier ones included), in file order.

    An interrupt (Ctrl-C) stops the sweep; the rows of the finished episodes stay in the file.
    """
    if backend not in ("process", "ray"):
        raise InvalidInputError(f"backend must be 'process' or 'ray', got {backend!r}")
    n_jobs = (os.cpu_count() or 1) if jobs is None else jobs
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 1:
        raise InvalidInputError(f"jobs must be an integer >= 1, got {jobs!r}")
    folder = pathlib.Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "episodes.jsonl"
    done = {row_key(r) for r in read_rows(path)}
    if done and not resume:
        raise InvalidInputError(f"{path} already holds {len(done)} episodes: resume them or choose another folder")
    todo = [s for s in specs if _spec_key(s) not in done]
    logger.info("sweep: %d episodes to run (%d done already) on %s with %d job(s)", len(todo), len(done),
                backend, n_jobs)
    if not todo:
        return read_rows(path)
    if backend == "ray":
        rows = _ray(todo, n_jobs, ray_address)
    elif n_jobs == 1:
        rows = (run_episode(s) for s in todo)
    else:
        rows = _pool(todo, min(n_jobs, len(todo)))
    with path.open("a", encoding="utf-8") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
            f.flush()
            if on_row is not None:
                on_row(row)
    return read_rows(path)
