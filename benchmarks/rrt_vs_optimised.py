"""Raw RRT paths against optimised ones, timed by TOPPRA.

Runs the same seeded problems (levels 2-4, both objects; benchmarks/problems.py)
through three variants and prints and saves
(benchmarks/results/rrt_vs_optimised.json) per variant: success, planning time
per stage (median, p95), path length in joint space [rad] and object space
(pose distance), trajectory duration [s], peak and RMS joint jerk [rad/s^3] and
the largest contact drift [m] of the 1 kHz samples.

- ``rrt``: RRT + shortcut + TOPPRA (mode ``rrt_only``),
- ``rrt+opt``: RRT + shortcut + CasADi + TOPPRA (mode ``rrt_then_opt``),
- ``opt_first``: the optimisation from a straight line first, RRT + CasADi when it fails.

Usage: python benchmarks/rrt_vs_optimised.py [N per level and object]   (default 20)
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _timing import print_table, save
from problems import problems

from rrc_opt import Pose
from rrc_opt.planning import PlanOptions, Planner
from rrc_opt.traj.rrt import path_length

VARIANTS = {"rrt": "rrt_only", "rrt+opt": "rrt_then_opt", "opt_first": "opt_first"}
STAGES = ("time_grasp", "time_rrt", "time_shortcut", "time_opt", "time_timing", "time_total")


def trajectory_figures(planner: Planner, plan) -> dict:
    traj = plan.trajectory
    s = traj.sample(1000.0)
    dt = np.diff(s["t"])
    jerk = np.diff(s["ddq"], axis=0) / dt[:, None]
    g = plan.grasp
    drift = 0.0
    tips = planner.robot.fingertip_positions_batch(s["q"])
    for k in range(len(s["t"])):
        tgt = g.tip_targets(Pose(s["positions"][k], s["quaternions"][k]))
        drift = max(drift, float(np.max(np.linalg.norm(tips[k][g.active] - tgt[g.active], axis=1))))
    return {
        "duration": traj.duration,
        "jerk_peak": float(np.max(np.abs(jerk))),
        "jerk_rms": float(np.sqrt(np.mean(jerk**2))),
        "drift": drift,
        "length_joint": float(np.sum(np.linalg.norm(np.diff(plan.joints, axis=0), axis=1))),
        "length_object": path_length(plan.positions, plan.quaternions),
    }


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    t_start = time.perf_counter()
    per = {v: [] for v in VARIANTS}
    for obj in ("cube", "cuboid"):
        planner = Planner(obj)
        planner.prepare()
        for level in (2, 3, 4):
            for k, (state, goal) in enumerate(problems(obj, level, n)):
                for name, mode in VARIANTS.items():
                    plan = planner.plan(state, goal, PlanOptions(seed=k, mode=mode))
                    rec = {"obj": obj, "level": level, "seed": k, "found": plan.found and plan.trajectory is not None,
                           "produced_by": plan.produced_by, **{st: plan.stats.get(st, 0.0) for st in STAGES}}
                    if rec["found"]:
                        rec.update(trajectory_figures(planner, plan))
                    per[name].append(rec)
            print(f"{obj} level {level} done ({time.perf_counter() - t_start:.0f} s)", flush=True)
    summary, rows = {}, []
    for name, recs in per.items():
        ok = [r for r in recs if r["found"]]
        med = lambda key, rs=ok: float(np.median([r[key] for r in rs])) if rs else float("nan")
        p95 = lambda key, rs=recs: float(np.percentile([r[key] for r in rs], 95)) if rs else float("nan")
        summary[name] = {
            "success": len(ok) / len(recs),
            **{f"{st}_ms_median": 1e3 * float(np.median([r[st] for r in recs])) for st in STAGES},
            **{f"{st}_ms_p95": 1e3 * p95(st) for st in STAGES},
            **{f"{key}_median": med(key) for key in ("duration", "jerk_peak", "jerk_rms", "drift", "length_joint", "length_object")},
            "drift_max": float(max(r["drift"] for r in ok)) if ok else float("nan"),
            "produced_by": {p: sum(r["produced_by"] == p for r in recs) for p in ("rrt", "rrt+opt", "opt", "")},
        }
        s = summary[name]
        rows.append((name, f"{s['success']:.2f}", f"{s['time_total_ms_median']:.0f}/{s['time_total_ms_p95']:.0f}",
                     f"{s['time_opt_ms_median']:.0f}", f"{s['time_timing_ms_median']:.0f}",
                     f"{s['length_joint_median']:.2f}", f"{s['length_object_median']:.3f}", f"{s['duration_median']:.3f}",
                     f"{s['jerk_peak_median']:.0f}", f"{s['jerk_rms_median']:.0f}", f"{s['drift_max'] * 1e3:.3f}"))
    # Paired ratios on the problems every variant solved.
    paired = {}
    base = {(r["obj"], r["level"], r["seed"]): r for r in per["rrt"] if r["found"]}
    for name in ("rrt+opt", "opt_first"):
        rat_d, rat_j, extra = [], [], []
        for r in per[name]:
            b = base.get((r["obj"], r["level"], r["seed"]))
            if r["found"] and b is not None:
                rat_d.append(r["duration"] / b["duration"])
                rat_j.append(r["jerk_rms"] / b["jerk_rms"])
                extra.append(r["time_total"] - b["time_total"])
        paired[name] = {"problems": len(rat_d), "duration_ratio_median": float(np.median(rat_d)),
                        "jerk_rms_ratio_median": float(np.median(rat_j)),
                        "extra_planning_ms_median": 1e3 * float(np.median(extra))}
    print_table(rows, ("variant", "success", "plan ms med/p95", "opt ms", "toppra ms", "joint len", "obj len",
                       "duration s", "jerk peak", "jerk rms", "drift mm"))
    for name, v in paired.items():
        print(f"{name} vs rrt on {v['problems']} shared problems: duration x{v['duration_ratio_median']:.2f}, "
              f"RMS jerk x{v['jerk_rms_ratio_median']:.3f}, planning +{v['extra_planning_ms_median']:.0f} ms (medians)")
    print(f"saved {save('rrt_vs_optimised', {'summary': summary, 'paired': paired, 'per_problem': per, 'n': n})}")


if __name__ == "__main__":
    main()
