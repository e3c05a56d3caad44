"""Planning benchmark: the grasp-planning loop (grasps + RRT + shortcut) on seeded problems.

The loop runs in mode ``rrt_only`` with the timing stage off: the figures are
those of the grasp search, the RRT and the shortcutting (see
rrt_vs_optimised.py for the optimisation and TOPPRA stages).

For each planner variant (the RRT variants, and ``rrt_connect+roadmap``: RRT-Connect after the
object's roadmap, :mod:`rrc_opt.planning.roadmap`, loaded from its cache or built and cached first), level
(2, 3, 4) and object, runs N problems
(benchmarks/problems.py) with the default 1 s budget and prints and saves
(benchmarks/results/bench_planning.json) the success rate, the remaining cost,
median and p95 planning time, nodes and pose checks per plan, and the share of
plans that regrasp (the object set down on the way: ``PlanOptions.regrasp``; a
regrasp plan's time and cost cover both of its plans).

Usage: python benchmarks/bench_planning.py [N] [--no-roadmap]   (default N = 100)
"""

from __future__ import annotations

import sys
import time
from functools import partial

import numpy as np
from _timing import print_table, save
from problems import problems

from rrc_opt.planning import Planner, PlanOptions, roadmap_for
from rrc_opt.traj.rrt import PLANNERS, RRTOptions

ROADMAP = "rrt_connect+roadmap"


def _progress(obj: str, done: int, total: int) -> None:
    print(f"\r{obj} roadmap: grasp {done}/{total}", end="", flush=True)


def run(n: int, roadmap: bool = True) -> dict:
    results = {}
    rows = []
    for obj in ("cube", "cuboid"):
        planner = Planner(obj)
        built = None
        if roadmap:
            built = roadmap_for(planner, progress=partial(_progress, obj))
            print(f"\r{obj}: {built}")
        for variant in PLANNERS + ((ROADMAP,) if roadmap else ()):
            planner.use_roadmap(built if variant == ROADMAP else None)
            rrt = RRTOptions(planner="rrt_connect" if variant == ROADMAP else variant)
            # The cube's level 4 also from a start aligned by yaw only (no align-pitch): up to 180 deg tilts.
            cases = [(2, None), (3, None), (4, None)] + ([(4, False)] if obj == "cube" else [])
            for level, pitch in cases:
                recs = []
                for k, (state, goal) in enumerate(problems(obj, level, n, pitch_align=pitch)):
                    opts = PlanOptions(seed=k, rrt=rrt, mode="rrt_only", timing=None, clock="wall")
                    plan = planner.plan(state, goal, options=opts)
                    recs.append((plan.found, plan.cost, plan.stats.time_total, plan.stats.nodes,
                                 plan.stats.checks, plan.stats.grasps_tried, plan.follow_up is not None,
                                 plan.stats.roadmap_segments))
                found = np.array([r[0] for r in recs])
                cost = np.array([r[1] for r in recs])
                t = np.array([r[2] for r in recs]) * 1e3
                entry = {
                    "problems": n,
                    "success_rate": float(found.mean()),
                    "cost_median": float(np.median(cost)),
                    "cost_le_0.01": float(np.mean(cost <= 0.01)),
                    "time_ms_median": float(np.median(t)),
                    "time_ms_p95": float(np.percentile(t, 95)),
                    "time_ms_median_success": float(np.median(t[found])) if found.any() else None,
                    "nodes_median": float(np.median([r[3] for r in recs])),
                    "checks_median": float(np.median([r[4] for r in recs])),
                    "grasps_tried_mean": float(np.mean([r[5] for r in recs])),
                    "regrasp_rate": float(np.mean([r[6] for r in recs])),
                    "roadmap_rate": float(np.mean([r[7] > 0 for r in recs])),
                    "roadmap_segments_mean": float(np.mean([r[7] for r in recs])),
                }
                label = f"{level}" if pitch is None else f"{level} yaw only"
                results[f"{obj}/{variant}/level{label.replace(' ', '_')}"] = entry
                rows.append((obj, variant, label, f"{entry['success_rate']:.2f}", f"{entry['cost_median']:.4f}",
                             f"{entry['cost_le_0.01']:.2f}", f"{entry['time_ms_median']:.1f}",
                             f"{entry['time_ms_p95']:.1f}",
                             f"{entry['nodes_median']:.0f}", f"{entry['checks_median']:.0f}",
                             f"{entry['regrasp_rate']:.2f}", f"{entry['roadmap_rate']:.2f}"))
                print(*rows[-1], flush=True)
    print()
    print_table(rows, ("object", "planner", "level", "success", "cost med", "cost<=.01", "t med ms", "t p95 ms",
                       "nodes", "checks", "regrasp", "roadmap"))
    return results


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    n = int(args[0]) if args else 100
    t0 = time.perf_counter()
    res = run(n, roadmap="--no-roadmap" not in sys.argv)
    path = save("bench_planning", {"results": res, "budget_s": PlanOptions().budget,
                                   "wall_time_s": time.perf_counter() - t0,
                                   "targets": {"success_cube": 0.98, "success_cuboid": 0.95,
                                               "level4_median_ms": 50, "level4_p95_ms": 300}})
    print(f"saved {path}")


if __name__ == "__main__":
    main()
