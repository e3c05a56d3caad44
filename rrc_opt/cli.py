"""Command-line tool ``rrc-opt``.

``rrc-opt run`` builds the models and the MuJoCo scene, samples an initial
object pose and a goal (or reads the goal), and runs a full episode
(:func:`rrc_opt.plan_and_execute`): plan, grasp, track, hold, re-plan after a
drop, printing what happens as it happens, then the reward and the final cost.
"""

from __future__ import annotations

import argparse
import logging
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
        res = plan_and_execute(state, goal, options=options, sim=scene)
    finally:
        log.removeHandler(handler)
    print(f"result: reward {res.reward:.1f} over {res.steps} steps (mean cost {res.mean_cost:.4f}), "
          f"final cost {res.final_cost:.4f}, {len(res.plans)} plan(s), {res.drops} drop(s)")
    print(f"final pose {res.final_pose}")
    print("wall time [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in res.wall_time.items()))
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
    args = parser.parse_args(argv)
    from .errors import RrcOptError

    try:
        return _run(args)
    except RrcOptError as exc:
        print(f"rrc-opt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
