"""Episode benchmark: full RRC episodes on the MuJoCo simulation with :func:`rrc_opt.plan_and_execute`.

For each object and level, runs N episodes from seeded random starts (object
anywhere on the floor, random face up and yaw; fingers at the default
configuration) and prints and saves (benchmarks/results/bench_episode.json)
the median reward, the median and best final cost, the share of episodes that
end within 0.02 of the goal (RRC cost; about 4 mm at levels 1-3), plans and
drops per episode, and the wall time per episode (planning and simulation).
Planning time runs on the simulated clock (the robot holds still meanwhile).

Usage: python benchmarks/bench_episode.py [N] [duration_s]   (default 5 episodes of 120 s)
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _timing import print_table, save

from rrc_opt import State, TriFinger, evaluate_state, sample_goal, sample_initial_pose
from rrc_opt.control.episode import EpisodeOptions, plan_and_execute
from rrc_opt.model.mujoco_scene import build_scene
from rrc_opt.planning import PlanOptions, planner_for

REACHED = 0.02


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    duration = float(sys.argv[2]) if len(sys.argv) > 2 else 120.0
    t0 = time.perf_counter()
    q0 = TriFinger.load().default_q
    results, rows = {}, []
    for obj in ("cube", "cuboid"):
        scene = build_scene(obj)
        planner_for(obj).prepare()
        for level in (1, 2, 3, 4):
            recs = []
            for seed in range(n):
                rng = np.random.default_rng(1000 + seed)
                start = sample_initial_pose(obj, rng)
                goal = sample_goal(level, obj, rng)
                opts = EpisodeOptions(duration=duration, plan=PlanOptions(seed=seed))
                res = plan_and_execute(State(q0, np.zeros(9), start, obj), goal, options=opts, sim=scene)
                recs.append({"seed": seed, "reward": res.reward, "final_cost": res.final_cost,
                             "initial_cost": evaluate_state(goal, start), "plans": len(res.plans), "drops": res.drops,
                             "wall_planning": res.wall_time["planning"], "wall_total": res.wall_time["total"]})
            get = lambda key: np.array([r[key] for r in recs])  # noqa: E731
            entry = {
                "episodes": n, "duration_s": duration,
                "reward_median": float(np.median(get("reward"))),
                "reward_if_held_at_start_median": float(np.median(-get("initial_cost") * duration * 1000)),
                "final_cost_median": float(np.median(get("final_cost"))),
                "final_cost_min": float(np.min(get("final_cost"))),
                f"share_final_cost_le_{REACHED}": float(np.mean(get("final_cost") <= REACHED)),
                "plans_mean": float(np.mean(get("plans"))), "drops_mean": float(np.mean(get("drops"))),
                "wall_s_median": float(np.median(get("wall_total"))),
                "wall_planning_s_median": float(np.median(get("wall_planning"))),
                "per_episode": recs,
            }
            results[f"{obj}/level{level}"] = entry
            rows.append((obj, str(level), f"{entry['reward_median']:.0f}", f"{entry['reward_if_held_at_start_median']:.0f}",
                         f"{entry['final_cost_median']:.4f}", f"{entry[f'share_final_cost_le_{REACHED}']:.2f}",
                         f"{entry['plans_mean']:.1f}", f"{entry['drops_mean']:.1f}", f"{entry['wall_s_median']:.1f}"))
            print(*rows[-1], flush=True)
    print()
    print_table(rows, ("object", "level", "reward med", "held at start", "final cost med", f"final<={REACHED}",
                       "plans", "drops", "wall s"))
    print(f"saved {save('bench_episode', {'results': results, 'wall_time_s': time.perf_counter() - t0})}")


if __name__ == "__main__":
    main()
