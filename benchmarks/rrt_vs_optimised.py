"""Raw RRT paths against optimised ones, timed by TOPPRA or by the smooth profile.

Runs the same seeded problems (levels 2-4, both objects; benchmarks/problems.py)
through these variants and prints and saves
(benchmarks/results/rrt_vs_optimised.json) per variant: success, planning time
per stage (median, p95), path length in joint space [rad] and object space
(pose distance), trajectory duration [s], peak and RMS joint jerk [rad/s^3] and
the largest contact drift [m] of the 1 kHz samples.

- ``rrt``: RRT + shortcut + TOPPRA (mode ``rrt_only``), the baseline of the ratios,
- ``rrt+opt``: RRT + shortcut + CasADi + TOPPRA (mode ``rrt_then_opt``),
- ``opt_first``: the optimisation from a straight line first, RRT + CasADi when it fails,
- the same three with the smooth (minimum-jerk) time scaling instead of TOPPRA.

Beside the paired ratios against ``rrt`` it reports two lower bounds that hold
for any rest-to-rest trajectory between a variant's own end points under the
same limits: the duration floor ``max(2 sqrt(|dp_i| / a_object), 2 sqrt(|dq_j| /
a_joint), |dq_j| / v)`` over object axes ``i`` and joints ``j`` (bang-bang), and
the RMS-jerk floor ``sqrt(120) |dq| / (3 T^3)`` at duration ``T`` (the
minimum of the integral of the squared jerk with zero end velocities and free
end accelerations is ``120 |dq|^2 / T^5``; the 3 is the square root of the 9
joints the RMS runs over), evaluated at 0.6 x the baseline's duration. The
fixed-rate tracking of the raw waypoints (the RRC 2020 system's execution) is
reported by its duration. Regrasps are off (``regrasp="never"``): every variant
returns one grasp's trajectory, the figures compare like with like.

Usage: python benchmarks/rrt_vs_optimised.py [N per level and object]   (default 20)
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _timing import print_table, save
from problems import problems

from rrc_opt import Pose
from rrc_opt.geometry import path_length
from rrc_opt.planning import Planner, PlanOptions
from rrc_opt.traj.timing import TimingOptions, fixed_rate_duration

VARIANTS = {"rrt": ("rrt_only", "time_optimal"), "rrt+opt": ("rrt_then_opt", "time_optimal"),
            "opt_first": ("opt_first", "time_optimal"), "rrt smooth": ("rrt_only", "smooth"),
            "rrt+opt smooth": ("rrt_then_opt", "smooth"), "opt_first smooth": ("opt_first", "smooth")}
JERK_FLOOR = np.sqrt(120.0) / 3.0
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
    o = TimingOptions()
    dq, dp = np.abs(plan.joints[-1] - plan.joints[0]), np.abs(plan.positions[-1] - plan.positions[0])
    floor = max(float(np.max(2 * np.sqrt(dp / o.object_acceleration_limit))),
                float(np.max(2 * np.sqrt(dq / o.acceleration_limit))), float(np.max(dq / o.velocity_limit)))
    return {
        "duration_floor": floor,
        "displacement_joint": float(np.linalg.norm(dq)),
        "fixed_rate_duration": float(fixed_rate_duration(plan.joints, plan.positions, planner.robot, o)),
        "duration": traj.duration,
        "jerk_peak": float(np.max(np.abs(jerk))),
        "jerk_rms": float(np.sqrt(np.mean(jerk**2))),
        "drift": drift,
        "length_joint": float(np.sum(np.linalg.norm(np.diff(plan.joints, axis=0), axis=1))),
        "length_object": path_length(plan.positions, plan.quaternions),
    }


def check_jerk_floor() -> float:
    """The sampled RMS-jerk metric of the free-end minimum-jerk motion against the closed-form floor
    (their ratio, ~1 when the 1 kHz metric measures what the bound bounds)."""
    T, D = 0.3, np.linspace(0.1, 0.9, 9)
    t = np.arange(0.0, T + 1e-12, 1e-3)
    u = t / T
    acc = np.outer(5.0 - 30.0 * u**2 + 20.0 * u**3, D) / T**2  # second derivative of 2.5u^2 - 2.5u^4 + u^5
    jerk = np.diff(acc, axis=0) / 1e-3
    return float(np.sqrt(np.mean(jerk**2)) / (JERK_FLOOR * np.linalg.norm(D) / T**3))


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    t_start = time.perf_counter()
    per = {v: [] for v in VARIANTS}
    for obj in ("cube", "cuboid"):
        planner = Planner(obj)
        planner.prepare()
        for level in (2, 3, 4):
            for k, (state, goal) in enumerate(problems(obj, level, n)):
                for name, (mode, profile) in VARIANTS.items():
                    plan = planner.plan(state, goal, options=PlanOptions(seed=k, mode=mode, regrasp="never",
                                                                    timing=TimingOptions(profile=profile)))
                    rec = {"obj": obj, "level": level, "seed": k, "found": plan.found and plan.trajectory is not None,
                           "produced_by": plan.produced_by, **{st: getattr(plan.stats, st) for st in STAGES}}
                    if rec["found"]:
                        rec.update(trajectory_figures(planner, plan))
                    per[name].append(rec)
            print(f"{obj} level {level} done ({time.perf_counter() - t_start:.0f} s)", flush=True)
    summary, rows = {}, []
    for name, recs in per.items():
        ok = [r for r in recs if r["found"]]
        def med(key, rs=ok):
            return float(np.median([r[key] for r in rs])) if rs else float("nan")
        def p95(key, rs=recs):
            return float(np.percentile([r[key] for r in rs], 95)) if rs else float("nan")
        summary[name] = {
            "success": len(ok) / len(recs),
            **{f"{st}_ms_median": 1e3 * float(np.median([r[st] for r in recs])) for st in STAGES},
            **{f"{st}_ms_p95": 1e3 * p95(st) for st in STAGES},
            **{f"{key}_median": med(key)
               for key in ("duration", "jerk_peak", "jerk_rms", "drift", "length_joint", "length_object")},
            "drift_max": float(max(r["drift"] for r in ok)) if ok else float("nan"),
            "produced_by": {p: sum(r["produced_by"] == p for r in recs) for p in ("rrt", "rrt+opt", "opt", "")},
        }
        s = summary[name]
        rows.append((name, f"{s['success']:.2f}", f"{s['time_total_ms_median']:.0f}/{s['time_total_ms_p95']:.0f}",
                     f"{s['time_opt_ms_median']:.0f}", f"{s['time_timing_ms_median']:.0f}",
                     f"{s['length_joint_median']:.2f}", f"{s['length_object_median']:.3f}",
                     f"{s['duration_median']:.3f}",
                     f"{s['jerk_peak_median']:.0f}", f"{s['jerk_rms_median']:.0f}", f"{s['drift_max'] * 1e3:.3f}"))
    # Paired ratios on the problems every variant solved.
    paired = {}
    base = {(r["obj"], r["level"], r["seed"]): r for r in per["rrt"] if r["found"]}
    for name in VARIANTS:
        rat_d, rat_j, extra, floor_d, floor_j, fixed = [], [], [], [], [], []
        for r in per[name]:
            b = base.get((r["obj"], r["level"], r["seed"]))
            if r["found"] and b is not None:
                rat_d.append(r["duration"] / b["duration"])
                rat_j.append(r["jerk_rms"] / b["jerk_rms"])
                extra.append(r["time_total"] - b["time_total"])
                floor_d.append(r["duration_floor"] / b["duration"])
                floor_j.append(JERK_FLOOR * r["displacement_joint"] / (0.6 * b["duration"]) ** 3 / b["jerk_rms"])
                fixed.append(r["duration"] / b["fixed_rate_duration"])
        floor_d, floor_j = np.array(floor_d), np.array(floor_j)
        paired[name] = {"problems": len(rat_d), "duration_ratio_median": float(np.median(rat_d)),
                        "jerk_rms_ratio_median": float(np.median(rat_j)),
                        "extra_planning_ms_median": 1e3 * float(np.median(extra)),
                        "duration_floor_ratio_median": float(np.median(floor_d)),
                        "jerk_floor_ratio_at_0.6_median": float(np.median(floor_j)),
                        "share_targets_attainable": float(np.mean((floor_d <= 0.6) & (floor_j <= 0.2))),
                        "duration_vs_raw_fixed_rate_median": float(np.median(fixed))}
    print_table(rows, ("variant", "success", "plan ms med/p95", "opt ms", "toppra ms", "joint len", "obj len",
                       "duration s", "jerk peak", "jerk rms", "drift mm"))
    for name, v in paired.items():
        print(f"{name} vs rrt on {v['problems']} shared problems: duration x{v['duration_ratio_median']:.2f}, "
              f"RMS jerk x{v['jerk_rms_ratio_median']:.3f}, planning +{v['extra_planning_ms_median']:.0f} ms; "
              f"floors: duration x{v['duration_floor_ratio_median']:.2f}, RMS jerk at 0.6 x duration "
              f"x{v['jerk_floor_ratio_at_0.6_median']:.2f}; both targets within the floors on "
              f"{100 * v['share_targets_attainable']:.0f} % of problems; duration vs the raw path at a fixed rate "
              f"x{v['duration_vs_raw_fixed_rate_median']:.2f} (medians)")
    print(f"jerk metric / jerk floor on the free-end minimum-jerk motion: {check_jerk_floor():.4f}")
    data = {"summary": summary, "paired": paired, "per_problem": per, "n": n, "jerk_floor_check": check_jerk_floor()}
    print(f"saved {save('rrt_vs_optimised', data)}")


if __name__ == "__main__":
    main()
