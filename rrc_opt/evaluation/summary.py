"""Summaries of a sweep's rows: per object, level and variant, the reward (mean, std, median), the share of
episodes that end within 0.02 of the goal, the median time to first reach it, drops and plans."""

from __future__ import annotations

import json
import math
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..control.runner import REACH_COST

__all__ = ["summarise", "summary_markdown", "write_summary", "paired"]

Row = dict[str, Any]


def _cells(rows: Sequence[Row]) -> dict[tuple[str, int, str], list[Row]]:
    cells: dict[tuple[str, int, str], list[Row]] = {}
    for r in rows:
        cells.setdefault((r["object"], r["level"], r["variant"]), []).append(r)
    return cells


def summarise(rows: Sequence[Row]) -> list[dict[str, Any]]:
    """One entry per (object, level, variant), sorted, over its rows without errors.

    Entries: ``object``, ``level``, ``variant``, ``episodes`` (rows), ``errors`` (rows without a reward),
    ``loop_errors`` (episodes whose loop failed and held still to the end; their rewards count), ``reward_mean``,
    ``reward_std`` (sample standard deviation), ``reward_median``, ``final_within`` (share with final cost
    <= 0.02), ``reach_time_median`` [s] (episodes that never reach count as never: None when half or more
    never do), ``reached`` (share that reached at some time), ``drops_mean``, ``plans_mean``,
    ``bound_ratio_median`` (the median of reward / the problem's lower-bound reward, >= 1), ``wall_total_median``
    [s]."""
    out = []
    for (obj, level, variant), cell in sorted(_cells(rows).items()):
        ok = [r for r in cell if r["reward"] is not None]  # "ok" and "loop_error" rows: the episode ran out
        rew = np.array([r["reward"] for r in ok], dtype=float)
        reach = np.array([math.inf if r["reach_time"] is None else r["reach_time"] for r in ok], dtype=float)
        med_reach = float(np.median(reach)) if len(ok) else math.inf
        out.append({
            "object": obj, "level": level, "variant": variant, "episodes": len(cell), "errors": len(cell) - len(ok),
            "loop_errors": sum(r["status"] == "loop_error" for r in cell),
            "reward_mean": float(rew.mean()) if len(ok) else None,
            "reward_std": float(rew.std(ddof=1)) if len(ok) > 1 else None,
            "reward_median": float(np.median(rew)) if len(ok) else None,
            "final_within": float(np.mean([r["final_cost"] <= REACH_COST for r in ok])) if ok else None,
            "reach_time_median": med_reach if math.isfinite(med_reach) else None,
            "reached": float(np.mean(np.isfinite(reach))) if len(ok) else None,
            "drops_mean": float(np.mean([r["drops"] for r in ok])) if ok else None,
            "plans_mean": float(np.mean([r["plans"] for r in ok])) if ok else None,
            "bound_ratio_median": _bound_ratio(ok),
            "wall_total_median": float(np.median([r["wall_total"] for r in cell])),
        })
    return out


def _bound_ratio(rows: Sequence[Row]) -> float | None:
    ratios = [r["reward"] / r["reward_bound"] for r in rows if r.get("reward_bound") not in (None, 0.0)]
    return float(np.median(ratios)) if ratios else None


def paired(rows: Sequence[Row], variant: str, baseline: str) -> list[dict[str, Any]]:
    """Per (object, level): the reward difference ``variant - baseline`` on the episodes both ran without
    error (same seeds): its mean, the standard error of the mean, and how many of the pairs it won."""
    by: dict[tuple[str, int, int, str], float] = {
        (r["object"], r["level"], r["seed"], r["variant"]): r["reward"] for r in rows if r["reward"] is not None}
    out = []
    for obj, level in sorted({(r["object"], r["level"]) for r in rows}):
        d = np.array([by[(obj, level, s, variant)] - by[(obj, level, s, baseline)]
                      for (o, lv, s, v) in by if (o, lv, v) == (obj, level, variant) and (o, lv, s, baseline) in by])
        if len(d):
            out.append({"object": obj, "level": level, "pairs": len(d), "mean": float(d.mean()),
                        "sem": float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else None,
                        "wins": int(np.sum(d > 0))})
    return out


def _f(v: float | None, fmt: str) -> str:
    return "—" if v is None else format(v, fmt)


def summary_markdown(entries: Sequence[dict[str, Any]], command: str = "") -> str:
    """A Markdown table of :func:`summarise` entries, with the command that made it."""
    lines = []
    if command:
        lines += [f"Made by: `{command}`", ""]
    lines += ["| object | level | variant | episodes | reward mean ± std | reward median | final ≤ 0.02 | "
              "reach median [s] | drops | plans | reward / bound |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in entries:
        err = f" ({e['errors']} errors)" if e["errors"] else ""
        if e.get("loop_errors"):
            err += f" ({e['loop_errors']} held still after a loop error)"
        lines.append(
            f"| {e['object']} | {e['level']} | {e['variant']} | {e['episodes']}{err} | "
            f"{_f(e['reward_mean'], '.0f')} ± {_f(e['reward_std'], '.0f')} | {_f(e['reward_median'], '.0f')} | "
            f"{_f(e['final_within'], '.2f')} | {_f(e['reach_time_median'], '.2f')} | {_f(e['drops_mean'], '.2f')} | "
            f"{_f(e['plans_mean'], '.1f')} | {_f(e.get('bound_ratio_median'), '.1f')} |")
    return "\n".join(lines) + "\n"


def write_summary(rows: Sequence[Row], out: str | pathlib.Path, command: str = "") -> list[dict[str, Any]]:
    """Write ``out/summary.md`` and ``out/summary.json`` for ``rows``; returns the entries."""
    entries = summarise(rows)
    folder = pathlib.Path(out)
    (folder / "summary.md").write_text(summary_markdown(entries, command), encoding="utf-8")
    (folder / "summary.json").write_text(json.dumps({"command": command, "cells": entries}, indent=1),
                                         encoding="utf-8")
    return entries
