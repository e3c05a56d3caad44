"""Episode benchmark: full RRC episodes on the MuJoCo simulation, through the sweep runner.

Runs ``rrc_opt.evaluation.run_sweep`` over both objects, levels 1-4 and N seeded episodes per cell (episode i
of a cell always has the same start and goal, :func:`rrc_opt.evaluation.episode_problem`), for the default
options or the named variants, in a pool of JOBS processes; prints the summary table (reward mean ± std and
median, share ending within 0.02 of the goal, median time to first reach it, drops and plans per episode)
and the wall time per episode, and saves them to benchmarks/results/bench_episode.json (the rows stay in
benchmarks/results/episodes/<name>/episodes.jsonl, so an interrupted run resumes).

Usage: python benchmarks/bench_episode.py [N] [duration_s] [--variants a,b|ablations] [--jobs J] [--name NAME]
(default 20 episodes of 120 s, the default options, all cores)
"""

from __future__ import annotations

import argparse
import os

import numpy as np
from _timing import run_cells, save

from rrc_opt.evaluation import ABLATIONS, VARIANTS, sweep_specs


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("episodes", nargs="?", type=int, default=20)
    parser.add_argument("duration", nargs="?", type=float, default=120.0)
    parser.add_argument("--variants", default="default")
    parser.add_argument("--objects", default="cube,cuboid")
    parser.add_argument("--levels", default="1,2,3,4")
    parser.add_argument("--jobs", type=int, default=os.cpu_count())
    parser.add_argument("--name", default=None, help="results folder name (default: from the variants)")
    args = parser.parse_args()
    names = list(ABLATIONS) if args.variants == "ablations" else args.variants.split(",")
    variants = {n: VARIANTS[n] for n in names}
    specs = sweep_specs(args.objects.split(","), [int(v) for v in args.levels.split(",")], args.episodes, variants,
                        args.duration)
    name = args.name or args.variants.replace(",", "+")
    rows, wall, command, entries = run_cells(specs, name, args.jobs, "bench_episode.py")
    per_episode = float(np.median([r["wall_total"] for r in rows]))
    print(f"{len(rows)} episodes; wall time per episode median {per_episode:.1f} s; this run {wall:.0f} s with "
          f"{args.jobs} jobs")
    data = {"cells": entries, "command": command, "wall_time_s": wall, "wall_per_episode_median_s": per_episode,
            "jobs": args.jobs}
    print(f"saved {save('bench_episode' if name == 'default' else f'bench_episode_{name}', data)}")


if __name__ == "__main__":
    main()
