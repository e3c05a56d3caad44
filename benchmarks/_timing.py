"""Timing helpers shared by the benchmark scripts."""

from __future__ import annotations

import json
import pathlib
import platform
import time

import numpy as np

RESULTS = pathlib.Path(__file__).resolve().parent / "results"


def time_call(fn, number: int, repeats: int = 7) -> dict:
    """Median and spread of the time per call [µs] over ``repeats`` runs of ``number`` calls."""
    fn()  # warm-up
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        per_call.append((time.perf_counter() - t0) / number * 1e6)
    return {"median_us": float(np.median(per_call)), "min_us": float(np.min(per_call)),
            "max_us": float(np.max(per_call)), "repeats": repeats, "calls_per_repeat": number}


def machine() -> dict:
    import os

    return {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()}


def save(name: str, data: dict) -> pathlib.Path:
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    data = {"machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M:%S"), **data}
    path.write_text(json.dumps(data, indent=2))
    return path


def print_table(rows: list[tuple], header: tuple) -> None:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(str(h).ljust(w) for h, w in zip(header, widths))
    print(line)
    print("-" * len(line))
    for r in rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))


def run_cells(specs: list, name: str, jobs: int, script: str) -> tuple[list[dict], float, str, list[dict]]:
    """Run the episodes ``specs`` through the sweep runner into ``results/episodes/<name>`` (resuming what is
    there), printing each row as it comes and then the summary table: (rows, wall time [s], the command that
    made them, the summary entries)."""
    import sys

    from rrc_opt.evaluation import run_sweep, summary_markdown, write_summary

    out = RESULTS / "episodes" / name
    t0 = time.perf_counter()
    done = [0]

    def progress(row: dict) -> None:
        done[0] += 1
        print(f"{done[0]}/{len(specs)} {row['object']} l{row['level']} #{row['seed']} {row['variant']}: "
              f"{row['status']} reward {row['reward']} wall {row['wall_total']:.1f} s", flush=True)

    rows = run_sweep(specs, out, jobs=jobs, resume=True, on_row=progress)
    wall = time.perf_counter() - t0
    command = f"python benchmarks/{script} " + " ".join(sys.argv[1:])
    entries = write_summary(rows, out, command)
    print(summary_markdown(entries, command))
    return rows, wall, command, entries
