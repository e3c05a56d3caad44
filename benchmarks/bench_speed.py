"""Episode speed: the wall time of RRC episodes against the bare physics of the same steps, and sweep throughput.

For each episode (object, level, seed; 120 s of simulated time by default) the script measures, in one run:

- ``episode``: the wall time of ``rrc_opt.evaluation.run_episode`` (total, and its planning and simulation
  parts), median over the repeats (the first episode of the process, which builds the scene and the
  optimiser's problems, is run once before and not counted);
- ``physics``: the bare MuJoCo time of the same steps: the episode's motor commands are recorded (one
  more run, untimed), the scene is reset to the episode's start, and ``mj_step`` is replayed with those
  commands, nothing else in the loop (the same contacts: the replay ends in the episode's final state,
  which is checked); median over the repeats;
- the ratios of the episode's total and simulation wall times to the physics time, and of the CPU times
  (``time.process_time``: the same ratio, less sensitive to other processes on the machine).

Then throughput: two episodes through ``rrc_opt.evaluation.run_sweep`` with ``jobs=2`` (a process pool)
and with ``jobs=1`` (in one fresh process), both from a cold start (imports, scene and optimiser builds), as
episodes per hour and the pool's speed-up.

Results go to ``benchmarks/results/bench_speed.json`` under the label given (``--label``, default
"after"); the other labels already in the file are kept, so a run on the original code (``--label
before``) and one on the current code end up side by side.

Usage: python benchmarks/bench_speed.py [--episodes cube:3:0,cuboid:2:0] [--duration 120] [--repeats 3]
       [--label after] [--set control_period=0.001] [--no-pool]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import multiprocessing
import statistics
import sys
import tempfile
import time
from typing import Any

import mujoco
import numpy as np
from _timing import RESULTS, machine

from rrc_opt.evaluation import EpisodeSpec, episode_problem, parse_override, run_episode, run_sweep, sweep
from rrc_opt.model import mujoco_scene
from rrc_opt.model.mujoco_scene import MujocoScene


def record_commands(spec: EpisodeSpec) -> tuple[list[tuple[np.ndarray, np.ndarray | None, int]], dict[str, Any]]:
    """Run the episode once with every ``MujocoScene.advance`` recorded: (the motors' controls before it, the
    control increment per step or None, the steps) per call, and the episode's row."""
    calls: list[tuple[np.ndarray, np.ndarray | None, int]] = []
    advance = MujocoScene.advance

    def recording(self: MujocoScene, n: int, increment: np.ndarray | None, poses: np.ndarray) -> None:
        calls.append((self.data.ctrl.copy(), None if increment is None else increment.copy(), int(n)))
        advance(self, n, increment, poses)

    mujoco_scene.MujocoScene.advance = recording  # type: ignore[method-assign]
    try:
        row = run_episode(spec)
    finally:
        mujoco_scene.MujocoScene.advance = advance  # type: ignore[method-assign]
    return calls, row


def replay(scene: MujocoScene, spec: EpisodeSpec,
           calls: list[tuple[np.ndarray, np.ndarray | None, int]]) -> tuple[float, float, np.ndarray]:
    """Wall and CPU time [s] of the bare replay of the recorded controls from the episode's start (``mj_step``
    and the control updates alone, with the episode's joint PD gains), and the object's final position (m)."""
    state, _ = episode_problem(spec.obj, spec.level, spec.index, spec.base_seed)
    control = spec.options().control
    scene.set_pd_gains(control.kp, control.kd)
    scene.reset(state.q, state.dq, state.object_pose)
    m, d = scene.model, scene.data
    ctrl = d.ctrl
    step = mujoco.mj_step
    t0, c0 = time.perf_counter(), time.process_time()
    for u, inc, n in calls:
        ctrl[:] = u
        if inc is None:
            for _ in range(n):
                step(m, d)
        else:
            for _ in range(n):
                step(m, d)
                ctrl += inc
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return wall, cpu, scene.object_pose().position.copy()


def bench_episode(spec: EpisodeSpec, repeats: int) -> dict[str, Any]:
    calls, row = record_commands(spec)
    final = sweep.platform_for(spec.obj, spec.options()).true_object_pose().position.copy()  # run_episode's scene
    steps = sum(n for _, _, n in calls)
    if row["status"] != "ok" or steps != row["steps"]:
        raise RuntimeError(f"episode {spec} failed or its steps were not all recorded: {row}")
    rows, cpu = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        r = run_episode(spec)
        cpu.append(time.process_time() - c0)
        if r["reward"] != row["reward"]:
            print(f"  note: reward {r['reward']!r}, the recorded run's {row['reward']!r}")
        rows.append(r)
    scene = spec.options().scene.build(spec.obj)
    physics, physics_cpu, offset = [], [], 0.0
    for _ in range(repeats):
        wall, c, end = replay(scene, spec, calls)
        physics.append(wall)
        physics_cpu.append(c)
        offset = max(offset, float(np.linalg.norm(end - final)))
    med = statistics.median
    total = med(r["wall_total"] for r in rows)
    simulation = med(r["wall_simulation"] for r in rows)
    phys = med(physics)
    return {
        "episode": f"{spec.obj}:{spec.level}:{spec.index}", "duration_s": spec.duration, "steps": steps,
        "reward": row["reward"], "plans": row["plans"],
        "wall_total_s": total, "wall_planning_s": med(r["wall_planning"] for r in rows),
        "wall_simulation_s": simulation, "physics_s": phys,
        "ratio_total": total / phys, "ratio_simulation": simulation / phys,
        "us_per_step_total": 1e6 * total / steps, "us_per_step_physics": 1e6 * phys / steps,
        "cpu_total_s": med(cpu), "physics_cpu_s": med(physics_cpu), "ratio_cpu": med(cpu) / med(physics_cpu),
        "replay_final_offset_m": offset, "repeats": repeats,
        "wall_total_runs_s": [r["wall_total"] for r in rows], "physics_runs_s": physics,
    }


def _sweep(specs: list[EpisodeSpec], folder: str, jobs: int) -> list[dict[str, Any]]:
    return run_sweep(specs, folder, jobs=jobs)


def bench_pool(specs: list[EpisodeSpec]) -> dict[str, Any]:
    """Wall time of the sweep of ``specs`` with jobs=2 and with jobs=1, each started from a fresh process (the
    pool's workers start cold; jobs=1 runs in one fresh process, so that both pay the same start-up)."""
    out: dict[str, Any] = {"episodes": [f"{s.obj}:{s.level}:{s.index}" for s in specs]}
    ctx = multiprocessing.get_context("spawn")
    for jobs in (2, 1):
        with tempfile.TemporaryDirectory() as folder:
            t0 = time.perf_counter()
            if jobs == 1:
                with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
                    rows = pool.submit(_sweep, specs, folder, 1).result()
            else:
                rows = _sweep(specs, folder, jobs)
            wall = time.perf_counter() - t0
        if any(r["status"] != "ok" for r in rows):
            raise RuntimeError(f"a sweep episode failed: {rows}")
        out[f"jobs{jobs}"] = {"wall_s": wall, "episodes_per_hour": 3600.0 * len(specs) / wall,
                              "rewards": sorted(r["reward"] for r in rows),
                              "wall_total_s": sorted(r["wall_total"] for r in rows)}
    out["speedup"] = out["jobs1"]["wall_s"] / out["jobs2"]["wall_s"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", default="cube:3:0,cuboid:2:0", help="object:level:seed,...")
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--label", default="after")
    parser.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                        help="an option override of every episode, e.g. control_period=0.001")
    parser.add_argument("--no-pool", action="store_true")
    args = parser.parse_args()
    overrides = tuple(sorted(parse_override(text) for text in args.set))
    specs = []
    for item in args.episodes.split(","):
        obj, level, seed = item.split(":")
        specs.append(EpisodeSpec(obj, int(level), int(seed), duration=args.duration, overrides=overrides))
    run_episode(EpisodeSpec(specs[0].obj, specs[0].level, specs[0].index, duration=1.0))  # builds, off the clock
    results = []
    for spec in specs:
        r = bench_episode(spec, args.repeats)
        results.append(r)
        print(f"{r['episode']} ({r['steps']} steps, {r['plans']} plans): episode {r['wall_total_s']:.2f} s "
              f"(planning {r['wall_planning_s']:.2f}, simulation {r['wall_simulation_s']:.2f}); physics "
              f"{r['physics_s']:.2f} s; ratio {r['ratio_total']:.2f} (simulation {r['ratio_simulation']:.2f}); "
              f"{r['us_per_step_total']:.1f} us/step against {r['us_per_step_physics']:.1f}; "
              f"CPU {r['cpu_total_s']:.2f} s against {r['physics_cpu_s']:.2f} s (ratio {r['ratio_cpu']:.2f}); "
              f"replay offset "
              f"{r['replay_final_offset_m']:.1e} m", flush=True)
    entry: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine(),
        "command": "python benchmarks/bench_speed.py " + " ".join(sys.argv[1:]),
        "overrides": dict(overrides),
        "episodes": results,
        "ratio_total_median": statistics.median(r["ratio_total"] for r in results),
        "ratio_simulation_median": statistics.median(r["ratio_simulation"] for r in results),
        "wall_total_median_s": statistics.median(r["wall_total_s"] for r in results),
    }
    if not args.no_pool:
        pool = bench_pool(specs[:2] if len(specs) >= 2 else specs * 2)
        entry["pool"] = pool
        print(f"2 episodes: jobs=2 {pool['jobs2']['wall_s']:.1f} s ({pool['jobs2']['episodes_per_hour']:.0f}/h), "
              f"jobs=1 {pool['jobs1']['wall_s']:.1f} s ({pool['jobs1']['episodes_per_hour']:.0f}/h); speed-up "
              f"{pool['speedup']:.2f}")
    path = RESULTS / "bench_speed.json"
    data = json.loads(path.read_text()) if path.is_file() else {}
    data[args.label] = entry
    RESULTS.mkdir(exist_ok=True)
    path.write_text(json.dumps(data, indent=2))
    print(f"saved {path} [{args.label}]")


if __name__ == "__main__":
    main()
