"""Grasp benchmark: force-closure tests, wrench distribution and the grasp sampler.

Prints and saves benchmarks/results/bench_grasp.json: median µs per force-closure
test and per wrench-distribution solve (cold: a new QP each call; warm: reused
and warm-started, the wrench varying smoothly as in a 1 kHz control loop, and
also at random each call), and for the sampler, per object, the time to the first
feasible grasp for an object resting near the centre and the feasible grasps
per second. Medians over repeats. Targets: force closure <= 30 µs, wrench
distribution <= 30 µs warm, first feasible grasp <= 5 ms.
"""

from __future__ import annotations

import time

import numpy as np
from _timing import print_table, save, time_call

from rrc_opt import CUBE, CUBOID, Pose, TriFinger, sample_initial_pose
from rrc_opt.grasp import WrenchDistributor, force_closure_margin, is_force_closure
from rrc_opt.grasp.sampler import GraspSampler, heuristic_contacts


def force_figures() -> dict:
    rng = np.random.default_rng(0)
    sets = []
    for obj in (CUBE, CUBOID):
        for _ in range(100):
            p, n, _ = obj.sample_surface(3, rng, 0.003)
            sets.append((p, -n, obj.friction))
    it = {"i": 0}

    def nxt():
        it["i"] = (it["i"] + 1) % len(sets)
        return sets[it["i"]]

    out = {
        "force_closure_test": time_call(lambda: is_force_closure(*nxt()), 2000),
        "force_closure_margin": time_call(lambda: force_closure_margin(*nxt()), 1000),
    }
    # Wrench distribution on a closure grasp of the cube, contacts in the object frame: hold it against
    # gravity plus a push that varies like a 1 kHz control loop's (smooth), or at random each call.
    pts, inward = heuristic_contacts(CUBE)[0]
    t = np.arange(2000) * 1e-3
    smooth = np.stack([0.2 * np.sin(3 * t), 0.2 * np.cos(2 * t), CUBE.mass * 9.81 + 0.1 * np.sin(5 * t),
                       0.004 * np.sin(4 * t), 0.004 * np.cos(3 * t), 0.002 * np.sin(t)], axis=1)
    jumpy = [np.array([*rng.normal(0, 0.2, 3) + [0, 0, CUBE.mass * 9.81], *rng.normal(0, 0.005, 3)])
             for _ in range(200)]
    dist = WrenchDistributor(n_contacts=3, mu=CUBE.friction)
    k = {"i": 0}

    def run(seq, fresh=False):
        def call():
            k["i"] = (k["i"] + 1) % len(seq)
            d = WrenchDistributor(n_contacts=3, mu=CUBE.friction) if fresh else dist
            r = d.solve(pts, inward, seq[k["i"]])
            if not r.found:
                raise RuntimeError(f"wrench distribution failed: {r.status}")
        return call

    out["wrench_distribution_warm"] = time_call(run(smooth), 2000)
    out["wrench_distribution_warm_random_wrenches"] = time_call(run(jumpy), 2000)
    out["wrench_distribution_cold"] = time_call(run(jumpy, fresh=True), 300)
    return out


def sampler_figures(robot: TriFinger) -> dict:
    out = {}
    for obj in (CUBE, CUBOID):
        sampler = GraspSampler(robot, obj)
        rng = np.random.default_rng(1)
        firsts, rates = [], []
        for trial in range(30):
            pose = sample_initial_pose(obj, rng)
            pose = Pose(rng.uniform(-0.03, 0.03, 3) * [1, 1, 0] + [0, 0, pose.position[2]], pose.orientation)
            t0 = time.perf_counter()
            stream = sampler.sample(pose, robot.default_q, trial, budget=0.5)
            first = next(stream, None)
            if first is not None:
                firsts.append(time.perf_counter() - t0)
            n = 1 + sum(1 for _ in stream)
            rates.append(n / (time.perf_counter() - t0))
        out[obj.name] = {
            "first_grasp_ms_median": float(np.median(firsts) * 1e3) if firsts else None,
            "first_grasp_ms_p95": float(np.percentile(firsts, 95) * 1e3) if firsts else None,
            "poses_with_a_grasp": len(firsts) / 30,
            "feasible_grasps_per_s_median": float(np.median(rates)),
        }
    return out


def main() -> None:
    robot = TriFinger.load()
    forces = force_figures()
    samp = sampler_figures(robot)
    targeted = ("force_closure_test", "wrench_distribution_warm")
    rows = [(k, f"{v['median_us']:.1f} µs", "<= 30 µs" if k in targeted else "") for k, v in forces.items()]
    for name, v in samp.items():
        first = f"{v['first_grasp_ms_median']:.2f} ms (p95 {v['first_grasp_ms_p95']:.2f})"
        rows.append((f"{name}: first feasible grasp", first, "<= 5 ms"))
        rows.append((f"{name}: feasible grasps / s", f"{v['feasible_grasps_per_s_median']:.0f}", ""))
        rows.append((f"{name}: poses with a grasp", f"{v['poses_with_a_grasp']:.2f}", ""))
    print_table(rows, ("quantity", "median", "target"))
    print(f"saved {save('bench_grasp', {'forces': forces, 'sampler': samp})}")


if __name__ == "__main__":
    main()
