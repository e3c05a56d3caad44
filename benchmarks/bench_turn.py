"""Benchmark of in-hand turning: a 60° turn of the cube in 0.5 s with a three-finger grasp, in MuJoCo.

Run:  .venv/bin/python benchmarks/bench_turn.py [--seeds 20] [--duration 0.5] [--angle 60]

For each seed the planner plans a level-4 goal at the arena's centre: the cube resting there, turned by
``angle`` about the vertical. The cube's symmetry lets a plan turn it the other way round (60° is -30°
modulo 90°), so only plans with three active fingers whose path turns the cube by at least 80 % of
``angle`` are kept. The path is retimed to ``duration`` seconds on the minimum-jerk law
(:meth:`~rrc_opt.traj.trajectory.Trajectory.retimed`) and carried out by the episode runner with the
default options: the approach, the grasp, the tracking with force control. Reported per kept plan: the
angle between the cube's orientation and the reference's at the end of the motion [deg], and 0.5 s
later; the position error at the end [mm]; whether the cube was held. The target is at most 5° at the end.

Results are printed and saved to benchmarks/results/bench_turn.json.
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import print_table, save
from scipy.spatial.transform import Rotation

from rrc_opt import CUBE, Pose, State
from rrc_opt.control import EpisodeOptions
from rrc_opt.control.runner import EpisodeRunner, _Executable
from rrc_opt.geometry import rotation_angle
from rrc_opt.model.mujoco_scene import build_scene
from rrc_opt.planning import PlanOptions
from rrc_opt.planning.loop import planner_for
from rrc_opt.task import Goal

TARGET_DEG = 5.0


def turn(seed: int, angle: float, duration: float) -> dict | None:
    """One turn (see the module docstring); None when the plan is not a three-finger turn by the angle."""
    scene = build_scene("cube")
    q0 = scene.joint_positions().copy()
    h = float(CUBE.half_size[2])
    start = Pose([0.0, 0.0, h], [0.0, 0.0, 0.0, 1.0])
    goal = Goal(Pose([0.0, 0.0, h], Rotation.from_euler("z", angle, degrees=True).as_quat()), 4, CUBE)
    state = State(q0, np.zeros(9), start, CUBE)
    planner = planner_for(CUBE)
    plan = planner.plan(state, goal, options=PlanOptions(seed=seed))
    if not plan.found or plan.trajectory is None or plan.grasp is None or plan.grasp.q is None:
        return None
    traj = plan.trajectory.retimed(duration)
    p_end, q_end = traj.object_pose(traj.duration)
    turned = float(np.degrees(rotation_angle(q_end, start.orientation)))
    if int(plan.grasp.active.sum()) < 3 or turned < 0.8 * abs(angle):
        return None
    scene.reset(state.q, state.dq, state.object_pose)
    options = EpisodeOptions(duration=10.0)
    runner = EpisodeRunner(scene, goal, options, planner)
    scene.set_pd_gains(options.control.kp, options.control.kd)  # as EpisodeRunner.run does
    ex = _Executable(plan, plan.grasp, plan.grasp.q, traj)
    runner.approach(ex)
    held = runner.track(ex)
    end = scene.object_pose()
    err_end = float(np.degrees(rotation_angle(end.orientation, q_end)))
    pos_end = float(np.linalg.norm(end.position - p_end)) * 1e3
    runner.hold(ex.end_q, 0.5, ex.grasp)
    err_later = float(np.degrees(rotation_angle(scene.object_pose().orientation, q_end)))
    return {"seed": seed, "turned_deg": turned, "held": bool(held), "error_end_deg": err_end,
            "error_after_0.5s_deg": err_later, "position_error_end_mm": pos_end,
            "planned_duration_s": float(plan.trajectory.duration)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--angle", type=float, default=60.0)
    a = ap.parse_args()
    rows = [r for r in (turn(s, a.angle, a.duration) for s in range(a.seeds)) if r is not None]
    print_table([(r["seed"], f"{r['turned_deg']:.1f}", r["held"], f"{r['error_end_deg']:.2f}",
                  f"{r['error_after_0.5s_deg']:.2f}", f"{r['position_error_end_mm']:.1f}",
                  f"{r['planned_duration_s']:.3f}") for r in rows],
                ("seed", "turn [deg]", "held", "error at end [deg]", "0.5 s later", "position [mm]",
                 "planned [s]"))
    errors = np.array([r["error_end_deg"] for r in rows])
    summary = {"turns": len(rows), "within_target": int(np.sum(errors <= TARGET_DEG)),
               "median_error_end_deg": float(np.median(errors)) if len(rows) else None,
               "max_error_end_deg": float(errors.max()) if len(rows) else None}
    print(f"\n{summary['turns']} three-finger turns of {a.angle:g}° in {a.duration:g} s; "
          f"{summary['within_target']} end within {TARGET_DEG:g}° of the reference"
          + (f" (median {summary['median_error_end_deg']:.2f}°, max {summary['max_error_end_deg']:.2f}°)"
             if len(rows) else ""))
    path = save("bench_turn", {"seeds": a.seeds, "duration_s": a.duration, "angle_deg": a.angle,
                               "target_deg": TARGET_DEG, "summary": summary, "turns": rows})
    print(f"saved {path}")


if __name__ == "__main__":
    main()
