"""Calibration of the planning work clock: the modelled time of a plan against its measured wall time.

Plans the benchmark problems (benchmarks/problems.py: levels 2-4, both objects, the episodes' starts from
anywhere on the floor as well, modes opt_first and rrt_only) on the wall clock, which counts the units of
work as the work clock charges them, and

1. fits the cost per unit of work by non-negative least squares on the plans' wall times (building
   optimisation problems excluded), with ``--fit``;
2. prints, for the costs in use (rrc_opt.clock.WORK_COSTS, or the fitted ones), the modelled time against
   the wall time per row: medians and the median of the per-plan ratio. The target: the medians agree
   within 25 %.

Saved to benchmarks/results/calibrate_work.json. Run it on a quiet machine of the kind the costs are for.

Usage: python benchmarks/calibrate_work.py [N] [--fit]   (N problems per row, default 30)
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np
from _timing import print_table, save
from problems import problems
from scipy.optimize import nnls

from rrc_opt.clock import WORK_COSTS, WorkCosts
from rrc_opt.evaluation import episode_problem
from rrc_opt.planning import Planner, PlanOptions

KINDS = [f.name for f in dataclasses.fields(WorkCosts)]


def collect(n: int) -> list[dict]:
    recs = []
    for obj in ("cube", "cuboid"):
        planner = Planner(obj)
        for mode in ("opt_first", "rrt_only"):
            planner.prepare(PlanOptions(clock="wall", mode=mode))
            for level in (2, 3, 4):
                cases = [(f"aligned l{level}", s, g) for s, g in problems(obj, level, n)]
                cases += [(f"floor l{level}", *episode_problem(obj, level, i, base_seed=7)) for i in range(n)]
                for label, state, goal in cases:
                    opts = PlanOptions(seed=len(recs), mode=mode, clock="wall")
                    plan = planner.plan(state, goal, options=opts)
                    s = plan.stats
                    recs.append({"row": f"{obj} {mode} {label}", "wall": s.time_total - s.time_build,
                                 "work": dict(s.work), "status": plan.status})
                print(f"{obj} {mode} level {level}: {len(recs)} plans", flush=True)
    return recs


def modelled(rec: dict, costs: WorkCosts) -> float:
    return sum(getattr(costs, k) * v for k, v in rec["work"].items())


def fit(recs: list[dict]) -> WorkCosts:
    A = np.array([[r["work"].get(k, 0.0) for k in KINDS] for r in recs])
    b = np.array([r["wall"] for r in recs])
    # Relative errors matter (short plans as much as long ones): weight each plan by 1 / its wall time.
    w = 1.0 / np.maximum(b, 1e-3)
    x, _ = nnls(A * w[:, None], b * w)
    return WorkCosts(**{k: float(v) for k, v in zip(KINDS, x)})


def report(recs: list[dict], costs: WorkCosts) -> tuple[list[tuple], dict]:
    rows, out = [], {}
    for name in sorted({r["row"] for r in recs}) + ["all"]:
        rs = [r for r in recs if name in ("all", r["row"])]
        wall = np.array([r["wall"] for r in rs])
        model = np.array([modelled(r, costs) for r in rs])
        ratio = model / np.maximum(wall, 1e-9)
        out[name] = {"plans": len(rs), "wall_ms_median": 1e3 * float(np.median(wall)),
                     "model_ms_median": 1e3 * float(np.median(model)),
                     "median_ratio_of_medians": float(np.median(model) / np.median(wall)),
                     "ratio_median": float(np.median(ratio)), "ratio_p10": float(np.percentile(ratio, 10)),
                     "ratio_p90": float(np.percentile(ratio, 90))}
        e = out[name]
        rows.append((name, len(rs), f"{e['wall_ms_median']:.1f}", f"{e['model_ms_median']:.1f}",
                     f"{e['median_ratio_of_medians']:.2f}", f"{e['ratio_median']:.2f}",
                     f"{e['ratio_p10']:.2f}-{e['ratio_p90']:.2f}"))
    return rows, out


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    n = int(args[0]) if args else 30
    t0 = time.perf_counter()
    recs = collect(n)
    costs = fit(recs) if "--fit" in sys.argv else WORK_COSTS
    rows, out = report(recs, costs)
    print()
    print("costs per unit [us]: " + ", ".join(f"{k} {1e6 * getattr(costs, k):.2f}" for k in KINDS))
    print_table(rows, ("row", "plans", "wall ms med", "model ms med", "model/wall (medians)", "ratio med",
                       "ratio p10-p90"))
    path = save("calibrate_work", {"costs_us": {k: 1e6 * getattr(costs, k) for k in KINDS},
                                   "fitted": "--fit" in sys.argv, "rows": out, "target": "medians within 25 %",
                                   "wall_time_s": time.perf_counter() - t0})
    print(f"saved {path}")


if __name__ == "__main__":
    main()
