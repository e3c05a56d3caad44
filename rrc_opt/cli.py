"""Command-line tool ``rrc-opt``.

``rrc-opt run`` builds the models and the MuJoCo scene, samples an initial
object pose and a goal (or reads the goal), and runs a full episode
(:func:`rrc_opt.plan_and_execute`): plan, grasp, track, hold, re-plan after a
drop, printing what happens as it happens, then the reward and the final cost.

``rrc-opt eval`` runs a sweep of episodes (objects x levels x episodes x variants) in a process pool or on
Ray and writes ``episodes.jsonl``, ``summary.md`` and ``summary.json`` (:mod:`rrc_opt.evaluation`);
``rrc-opt plot`` draws a sweep's figures; ``rrc-opt render`` writes a video of one episode.
``rrc-opt roadmap build`` builds an object's roadmap over object poses and caches it on disk
(:mod:`rrc_opt.planning.roadmap`); ``rrc-opt roadmap check`` says whether a cached one is usable.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import time

import numpy as np


def _run(args: argparse.Namespace) -> int:
    from . import Goal, State, TriFinger, evaluate_state, sample_goal, sample_initial_pose
    from .control.episode import EpisodeOptions, plan_and_execute
    from .model.collision import CollisionModel
    from .model.mujoco_scene import build_scene
    from .planning import PlanOptions, planner_for

    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    robot = TriFinger.load()
    collision = CollisionModel(robot, args.object)
    scene = build_scene(args.object)
    planner = planner_for(args.object)
    planner.prepare()
    t_load = time.perf_counter() - t0
    start = sample_initial_pose(args.object, rng)
    goal = Goal.from_json(args.goal, obj=args.object) if args.goal else sample_goal(args.level, args.object, rng)
    scene.reset(robot.default_q, object_pose=start)

    print("== rrc_opt: one episode on the MuJoCo simulation ==")
    print(scene.summary())
    print(f"collision model: {len(collision.pairs)} pairs, fingertip radius {collision.tip_radius * 1000:.1f} mm")
    print(f"models and optimisation problems built in {t_load:.2f} s")
    print(f"object: {scene.obj.name}, start {start}")
    print(f"goal (level {goal.level}): {goal.to_json()}")
    cost = evaluate_state(goal, start)
    print(f"initial cost per step: {cost:.4f} (held for the episode: reward {-cost * args.duration * 1000:.0f})")
    print(f"episode: {args.duration:g} s of simulated time at 1 kHz")

    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("  %(message)s"))
    log = logging.getLogger("rrc_opt.control.episode")
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        state = State(robot.default_q, np.zeros(9), start, scene.obj)
        options = EpisodeOptions(duration=args.duration, plan=PlanOptions(seed=args.seed))
        res = plan_and_execute(state, goal, options=options, platform=scene)
    finally:
        log.removeHandler(handler)
    print(f"result: reward {res.reward:.1f} over {res.steps} steps (mean cost {res.mean_cost:.4f}), "
          f"final cost {res.final_cost:.4f}, {len(res.plans)} plan(s), {res.drops} drop(s)")
    print(f"final pose {res.final_pose}")
    print("wall time [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in res.wall_time.items()))
    return 0


def _eval(args: argparse.Namespace) -> int:
    from .errors import InvalidInputError
    from .evaluation import (
        ABLATIONS,
        ROBUSTNESS,
        VARIANTS,
        load_variants,
        parse_override,
        run_sweep,
        sweep_specs,
        write_summary,
    )

    known = dict(VARIANTS)
    if args.variants_file:
        known.update(load_variants(args.variants_file))
    names = [v for v in args.variants.split(",") if v] if args.variants else ["default"]
    if names == ["ablations"]:
        names = list(ABLATIONS)
    elif names == ["robustness"]:
        names = list(ROBUSTNESS)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise InvalidInputError(f"unknown variant(s) {unknown}; known: {', '.join(known)} "
                                "(or 'ablations', 'robustness')")
    common = dict(parse_override(text) for text in args.set)
    if args.platform is not None:
        common["platform"] = args.platform
    variants = {n: {**known[n], **common} for n in names}
    objects = [o for o in args.objects.split(",") if o]
    try:
        levels = [int(v) for v in args.levels.split(",") if v]
    except ValueError as exc:
        raise InvalidInputError(f"levels must be a comma-separated list of 1-4, got {args.levels!r}") from exc
    specs = sweep_specs(objects, levels, args.episodes, variants, args.duration, args.base_seed, args.first,
                        args.starts)
    command = "rrc-opt " + " ".join(sys.argv[1:]) if args.command_text is None else args.command_text
    print(f"== rrc_opt: {len(specs)} episodes ({len(objects)} objects x {len(levels)} levels x "
          f"{args.episodes} episodes x {len(variants)} variants), {args.duration:g} s each, into {args.out}")
    from tqdm import tqdm

    bar = tqdm(total=len(specs), unit="episode", dynamic_ncols=True, disable=args.quiet)
    errors = 0

    def on_row(row: dict[str, object]) -> None:
        nonlocal errors
        errors += row["status"] != "ok"
        bar.update(1)
        bar.set_postfix(errors=errors)

    def stop(signum: int, frame: object) -> None:  # SIGTERM as Ctrl-C: the pool is shut down, rows kept
        raise KeyboardInterrupt

    interrupted = False
    previous = signal.signal(signal.SIGTERM, stop)
    try:
        rows = run_sweep(specs, args.out, jobs=args.jobs, backend=args.backend, ray_address=args.ray_address,
                         resume=args.resume, on_row=on_row)
    except KeyboardInterrupt:
        interrupted = True
        from .evaluation import read_rows

        rows = read_rows(f"{args.out}/episodes.jsonl")
    finally:
        signal.signal(signal.SIGTERM, previous)
        bar.close()
    write_summary(rows, args.out, command)
    with open(f"{args.out}/summary.md", encoding="utf-8") as f:
        print(f.read())
    if interrupted:
        print(f"interrupted: {len(rows)} episodes kept; run again with --resume to go on", file=sys.stderr)
        return 130
    return 0


PLOT_HELP = """Draw a sweep's figures from FOLDER/episodes.jsonl as PNG files in FOLDER (or --out DIR), each
name after --prefix:
  rewards.png     the reward per variant, box plots, one panel per (object, level) cell;
  cost.png        the per-step cost over simulated time (log scale, the 0.02 line) of the first --traces
                  episodes of one cell and variant (--object, --level, --variant; default: the first cell,
                  variant default), run again (episodes.jsonl holds no traces);
  trajectory.png  the first of them: the object's position (x, y, z) against the goal's, and its
                  orientation error, over time.
--traces 0 draws rewards.png alone."""

RENDER_HELP = """Run one episode and write a video of it, rendered offscreen by MuJoCo: MP4 (--format mp4, needs
imageio and imageio-ffmpeg) or GIF (--format gif, needs Pillow), or with --frame PATH one PNG of its last
state. The goal is drawn as a translucent green copy of the object. --camera cameras tiles three views placed
like the TriFinger platform's cameras side by side (approximately), --camera free shows one view of the arena;
--width and --height are the size of one view. OpenGL without a display: MUJOCO_GL=egl (the default; Debian
packages libegl1 libegl-mesa0 libgl1-mesa-dri) or MUJOCO_GL=osmesa (libosmesa6)."""


def _plot(args: argparse.Namespace) -> int:
    from .evaluation.plots import plot_sweep

    handler = logging.StreamHandler(sys.stderr)  # which episodes run again, and re-runs unlike their rows
    handler.setFormatter(logging.Formatter("  %(message)s"))
    log = logging.getLogger("rrc_opt.evaluation.plots")
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        paths = plot_sweep(args.folder, args.out, obj=args.object, level=args.level, variant=args.variant,
                           traces=args.traces, base_seed=args.base_seed, duration=args.duration, prefix=args.prefix)
    finally:
        log.removeHandler(handler)
    for path in paths:
        print(f"wrote {path}")
    return 0


def _render(args: argparse.Namespace) -> int:
    from .errors import InvalidInputError
    from .evaluation import VARIANTS, EpisodeSpec, load_variants, parse_override
    from .evaluation.render import render_episode, render_frame

    known = dict(VARIANTS)
    if args.variants_file:
        known.update(load_variants(args.variants_file))
    if args.variant not in known:
        raise InvalidInputError(f"unknown variant {args.variant!r}; known: {', '.join(known)}")
    overrides = {**known[args.variant], **dict(parse_override(text) for text in args.set)}
    spec = EpisodeSpec(args.object, args.level, args.seed, args.variant, tuple(sorted(overrides.items())),
                       args.duration, args.base_seed)
    spec.options()  # bad overrides and durations fail here, before anything runs
    if args.frame:
        rec = render_frame(spec, args.frame, width=args.width, height=args.height, camera=args.camera)
        print(f"wrote {args.frame}: t = {rec.times[-1]:.3f} s, {rec.result}")
        return 0
    out = args.out or f"episode.{args.format}"
    rec = render_episode(spec, out, fps=args.fps, width=args.width, height=args.height, camera=args.camera,
                         fmt=args.format)
    print(f"wrote {out}: {len(rec.times)} frames at {args.fps:g} fps, {rec.result}")
    return 0


def _roadmap(args: argparse.Namespace) -> int:
    from .errors import RoadmapError
    from .planning import Planner, RoadmapOptions, build_roadmap
    from .planning.roadmap import default_roadmap_path, load_cached

    planner = Planner(args.object)
    path = args.out or default_roadmap_path(planner.obj.name)
    options = RoadmapOptions(**({} if args.nodes is None else {"nodes": args.nodes}),
                             **({} if args.grasps_per_rest is None else {"grasps_per_rest": args.grasps_per_rest}))
    if args.action == "check":
        try:
            rm = load_cached(planner, path, options)
        except RoadmapError as exc:
            print(f"rrc-opt: {exc}", file=sys.stderr)
            return 1
        print(f"{path}: {rm}")
        return 0
    t0 = time.perf_counter()

    def progress(done: int, total: int) -> None:
        print(f"\r  grasp {done}/{total}, {time.perf_counter() - t0:.0f} s", end="", flush=True)

    print(f"building the {planner.obj.name}'s roadmap ({options})")
    rm = build_roadmap(planner, options, progress=progress)
    print()
    rm.save(path)
    print(f"wrote {path}: {rm} in {time.perf_counter() - t0:.0f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rrc-opt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="build the scene, sample a goal and run the main job")
    run.add_argument("--object", choices=["cube", "cuboid"], default="cube")
    run.add_argument("--level", type=int, choices=[1, 2, 3, 4], default=4)
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--goal", help="RRC goal JSON (a string or a file) instead of a sampled goal")
    run.add_argument("--duration", type=float, default=120.0, help="episode length [s] of simulated time")
    ev = sub.add_parser("eval", help="run a sweep of episodes and summarise it")
    ev.add_argument("--objects", default="cube,cuboid", help="comma-separated: cube, cuboid")
    ev.add_argument("--levels", default="1,2,3,4", help="comma-separated levels 1-4")
    ev.add_argument("--episodes", type=int, default=20, help="episodes per object, level and variant")
    ev.add_argument("--first", type=int, default=0, help="index of the first episode of each cell")
    ev.add_argument("--duration", type=float, default=120.0, help="episode length [s] of simulated time")
    ev.add_argument("--variants", default="", help="comma-separated variant names, 'ablations' or 'robustness'")
    ev.add_argument("--variants-file", help="a TOML or JSON file of named variants")
    ev.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                    help="an option override for every variant, e.g. plan.mode=rrt_only (repeatable)")
    ev.add_argument("--platform", choices=["mujoco", "pybullet"],
                    help="run every variant on this platform (the variant 'pybullet' runs on the organisers' "
                         "simulator beside the others)")
    ev.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    ev.add_argument("--backend", choices=["process", "ray"], default="process")
    ev.add_argument("--ray-address", help="join the Ray cluster at this address (default: a local Ray)")
    ev.add_argument("--out", default="results", help="output folder")
    ev.add_argument("--resume", action="store_true", help="skip the episodes already in OUT/episodes.jsonl")
    ev.add_argument("--base-seed", type=int, default=0, help="seed of the problem sequence")
    ev.add_argument("--starts", choices=["standard", "anywhere"], default="standard",
                    help="start distribution: the RRC's, or anywhere (against the wall, the cuboid on its end)")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.add_argument("--command-text", help=argparse.SUPPRESS)
    fmt = argparse.RawDescriptionHelpFormatter
    pl = sub.add_parser("plot", help="draw a sweep's figures (PNG)", description=PLOT_HELP, formatter_class=fmt)
    pl.add_argument("folder", help="a sweep's output folder (with episodes.jsonl)")
    pl.add_argument("--out", help="folder for the PNG files (default: FOLDER)")
    pl.add_argument("--prefix", default="", help="prefix of the file names")
    pl.add_argument("--object", choices=["cube", "cuboid"], help="the cell of the traced episodes: object")
    pl.add_argument("--level", type=int, choices=[1, 2, 3, 4], help="the cell of the traced episodes: level")
    pl.add_argument("--variant", help="the variant of the traced episodes (default: default)")
    pl.add_argument("--traces", type=int, default=3, help="episodes to run again for cost.png (0: none)")
    pl.add_argument("--duration", type=float, help="run them this long [s] (default: as long as in the sweep)")
    pl.add_argument("--base-seed", type=int, default=0, help="the sweep's seed of the problem sequence")
    rd = sub.add_parser("render", help="write a video (or a frame) of one episode", description=RENDER_HELP,
                        formatter_class=fmt)
    rd.add_argument("--object", choices=["cube", "cuboid"], default="cube")
    rd.add_argument("--level", type=int, choices=[1, 2, 3, 4], default=4)
    rd.add_argument("--seed", type=int, default=0, help="the episode's index in its cell (as in a sweep's rows)")
    rd.add_argument("--variant", default="default", help="a variant name (see eval)")
    rd.add_argument("--variants-file", help="a TOML or JSON file of named variants")
    rd.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                    help="an option override, e.g. plan.mode=rrt_only (repeatable)")
    rd.add_argument("--duration", type=float, default=30.0, help="episode length [s] of simulated time")
    rd.add_argument("--fps", type=float, default=30.0, help="frames per second of simulated time")
    rd.add_argument("--width", type=int, default=320, help="width of one view [px]")
    rd.add_argument("--height", type=int, default=240, help="height of one view [px]")
    rd.add_argument("--camera", choices=["cameras", "free"], default="cameras",
                    help="three platform-like views side by side, or one free view")
    rd.add_argument("--format", choices=["mp4", "gif"], default="mp4")
    rd.add_argument("--out", help="the video file (default: episode.mp4 or episode.gif)")
    rd.add_argument("--frame", metavar="PATH", help="write the last state as a PNG instead of a video")
    rd.add_argument("--base-seed", type=int, default=0, help="seed of the problem sequence")
    rm = sub.add_parser("roadmap", help="build or check an object's roadmap over object poses")
    rm.add_argument("action", choices=["build", "check"])
    rm.add_argument("--object", choices=["cube", "cuboid"], default="cube")
    rm.add_argument("--out", help="the roadmap file (default: $RRC_OPT_CACHE or ~/.cache/rrc_opt, "
                                  "roadmap-OBJECT-vN.npz)")
    rm.add_argument("--nodes", type=int, help="free nodes per grasp (default: RoadmapOptions.nodes)")
    rm.add_argument("--grasps-per-rest", type=int, help="grasps per rest orientation (default: RoadmapOptions)")
    args = parser.parse_args(argv)
    from .errors import RrcOptError

    try:
        return {"run": _run, "eval": _eval, "plot": _plot, "render": _render, "roadmap": _roadmap}[args.command](args)
    except RrcOptError as exc:
        print(f"rrc-opt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
