"""Command-line tool ``rrc-opt``.

``rrc-opt run`` builds the models and the MuJoCo scene, samples an initial
object pose and a goal, prints the scene and the initial cost, and plans a
grasp and a timed trajectory to the goal from the object aligned on the floor.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _run(args: argparse.Namespace) -> int:
    from . import Goal, TriFinger, evaluate_state, sample_goal, sample_initial_pose
    from .model.collision import CollisionModel
    from .model.mujoco_scene import build_scene

    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    robot = TriFinger.load()
    collision = CollisionModel(robot, args.object)
    scene = build_scene(args.object)
    t_load = time.perf_counter() - t0
    start = sample_initial_pose(args.object, rng)
    goal = Goal.from_json(args.goal, obj=args.object) if args.goal else sample_goal(args.level, args.object, rng)
    scene.reset(robot.default_q, object_pose=start)

    print("== rrc_opt scene ==")
    print(scene.summary())
    print(f"Pinocchio model: nq = {robot.model.nq}, {robot.model.nframes} frames, fingertip frames "
          f"{[robot.model.frames[i].name for i in robot.tip_frame_ids]}")
    print(f"collision model: {len(collision.pairs)} pairs, capsule radii "
          + ", ".join(f"{k} {c.radius * 1000:.1f} mm" for k, c in collision.capsules.items())
          + f", fingertip radius {collision.tip_radius * 1000:.1f} mm")
    print(f"models built in {t_load:.2f} s")
    print(f"object: {scene.obj.name}, start {start}")
    print(f"goal (level {goal.level}): {goal.to_json()}")
    q = scene.joint_positions()
    print(f"fingertips (MuJoCo vs Pinocchio): max difference "
          f"{np.abs(scene.fingertip_positions() - robot.fingertip_positions(q)).max():.2e} m")
    print(f"default configuration in collision: {collision.in_collision(q, start)}")
    cost = evaluate_state(goal, scene.object_pose())
    print(f"initial cost per step: {cost:.4f}  (an episode of {120_000} steps held here scores {-cost * 120_000:.0f})")

    # Planning from the object centred and aligned with the goal on the floor (what the
    # move-to-centre and align primitives produce).
    from . import Pose, State
    from .planning import PlanOptions, Planner
    from .task import resting_orientation

    planner = Planner(args.object, robot)
    t0 = time.perf_counter()
    planner.prepare()
    print(f"trajectory-optimisation problems built in {time.perf_counter() - t0:.2f} s")
    face = None if not scene.obj.long_axis_cost else start.orientation
    aligned = Pose([0.0, 0.0, scene.obj.min_height], resting_orientation(goal.pose.orientation, scene.obj, face))
    state = State(robot.default_q, np.zeros(9), aligned, scene.obj)
    print(f"aligned start: {aligned}, cost {evaluate_state(goal, aligned):.4f}")
    plan = planner.plan(state, goal, options=PlanOptions(seed=args.seed))
    st = plan.stats
    print(f"plan: {plan.status} by {plan.produced_by or '-'}; {st['grasps_tried']} grasp(s) tried, "
          f"{len(plan.positions)} waypoints, remaining cost {plan.cost:.4f} (goal region {plan.tolerance:.4f})")
    print("stage times [ms]: " + ", ".join(f"{k[5:]} {v * 1e3:.1f}" for k, v in st.items() if k.startswith("time_")))
    if plan.grasp is not None:
        print(f"grasp: {plan.grasp}")
    if plan.trajectory is not None:
        print(f"trajectory: {plan.trajectory.duration:.3f} s (TOPPRA)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rrc-opt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="build the scene, sample a goal and run the main job")
    run.add_argument("--object", choices=["cube", "cuboid"], default="cube")
    run.add_argument("--level", type=int, choices=[1, 2, 3, 4], default=4)
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--goal", help="RRC goal JSON (a string or a file) instead of a sampled goal")
    args = parser.parse_args(argv)
    from .errors import RrcOptError

    try:
        return _run(args)
    except RrcOptError as exc:
        print(f"rrc-opt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
