"""Model benchmark: FK, Jacobians, IK, collision checks, the grasp sampler and MuJoCo stepping.

Prints a table and saves benchmarks/results/bench_model.json. Each figure is the
median over 7 repeats. Targets: fingertip FK <= 5 µs, IK <= 30 µs per finger,
full collision check <= 20 µs, MuJoCo >= 20 000 steps/s. The sampler figures are
the time of a fixed amount of work (every grasp of the heuristic batch and four
random batches, seed 0, no time limit), with and without a goal pose.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from _timing import print_table, save, time_call

from rrc_opt import Pose, TriFinger
from rrc_opt.grasp.sampler import GraspOptions, GraspSampler
from rrc_opt.model.collision import CollisionModel
from rrc_opt.model.mujoco_scene import build_scene

TARGETS = {"fk": 5.0, "ik_finger": 30.0, "collision_full": 20.0}


def mujoco_rate(scene, robot, moving: bool, steps: int = 20_000, repeats: int = 5) -> float:
    """Median steps per second [1/s], physics plus the PD + gravity controller when ``moving``."""
    rates = []
    kp, kd = 2.0, 0.05
    for _ in range(repeats):
        scene.reset(robot.default_q, object_pose=Pose([0.0, 0.0, 0.0325]))
        t0 = time.perf_counter()
        for k in range(steps):
            if moving:
                t = k * 1e-3
                q_des = robot.default_q + 0.3 * np.sin(2 * np.pi * 0.5 * t + np.arange(9))
                q, dq = scene.joint_positions(), scene.joint_velocities()
                scene.set_torques(kp * (q_des - q) - kd * dq + scene.gravity_torques())
            scene.step()
        rates.append(steps / (time.perf_counter() - t0))
    return float(np.median(rates))


def sampler_figures(robot: TriFinger, cm: CollisionModel) -> dict:
    """Time [µs] to draw every grasp of five batches (heuristic + four random), cube and cuboid."""
    out = {}
    options = GraspOptions(max_batches=4)
    for name, start, goal in (
        ("cube", Pose([0.03, -0.02, 0.0325]), Pose([-0.02, 0.05, 0.06], [0.0, 0.3826834, 0.0, 0.9238795])),
        ("cuboid", Pose([0.03, -0.02, 0.01]), Pose([-0.02, 0.05, 0.05], [0.3826834, 0.0, 0.0, 0.9238795])),
    ):
        sampler = GraspSampler(robot, name, options, collision=cm if name == "cube" else None)
        out[f"sampler_{name}_5_batches"] = time_call(draw_all(sampler, start, robot.default_q, None), 3)
        out[f"sampler_{name}_5_batches_with_goal"] = time_call(draw_all(sampler, start, robot.default_q, goal), 3)
    return out


def draw_all(sampler: GraspSampler, start: Pose, q0: np.ndarray, goal: Pose | None) -> Callable[[], int]:
    """A call that draws every grasp of ``sampler`` at ``start`` (towards ``goal``), seed 0, no time limit."""
    return lambda: sum(1 for _ in sampler.sample(start, q0, 0, budget=600.0, goal_pose=goal))


def per_item(timing: dict, n: int) -> dict:
    """The times [µs] of a call over ``n`` items, per item."""
    return {k: (v / n if k.endswith("us") else v) for k, v in timing.items()}


def main() -> None:
    robot = TriFinger.load()
    cm = CollisionModel(robot, "cube")
    rng = np.random.default_rng(0)
    Q = rng.uniform(robot.lower, robot.upper, size=(1000, 9))
    P = robot.fingertip_positions_batch(Q)
    free = [q for q in Q if not cm.in_collision(q, Pose([0, 0, 0.0325]))]
    pose = Pose([0.0, 0.0, 0.0325])
    it = {"i": 0}

    def nxt():
        it["i"] = (it["i"] + 1) % len(Q)
        return it["i"]

    res = {}
    res["fk"] = time_call(lambda: robot.fingertip_positions(Q[nxt()]), 5000)
    res["fk_batch_1000_per_config"] = time_call(lambda: robot.fingertip_positions_batch(Q), 20)
    res["fk_batch_1000_per_config"] = per_item(res["fk_batch_1000_per_config"], 1000)
    res["jacobians"] = time_call(lambda: robot.fingertip_jacobians(Q[nxt()]), 5000)
    res["gravity"] = time_call(lambda: robot.gravity_torques(Q[nxt()]), 5000)

    def ik():
        i = nxt()
        robot.ik_finger(i % 3, P[i, i % 3], seed=Q[(i + 1) % len(Q), 3 * (i % 3) : 3 * (i % 3) + 3])

    res["ik_finger"] = time_call(ik, 5000)
    seeds = np.roll(Q[:, :3], 1, axis=0)
    res["ik_batch_1000_per_target"] = time_call(lambda: robot.ik_finger_batch(0, P[:, 0], seeds), 20)
    res["ik_batch_1000_per_target"] = per_item(res["ik_batch_1000_per_target"], 1000)
    fi = {"i": 0}

    def coll_free():
        fi["i"] = (fi["i"] + 1) % len(free)
        cm.in_collision(free[fi["i"]], pose)

    # A full check: every pair evaluated (a collision-free configuration cannot stop early).
    res["collision_full"] = time_call(coll_free, 3000)
    res["collision_random_q"] = time_call(lambda: cm.in_collision(Q[nxt()], pose), 3000)
    res["min_distance"] = time_call(lambda: cm.min_distance(free[nxt() % len(free)], pose), 1000)
    res.update(sampler_figures(robot, cm))
    scene = build_scene("cube")
    res["mujoco_steps_per_s_rest"] = mujoco_rate(scene, robot, moving=False)
    res["mujoco_steps_per_s_pd"] = mujoco_rate(scene, robot, moving=True)

    rows = []
    for k, v in res.items():
        if isinstance(v, dict):
            tgt = TARGETS.get(k)
            verdict = ("ok" if v["median_us"] <= tgt else "MISS") if tgt else ""
            rows.append((k, f"{v['median_us']:.2f} µs", f"<= {tgt} µs" if tgt else "", verdict))
        else:
            rows.append((k, f"{v:,.0f} steps/s", ">= 20,000 steps/s", "ok" if v >= 20_000 else "MISS"))
    print_table(rows, ("quantity", "median", "target", ""))
    print(f"collision-free share of the random configurations: {len(free) / len(Q):.2f}")
    path = save("bench_model", {"results": res, "targets_us": TARGETS})
    print(f"saved {path}")


if __name__ == "__main__":
    main()
