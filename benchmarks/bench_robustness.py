"""Robustness benchmark: episodes seen through the camera model, in randomised worlds and with faults injected,
against the exact observation on the same seeds, through the sweep runner.

The variants are :data:`rrc_opt.evaluation.ROBUSTNESS`: ``default`` (the exact pose at 1 kHz), ``tracker``
(the object's camera profile and joint noise, :data:`rrc_opt.model.observation.PROFILES`),
``tracker+random`` (that, with mass, friction, size, torque gain and joint damping drawn per episode),
``faults`` (the exact observation; a finger blocked at 1 s for 0.5 s, a knock at 3 s, a drop at 6 s) and
``tracker+random+faults`` (everything, with a camera blackout from 2 s to 3 s). Prints, per object and level:

- the summary table (reward mean ± std and median, share ending within 0.02 of the goal, drops, plans);
- each variant's reward change against ``default`` over the same seeds, ``(mean(variant) - mean(default)) /
  |mean(default)|`` (-20 %: a fifth of the reward lost), with the paired mean difference and its standard
  error;
- the share of the ``faults`` episodes ending within 0.02 of the goal at levels 1-3;
- how many episodes raised (``status`` ``error``) or held still after a loop error (``loop_error``).

Results: benchmarks/results/bench_robustness.json, rows in benchmarks/results/episodes/robustness/ (an
interrupted run resumes).

Usage: python benchmarks/bench_robustness.py [N] [duration_s] [--objects cube,cuboid] [--levels 1,2,3,4]
[--jobs J] [--variants default,tracker,...] (default 20 episodes of 120 s, all cores, every variant)
"""

from __future__ import annotations

import argparse
import math
import os
from typing import Any

import numpy as np
from _timing import run_cells, save

from rrc_opt.evaluation import ROBUSTNESS, VARIANTS, paired, sweep_specs


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("episodes", nargs="?", type=int, default=20)
    parser.add_argument("duration", nargs="?", type=float, default=120.0)
    parser.add_argument("--objects", default="cube,cuboid")
    parser.add_argument("--levels", default="1,2,3,4")
    parser.add_argument("--jobs", type=int, default=os.cpu_count())
    parser.add_argument("--variants", default=",".join(ROBUSTNESS), help="a subset of the robustness variants")
    args = parser.parse_args()
    names = args.variants.split(",")
    if names[0] != "default" or not set(names) <= set(ROBUSTNESS):
        parser.error(f"--variants: 'default' first, then some of {', '.join(ROBUSTNESS[1:])}")
    variants = {n: VARIANTS[n] for n in names}
    specs = sweep_specs(args.objects.split(","), [int(v) for v in args.levels.split(",")], args.episodes, variants,
                        args.duration)
    rows, wall, command, entries = run_cells(specs, "robustness", args.jobs, "bench_robustness.py")
    means = {(e["object"], e["level"], e["variant"]): e["reward_mean"] for e in entries}
    losses: list[dict[str, Any]] = []
    print("\n| object | level | variant | reward vs default | paired Δ (mean ± s.e.) |\n|---|---|---|---|---|")
    for v in names[1:]:
        for p in paired(rows, v, "default"):
            base, mine = means.get((p["object"], p["level"], "default")), means.get((p["object"], p["level"], v))
            change = None if not base or mine is None else (mine - base) / abs(base)  # -0.2: 20 % lost
            losses.append({**p, "variant": v, "reward_change": change})
            sem = "—" if p["sem"] is None else f"{p['sem']:.0f}"
            shown = "—" if change is None else f"{change:+.0%}"
            print(f"| {p['object']} | {p['level']} | {v} | {shown} | {p['mean']:+.0f} ± {sem} |")
    faulty = [r for r in rows if r["variant"] == "faults" and r["level"] in (1, 2, 3) and r["final_cost"] is not None]
    within = float(np.mean([r["final_cost"] <= 0.02 for r in faulty])) if faulty else math.nan
    errors = sum(r["status"] == "error" for r in rows)
    loop_errors = sum(r["status"] == "loop_error" for r in rows)
    print(f"\nfaults, levels 1-3: {within:.0%} of {len(faulty)} episodes end within 0.02 of the goal")
    print(f"{len(rows)} episodes: {errors} raised, {loop_errors} held still after a loop error; this run {wall:.0f} s "
          f"with {args.jobs} jobs")
    data = {"cells": entries, "losses": losses, "faults_within_l123": within, "errors": errors,
            "loop_errors": loop_errors, "episodes": len(rows), "command": command, "wall_time_s": wall,
            "jobs": args.jobs}
    print(f"saved {save('bench_robustness', data)}")


if __name__ == "__main__":
    main()
